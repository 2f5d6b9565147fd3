# Generates shaders/linalg_matmul.wgsl, linalg_matmul_common.wgsl and linalg_matmul_subgroups.wgsl
# (the chosen variant: python3 tools/shadergen/matmul.py shaders 8 3 8 8 1; .ci/run checks the
# committed files equal its output).
# Arguments: output folder, rows per invocation, vec4 column groups, invocations along columns
# and rows, vec4-along-k loads.
import sys
out_dir = sys.argv[1] if len(sys.argv) > 1 else "shaders"
R = int(sys.argv[2]) if len(sys.argv) > 2 else 8   # rows per invocation
CV = int(sys.argv[3]) if len(sys.argv) > 3 else 2  # vec4 column groups per invocation
LX = int(sys.argv[4]) if len(sys.argv) > 4 else 8  # invocations along columns
LY = int(sys.argv[5]) if len(sys.argv) > 5 else 8  # invocations along rows
AVEC = int(sys.argv[6]) if len(sys.argv) > 6 else 0  # trans: load A and B as vec4 along k
C = 4 * CV
WG = LX * LY
TM = R * LY
TN = C * LX
TAIL_R = 1
TM_MAIN = R * LY
o = []
w = o.append
w(f"""// Batched matmul with fused epilogue: C = act(alpha * A · op(B) + bias).
// A is (M, K) row-major with row stride a_ld; op(B) is B (K, N) or, with TRANS_B, B^T where
// B is (N, K) (the nn.Linear weight layout). Batch index = i0 * batch1 + i1, each operand
// has its own strides for i0 and i1 (0 broadcasts).
//
// Tuned for lavapipe (llvmpipe runs 8 invocations as one 8-wide SIMD vector; every storage
// load inside a loop is gathered lane by lane, so the kernel maximises FMAs per loaded
// element): in `matmul` a workgroup of {WG} owns {TM} rows x {TN} columns of C, each
// invocation {R} rows x {C} columns in {R*CV} named vec4 accumulators (dynamically indexed
// private arrays spill). `matmul_tail_rows` ({TAIL_R} row per invocation, {TAIL_R * LY} rows per
// workgroup) takes the last M mod {TM} rows, so M = 193 does not cost a fourth full tile.
// Rows and columns past the edge are clamped to valid memory and never stored.
// requires: elementwise_activation.wgsl

struct MatmulParams {{
    m: u32,
    n: u32,
    k: u32,
    batch1: u32,
    a_offset: u32,
    a_ld: u32,
    a_stride0: u32,
    a_stride1: u32,
    b_offset: u32,
    b_ld: u32,
    b_stride0: u32,
    b_stride1: u32,
    c_offset: u32,
    c_ld: u32,
    c_stride0: u32,
    c_stride1: u32,
    bias_offset: u32,
    tiles_n: u32,
    tiles_m: u32,
    batch: u32,
    alpha: f32,
    act_param: f32,
    _pad0: u32,
    _pad1: u32,
}}

override TRANS_B: bool = false;
override HAS_BIAS: bool = false;
// The bias is per row of C (a 1 × 1 convolution W · x: one per output channel), not per column.
override BIAS_ROWS: bool = false;
override ACT: u32 = 0u;
// A rows and offsets are multiples of 4, so A can be read as aligned vec4.
override VEC_A: bool = false;
// B rows, offsets and N (non-transposed) or K (transposed) are multiples of 4.
override VEC_B: bool = false;

const AVEC_NT: bool = {"true" if AVEC else "false"};

@group(0) @binding(0) var<uniform> params: MatmulParams;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;
// The same A and B buffers bound again as scalars: indexing a vec4 by a runtime component
// (a[i / 4u][i % 4u]) costs CPU drivers a select per load, which made odd-K products several
// times slower.
@group(0) @binding(5) var<storage, read> a_scalar: array<f32>;
@group(0) @binding(6) var<storage, read> b_scalar: array<f32>;

fn a_at(i: u32) -> f32 {{
    return a_scalar[i];
}}

fn b_at(i: u32) -> f32 {{
    return b_scalar[i];
}}

// op(B)[k][n0..n0+4] for non-transposed B, n0 already clamped so that n0 + 3 < n when VEC_B.
fn load_b4(b_base: u32, k: u32, n0: u32) -> vec4<f32> {{
    let base = b_base + k * params.b_ld;
    if (VEC_B) {{
        return b[(base + n0) / 4u];
    }}
    let n1 = params.n - 1u;
    return vec4<f32>(b_at(base + min(n0, n1)), b_at(base + min(n0 + 1u, n1)), b_at(base + min(n0 + 2u, n1)), b_at(base + min(n0 + 3u, n1)));
}}

fn load4(v: bool, i: u32, is_a: bool) -> vec4<f32> {{
    if (is_a) {{
        if (v) {{ return a[i / 4u]; }}
        return vec4<f32>(a_at(i), a_at(i + 1u), a_at(i + 2u), a_at(i + 3u));
    }}
    if (v) {{ return b[i / 4u]; }}
    return vec4<f32>(b_at(i), b_at(i + 1u), b_at(i + 2u), b_at(i + 3u));
}}

fn store4(acc: vec4<f32>, row: u32, col0: u32, c_base: u32) {{
    if (row >= params.m) {{
        return;
    }}
    let values = array<f32, 4>(acc.x, acc.y, acc.z, acc.w);
    for (var j = 0u; j < 4u; j = j + 1u) {{
        let col = col0 + j;
        if (col < params.n) {{
            var v = values[j] * params.alpha;
            if (HAS_BIAS) {{
                v = v + bias[params.bias_offset + select(col, row, BIAS_ROWS)];
            }}
            c[c_base + row * params.c_ld + col] = apply_activation(v, ACT, params.act_param);
        }}
    }}
}}

""")


