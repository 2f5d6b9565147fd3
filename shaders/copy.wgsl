// Data movement: `strided_copy` (permute, narrow, concat pieces, contiguous copies) and
// `gather` (index_select along a dimension).

struct CopyParams {
    shape: array<vec4<u32>, 2>,
    src_strides: array<vec4<u32>, 2>,
    dst_strides: array<vec4<u32>, 2>,
    rank: u32,
    count: u32,
    src_offset: u32,
    dst_offset: u32,
}

@group(0) @binding(0) var<uniform> params: CopyParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn dim_of(v: array<vec4<u32>, 2>, i: u32) -> u32 {
    return v[i / 4u][i % 4u];
}

@compute @workgroup_size(256)
fn strided_copy(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid;
    if (i >= params.count) {
        return;
    }
    var rem = i;
    var s = params.src_offset;
    var t = params.dst_offset;
    for (var d = i32(params.rank) - 1; d >= 0; d = d - 1) {
        let n = dim_of(params.shape, u32(d));
        let idx = rem % n;
        rem = rem / n;
        s = s + idx * dim_of(params.src_strides, u32(d));
        t = t + idx * dim_of(params.dst_strides, u32(d));
    }
    dst[t] = src[s];
}
