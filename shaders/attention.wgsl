// Fused scaled-dot-product attention with an online softmax (flash-style): no score matrix
// is written to memory, so memory stays O(N) however long the key sequence is.
// out[r] = Σ_j softmax_j(scale · q_r·k_j + mask[r, j]) v_j for every query row r.
// One invocation per query row; the 64 rows of a workgroup share (batch, head), so every
// key and value load is the same address across the workgroup.
// A dispatch covers keys [key_begin, key_end): long key sequences take several dispatches
// (an invocation's loop iterations are bounded; engine/src/bounds.rs), which carry the
// running maximum and sum in `state` and the unnormalised accumulator in `out`.
// requires: common.wgsl

struct AttentionParams {
    rows: u32,          // batch·heads·Nq
    nq: u32,
    nk: u32,
    head_dim: u32,
    value_dim: u32,
    q_offset: u32,
    k_offset: u32,
    v_offset: u32,
    out_offset: u32,
    scale: f32,
    has_mask: u32,
    mask_offset: u32,
    // Mask broadcasting as in norm_softmax.wgsl: row = (i0 * dim1 + i1) * dim2 + i2.
    dim1: u32,
    dim2: u32,
    mask_stride0: u32,
    mask_stride1: u32,
    mask_stride2: u32,
    mask_stride_col: u32,
    key_begin: u32,
    key_end: u32,
    // Bit 0: the first dispatch of the row (no carried state); bit 1: the last (normalise).
    stage_flags: u32,
    state_offset: u32,
}

// Head dims up to 4 * MAX_VEC = 256.
const MAX_VEC: u32 = 64u;
const KEY_BLOCK: u32 = 4u;

@group(0) @binding(0) var<uniform> params: AttentionParams;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read> mask: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<storage, read_write> state: array<f32>;

fn score(q_row: ptr<function, array<vec4<f32>, 64>>, k_base: u32, d4: u32, tail: u32) -> f32 {
    var s = vec4<f32>(0.0);
    for (var i = 0u; i < d4; i = i + 1u) {
        let b = k_base + 4u * i;
        s = fma((*q_row)[i], vec4<f32>(k[b], k[b + 1u], k[b + 2u], k[b + 3u]), s);
    }
    var t = s.x + s.y + s.z + s.w;
    for (var i = 4u * d4; i < 4u * d4 + tail; i = i + 1u) {
        t = fma((*q_row)[i / 4u][i % 4u], k[k_base + i], t);
    }
    return t;
}

@compute @workgroup_size(64)
fn flash_attention(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let tiles_per_head = (params.nq + 63u) / 64u;
    let group = workgroup_index(wid, nwg);
    let bh = group / tiles_per_head;
    let qi = (group % tiles_per_head) * 64u + lid;
    if (bh * params.nq >= params.rows || qi >= params.nq) {
        return;
    }
    let row = bh * params.nq + qi;
    let d = params.head_dim;
    let dv = params.value_dim;
    let d4 = d / 4u;
    let tail = d % 4u;

    var q_row: array<vec4<f32>, 64>;
    let q_base = params.q_offset + row * d;
    for (var i = 0u; i < (d + 3u) / 4u; i = i + 1u) {
        var x = vec4<f32>(0.0);
        for (var c = 0u; c < 4u; c = c + 1u) {
            if (4u * i + c < d) {
                x[c] = q[q_base + 4u * i + c] * params.scale;
            }
        }
        q_row[i] = x;
    }
    let first = (params.stage_flags & 1u) != 0u;
    let last = (params.stage_flags & 2u) != 0u;
    let o_base = params.out_offset + row * dv;
    let s_base = params.state_offset + row * 2u;
    var acc: array<vec4<f32>, 64>;
    let dv4 = (dv + 3u) / 4u;
    var running_max = -3.4028235e38;
    var denom = 0.0;
    if (first) {
        for (var i = 0u; i < dv4; i = i + 1u) {
            acc[i] = vec4<f32>(0.0);
        }
    } else {
        running_max = state[s_base];
        denom = state[s_base + 1u];
        for (var i = 0u; i < dv; i = i + 1u) {
            acc[i / 4u][i % 4u] = out[o_base + i];
        }
    }

    let i2 = row % params.dim2;
    let i1 = (row / params.dim2) % params.dim1;
    let i0 = row / (params.dim2 * params.dim1);
    let mask_base = params.mask_offset + i0 * params.mask_stride0 + i1 * params.mask_stride1 + i2 * params.mask_stride2;
    let k_head = params.k_offset + bh * params.nk * d;
    let v_head = params.v_offset + bh * params.nk * dv;

    for (var j0 = params.key_begin; j0 < params.key_end; j0 = j0 + KEY_BLOCK) {
        let count = min(KEY_BLOCK, params.key_end - j0);
        // Scores of a block of keys, then one rescale of the accumulator per block.
        var s = vec4<f32>(-3.4028235e38);
        for (var j = 0u; j < count; j = j + 1u) {
            var x = score(&q_row, k_head + (j0 + j) * d, d4, tail);
            if (params.has_mask != 0u) {
                x = x + mask[mask_base + (j0 + j) * params.mask_stride_col];
            }
            s[j] = x;
        }
        let block_max = max(max(s.x, s.y), max(s.z, s.w));
        let new_max = max(running_max, block_max);
        // A fully masked prefix keeps running_max at -inf-like values; exp(0) = 1 there is harmless
        // because denom and acc are still zero.
        let correction = exp(running_max - new_max);
        var p = vec4<f32>(0.0);
        for (var j = 0u; j < count; j = j + 1u) {
            p[j] = exp(s[j] - new_max);
        }
        denom = denom * correction + p.x + p.y + p.z + p.w;
        running_max = new_max;
        for (var i = 0u; i < dv4; i = i + 1u) {
            var a = acc[i] * correction;
            for (var j = 0u; j < count; j = j + 1u) {
                let b = v_head + (j0 + j) * dv + 4u * i;
                var vv = vec4<f32>(0.0);
                for (var c = 0u; c < 4u; c = c + 1u) {
                    if (4u * i + c < dv) {
                        vv[c] = v[b + c];
                    }
                }
                a = fma(vec4<f32>(p[j]), vv, a);
            }
            acc[i] = a;
        }
    }
    if (!last) {
        state[s_base] = running_max;
        state[s_base + 1u] = denom;
        for (var i = 0u; i < dv; i = i + 1u) {
            out[o_base + i] = acc[i / 4u][i % 4u];
        }
        return;
    }
    let inv = 1.0 / denom;
    for (var i = 0u; i < dv; i = i + 1u) {
        out[o_base + i] = acc[i / 4u][i % 4u] * inv;
    }
}