def entry(NAME, R):
    TM = R * LY
    o = []
    w = o.append
    w(f"""@compute @workgroup_size({WG})
fn {NAME}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {{
    let group = workgroup_index(wid, nwg);
    let tiles = params.tiles_n * params.tiles_m;
    if (group >= tiles * params.batch) {{
        return;
    }}
    let batch = group / tiles;
    let tile_m = (group % tiles) / params.tiles_n;
    let tile_n = group % params.tiles_n;
    let i0 = batch / params.batch1;
    let i1 = batch % params.batch1;
    let a_base = params.a_offset + i0 * params.a_stride0 + i1 * params.a_stride1;
    let b_base = params.b_offset + i0 * params.b_stride0 + i1 * params.b_stride1;
    let c_base = params.c_offset + i0 * params.c_stride0 + i1 * params.c_stride1;
    let row0 = tile_m * {TM}u + (lid / {LX}u) * {R}u;
    let col0 = tile_n * {TN}u + (lid % {LX}u) * {C}u;
    let m1 = params.m - 1u;
    let n1 = params.n - 1u;
""")
    for r in range(R):
        w(f"    let ra{r} = a_base + min(row0 + {r}u, m1) * params.a_ld;\n")
    for r in range(R):
        for j in range(CV):
            w(f"    var c{r}_{j} = vec4<f32>(0.0);\n")
    w("    let k4 = params.k & ~3u;\n")
    # ---- transposed path
    w("    if (TRANS_B) {\n")
    for q in range(C):
        w(f"        let rb{q} = b_base + min(col0 + {q}u, n1) * params.b_ld;\n")
    w("        for (var k = 0u; k < k4; k = k + 4u) {\n")
    if AVEC:
        for q in range(C):
            w(f"            let b{q} = load4(VEC_B, rb{q} + k, false);\n")
        for r in range(R):
            w(f"            let a{r} = load4(VEC_A, ra{r} + k, true);\n")
            for j in range(CV):
                for kk, comp in enumerate("xyzw"):
                    w(f"            c{r}_{j} = fma(vec4<f32>(a{r}.{comp}), vec4<f32>(b{4*j}.{comp}, b{4*j+1}.{comp}, b{4*j+2}.{comp}, b{4*j+3}.{comp}), c{r}_{j});\n")
    else:
        for kk in range(4):
            for j in range(CV):
                w(f"            let bt{kk}_{j} = vec4<f32>(" + ", ".join(f"b_at(rb{4*j+q} + k + {kk}u)" for q in range(4)) + ");\n")
            for r in range(R):
                w(f"            let a{kk}_{r} = a_at(ra{r} + k + {kk}u);\n")
                for j in range(CV):
                    w(f"            c{r}_{j} = fma(vec4<f32>(a{kk}_{r}), bt{kk}_{j}, c{r}_{j});\n")
    w("        }\n")
    w("        for (var k = k4; k < params.k; k = k + 1u) {\n")
    for j in range(CV):
        w(f"            let bt{j} = vec4<f32>(" + ", ".join(f"b_at(rb{4*j+q} + k)" for q in range(4)) + ");\n")
    for r in range(R):
        w(f"            let a{r} = a_at(ra{r} + k);\n")
        for j in range(CV):
            w(f"            c{r}_{j} = fma(vec4<f32>(a{r}), bt{j}, c{r}_{j});\n")
    w("        }\n")
    w("    } else {\n")
    # ---- non-transposed path: b col groups clamped
    for j in range(CV):
        w(f"        let n{j} = select(col0 + {4*j}u, min(col0 + {4*j}u, params.n - 4u), VEC_B);\n")
    if AVEC:
        w("        for (var k = 0u; k < k4; k = k + 4u) {\n")
        for r in range(R):
            w(f"            let a{r} = load4(VEC_A, ra{r} + k, true);\n")
        for kk, comp in enumerate("xyzw"):
            for j in range(CV):
                w(f"            let b{kk}_{j} = load_b4(b_base, k + {kk}u, n{j});\n")
            for r in range(R):
                for j in range(CV):
                    w(f"            c{r}_{j} = fma(vec4<f32>(a{r}.{comp}), b{kk}_{j}, c{r}_{j});\n")
        w("        }\n")
    w("        for (var k = select(0u, k4, AVEC_NT); k < params.k; k = k + 1u) {\n")
    for j in range(CV):
        w(f"            let b{j} = load_b4(b_base, k, n{j});\n")
    for r in range(R):
        w(f"            let a{r} = a_at(ra{r} + k);\n")
        for j in range(CV):
            w(f"            c{r}_{j} = fma(vec4<f32>(a{r}), b{j}, c{r}_{j});\n")
    w("        }\n")
    w("    }\n")
    for r in range(R):
        for j in range(CV):
            w(f"    store4(c{r}_{j}, row0 + {r}u, col0 + {4*j}u, c_base);\n")
    w("}\n")

    return "".join(o)

