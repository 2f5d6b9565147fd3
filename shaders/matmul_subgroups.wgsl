// Generated with matmul.wgsl by tools/shadergen/matmul.py: the same kernel for devices whose
// subgroup size is exactly 8: lanes share the B values of a k step by broadcast.

// Batched matmul with fused epilogue: C = act(alpha * A · op(B) + bias).
// A is (M, K) row-major with row stride a_ld; op(B) is B (K, N) or, with TRANS_B, B^T where
// B is (N, K) (the nn.Linear weight layout). Batch index = i0 * batch1 + i1, each operand
// has its own strides for i0 and i1 (0 broadcasts).
//
// Tuned for lavapipe (llvmpipe runs 8 invocations as one 8-wide SIMD vector; every storage
// load inside a loop is gathered lane by lane, so the kernel maximises FMAs per loaded
// element): in `matmul` a workgroup of 64 owns 64 rows x 96 columns of C, each
// invocation 8 rows x 12 columns in 24 named vec4 accumulators (dynamically indexed
// private arrays spill). `matmul_tail_rows` (1 row per invocation, 8 rows per
// workgroup) takes the last M mod 64 rows, so M = 193 does not cost a fourth full tile.
// Rows and columns past the edge are clamped to valid memory and never stored.
// requires: activation.wgsl

struct MatmulParams {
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
}

override TRANS_B: bool = false;
override HAS_BIAS: bool = false;
override ACT: u32 = 0u;
// A rows and offsets are multiples of 4, so A can be read as aligned vec4.
override VEC_A: bool = false;
// B rows, offsets and N (non-transposed) or K (transposed) are multiples of 4.
override VEC_B: bool = false;

const AVEC_NT: bool = true;

@group(0) @binding(0) var<uniform> params: MatmulParams;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

fn a_at(i: u32) -> f32 {
    return a[i / 4u][i % 4u];
}

fn b_at(i: u32) -> f32 {
    return b[i / 4u][i % 4u];
}

// op(B)[k][n0..n0+4] for non-transposed B, n0 already clamped so that n0 + 3 < n when VEC_B.
fn load_b4(b_base: u32, k: u32, n0: u32) -> vec4<f32> {
    let base = b_base + k * params.b_ld;
    if (VEC_B) {
        return b[(base + n0) / 4u];
    }
    let n1 = params.n - 1u;
    return vec4<f32>(b_at(base + min(n0, n1)), b_at(base + min(n0 + 1u, n1)), b_at(base + min(n0 + 2u, n1)), b_at(base + min(n0 + 3u, n1)));
}

fn load4(v: bool, i: u32, is_a: bool) -> vec4<f32> {
    if (is_a) {
        if (v) { return a[i / 4u]; }
        return vec4<f32>(a_at(i), a_at(i + 1u), a_at(i + 2u), a_at(i + 3u));
    }
    if (v) { return b[i / 4u]; }
    return vec4<f32>(b_at(i), b_at(i + 1u), b_at(i + 2u), b_at(i + 3u));
}

fn store4(acc: vec4<f32>, row: u32, col0: u32, c_base: u32) {
    if (row >= params.m) {
        return;
    }
    let values = array<f32, 4>(acc.x, acc.y, acc.z, acc.w);
    for (var j = 0u; j < 4u; j = j + 1u) {
        let col = col0 + j;
        if (col < params.n) {
            var v = values[j] * params.alpha;
            if (HAS_BIAS) {
                v = v + bias[params.bias_offset + col];
            }
            c[c_base + row * params.c_ld + col] = apply_activation(v, ACT, params.act_param);
        }
    }
}

