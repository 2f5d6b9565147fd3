// Elementwise kernels: `fill` writes a constant, `unary` applies an activation, `binary` combines two tensors with NumPy
// broadcasting (a broadcast dimension has stride 0).
// requires: elementwise_activation.wgsl, common.wgsl

struct ElementwiseParams {
    shape: array<vec4<u32>, 2>,
    a_strides: array<vec4<u32>, 2>,
    b_strides: array<vec4<u32>, 2>,
    rank: u32,
    count: u32,
    a_offset: u32,
    b_offset: u32,
    out_offset: u32,
    param: f32,
    // binary_rows: workgroups per row of the collapsed shape's last dimension.
    row_tiles: u32,
    _pad1: u32,
}

// Unary: activation code (see elementwise_activation.wgsl). Binary: 0 add, 1 sub, 2 mul, 3 div, 4 max, 5 min, 6 pow.
override OP: u32 = 0u;
// Both operands have the output's shape. A specialisation, not a uniform: SIMD CPU drivers
// run a uniform-skipped loop anyway under an all-off mask, and its divisions cost 8x.
override CONTIGUOUS: bool = false;
// binary_rows: the rank of the collapsed shape (1 to 8), a constant so that its index loop
// unrolls into per-workgroup (uniform) arithmetic.
override RANK: u32 = 1u;

@group(0) @binding(0) var<uniform> params: ElementwiseParams;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(256)
fn fill(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    out[params.out_offset + i] = params.param;
}

@compute @workgroup_size(256)
fn unary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    out[params.out_offset + i] = apply_activation(a[params.a_offset + i], OP, params.param);
}

fn combine(x: f32, y: f32) -> f32 {
    switch OP {
        case 1u: { return x - y; }
        case 2u: { return x * y; }
        case 3u: { return x / y; }
        case 4u: { return max(x, y); }
        case 5u: { return min(x, y); }
        case 6u: { return pow(x, y); }
        default: { return x + y; }
    }
}

@compute @workgroup_size(256)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    var ia = i;
    var ib = i;
    if (!CONTIGUOUS) {
        let o = strided_offsets(i, params.rank, params.shape, params.a_strides, params.b_strides);
        ia = o.x;
        ib = o.y;
    }
    out[params.out_offset + i] = combine(a[params.a_offset + ia], b[params.b_offset + ib]);
}

// A broadcasting binary op over the collapsed shape (adjacent dimensions merged where both
// operands allow it), one workgroup per 256 elements (4 per lane) of one row of its last
// dimension: the divisions that split the row index into the outer dimensions depend on the
// workgroup only (SIMD CPU drivers compute them once, not per lane), the column needs none.
// Squeeze-excitation's per-channel scale of a (B, C, H, W) map ran ~100x slower than a
// contiguous add with `binary`'s per-element index loop.
@compute @workgroup_size(64)
fn binary_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let group = workgroup_index(wid, nwg);
    let row = group / params.row_tiles;
    let inner = dim_of(params.shape, RANK - 1u);
    if (row * inner >= params.count) {
        return;
    }
    // The row's outer dimensions: every dimension but the last.
    let o = strided_offsets(row, RANK - 1u, params.shape, params.a_strides, params.b_strides);
    let ia = params.a_offset + o.x;
    let ib = params.b_offset + o.y;
    let sa = dim_of(params.a_strides, RANK - 1u);
    let sb = dim_of(params.b_strides, RANK - 1u);
    let first = (group - row * params.row_tiles) * 256u + lid;
    for (var k = 0u; k < 4u; k = k + 1u) {
        let col = first + 64u * k;
        if (col < inner) {
            out[params.out_offset + row * inner + col] = combine(a[ia + col * sa], b[ib + col * sb]);
        }
    }
}
