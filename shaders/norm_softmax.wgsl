// Row softmax over the last dimension: y = softmax(scale * x + mask). One workgroup per row;
// the max is subtracted first so large logits cannot overflow exp.
// requires: common.wgsl

struct SoftmaxParams {
    rows: u32,
    len: u32,
    src_offset: u32,
    dst_offset: u32,
    scale: f32,
    has_mask: u32,
    mask_offset: u32,
    // The row index decomposes as (i0 * dim1 + i1) * dim2 + i2 for mask broadcasting.
    dim1: u32,
    dim2: u32,
    mask_stride0: u32,
    mask_stride1: u32,
    mask_stride2: u32,
    mask_stride_col: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const WG: u32 = 64u;

@group(0) @binding(0) var<uniform> params: SoftmaxParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> mask: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

var<workgroup> partial: array<f32, WG>;

fn logit(row_base: u32, mask_base: u32, c: u32) -> f32 {
    var v = src[row_base + c] * params.scale;
    if (params.has_mask != 0u) {
        v = v + mask[mask_base + c * params.mask_stride_col];
    }
    return v;
}

@compute @workgroup_size(64)
fn softmax(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let row = workgroup_index(wid, nwg);
    // Uniform across the workgroup, so the barriers below stay in uniform control flow.
    let in_range = row < params.rows;
    let r = min(row, params.rows - 1u);
    let row_base = params.src_offset + r * params.len;
    let i2 = r % params.dim2;
    let i1 = (r / params.dim2) % params.dim1;
    let i0 = r / (params.dim2 * params.dim1);
    let mask_base = params.mask_offset + i0 * params.mask_stride0 + i1 * params.mask_stride1
        + i2 * params.mask_stride2;

    var m = -3.4028235e38;
    for (var c = lid; c < params.len; c = c + WG) {
        m = max(m, logit(row_base, mask_base, c));
    }
    partial[lid] = m;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (lid < s) {
            partial[lid] = max(partial[lid], partial[lid + s]);
        }
        workgroupBarrier();
    }
    let row_max = partial[0];
    workgroupBarrier();

    var sum = 0.0;
    for (var c = lid; c < params.len; c = c + WG) {
        sum = sum + exp(logit(row_base, mask_base, c) - row_max);
    }
    partial[lid] = sum;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (lid < s) {
            partial[lid] = partial[lid] + partial[lid + s];
        }
        workgroupBarrier();
    }
    let inv = 1.0 / partial[0];
    if (!in_range) {
        return;
    }
    let out_base = params.dst_offset + r * params.len;
    for (var c = lid; c < params.len; c = c + WG) {
        // Subnormal probabilities flushed to zero: they would slow the next matmul on CPUs.
        let p = exp(logit(row_base, mask_base, c) - row_max) * inv;
        dst[out_base + c] = select(p, 0.0, abs(p) < 1.17549435e-38);
    }
}

// One invocation per row and no barriers: better on SIMD CPUs, where each workgroup barrier
// is a context switch, whenever there are enough rows to fill the machine.
@compute @workgroup_size(64)
fn softmax_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let r = invocation_index(wid, nwg, lid, WG);
    if (r >= params.rows) {
        return;
    }
    let row_base = params.src_offset + r * params.len;
    let i2 = r % params.dim2;
    let i1 = (r / params.dim2) % params.dim1;
    let i0 = r / (params.dim2 * params.dim1);
    let mask_base = params.mask_offset + i0 * params.mask_stride0 + i1 * params.mask_stride1
        + i2 * params.mask_stride2;
    var m = -3.4028235e38;
    for (var c = 0u; c < params.len; c = c + 1u) {
        m = max(m, logit(row_base, mask_base, c));
    }
    // exp once per element: the unnormalised values go to dst, then are scaled in place.
    let out_base = params.dst_offset + r * params.len;
    var sum = 0.0;
    for (var c = 0u; c < params.len; c = c + 1u) {
        let e = exp(logit(row_base, mask_base, c) - m);
        dst[out_base + c] = e;
        sum = sum + e;
    }
    let inv = 1.0 / sum;
    for (var c = 0u; c < params.len; c = c + 1u) {
        let p = dst[out_base + c] * inv;
        dst[out_base + c] = select(p, 0.0, abs(p) < 1.17549435e-38);
    }
}
