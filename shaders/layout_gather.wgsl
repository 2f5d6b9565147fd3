// index_select: out[o, j, i] = src[o, index[j], i]. An index outside [0, len) yields 0 rather
// than reading out of bounds (PyTorch raises; a shader cannot).
// requires: common.wgsl

struct GatherParams {
    outer: u32,
    src_len: u32,
    index_count: u32,
    inner: u32,
    src_offset: u32,
    index_offset: u32,
    dst_offset: u32,
    count: u32,
}

@group(0) @binding(0) var<uniform> params: GatherParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read> index: array<i32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn gather(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    let inner_i = i % params.inner;
    let j = (i / params.inner) % params.index_count;
    let o = i / (params.inner * params.index_count);
    let k = index[params.index_offset + j];
    var v = 0.0;
    if (k >= 0 && u32(k) < params.src_len) {
        v = src[params.src_offset + (o * params.src_len + u32(k)) * params.inner + inner_i];
    }
    dst[params.dst_offset + i] = v;
}
