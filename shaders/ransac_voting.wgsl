// RANSAC voting for keypoints from a vector field (clean-pvnet's ransac_voting_layer_v3,
// made deterministic), in four stages:
//
// ransac_compact: one workgroup per image lists its foreground pixels (mask > 0.5) in
//   row-major order: fg[b, 0] = n, fg[b, 1 + i] = the i-th foreground pixel's index y·W + x.
//   Each of the 256 lanes counts a contiguous segment, a workgroup scan gives the offsets.
// ransac_hypotheses: per (b, k, h) two foreground pixels drawn by a counter-based hash, the
//   intersection of the lines through them along their vectors: (x, y, valid).
// ransac_clear, ransac_vote: per hypothesis the foreground pixels whose vector points at it
//   (cosine above the threshold); lanes are hypotheses and walk the same pixels, so every
//   pixel load is uniform; a dispatch covers chunks of pixels, counts are added atomically.
// ransac_refine: one workgroup per (b, k): the winner (most inliers, the lowest h on ties),
//   then least squares over its inliers with the unnormalised normals n = (d_y, −d_x):
//   x = (Σ n nᵀ)⁻¹ Σ n (n·p), solved about the winning hypothesis h (x = h + (Σ n nᵀ)⁻¹ Σ n
//   (n·(p − h)), the same solution with small numbers in f32); singular when
//   det < 1e-6 · a00 · a11. Out: (x, y, inliers, status) with status 0 invalid (fewer
//   than 5 foreground pixels or no valid hypothesis), 1 the winning hypothesis (a singular
//   system), 2 refined.
// requires: common.wgsl

