// LayerNorm over the last dimension, one workgroup per row. Variance is computed from the
// mean-subtracted values (two passes) rather than E[x^2] - E[x]^2, which cancels badly.
// requires: common.wgsl

struct LayerNormParams {
    rows: u32,
    len: u32,
    src_offset: u32,
    dst_offset: u32,
    weight_offset: u32,
    bias_offset: u32,
    eps: f32,
    affine: u32,
}

const WG: u32 = 64u;

@group(0) @binding(0) var<uniform> params: LayerNormParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

var<workgroup> partial: array<f32, WG>;

fn workgroup_sum(v: f32, lid: u32) -> f32 {
    partial[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (lid < s) {
            partial[lid] = partial[lid] + partial[lid + s];
        }
        workgroupBarrier();
    }
    let total = partial[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(64)
fn layer_norm(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let row = workgroup_index(wid, nwg);
    let in_range = row < params.rows;
    let r = min(row, params.rows - 1u);
    let base = params.src_offset + r * params.len;
    var s = 0.0;
    for (var c = lid; c < params.len; c = c + WG) {
        s = s + src[base + c];
    }
    let mean = workgroup_sum(s, lid) / f32(params.len);
    var q = 0.0;
    for (var c = lid; c < params.len; c = c + WG) {
        let d = src[base + c] - mean;
        q = q + d * d;
    }
    let rstd = inverseSqrt(workgroup_sum(q, lid) / f32(params.len) + params.eps);
    if (!in_range) {
        return;
    }
    let out_base = params.dst_offset + r * params.len;
    for (var c = lid; c < params.len; c = c + WG) {
        var y = (src[base + c] - mean) * rstd;
        if (params.affine != 0u) {
            y = y * weight[params.weight_offset + c] + bias[params.bias_offset + c];
        }
        dst[out_base + c] = y;
    }
}

// One invocation per row, no barriers: for many short rows (MaxViT's 3136 tokens of 64
// channels), where a workgroup per row spends its time in the reductions' barriers.
@compute @workgroup_size(64)
fn layer_norm_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let row = invocation_index(wid, nwg, lid, WG);
    if (row >= params.rows) {
        return;
    }
    let base = params.src_offset + row * params.len;
    var s = 0.0;
    for (var c = 0u; c < params.len; c = c + 1u) {
        s = s + src[base + c];
    }
    let mean = s / f32(params.len);
    var q = 0.0;
    for (var c = 0u; c < params.len; c = c + 1u) {
        let d = src[base + c] - mean;
        q = q + d * d;
    }
    let rstd = inverseSqrt(q / f32(params.len) + params.eps);
    let out_base = params.dst_offset + row * params.len;
    for (var c = 0u; c < params.len; c = c + 1u) {
        var y = (src[base + c] - mean) * rstd;
        if (params.affine != 0u) {
            y = y * weight[params.weight_offset + c] + bias[params.bias_offset + c];
        }
        dst[out_base + c] = y;
    }
}
