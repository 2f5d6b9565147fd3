// Reductions along one dimension of a tensor viewed as (outer, len, inner); one invocation
// per output element. NaN propagates like PyTorch (max and argmax pick the NaN).

struct ReduceParams {
    outer: u32,
    len: u32,
    inner: u32,
    count: u32,
    src_offset: u32,
    dst_offset: u32,
    _pad0: u32,
    _pad1: u32,
}

// 0 sum, 1 mean, 2 max, 3 min.
override OP: u32 = 0u;

@group(0) @binding(0) var<uniform> params: ReduceParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst_index: array<i32>;

fn is_nan(x: f32) -> bool {
    // Bit test: `x != x` may be folded away by fast-math drivers.
    return (bitcast<u32>(x) & 0x7fffffffu) > 0x7f800000u;
}

fn base_of(i: u32) -> u32 {
    let o = i / params.inner;
    let inner_i = i % params.inner;
    return params.src_offset + o * params.len * params.inner + inner_i;
}

@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid;
    if (i >= params.count) {
        return;
    }
    let base = base_of(i);
    var acc = src[base];
    for (var r = 1u; r < params.len; r = r + 1u) {
        let v = src[base + r * params.inner];
        switch OP {
            case 2u: { if (v > acc || is_nan(v)) { acc = select(v, acc, is_nan(acc)); } }
            case 3u: { if (v < acc || is_nan(v)) { acc = select(v, acc, is_nan(acc)); } }
            default: { acc = acc + v; }
        }
    }
    if (OP == 1u) {
        acc = acc / f32(params.len);
    }
    dst[params.dst_offset + i] = acc;
}

// First index of the maximum (PyTorch's tie rule); the first NaN wins over any number.
@compute @workgroup_size(256)
fn argmax(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid;
    if (i >= params.count) {
        return;
    }
    let base = base_of(i);
    var best = src[base];
    var best_r = 0u;
    for (var r = 1u; r < params.len; r = r + 1u) {
        let v = src[base + r * params.inner];
        if (!is_nan(best) && (v > best || is_nan(v))) {
            best = v;
            best_r = r;
        }
    }
    dst_index[params.dst_offset + i] = i32(best_r);
}