struct RansacParams {
    batch: u32,
    height: u32,
    width: u32,
    keypoints: u32,
    hypotheses: u32,
    seed: u32,
    chunk: u32,
    count: u32,
    a_offset: u32,
    b_offset: u32,
    c_offset: u32,
    d_offset: u32,
    out_offset: u32,
    chunks: u32,
    threshold: f32,
    min_foreground: u32,
    mask_threshold: f32,
    max_pixels: u32,
    h_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> rv: RansacParams;

// The hash of the issue: pcg_hash(0) = 129708002.
fn pcg_hash(v: u32) -> u32 {
    let s = v * 747796405u + 2891336453u;
    let w = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    return (w >> 22u) ^ w;
}

// ---- ransac_compact: a = mask (B, H, W) f32; out = fg (B, 1 + H·W) i32.
@group(0) @binding(1) var<storage, read> mask: array<f32>;
@group(0) @binding(5) var<storage, read_write> fg_out: array<i32>;

var<workgroup> scan: array<u32, 256>;

@compute @workgroup_size(256)
fn ransac_compact(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let b = min(workgroup_index(wid, nwg), rv.batch - 1u);
    let hw = rv.height * rv.width;
    let seg = (hw + 255u) / 256u;
    let start = min(lid * seg, hw);
    let end = min(start + seg, hw);
    let base = rv.a_offset + b * hw;
    var n = 0u;
    for (var i = start; i < end; i++) {
        n += select(0u, 1u, mask[base + i] > rv.mask_threshold);
    }
    scan[lid] = n;
    workgroupBarrier();
    // Inclusive Hillis–Steele scan over the 256 counts.
    for (var off = 1u; off < 256u; off = off * 2u) {
        let v = select(0u, scan[lid - off], lid >= off);
        workgroupBarrier();
        scan[lid] += v;
        workgroupBarrier();
    }
    let out = rv.out_offset + b * (hw + 1u);
    var at = scan[lid] - n;
    for (var i = start; i < end; i++) {
        if (mask[base + i] > rv.mask_threshold) {
            fg_out[out + 1u + at] = i32(i);
            at += 1u;
        }
    }
    if (lid == 255u) {
        fg_out[out] = i32(scan[255]);
    }
}

// ---- shared by the later stages: a = fg (B, 1 + H·W) i32, b = vertex (B, 2K, H, W) f32.
@group(0) @binding(1) var<storage, read> fg: array<i32>;
@group(0) @binding(2) var<storage, read> vertex: array<f32>;

fn foreground_all(b: u32) -> u32 {
    return u32(fg[rv.a_offset + b * (rv.height * rv.width + 1u)]);
}

// The pixels voting: all n foreground pixels, or max_pixels of them when there are more.
fn foreground(b: u32) -> u32 {
    let n = foreground_all(b);
    return select(n, min(n, rv.max_pixels), rv.max_pixels > 0u);
}

// Voting pixel i of image b: (x, y) and its vector for keypoint k. Above max_pixels, slot i
// is foreground pixel pcg_hash(seed ^ pcg_hash(0x9e3779b9 ^ i)) % n (drawn with repetition).
fn pixel_at(b: u32, k: u32, slot: u32) -> array<vec2<f32>, 2> {
    let hw = rv.height * rv.width;
    let n = foreground_all(b);
    var i = slot;
    if (rv.max_pixels > 0u && n > rv.max_pixels) {
        i = pcg_hash(rv.seed ^ pcg_hash(0x9e3779b9u ^ slot)) % n;
    }
    let idx = u32(fg[rv.a_offset + b * (hw + 1u) + 1u + i]);
    let p = vec2(f32(idx % rv.width), f32(idx / rv.width));
    let vb = rv.b_offset + (b * 2u * rv.keypoints + 2u * k) * hw + idx;
    return array<vec2<f32>, 2>(p, vec2(vertex[vb], vertex[vb + hw]));
}

// ---- ransac_hypotheses: out = (B, K, NH, 3) f32.
@group(0) @binding(5) var<storage, read_write> hyp_out: array<f32>;

@compute @workgroup_size(64)
fn ransac_hypotheses(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 64u);
    if (i >= rv.count) {
        return;
    }
    let h = i % rv.hypotheses;
    let k = (i / rv.hypotheses) % rv.keypoints;
    let b = i / (rv.hypotheses * rv.keypoints);
    let n = foreground(b);
    var out = vec3(0.0);
    if (n >= rv.min_foreground) {
        let hh = h + rv.h_offset;
        let key = rv.seed ^ pcg_hash(k ^ pcg_hash(2u * hh));
        let key1 = rv.seed ^ pcg_hash(k ^ pcg_hash(2u * hh + 1u));
        let q0 = pixel_at(b, k, pcg_hash(key) % n);
        let q1 = pixel_at(b, k, pcg_hash(key1) % n);
        let n0 = vec2(q0[1].y, -q0[1].x);
        let n1 = vec2(q1[1].y, -q1[1].x);
        let det = n0.x * n1.y - n0.y * n1.x;
        if (abs(det) >= 1e-6) {
            let c0 = dot(n0, q0[0]);
            let c1 = dot(n1, q1[0]);
            out = vec3((c0 * n1.y - n0.y * c1) / det, (n0.x * c1 - c0 * n1.x) / det, 1.0);
        }
    }
    hyp_out[rv.out_offset + 3u * i] = out.x;
    hyp_out[rv.out_offset + 3u * i + 1u] = out.y;
    hyp_out[rv.out_offset + 3u * i + 2u] = out.z;
}

// ---- ransac_clear, ransac_vote: c = hypotheses (B, K, NH, 3); out = counts (B, K, NH).
@group(0) @binding(3) var<storage, read> hyps: array<f32>;
@group(0) @binding(5) var<storage, read_write> votes: array<atomic<u32>>;

@compute @workgroup_size(256)
fn ransac_clear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i < rv.count) {
        atomicStore(&votes[rv.out_offset + i], 0u);
    }
}

fn is_inlier(h: vec2<f32>, p: vec2<f32>, d: vec2<f32>) -> bool {
    let diff = h - p;
    let nd = length(diff);
    let nv = length(d);
    return nd >= 1e-6 && nv >= 1e-6 && dot(diff, d) / (nd * nv) > rv.threshold;
}

