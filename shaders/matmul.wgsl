// Batched matmul with fused epilogue: C = act(alpha * A · op(B) + bias).
// A is (M, K) row-major with row stride a_ld; op(B) is B (K, N) or, with TRANS_B, B^T where
// B is (N, K) (the nn.Linear weight layout). Batch index = i0 * batch1 + i1, each operand
// has its own strides for i0 and i1 (0 broadcasts).
//
// Shaped for SIMD CPUs (lavapipe runs 8 invocations per vector) as much as for GPUs: a
// workgroup owns 128 rows x 8 columns of C, each invocation 2 rows x 8 columns in four vec4
// accumulators (dynamically indexed private arrays would spill). B addresses depend only on
// the workgroup, so B loads are uniform (one scalar load, broadcast); A is read as vec4 along
// k. Rows and columns past the edge are clamped to valid memory and never stored.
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

const ROWS_PER_INVOCATION: u32 = 2u;
const TILE_M: u32 = 128u;
const TILE_N: u32 = 8u;

@group(0) @binding(0) var<uniform> params: MatmulParams;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

fn a_at(i: u32) -> f32 {
    return a[i / 4u][i % 4u];
}

// A[row][k..k+4] for a row base index.
fn load_a4(base: u32, k: u32) -> vec4<f32> {
    if (VEC_A) {
        return a[(base + k) / 4u];
    }
    return vec4<f32>(a_at(base + k), a_at(base + k + 1u), a_at(base + k + 2u), a_at(base + k + 3u));
}

// op(B)[k][n0..n0+4].
fn load_b4(b_base: u32, k: u32, n0: u32) -> vec4<f32> {
    let n1 = params.n - 1u;
    if (TRANS_B) {
        let base = b_base + k;
        return vec4<f32>(b[base + min(n0, n1) * params.b_ld], b[base + min(n0 + 1u, n1) * params.b_ld],
                         b[base + min(n0 + 2u, n1) * params.b_ld], b[base + min(n0 + 3u, n1) * params.b_ld]);
    }
    let base = b_base + k * params.b_ld;
    return vec4<f32>(b[base + min(n0, n1)], b[base + min(n0 + 1u, n1)], b[base + min(n0 + 2u, n1)], b[base + min(n0 + 3u, n1)]);
}

fn epilogue(acc: vec4<f32>, row: u32, col0: u32, c_base: u32) {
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

@compute @workgroup_size(64)
fn matmul(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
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
    let row0 = tile_m * TILE_M + lid * ROWS_PER_INVOCATION;
    let n0 = tile_n * TILE_N;
    let m1 = params.m - 1u;
    let ra = a_base + min(row0, m1) * params.a_ld;
    let rb = a_base + min(row0 + 1u, m1) * params.a_ld;

    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    let k4 = params.k & ~3u;
    for (var k = 0u; k < k4; k = k + 4u) {
        let a0 = load_a4(ra, k);
        let a1 = load_a4(rb, k);
        var b0 = load_b4(b_base, k, n0);
        var b1 = load_b4(b_base, k, n0 + 4u);
        c00 = fma(vec4<f32>(a0.x), b0, c00);
        c01 = fma(vec4<f32>(a0.x), b1, c01);
        c10 = fma(vec4<f32>(a1.x), b0, c10);
        c11 = fma(vec4<f32>(a1.x), b1, c11);
        b0 = load_b4(b_base, k + 1u, n0);
        b1 = load_b4(b_base, k + 1u, n0 + 4u);
        c00 = fma(vec4<f32>(a0.y), b0, c00);
        c01 = fma(vec4<f32>(a0.y), b1, c01);
        c10 = fma(vec4<f32>(a1.y), b0, c10);
        c11 = fma(vec4<f32>(a1.y), b1, c11);
        b0 = load_b4(b_base, k + 2u, n0);
        b1 = load_b4(b_base, k + 2u, n0 + 4u);
        c00 = fma(vec4<f32>(a0.z), b0, c00);
        c01 = fma(vec4<f32>(a0.z), b1, c01);
        c10 = fma(vec4<f32>(a1.z), b0, c10);
        c11 = fma(vec4<f32>(a1.z), b1, c11);
        b0 = load_b4(b_base, k + 3u, n0);
        b1 = load_b4(b_base, k + 3u, n0 + 4u);
        c00 = fma(vec4<f32>(a0.w), b0, c00);
        c01 = fma(vec4<f32>(a0.w), b1, c01);
        c10 = fma(vec4<f32>(a1.w), b0, c10);
        c11 = fma(vec4<f32>(a1.w), b1, c11);
    }
    for (var k = k4; k < params.k; k = k + 1u) {
        let x0 = a_at(ra + k);
        let x1 = a_at(rb + k);
        let b0 = load_b4(b_base, k, n0);
        let b1 = load_b4(b_base, k, n0 + 4u);
        c00 = fma(vec4<f32>(x0), b0, c00);
        c01 = fma(vec4<f32>(x0), b1, c01);
        c10 = fma(vec4<f32>(x1), b0, c10);
        c11 = fma(vec4<f32>(x1), b1, c11);
    }
    epilogue(c00, row0, n0, c_base);
    epilogue(c01, row0, n0 + 4u, c_base);
    epilogue(c10, row0 + 1u, n0, c_base);
    epilogue(c11, row0 + 1u, n0 + 4u, c_base);
}
