// Strided copy (permute, narrow, expand, concat pieces). Each invocation copies one run of
// the innermost dimension, so the index arithmetic (integer division, which SIMD CPUs do
// lane by lane) is paid once per run rather than once per element. A run longer than
// `part_len` is split into `parts` invocations (an invocation's loop iterations are bounded;
// engine/src/bounds.rs).
// requires: common.wgsl

struct CopyParams {
    shape: array<vec4<u32>, 2>,
    src_strides: array<vec4<u32>, 2>,
    dst_strides: array<vec4<u32>, 2>,
    rank: u32,
    // Invocations: elements / shape[rank - 1] · parts.
    count: u32,
    src_offset: u32,
    dst_offset: u32,
    part_len: u32,
    parts: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: CopyParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn strided_copy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    let last = params.rank - 1u;
    var rem = i;
    var begin = 0u;
    if (params.parts > 1u) {
        begin = (i % params.parts) * params.part_len;
        rem = i / params.parts;
    }
    let end = min(begin + params.part_len, dim_of(params.shape, last));
    let o = strided_offsets(rem, last, params.shape, params.src_strides, params.dst_strides);
    let s = params.src_offset + o.x;
    let t = params.dst_offset + o.y;
    let ss = dim_of(params.src_strides, last);
    let ts = dim_of(params.dst_strides, last);
    for (var j = begin; j < end; j = j + 1u) {
        dst[t + j * ts] = src[s + j * ss];
    }
}