// Workgroups: (hypothesis blocks of 64) × (pixel chunks) × (b, k).
@compute @workgroup_size(64)
fn ransac_vote(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let wg = workgroup_index(wid, nwg);
    let h_blocks = (rv.hypotheses + 63u) / 64u;
    let hb = wg % h_blocks;
    let chunk = (wg / h_blocks) % rv.chunks;
    let bk = wg / (h_blocks * rv.chunks);
    if (bk >= rv.batch * rv.keypoints) {
        return;
    }
    let b = bk / rv.keypoints;
    let k = bk % rv.keypoints;
    let h = min(hb * 64u + lid, rv.hypotheses - 1u);
    let n = foreground(b);
    let start = chunk * rv.chunk;
    let end = min(start + rv.chunk, n);
    let hi = rv.c_offset + 3u * (bk * rv.hypotheses + h);
    let hp = vec2(hyps[hi], hyps[hi + 1u]);
    let valid = hyps[hi + 2u] > 0.5 && hb * 64u + lid < rv.hypotheses;
    var count = 0u;
    for (var i = start; i < end; i++) {
        let q = pixel_at(b, k, i);
        count += select(0u, 1u, is_inlier(hp, q[0], q[1]));
    }
    if (valid && count > 0u) {
        atomicAdd(&votes[rv.out_offset + bk * rv.hypotheses + h], count);
    }
}

// ---- ransac_refine: d = counts (B, K, NH) i32; out = (B, K, 4) f32.
@group(0) @binding(4) var<storage, read> counts: array<i32>;
@group(0) @binding(5) var<storage, read_write> refined: array<f32>;

var<workgroup> best_count: array<u32, 256>;
var<workgroup> best_index: array<u32, 256>;
var<workgroup> sums: array<vec4<f32>, 256>;
var<workgroup> sums2: array<f32, 256>;

@compute @workgroup_size(256)
fn ransac_refine(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let bk = min(workgroup_index(wid, nwg), rv.batch * rv.keypoints - 1u);
    let b = bk / rv.keypoints;
    let k = bk % rv.keypoints;
    let n = foreground(b);
    // The winner: most inliers among valid hypotheses, the lowest index on ties.
    var bc = 0u;
    var bi = 0xffffffffu;
    for (var h = lid; h < rv.hypotheses; h += 256u) {
        let hi = rv.c_offset + 3u * (bk * rv.hypotheses + h);
        let c = u32(counts[rv.d_offset + bk * rv.hypotheses + h]);
        if (hyps[hi + 2u] > 0.5 && (bi == 0xffffffffu || c > bc)) {
            bc = c;
            bi = h;
        }
    }
    best_count[lid] = bc;
    best_index[lid] = bi;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s / 2u) {
        if (lid < s) {
            let oc = best_count[lid + s];
            let oi = best_index[lid + s];
            let mine = best_index[lid];
            if (oi != 0xffffffffu && (mine == 0xffffffffu || oc > best_count[lid] || (oc == best_count[lid] && oi < mine))) {
                best_count[lid] = oc;
                best_index[lid] = oi;
            }
        }
        workgroupBarrier();
    }
    let win = best_index[0];
    let found = n >= rv.min_foreground && win != 0xffffffffu;
    var hp = vec2(0.0);
    if (found) {
        let hi = rv.c_offset + 3u * (bk * rv.hypotheses + win);
        hp = vec2(hyps[hi], hyps[hi + 1u]);
    }
    // Least squares over the winner's inliers: (a00, a01, a11, b0), b1.
    var acc = vec4(0.0);
    var acc2 = 0.0;
    if (found) {
        for (var i = lid; i < n; i += 256u) {
            let q = pixel_at(b, k, i);
            if (is_inlier(hp, q[0], q[1])) {
                let nn = vec2(q[1].y, -q[1].x);
                // About the hypothesis: the same solution, small numbers in f32.
                let c = dot(nn, q[0] - hp);
                acc += vec4(nn.x * nn.x, nn.x * nn.y, nn.y * nn.y, nn.x * c);
                acc2 += nn.y * c;
            }
        }
    }
    sums[lid] = acc;
    sums2[lid] = acc2;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s / 2u) {
        if (lid < s) {
            sums[lid] += sums[lid + s];
            sums2[lid] += sums2[lid + s];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let o = rv.out_offset + 4u * bk;
        var out = vec4(0.0);
        if (found) {
            let a = sums[0];
            let det = a.x * a.z - a.y * a.y;
            // Singular (all inlier vectors parallel): keep the winning hypothesis.
            if (abs(det) > 1e-6 * max(a.x * a.z, 1e-30)) {
                let delta = vec2((a.z * a.w - a.y * sums2[0]) / det, (a.x * sums2[0] - a.y * a.w) / det);
                out = vec4(hp + delta, f32(best_count[0]), 2.0);
            } else {
                out = vec4(hp, f32(best_count[0]), 1.0);
            }
        }
        refined[o] = out.x;
        refined[o + 1u] = out.y;
        refined[o + 2u] = out.z;
        refined[o + 3u] = out.w;
    }
}