// For 8-lane subgroups: lanes own 4 rows each and share the subgroup's 24 columns of
// op(B); each lane loads its share of the B values a k step needs and subgroupBroadcast hands
// them to the others (4 + 3 gathered loads per k step instead of the
// 8 + 12 of `matmul`).
@compute @workgroup_size(64)
fn matmul_shared_b(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(subgroup_invocation_id) lane: u32, @builtin(subgroup_id) sg: u32) {
    let group = wid.x + wid.y * nwg.x;
    let tiles = params.tiles_n * params.tiles_m;
    if (group >= tiles * params.batch) {
        return;
    }
    let batch = group / tiles;
    let tile_m = (group % tiles) / params.tiles_n;
    let tile_n = group % params.tiles_n;
    let i0 = batch / params.batch1;
    let i1 = batch % params.batch1;
    let a_base = params.a_offset + i0 * params.a_stride0 + i1 * params.a_stride1;
    let b_base = params.b_offset + i0 * params.b_stride0 + i1 * params.b_stride1;
    let c_base = params.c_offset + i0 * params.c_stride0 + i1 * params.c_stride1;
    let row0 = tile_m * 64u + (sg / 4u) * 32u + lane * 4u;
    let col0 = tile_n * 96u + (sg % 4u) * 24u;
    let m1 = params.m - 1u;
    let n1 = params.n - 1u;
    let ra0 = a_base + min(row0 + 0u, m1) * params.a_ld;
    let ra1 = a_base + min(row0 + 1u, m1) * params.a_ld;
    let ra2 = a_base + min(row0 + 2u, m1) * params.a_ld;
    let ra3 = a_base + min(row0 + 3u, m1) * params.a_ld;
    let rs0 = b_base + min(col0 + 0u + lane, n1) * params.b_ld;
    let rs1 = b_base + min(col0 + 8u + lane, n1) * params.b_ld;
    let rs2 = b_base + min(col0 + 16u + lane, n1) * params.b_ld;
    var c0_0 = vec4<f32>(0.0);
    var c0_1 = vec4<f32>(0.0);
    var c0_2 = vec4<f32>(0.0);
    var c0_3 = vec4<f32>(0.0);
    var c0_4 = vec4<f32>(0.0);
    var c0_5 = vec4<f32>(0.0);
    var c1_0 = vec4<f32>(0.0);
    var c1_1 = vec4<f32>(0.0);
    var c1_2 = vec4<f32>(0.0);
    var c1_3 = vec4<f32>(0.0);
    var c1_4 = vec4<f32>(0.0);
    var c1_5 = vec4<f32>(0.0);
    var c2_0 = vec4<f32>(0.0);
    var c2_1 = vec4<f32>(0.0);
    var c2_2 = vec4<f32>(0.0);
    var c2_3 = vec4<f32>(0.0);
    var c2_4 = vec4<f32>(0.0);
    var c2_5 = vec4<f32>(0.0);
    var c3_0 = vec4<f32>(0.0);
    var c3_1 = vec4<f32>(0.0);
    var c3_2 = vec4<f32>(0.0);
    var c3_3 = vec4<f32>(0.0);
    var c3_4 = vec4<f32>(0.0);
    var c3_5 = vec4<f32>(0.0);
    let k4 = params.k & ~3u;
    if (TRANS_B) {
    for (var k = 0u; k < k4; k = k + 4u) {
        let mine0 = load4(VEC_B, rs0 + k, false);
        let mine1 = load4(VEC_B, rs1 + k, false);
        let mine2 = load4(VEC_B, rs2 + k, false);
        let b0 = subgroupBroadcast(mine0, 0u);
        let b1 = subgroupBroadcast(mine0, 1u);
        let b2 = subgroupBroadcast(mine0, 2u);
        let b3 = subgroupBroadcast(mine0, 3u);
        let b4 = subgroupBroadcast(mine0, 4u);
        let b5 = subgroupBroadcast(mine0, 5u);
        let b6 = subgroupBroadcast(mine0, 6u);
        let b7 = subgroupBroadcast(mine0, 7u);
        let b8 = subgroupBroadcast(mine1, 0u);
        let b9 = subgroupBroadcast(mine1, 1u);
        let b10 = subgroupBroadcast(mine1, 2u);
        let b11 = subgroupBroadcast(mine1, 3u);
        let b12 = subgroupBroadcast(mine1, 4u);
        let b13 = subgroupBroadcast(mine1, 5u);
        let b14 = subgroupBroadcast(mine1, 6u);
        let b15 = subgroupBroadcast(mine1, 7u);
        let b16 = subgroupBroadcast(mine2, 0u);
        let b17 = subgroupBroadcast(mine2, 1u);
        let b18 = subgroupBroadcast(mine2, 2u);
        let b19 = subgroupBroadcast(mine2, 3u);
        let b20 = subgroupBroadcast(mine2, 4u);
        let b21 = subgroupBroadcast(mine2, 5u);
        let b22 = subgroupBroadcast(mine2, 6u);
        let b23 = subgroupBroadcast(mine2, 7u);
        let a0 = load4(VEC_A, ra0 + k, true);
        c0_0 = fma(vec4<f32>(a0.x), vec4<f32>(b0.x, b1.x, b2.x, b3.x), c0_0);
        c0_0 = fma(vec4<f32>(a0.y), vec4<f32>(b0.y, b1.y, b2.y, b3.y), c0_0);
        c0_0 = fma(vec4<f32>(a0.z), vec4<f32>(b0.z, b1.z, b2.z, b3.z), c0_0);
        c0_0 = fma(vec4<f32>(a0.w), vec4<f32>(b0.w, b1.w, b2.w, b3.w), c0_0);
        c0_1 = fma(vec4<f32>(a0.x), vec4<f32>(b4.x, b5.x, b6.x, b7.x), c0_1);
        c0_1 = fma(vec4<f32>(a0.y), vec4<f32>(b4.y, b5.y, b6.y, b7.y), c0_1);
        c0_1 = fma(vec4<f32>(a0.z), vec4<f32>(b4.z, b5.z, b6.z, b7.z), c0_1);
        c0_1 = fma(vec4<f32>(a0.w), vec4<f32>(b4.w, b5.w, b6.w, b7.w), c0_1);
        c0_2 = fma(vec4<f32>(a0.x), vec4<f32>(b8.x, b9.x, b10.x, b11.x), c0_2);
        c0_2 = fma(vec4<f32>(a0.y), vec4<f32>(b8.y, b9.y, b10.y, b11.y), c0_2);
        c0_2 = fma(vec4<f32>(a0.z), vec4<f32>(b8.z, b9.z, b10.z, b11.z), c0_2);
        c0_2 = fma(vec4<f32>(a0.w), vec4<f32>(b8.w, b9.w, b10.w, b11.w), c0_2);
        c0_3 = fma(vec4<f32>(a0.x), vec4<f32>(b12.x, b13.x, b14.x, b15.x), c0_3);
        c0_3 = fma(vec4<f32>(a0.y), vec4<f32>(b12.y, b13.y, b14.y, b15.y), c0_3);
        c0_3 = fma(vec4<f32>(a0.z), vec4<f32>(b12.z, b13.z, b14.z, b15.z), c0_3);
        c0_3 = fma(vec4<f32>(a0.w), vec4<f32>(b12.w, b13.w, b14.w, b15.w), c0_3);
        c0_4 = fma(vec4<f32>(a0.x), vec4<f32>(b16.x, b17.x, b18.x, b19.x), c0_4);
        c0_4 = fma(vec4<f32>(a0.y), vec4<f32>(b16.y, b17.y, b18.y, b19.y), c0_4);
        c0_4 = fma(vec4<f32>(a0.z), vec4<f32>(b16.z, b17.z, b18.z, b19.z), c0_4);
        c0_4 = fma(vec4<f32>(a0.w), vec4<f32>(b16.w, b17.w, b18.w, b19.w), c0_4);
        c0_5 = fma(vec4<f32>(a0.x), vec4<f32>(b20.x, b21.x, b22.x, b23.x), c0_5);
        c0_5 = fma(vec4<f32>(a0.y), vec4<f32>(b20.y, b21.y, b22.y, b23.y), c0_5);
        c0_5 = fma(vec4<f32>(a0.z), vec4<f32>(b20.z, b21.z, b22.z, b23.z), c0_5);
        c0_5 = fma(vec4<f32>(a0.w), vec4<f32>(b20.w, b21.w, b22.w, b23.w), c0_5);
        let a1 = load4(VEC_A, ra1 + k, true);
        c1_0 = fma(vec4<f32>(a1.x), vec4<f32>(b0.x, b1.x, b2.x, b3.x), c1_0);
        c1_0 = fma(vec4<f32>(a1.y), vec4<f32>(b0.y, b1.y, b2.y, b3.y), c1_0);
        c1_0 = fma(vec4<f32>(a1.z), vec4<f32>(b0.z, b1.z, b2.z, b3.z), c1_0);
        c1_0 = fma(vec4<f32>(a1.w), vec4<f32>(b0.w, b1.w, b2.w, b3.w), c1_0);
        c1_1 = fma(vec4<f32>(a1.x), vec4<f32>(b4.x, b5.x, b6.x, b7.x), c1_1);
        c1_1 = fma(vec4<f32>(a1.y), vec4<f32>(b4.y, b5.y, b6.y, b7.y), c1_1);
        c1_1 = fma(vec4<f32>(a1.z), vec4<f32>(b4.z, b5.z, b6.z, b7.z), c1_1);
        c1_1 = fma(vec4<f32>(a1.w), vec4<f32>(b4.w, b5.w, b6.w, b7.w), c1_1);
        c1_2 = fma(vec4<f32>(a1.x), vec4<f32>(b8.x, b9.x, b10.x, b11.x), c1_2);
        c1_2 = fma(vec4<f32>(a1.y), vec4<f32>(b8.y, b9.y, b10.y, b11.y), c1_2);
        c1_2 = fma(vec4<f32>(a1.z), vec4<f32>(b8.z, b9.z, b10.z, b11.z), c1_2);
        c1_2 = fma(vec4<f32>(a1.w), vec4<f32>(b8.w, b9.w, b10.w, b11.w), c1_2);
        c1_3 = fma(vec4<f32>(a1.x), vec4<f32>(b12.x, b13.x, b14.x, b15.x), c1_3);
        c1_3 = fma(vec4<f32>(a1.y), vec4<f32>(b12.y, b13.y, b14.y, b15.y), c1_3);
        c1_3 = fma(vec4<f32>(a1.z), vec4<f32>(b12.z, b13.z, b14.z, b15.z), c1_3);
        c1_3 = fma(vec4<f32>(a1.w), vec4<f32>(b12.w, b13.w, b14.w, b15.w), c1_3);
        c1_4 = fma(vec4<f32>(a1.x), vec4<f32>(b16.x, b17.x, b18.x, b19.x), c1_4);
        c1_4 = fma(vec4<f32>(a1.y), vec4<f32>(b16.y, b17.y, b18.y, b19.y), c1_4);
        c1_4 = fma(vec4<f32>(a1.z), vec4<f32>(b16.z, b17.z, b18.z, b19.z), c1_4);
        c1_4 = fma(vec4<f32>(a1.w), vec4<f32>(b16.w, b17.w, b18.w, b19.w), c1_4);
        c1_5 = fma(vec4<f32>(a1.x), vec4<f32>(b20.x, b21.x, b22.x, b23.x), c1_5);
        c1_5 = fma(vec4<f32>(a1.y), vec4<f32>(b20.y, b21.y, b22.y, b23.y), c1_5);
        c1_5 = fma(vec4<f32>(a1.z), vec4<f32>(b20.z, b21.z, b22.z, b23.z), c1_5);
        c1_5 = fma(vec4<f32>(a1.w), vec4<f32>(b20.w, b21.w, b22.w, b23.w), c1_5);
        let a2 = load4(VEC_A, ra2 + k, true);
        c2_0 = fma(vec4<f32>(a2.x), vec4<f32>(b0.x, b1.x, b2.x, b3.x), c2_0);
        c2_0 = fma(vec4<f32>(a2.y), vec4<f32>(b0.y, b1.y, b2.y, b3.y), c2_0);
        c2_0 = fma(vec4<f32>(a2.z), vec4<f32>(b0.z, b1.z, b2.z, b3.z), c2_0);
        c2_0 = fma(vec4<f32>(a2.w), vec4<f32>(b0.w, b1.w, b2.w, b3.w), c2_0);
        c2_1 = fma(vec4<f32>(a2.x), vec4<f32>(b4.x, b5.x, b6.x, b7.x), c2_1);
        c2_1 = fma(vec4<f32>(a2.y), vec4<f32>(b4.y, b5.y, b6.y, b7.y), c2_1);
        c2_1 = fma(vec4<f32>(a2.z), vec4<f32>(b4.z, b5.z, b6.z, b7.z), c2_1);
        c2_1 = fma(vec4<f32>(a2.w), vec4<f32>(b4.w, b5.w, b6.w, b7.w), c2_1);
        c2_2 = fma(vec4<f32>(a2.x), vec4<f32>(b8.x, b9.x, b10.x, b11.x), c2_2);
        c2_2 = fma(vec4<f32>(a2.y), vec4<f32>(b8.y, b9.y, b10.y, b11.y), c2_2);
        c2_2 = fma(vec4<f32>(a2.z), vec4<f32>(b8.z, b9.z, b10.z, b11.z), c2_2);
        c2_2 = fma(vec4<f32>(a2.w), vec4<f32>(b8.w, b9.w, b10.w, b11.w), c2_2);
        c2_3 = fma(vec4<f32>(a2.x), vec4<f32>(b12.x, b13.x, b14.x, b15.x), c2_3);
        c2_3 = fma(vec4<f32>(a2.y), vec4<f32>(b12.y, b13.y, b14.y, b15.y), c2_3);
        c2_3 = fma(vec4<f32>(a2.z), vec4<f32>(b12.z, b13.z, b14.z, b15.z), c2_3);
        c2_3 = fma(vec4<f32>(a2.w), vec4<f32>(b12.w, b13.w, b14.w, b15.w), c2_3);
        c2_4 = fma(vec4<f32>(a2.x), vec4<f32>(b16.x, b17.x, b18.x, b19.x), c2_4);
        c2_4 = fma(vec4<f32>(a2.y), vec4<f32>(b16.y, b17.y, b18.y, b19.y), c2_4);
        c2_4 = fma(vec4<f32>(a2.z), vec4<f32>(b16.z, b17.z, b18.z, b19.z), c2_4);
        c2_4 = fma(vec4<f32>(a2.w), vec4<f32>(b16.w, b17.w, b18.w, b19.w), c2_4);
        c2_5 = fma(vec4<f32>(a2.x), vec4<f32>(b20.x, b21.x, b22.x, b23.x), c2_5);
        c2_5 = fma(vec4<f32>(a2.y), vec4<f32>(b20.y, b21.y, b22.y, b23.y), c2_5);
        c2_5 = fma(vec4<f32>(a2.z), vec4<f32>(b20.z, b21.z, b22.z, b23.z), c2_5);
        c2_5 = fma(vec4<f32>(a2.w), vec4<f32>(b20.w, b21.w, b22.w, b23.w), c2_5);
        let a3 = load4(VEC_A, ra3 + k, true);
        c3_0 = fma(vec4<f32>(a3.x), vec4<f32>(b0.x, b1.x, b2.x, b3.x), c3_0);
        c3_0 = fma(vec4<f32>(a3.y), vec4<f32>(b0.y, b1.y, b2.y, b3.y), c3_0);
        c3_0 = fma(vec4<f32>(a3.z), vec4<f32>(b0.z, b1.z, b2.z, b3.z), c3_0);
        c3_0 = fma(vec4<f32>(a3.w), vec4<f32>(b0.w, b1.w, b2.w, b3.w), c3_0);
        c3_1 = fma(vec4<f32>(a3.x), vec4<f32>(b4.x, b5.x, b6.x, b7.x), c3_1);
        c3_1 = fma(vec4<f32>(a3.y), vec4<f32>(b4.y, b5.y, b6.y, b7.y), c3_1);
        c3_1 = fma(vec4<f32>(a3.z), vec4<f32>(b4.z, b5.z, b6.z, b7.z), c3_1);
        c3_1 = fma(vec4<f32>(a3.w), vec4<f32>(b4.w, b5.w, b6.w, b7.w), c3_1);
        c3_2 = fma(vec4<f32>(a3.x), vec4<f32>(b8.x, b9.x, b10.x, b11.x), c3_2);
        c3_2 = fma(vec4<f32>(a3.y), vec4<f32>(b8.y, b9.y, b10.y, b11.y), c3_2);
        c3_2 = fma(vec4<f32>(a3.z), vec4<f32>(b8.z, b9.z, b10.z, b11.z), c3_2);
        c3_2 = fma(vec4<f32>(a3.w), vec4<f32>(b8.w, b9.w, b10.w, b11.w), c3_2);
        c3_3 = fma(vec4<f32>(a3.x), vec4<f32>(b12.x, b13.x, b14.x, b15.x), c3_3);
        c3_3 = fma(vec4<f32>(a3.y), vec4<f32>(b12.y, b13.y, b14.y, b15.y), c3_3);
        c3_3 = fma(vec4<f32>(a3.z), vec4<f32>(b12.z, b13.z, b14.z, b15.z), c3_3);
        c3_3 = fma(vec4<f32>(a3.w), vec4<f32>(b12.w, b13.w, b14.w, b15.w), c3_3);
        c3_4 = fma(vec4<f32>(a3.x), vec4<f32>(b16.x, b17.x, b18.x, b19.x), c3_4);
        c3_4 = fma(vec4<f32>(a3.y), vec4<f32>(b16.y, b17.y, b18.y, b19.y), c3_4);
        c3_4 = fma(vec4<f32>(a3.z), vec4<f32>(b16.z, b17.z, b18.z, b19.z), c3_4);
        c3_4 = fma(vec4<f32>(a3.w), vec4<f32>(b16.w, b17.w, b18.w, b19.w), c3_4);
        c3_5 = fma(vec4<f32>(a3.x), vec4<f32>(b20.x, b21.x, b22.x, b23.x), c3_5);
        c3_5 = fma(vec4<f32>(a3.y), vec4<f32>(b20.y, b21.y, b22.y, b23.y), c3_5);
        c3_5 = fma(vec4<f32>(a3.z), vec4<f32>(b20.z, b21.z, b22.z, b23.z), c3_5);
        c3_5 = fma(vec4<f32>(a3.w), vec4<f32>(b20.w, b21.w, b22.w, b23.w), c3_5);
    }
    for (var k = k4; k < params.k; k = k + 1u) {
        let bt0 = vec4<f32>(b_at(b_base + min(col0 + 0u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 1u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 2u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 3u, n1) * params.b_ld + k));
        let bt1 = vec4<f32>(b_at(b_base + min(col0 + 4u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 5u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 6u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 7u, n1) * params.b_ld + k));
        let bt2 = vec4<f32>(b_at(b_base + min(col0 + 8u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 9u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 10u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 11u, n1) * params.b_ld + k));
        let bt3 = vec4<f32>(b_at(b_base + min(col0 + 12u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 13u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 14u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 15u, n1) * params.b_ld + k));
        let bt4 = vec4<f32>(b_at(b_base + min(col0 + 16u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 17u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 18u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 19u, n1) * params.b_ld + k));
        let bt5 = vec4<f32>(b_at(b_base + min(col0 + 20u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 21u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 22u, n1) * params.b_ld + k), b_at(b_base + min(col0 + 23u, n1) * params.b_ld + k));
        let a0 = a_at(ra0 + k);
        c0_0 = fma(vec4<f32>(a0), bt0, c0_0);
        c0_1 = fma(vec4<f32>(a0), bt1, c0_1);
        c0_2 = fma(vec4<f32>(a0), bt2, c0_2);
        c0_3 = fma(vec4<f32>(a0), bt3, c0_3);
        c0_4 = fma(vec4<f32>(a0), bt4, c0_4);
        c0_5 = fma(vec4<f32>(a0), bt5, c0_5);
        let a1 = a_at(ra1 + k);
        c1_0 = fma(vec4<f32>(a1), bt0, c1_0);
        c1_1 = fma(vec4<f32>(a1), bt1, c1_1);
        c1_2 = fma(vec4<f32>(a1), bt2, c1_2);
        c1_3 = fma(vec4<f32>(a1), bt3, c1_3);
        c1_4 = fma(vec4<f32>(a1), bt4, c1_4);
        c1_5 = fma(vec4<f32>(a1), bt5, c1_5);
        let a2 = a_at(ra2 + k);
        c2_0 = fma(vec4<f32>(a2), bt0, c2_0);
        c2_1 = fma(vec4<f32>(a2), bt1, c2_1);
        c2_2 = fma(vec4<f32>(a2), bt2, c2_2);
        c2_3 = fma(vec4<f32>(a2), bt3, c2_3);
        c2_4 = fma(vec4<f32>(a2), bt4, c2_4);
        c2_5 = fma(vec4<f32>(a2), bt5, c2_5);
        let a3 = a_at(ra3 + k);
        c3_0 = fma(vec4<f32>(a3), bt0, c3_0);
        c3_1 = fma(vec4<f32>(a3), bt1, c3_1);
        c3_2 = fma(vec4<f32>(a3), bt2, c3_2);
        c3_3 = fma(vec4<f32>(a3), bt3, c3_3);
        c3_4 = fma(vec4<f32>(a3), bt4, c3_4);
        c3_5 = fma(vec4<f32>(a3), bt5, c3_5);
    }
    } else {
    let slot0 = 0u + lane;
    let kk0 = slot0 / 6u;
    let nb0 = col0 + 4u * (slot0 % 6u);
    let nc0 = select(nb0, min(nb0, params.n - 4u), VEC_B);
    let slot1 = 8u + lane;
    let kk1 = slot1 / 6u;
    let nb1 = col0 + 4u * (slot1 % 6u);
    let nc1 = select(nb1, min(nb1, params.n - 4u), VEC_B);
    let slot2 = 16u + lane;
    let kk2 = slot2 / 6u;
    let nb2 = col0 + 4u * (slot2 % 6u);
    let nc2 = select(nb2, min(nb2, params.n - 4u), VEC_B);
    for (var k = 0u; k < k4; k = k + 4u) {
        let mine0 = load_b4(b_base, k + kk0, nc0);
        let mine1 = load_b4(b_base, k + kk1, nc1);
        let mine2 = load_b4(b_base, k + kk2, nc2);
        let a0 = load4(VEC_A, ra0 + k, true);
        let a1 = load4(VEC_A, ra1 + k, true);
        let a2 = load4(VEC_A, ra2 + k, true);
        let a3 = load4(VEC_A, ra3 + k, true);
        let b0_0 = subgroupBroadcast(mine0, 0u);
        let b0_1 = subgroupBroadcast(mine0, 1u);
        let b0_2 = subgroupBroadcast(mine0, 2u);
        let b0_3 = subgroupBroadcast(mine0, 3u);
        let b0_4 = subgroupBroadcast(mine0, 4u);
        let b0_5 = subgroupBroadcast(mine0, 5u);
        c0_0 = fma(vec4<f32>(a0.x), b0_0, c0_0);
        c0_1 = fma(vec4<f32>(a0.x), b0_1, c0_1);
        c0_2 = fma(vec4<f32>(a0.x), b0_2, c0_2);
        c0_3 = fma(vec4<f32>(a0.x), b0_3, c0_3);
        c0_4 = fma(vec4<f32>(a0.x), b0_4, c0_4);
        c0_5 = fma(vec4<f32>(a0.x), b0_5, c0_5);
        c1_0 = fma(vec4<f32>(a1.x), b0_0, c1_0);
        c1_1 = fma(vec4<f32>(a1.x), b0_1, c1_1);
        c1_2 = fma(vec4<f32>(a1.x), b0_2, c1_2);
        c1_3 = fma(vec4<f32>(a1.x), b0_3, c1_3);
        c1_4 = fma(vec4<f32>(a1.x), b0_4, c1_4);
        c1_5 = fma(vec4<f32>(a1.x), b0_5, c1_5);
        c2_0 = fma(vec4<f32>(a2.x), b0_0, c2_0);
        c2_1 = fma(vec4<f32>(a2.x), b0_1, c2_1);
        c2_2 = fma(vec4<f32>(a2.x), b0_2, c2_2);
        c2_3 = fma(vec4<f32>(a2.x), b0_3, c2_3);
        c2_4 = fma(vec4<f32>(a2.x), b0_4, c2_4);
        c2_5 = fma(vec4<f32>(a2.x), b0_5, c2_5);
        c3_0 = fma(vec4<f32>(a3.x), b0_0, c3_0);
        c3_1 = fma(vec4<f32>(a3.x), b0_1, c3_1);
        c3_2 = fma(vec4<f32>(a3.x), b0_2, c3_2);
        c3_3 = fma(vec4<f32>(a3.x), b0_3, c3_3);
        c3_4 = fma(vec4<f32>(a3.x), b0_4, c3_4);
        c3_5 = fma(vec4<f32>(a3.x), b0_5, c3_5);
        let b1_0 = subgroupBroadcast(mine0, 6u);
        let b1_1 = subgroupBroadcast(mine0, 7u);
        let b1_2 = subgroupBroadcast(mine1, 0u);
        let b1_3 = subgroupBroadcast(mine1, 1u);
        let b1_4 = subgroupBroadcast(mine1, 2u);
        let b1_5 = subgroupBroadcast(mine1, 3u);
        c0_0 = fma(vec4<f32>(a0.y), b1_0, c0_0);
        c0_1 = fma(vec4<f32>(a0.y), b1_1, c0_1);
        c0_2 = fma(vec4<f32>(a0.y), b1_2, c0_2);
        c0_3 = fma(vec4<f32>(a0.y), b1_3, c0_3);
        c0_4 = fma(vec4<f32>(a0.y), b1_4, c0_4);
        c0_5 = fma(vec4<f32>(a0.y), b1_5, c0_5);
        c1_0 = fma(vec4<f32>(a1.y), b1_0, c1_0);
        c1_1 = fma(vec4<f32>(a1.y), b1_1, c1_1);
        c1_2 = fma(vec4<f32>(a1.y), b1_2, c1_2);
        c1_3 = fma(vec4<f32>(a1.y), b1_3, c1_3);
        c1_4 = fma(vec4<f32>(a1.y), b1_4, c1_4);
        c1_5 = fma(vec4<f32>(a1.y), b1_5, c1_5);
        c2_0 = fma(vec4<f32>(a2.y), b1_0, c2_0);
        c2_1 = fma(vec4<f32>(a2.y), b1_1, c2_1);
        c2_2 = fma(vec4<f32>(a2.y), b1_2, c2_2);
        c2_3 = fma(vec4<f32>(a2.y), b1_3, c2_3);
        c2_4 = fma(vec4<f32>(a2.y), b1_4, c2_4);
        c2_5 = fma(vec4<f32>(a2.y), b1_5, c2_5);
        c3_0 = fma(vec4<f32>(a3.y), b1_0, c3_0);
        c3_1 = fma(vec4<f32>(a3.y), b1_1, c3_1);
        c3_2 = fma(vec4<f32>(a3.y), b1_2, c3_2);
        c3_3 = fma(vec4<f32>(a3.y), b1_3, c3_3);
        c3_4 = fma(vec4<f32>(a3.y), b1_4, c3_4);
        c3_5 = fma(vec4<f32>(a3.y), b1_5, c3_5);
        let b2_0 = subgroupBroadcast(mine1, 4u);
        let b2_1 = subgroupBroadcast(mine1, 5u);
        let b2_2 = subgroupBroadcast(mine1, 6u);
        let b2_3 = subgroupBroadcast(mine1, 7u);
        let b2_4 = subgroupBroadcast(mine2, 0u);
        let b2_5 = subgroupBroadcast(mine2, 1u);
        c0_0 = fma(vec4<f32>(a0.z), b2_0, c0_0);
        c0_1 = fma(vec4<f32>(a0.z), b2_1, c0_1);
        c0_2 = fma(vec4<f32>(a0.z), b2_2, c0_2);
        c0_3 = fma(vec4<f32>(a0.z), b2_3, c0_3);
        c0_4 = fma(vec4<f32>(a0.z), b2_4, c0_4);
        c0_5 = fma(vec4<f32>(a0.z), b2_5, c0_5);
        c1_0 = fma(vec4<f32>(a1.z), b2_0, c1_0);
        c1_1 = fma(vec4<f32>(a1.z), b2_1, c1_1);
        c1_2 = fma(vec4<f32>(a1.z), b2_2, c1_2);
        c1_3 = fma(vec4<f32>(a1.z), b2_3, c1_3);
        c1_4 = fma(vec4<f32>(a1.z), b2_4, c1_4);
        c1_5 = fma(vec4<f32>(a1.z), b2_5, c1_5);
        c2_0 = fma(vec4<f32>(a2.z), b2_0, c2_0);
        c2_1 = fma(vec4<f32>(a2.z), b2_1, c2_1);
        c2_2 = fma(vec4<f32>(a2.z), b2_2, c2_2);
        c2_3 = fma(vec4<f32>(a2.z), b2_3, c2_3);
        c2_4 = fma(vec4<f32>(a2.z), b2_4, c2_4);
        c2_5 = fma(vec4<f32>(a2.z), b2_5, c2_5);
        c3_0 = fma(vec4<f32>(a3.z), b2_0, c3_0);
        c3_1 = fma(vec4<f32>(a3.z), b2_1, c3_1);
        c3_2 = fma(vec4<f32>(a3.z), b2_2, c3_2);
        c3_3 = fma(vec4<f32>(a3.z), b2_3, c3_3);
        c3_4 = fma(vec4<f32>(a3.z), b2_4, c3_4);
        c3_5 = fma(vec4<f32>(a3.z), b2_5, c3_5);
        let b3_0 = subgroupBroadcast(mine2, 2u);
        let b3_1 = subgroupBroadcast(mine2, 3u);
        let b3_2 = subgroupBroadcast(mine2, 4u);
        let b3_3 = subgroupBroadcast(mine2, 5u);
        let b3_4 = subgroupBroadcast(mine2, 6u);
        let b3_5 = subgroupBroadcast(mine2, 7u);
        c0_0 = fma(vec4<f32>(a0.w), b3_0, c0_0);
        c0_1 = fma(vec4<f32>(a0.w), b3_1, c0_1);
        c0_2 = fma(vec4<f32>(a0.w), b3_2, c0_2);
        c0_3 = fma(vec4<f32>(a0.w), b3_3, c0_3);
        c0_4 = fma(vec4<f32>(a0.w), b3_4, c0_4);
        c0_5 = fma(vec4<f32>(a0.w), b3_5, c0_5);
        c1_0 = fma(vec4<f32>(a1.w), b3_0, c1_0);
        c1_1 = fma(vec4<f32>(a1.w), b3_1, c1_1);
        c1_2 = fma(vec4<f32>(a1.w), b3_2, c1_2);
        c1_3 = fma(vec4<f32>(a1.w), b3_3, c1_3);
        c1_4 = fma(vec4<f32>(a1.w), b3_4, c1_4);
        c1_5 = fma(vec4<f32>(a1.w), b3_5, c1_5);
        c2_0 = fma(vec4<f32>(a2.w), b3_0, c2_0);
        c2_1 = fma(vec4<f32>(a2.w), b3_1, c2_1);
        c2_2 = fma(vec4<f32>(a2.w), b3_2, c2_2);
        c2_3 = fma(vec4<f32>(a2.w), b3_3, c2_3);
        c2_4 = fma(vec4<f32>(a2.w), b3_4, c2_4);
        c2_5 = fma(vec4<f32>(a2.w), b3_5, c2_5);
        c3_0 = fma(vec4<f32>(a3.w), b3_0, c3_0);
        c3_1 = fma(vec4<f32>(a3.w), b3_1, c3_1);
        c3_2 = fma(vec4<f32>(a3.w), b3_2, c3_2);
        c3_3 = fma(vec4<f32>(a3.w), b3_3, c3_3);
        c3_4 = fma(vec4<f32>(a3.w), b3_4, c3_4);
        c3_5 = fma(vec4<f32>(a3.w), b3_5, c3_5);
    }
    let nt0 = select(col0 + 0u, min(col0 + 0u, params.n - 4u), VEC_B);
    let nt1 = select(col0 + 4u, min(col0 + 4u, params.n - 4u), VEC_B);
    let nt2 = select(col0 + 8u, min(col0 + 8u, params.n - 4u), VEC_B);
    let nt3 = select(col0 + 12u, min(col0 + 12u, params.n - 4u), VEC_B);
    let nt4 = select(col0 + 16u, min(col0 + 16u, params.n - 4u), VEC_B);
    let nt5 = select(col0 + 20u, min(col0 + 20u, params.n - 4u), VEC_B);
    for (var k = k4; k < params.k; k = k + 1u) {
        let bt0 = load_b4(b_base, k, nt0);
        let bt1 = load_b4(b_base, k, nt1);
        let bt2 = load_b4(b_base, k, nt2);
        let bt3 = load_b4(b_base, k, nt3);
        let bt4 = load_b4(b_base, k, nt4);
        let bt5 = load_b4(b_base, k, nt5);
        let a0 = a_at(ra0 + k);
        c0_0 = fma(vec4<f32>(a0), bt0, c0_0);
        c0_1 = fma(vec4<f32>(a0), bt1, c0_1);
        c0_2 = fma(vec4<f32>(a0), bt2, c0_2);
        c0_3 = fma(vec4<f32>(a0), bt3, c0_3);
        c0_4 = fma(vec4<f32>(a0), bt4, c0_4);
        c0_5 = fma(vec4<f32>(a0), bt5, c0_5);
        let a1 = a_at(ra1 + k);
        c1_0 = fma(vec4<f32>(a1), bt0, c1_0);
        c1_1 = fma(vec4<f32>(a1), bt1, c1_1);
        c1_2 = fma(vec4<f32>(a1), bt2, c1_2);
        c1_3 = fma(vec4<f32>(a1), bt3, c1_3);
        c1_4 = fma(vec4<f32>(a1), bt4, c1_4);
        c1_5 = fma(vec4<f32>(a1), bt5, c1_5);
        let a2 = a_at(ra2 + k);
        c2_0 = fma(vec4<f32>(a2), bt0, c2_0);
        c2_1 = fma(vec4<f32>(a2), bt1, c2_1);
        c2_2 = fma(vec4<f32>(a2), bt2, c2_2);
        c2_3 = fma(vec4<f32>(a2), bt3, c2_3);
        c2_4 = fma(vec4<f32>(a2), bt4, c2_4);
        c2_5 = fma(vec4<f32>(a2), bt5, c2_5);
        let a3 = a_at(ra3 + k);
        c3_0 = fma(vec4<f32>(a3), bt0, c3_0);
        c3_1 = fma(vec4<f32>(a3), bt1, c3_1);
        c3_2 = fma(vec4<f32>(a3), bt2, c3_2);
        c3_3 = fma(vec4<f32>(a3), bt3, c3_3);
        c3_4 = fma(vec4<f32>(a3), bt4, c3_4);
        c3_5 = fma(vec4<f32>(a3), bt5, c3_5);
    }
    }
    store4(c0_0, row0 + 0u, col0 + 0u, c_base);
    store4(c0_1, row0 + 0u, col0 + 4u, c_base);
    store4(c0_2, row0 + 0u, col0 + 8u, c_base);
    store4(c0_3, row0 + 0u, col0 + 12u, c_base);
    store4(c0_4, row0 + 0u, col0 + 16u, c_base);
    store4(c0_5, row0 + 0u, col0 + 20u, c_base);
    store4(c1_0, row0 + 1u, col0 + 0u, c_base);
    store4(c1_1, row0 + 1u, col0 + 4u, c_base);
    store4(c1_2, row0 + 1u, col0 + 8u, c_base);
    store4(c1_3, row0 + 1u, col0 + 12u, c_base);
    store4(c1_4, row0 + 1u, col0 + 16u, c_base);
    store4(c1_5, row0 + 1u, col0 + 20u, c_base);
    store4(c2_0, row0 + 2u, col0 + 0u, c_base);
    store4(c2_1, row0 + 2u, col0 + 4u, c_base);
    store4(c2_2, row0 + 2u, col0 + 8u, c_base);
    store4(c2_3, row0 + 2u, col0 + 12u, c_base);
    store4(c2_4, row0 + 2u, col0 + 16u, c_base);
    store4(c2_5, row0 + 2u, col0 + 20u, c_base);
    store4(c3_0, row0 + 3u, col0 + 0u, c_base);
    store4(c3_1, row0 + 3u, col0 + 4u, c_base);
    store4(c3_2, row0 + 3u, col0 + 8u, c_base);
    store4(c3_3, row0 + 3u, col0 + 12u, c_base);
    store4(c3_4, row0 + 3u, col0 + 16u, c_base);
    store4(c3_5, row0 + 3u, col0 + 20u, c_base);
}
