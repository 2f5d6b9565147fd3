// Reductions along one dimension of a tensor viewed as (outer, len, inner); one invocation
// per output element. NaN propagates like PyTorch (max and argmax pick the NaN).
// An invocation combines at most `chunk` elements (an invocation's loop iterations are
// bounded; engine/src/bounds.rs): a longer dimension is first reduced chunk by chunk into an
// (outer, chunks, inner) scratch, which a second dispatch reduces (chunks = 1 there).
// requires: common.wgsl

struct ReduceParams {
    outer: u32,
    len: u32,
    inner: u32,
    // outer · chunks · inner
    count: u32,
    src_offset: u32,
    dst_offset: u32,
    chunk: u32,
    chunks: u32,
    // What the mean divides by: the whole dimension's length, also in the second pass.
    divisor: f32,
    index_offset: u32,
    _pad0: u32,
    _pad1: u32,
}

// 0 sum, 1 mean, 2 max, 3 min.
override OP: u32 = 0u;
// argmax: 0 the whole dimension, 1 a chunk (value and absolute index to the scratch pair),
// 2 over the chunks' results (the index read from `src_index`).
override STAGE: u32 = 0u;

@group(0) @binding(0) var<uniform> params: ReduceParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst_index: array<i32>;
@group(0) @binding(4) var<storage, read> src_index: array<i32>;

// The chunk invocation i covers: (first element's address, its index along len, length).
fn chunk_of(i: u32) -> vec3<u32> {
    let inner_i = i % params.inner;
    var o = i / params.inner;
    var c = 0u;
    if (params.chunks > 1u) {
        c = o % params.chunks;
        o = o / params.chunks;
    }
    let start = c * params.chunk;
    let base = params.src_offset + (o * params.len + start) * params.inner + inner_i;
    return vec3(base, start, min(params.chunk, params.len - start));
}

@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    let span = chunk_of(i);
    let base = span.x;
    var acc = src[base];
    for (var r = 1u; r < span.z; r = r + 1u) {
        let v = src[base + r * params.inner];
        switch OP {
            case 2u: { if (v > acc || is_nan(v)) { acc = select(v, acc, is_nan(acc)); } }
            case 3u: { if (v < acc || is_nan(v)) { acc = select(v, acc, is_nan(acc)); } }
            default: { acc = acc + v; }
        }
    }
    if (OP == 1u) {
        acc = acc / params.divisor;
    }
    dst[params.dst_offset + i] = acc;
}

// First index of the maximum (PyTorch's tie rule); the first NaN wins over any number. Chunks
// are merged in order with the same strict rule, so ties and NaNs resolve as in one pass.
@compute @workgroup_size(256)
fn argmax(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    let span = chunk_of(i);
    let base = span.x;
    var best = src[base];
    var best_r = 0u;
    for (var r = 1u; r < span.z; r = r + 1u) {
        let v = src[base + r * params.inner];
        if (!is_nan(best) && (v > best || is_nan(v))) {
            best = v;
            best_r = r;
        }
    }
    switch STAGE {
        case 1u: {
            dst[params.dst_offset + i] = best;
            dst_index[params.index_offset + i] = i32(span.y + best_r);
        }
        case 2u: {
            dst_index[params.dst_offset + i] = src_index[params.index_offset + (base - params.src_offset) + best_r * params.inner];
        }
        default: {
            dst_index[params.dst_offset + i] = i32(best_r);
        }
    }
}