// ---- ransac_covariance: c = the uncertainty rounds' hypotheses (B, K, NU, 3), d = their
// votes (B, K, NU), b = the refined keypoints (B, K, 4); out = (B, K, 4): the 2 × 2
// covariance row-major. clean-pvnet's estimate_voting_distribution_with_mean: ratio =
// inliers / voting pixels, weight = ratio where ratio ≥ the best ratio − 0.1 (else 0),
// cov = Σ w (h − μ)(h − μ)ᵀ / (Σ w + 1e-3) about the refined keypoint μ.
@group(0) @binding(2) var<storage, read> means: array<f32>;

var<workgroup> best_ratio: array<f32, 256>;
var<workgroup> moments: array<vec4<f32>, 256>;

@compute @workgroup_size(256)
fn ransac_covariance(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let bk = min(workgroup_index(wid, nwg), rv.batch * rv.keypoints - 1u);
    let b = bk / rv.keypoints;
    let n = f32(max(foreground(b), 1u));
    var best = 0.0;
    for (var h = lid; h < rv.hypotheses; h += 256u) {
        let hi = rv.c_offset + 3u * (bk * rv.hypotheses + h);
        if (hyps[hi + 2u] > 0.5) {
            best = max(best, f32(counts[rv.d_offset + bk * rv.hypotheses + h]) / n);
        }
    }
    best_ratio[lid] = best;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s / 2u) {
        if (lid < s) {
            best_ratio[lid] = max(best_ratio[lid], best_ratio[lid + s]);
        }
        workgroupBarrier();
    }
    let cut = best_ratio[0] - 0.1;
    let mo = rv.b_offset + 4u * bk;
    let mu = vec2(means[mo], means[mo + 1u]);
    var m = vec4(0.0);
    for (var h = lid; h < rv.hypotheses; h += 256u) {
        let hi = rv.c_offset + 3u * (bk * rv.hypotheses + h);
        let ratio = f32(counts[rv.d_offset + bk * rv.hypotheses + h]) / n;
        if (hyps[hi + 2u] > 0.5 && ratio >= cut) {
            let e = vec2(hyps[hi], hyps[hi + 1u]) - mu;
            m += ratio * vec4(e.x * e.x, e.x * e.y, e.y * e.y, 1.0);
        }
    }
    moments[lid] = m;
    workgroupBarrier();
    for (var s = 128u; s > 0u; s = s / 2u) {
        if (lid < s) {
            moments[lid] += moments[lid + s];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let t = moments[0];
        let d = t.w + 1e-3;
        // An invalid keypoint (status 0) has no distribution: zeros.
        let ok = means[mo + 3u] > 0.5;
        let o = rv.out_offset + 4u * bk;
        refined[o] = select(0.0, t.x / d, ok);
        refined[o + 1u] = select(0.0, t.y / d, ok);
        refined[o + 2u] = select(0.0, t.y / d, ok);
        refined[o + 3u] = select(0.0, t.z / d, ok);
    }
}

// ---- ransac_flags: b = the refined rows (B, K, 4); out = (B, K, 3) i32: inliers, valid
// (status > 0), status.
@compute @workgroup_size(64)
fn ransac_flags(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 64u);
    if (i >= rv.count) {
        return;
    }
    let status = i32(means[rv.b_offset + 4u * i + 3u]);
    fg_out[rv.out_offset + 3u * i] = i32(means[rv.b_offset + 4u * i + 2u]);
    fg_out[rv.out_offset + 3u * i + 1u] = select(0, 1, status > 0);
    fg_out[rv.out_offset + 3u * i + 2u] = status;
}