def entry_bt_shared_b(NAME, R2=4, CV2=6, SG_ROWS=2):
    """For subgroups of exactly 8 (both B layouts): lanes own different rows (R2 each) and
    share the subgroup's 4 * CV2 columns; each lane loads a third of those B rows and
    subgroupBroadcast hands them out. Per k step: R2 + 4 * CV2 / 8 gathered loads for
    R2 * 16 * CV2 FMAs (4 + 3 for 384 with the defaults, against 8 + 12 in `matmul`).
    Same 64 x 96 workgroup tile as `matmul`: 2 x 4 subgroups of 32 rows x 24 columns."""
    C2 = 4 * CV2
    SG_COLS = WG // 8 // SG_ROWS
    assert SG_ROWS * 8 * R2 == TM_MAIN and SG_COLS * C2 == TN and C2 % 8 == 0
    SHARE = C2 // 8
    o = []
    w = o.append
    w(f"""// For 8-lane subgroups: lanes own {R2} rows each and share the subgroup's {C2} columns of
// op(B); each lane loads its share of the B values a k step needs and subgroupBroadcast hands
// them to the others ({R2} + {SHARE} gathered loads per k step instead of the
// {TM_MAIN // LY} + {C} of `matmul`).
@compute @workgroup_size({WG})
fn {NAME}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(subgroup_invocation_id) lane: u32, @builtin(subgroup_id) sg: u32) {{
    let group = workgroup_index(wid, nwg);
    let tiles = params.tiles_n * params.tiles_m;
    if (group >= tiles * params.batch) {{
        return;
    }}
    let batch = group / tiles;
    let tile_m = (group % tiles) / params.tiles_n;
    let tile_n = group % params.tiles_n;
    let i0 = batch / params.batch1;
    let i1 = batch % params.batch1;
    let a_base = params.a_offset + i0 * params.a_stride0 + i1 * params.a_stride1;
    let b_base = params.b_offset + i0 * params.b_stride0 + i1 * params.b_stride1;
    let c_base = params.c_offset + i0 * params.c_stride0 + i1 * params.c_stride1;
    let row0 = tile_m * {TM_MAIN}u + (sg / {SG_COLS}u) * {8 * R2}u + lane * {R2}u;
    let col0 = tile_n * {TN}u + (sg % {SG_COLS}u) * {C2}u;
    let m1 = params.m - 1u;
    let n1 = params.n - 1u;
""")
    for r in range(R2):
        w(f"    let ra{r} = a_base + min(row0 + {r}u, m1) * params.a_ld;\n")
    for s_ in range(SHARE):
        w(f"    let rs{s_} = b_base + min(col0 + {8 * s_}u + lane, n1) * params.b_ld;\n")
    for r in range(R2):
        for j in range(CV2):
            w(f"    var c{r}_{j} = vec4<f32>(0.0);\n")
    w("    let k4 = params.k & ~3u;\n")
    w("    if (TRANS_B) {\n")
    w("    for (var k = 0u; k < k4; k = k + 4u) {\n")
    for s_ in range(SHARE):
        w(f"        let mine{s_} = load4(VEC_B, rs{s_} + k, false);\n")
    for q in range(C2):
        w(f"        let b{q} = subgroupBroadcast(mine{q // 8}, {q % 8}u);\n")
    for r in range(R2):
        w(f"        let a{r} = load4(VEC_A, ra{r} + k, true);\n")
        for j in range(CV2):
            for comp in "xyzw":
                w(f"        c{r}_{j} = fma(vec4<f32>(a{r}.{comp}), vec4<f32>(b{4*j}.{comp}, b{4*j+1}.{comp}, b{4*j+2}.{comp}, b{4*j+3}.{comp}), c{r}_{j});\n")
    w("    }\n")
    w("    for (var k = k4; k < params.k; k = k + 1u) {\n")
    for j in range(CV2):
        w(f"        let bt{j} = vec4<f32>(" + ", ".join(f"b_at(b_base + min(col0 + {4*j+q}u, n1) * params.b_ld + k)" for q in range(4)) + ");\n")
    for r in range(R2):
        w(f"        let a{r} = a_at(ra{r} + k);\n")
        for j in range(CV2):
            w(f"        c{r}_{j} = fma(vec4<f32>(a{r}), bt{j}, c{r}_{j});\n")
    w("    }\n")
    w("    } else {\n")
    # B is (K, N): per k step of 4 the subgroup needs 4 x CV2 vec4 along n; lane l loads
    # entries l, l + 8, ... of that list and broadcasts them.
    per_k4 = 4 * CV2
    assert per_k4 % 8 == 0
    for s_ in range(per_k4 // 8):
        w(f"    let slot{s_} = {8 * s_}u + lane;\n")
        w(f"    let kk{s_} = slot{s_} / {CV2}u;\n")
        w(f"    let nb{s_} = col0 + 4u * (slot{s_} % {CV2}u);\n")
        w(f"    let nc{s_} = select(nb{s_}, min(nb{s_}, params.n - 4u), VEC_B);\n")
    w("    for (var k = 0u; k < k4; k = k + 4u) {\n")
    for s_ in range(per_k4 // 8):
        w(f"        let mine{s_} = load_b4(b_base, k + kk{s_}, nc{s_});\n")
    for r in range(R2):
        w(f"        let a{r} = load4(VEC_A, ra{r} + k, true);\n")
    for kk, comp in enumerate("xyzw"):
        for j in range(CV2):
            idx = kk * CV2 + j
            w(f"        let b{kk}_{j} = subgroupBroadcast(mine{idx // 8}, {idx % 8}u);\n")
        for r in range(R2):
            for j in range(CV2):
                w(f"        c{r}_{j} = fma(vec4<f32>(a{r}.{comp}), b{kk}_{j}, c{r}_{j});\n")
    w("    }\n")
    for j in range(CV2):
        w(f"    let nt{j} = select(col0 + {4*j}u, min(col0 + {4*j}u, params.n - 4u), VEC_B);\n")
    w("    for (var k = k4; k < params.k; k = k + 1u) {\n")
    for j in range(CV2):
        w(f"        let bt{j} = load_b4(b_base, k, nt{j});\n")
    for r in range(R2):
        w(f"        let a{r} = a_at(ra{r} + k);\n")
        for j in range(CV2):
            w(f"        c{r}_{j} = fma(vec4<f32>(a{r}), bt{j}, c{r}_{j});\n")
    w("    }\n")
    w("    }\n")
    for r in range(R2):
        for j in range(CV2):
            w(f"    store4(c{r}_{j}, row0 + {r}u, col0 + {4*j}u, c_base);\n")
    w("}\n")
    return "".join(o)


prelude = "".join(o)
# The description heads linalg_matmul.wgsl; parameters, bindings, constants and helpers go to
# linalg_matmul_common.wgsl, which both kernel files append (WGSL declarations may come in any order).
split = prelude.index("struct MatmulParams")
description, common = prelude[:split], prelude[split:]
requires = "// requires: linalg_matmul_common.wgsl, elementwise_activation.wgsl, common.wgsl\n"
# The first line of every generated file names the generator and its arguments.
generated = f"// Generated by tools/shadergen/matmul.py {' '.join(sys.argv[2:7])}: do not edit, change the generator and rerun it.\n"
with open(f"{out_dir}/linalg_matmul_common.wgsl", "w") as f:
    f.write(
        generated +
        "// Shared by linalg_matmul.wgsl and linalg_matmul_subgroups.wgsl (generated by tools/shadergen/matmul.py):\n"
        "// the parameter block, bindings, specialisation constants and load/store helpers.\n"
        "// requires: elementwise_activation.wgsl\n\n" + common
    )
with open(f"{out_dir}/linalg_matmul.wgsl", "w") as f:
    f.write(generated + description.replace("// requires: elementwise_activation.wgsl\n", requires) + entry("matmul", R) + "\n" + entry("matmul_tail_rows", TAIL_R))
# A module of its own: wgpu rejects a module using subgroup builtins on a device without
# the SUBGROUP feature. (naga 30 takes no `enable subgroups;` yet; the feature gates it.)
with open(f"{out_dir}/linalg_matmul_subgroups.wgsl", "w") as f:
    header = (
        generated +
        "// Generated with linalg_matmul.wgsl by tools/shadergen/matmul.py: the same kernel for devices whose\n"
        f"// subgroup size is exactly 8: lanes share the B values of a k step by broadcast.\n"
        "\n"
    )
    f.write(header + requires + "\n" + entry_bt_shared_b("matmul_shared_b"))
sys.stderr.write(f"main tile {TM} x {TN}, tail tile {TAIL_R * LY} x {TN}, workgroup {WG}, subgroup variant for size {LX}: keep MATMUL_* in engine/src/kernels/linalg.rs in step\n")
