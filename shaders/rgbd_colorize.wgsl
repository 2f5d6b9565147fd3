// mm-PVNet's depth colourisation (Graph::colorize_depth), in five kernels:
//
// colorize_sums: one workgroup per (image, tile of 4096 pixels): the tile's foreground count,
//   Σx and Σy as u32 (exact; the graph refuses images whose sums could pass 2³² − 1).
// colorize_centroid: one workgroup per image adds the tiles' sums and writes
//   [n, bits(cx), bits(cy), 0] with cx = f32(Σx) / f32(n) rounded as IEEE float32 does
//   (conversions and the division to nearest, ties to even), computed with integers: a GPU's
//   f32 division need not be correctly rounded.
// colorize_candidates: one workgroup per (image, tile): the tile's `neighbours` smallest keys
//   (d², pixel index) among its foreground pixels with a valid depth (finite, > 0), d² =
//   (x − cx)² + (y − cy)² in f32, ascending; `neighbours` rounds of a workgroup minimum over
//   keys greater than the last one chosen. A key is written as (bits(d²) + 1, index) so that
//   bit order is (distance, index) order; (NONE, NONE) fills a list with fewer pixels.
// colorize_merge: one workgroup per group of lists: the same selection over the lists' keys
//   (at most 4096 per workgroup), until one list per image is left.
// colorize_reference: per image, d_ref = (Σ of the list's depths, in list order) / count, the
//   division again exact; out [d_ref, found].
// colorize_map: per pixel, u = round_half_even((clamp(d − d_ref, −D/2, D) + D/2) · scale),
//   scale = 255 / (1.5 D) (both in f32, computed on the host), the jet table's row u → RGB.
// requires: common.wgsl

struct ColorizeParams {
    batch: u32,
    height: u32,
    width: u32,
    // Tiles (sums, centroid, candidates) or input lists (merge, reference) per image.
    lists: u32,
    // Output lists per image (merge).
    groups: u32,
    // Input lists one merge workgroup takes.
    per_group: u32,
    neighbours: u32,
    // Always 0: XORed into the squared coordinates so no compiler fuses their sum into an
    // fma (which would round differently from the definition).
    opaque: u32,
    a_offset: u32,
    b_offset: u32,
    c_offset: u32,
    out_offset: u32,
    mask_threshold: f32,
    half: f32,
    diameter: f32,
    scale: f32,
}

const TILE: u32 = 4096u;
const LANES: u32 = 256u;
const SLOTS: u32 = 16u; // TILE / LANES
const NONE: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> cz: ColorizeParams;
@group(0) @binding(1) var<storage, read> a_f32: array<f32>;
@group(0) @binding(1) var<storage, read> a_u32: array<u32>;
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read> c_u32: array<u32>;
@group(0) @binding(3) var<storage, read> c_f32: array<f32>;
@group(0) @binding(4) var<storage, read_write> out_u32: array<u32>;
@group(0) @binding(4) var<storage, read_write> out_f32: array<f32>;

var<workgroup> red_a: array<u32, 256>;
var<workgroup> red_b: array<u32, 256>;
var<workgroup> red_c: array<u32, 256>;

fn valid_depth(d: f32) -> bool {
    return is_finite(d) && d > 0.0;
}

// (a / b) · 2^e rounded to nearest, ties to even, for integers a ≥ 0 and b > 0 (the result in
// f32's normal range): long division to 25 significant bits, then the remainder as sticky.
fn quotient_rne(a: u32, b: u32, e: i32) -> f32 {
    if (a == 0u) {
        return 0.0;
    }
    var m = a / b;
    var r = a % b;
    var shift = 0;
    var sticky = false;
    for (var i = 0u; i < 8u && m >= (1u << 25u); i++) {
        sticky = sticky || (m & 1u) != 0u;
        m >>= 1u;
        shift -= 1;
    }
    // a / b ≥ 2^-32, so 56 steps always reach 2^24.
    for (var i = 0u; i < 64u && m < (1u << 24u); i++) {
        let bit = r >= b - r; // 2r ≥ b without overflow
        r = select(r + r, r - (b - r), bit);
        m = (m << 1u) | select(0u, 1u, bit);
        shift += 1;
    }
    sticky = sticky || r != 0u;
    var mant = m >> 1u;
    if ((m & 1u) != 0u && (sticky || (mant & 1u) != 0u)) {
        mant += 1u;
    }
    return ldexp(f32(mant), e + 1 - shift);
}

// f32(s) as IEEE float32 rounds it (to nearest, ties to even), as (m, e): f32(s) = m · 2^e.
fn rounded_u32(s: u32) -> vec2<i32> {
    if (s < (1u << 24u)) {
        return vec2(i32(s), 0);
    }
    let shift = 8u - countLeadingZeros(s);
    var m = s >> shift;
    let rest = s & ((1u << shift) - 1u);
    let half = 1u << (shift - 1u);
    if (rest > half || (rest == half && (m & 1u) != 0u)) {
        m += 1u;
    }
    return vec2(i32(m), i32(shift));
}

// f32(sum) / f32(n), correctly rounded.
fn mean_coordinate(sum: u32, n: u32) -> f32 {
    let a = rounded_u32(sum);
    let b = rounded_u32(n);
    return quotient_rne(u32(a.x), u32(b.x), a.y - b.y);
}

// ---- colorize_sums: a = mask (B, H, W); out = (B, tiles, 3) u32.
@compute @workgroup_size(256)
fn colorize_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let g = min(workgroup_index(wid, nwg), cz.batch * cz.lists - 1u);
    let b = g / cz.lists;
    let tile = g % cz.lists;
    let hw = cz.height * cz.width;
    var n = 0u;
    var sx = 0u;
    var sy = 0u;
    for (var j = 0u; j < SLOTS; j++) {
        let p = tile * TILE + j * LANES + lid;
        if (p < hw && a_f32[cz.a_offset + b * hw + p] > cz.mask_threshold) {
            n += 1u;
            sx += p % cz.width;
            sy += p / cz.width;
        }
    }
    red_a[lid] = n;
    red_b[lid] = sx;
    red_c[lid] = sy;
    workgroupBarrier();
    for (var half = LANES / 2u; half > 0u; half >>= 1u) {
        if (lid < half) {
            red_a[lid] += red_a[lid + half];
            red_b[lid] += red_b[lid + half];
            red_c[lid] += red_c[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let o = cz.out_offset + g * 3u;
        out_u32[o] = red_a[0];
        out_u32[o + 1u] = red_b[0];
        out_u32[o + 2u] = red_c[0];
    }
}

// ---- colorize_centroid: a = the tiles' sums (B, tiles, 3); out = (B, 4) [n, cx, cy, 0].
@compute @workgroup_size(256)
fn colorize_centroid(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let b = min(workgroup_index(wid, nwg), cz.batch - 1u);
    var n = 0u;
    var sx = 0u;
    var sy = 0u;
    for (var t = lid; t < cz.lists; t += LANES) {
        let o = cz.a_offset + (b * cz.lists + t) * 3u;
        n += a_u32[o];
        sx += a_u32[o + 1u];
        sy += a_u32[o + 2u];
    }
    red_a[lid] = n;
    red_b[lid] = sx;
    red_c[lid] = sy;
    workgroupBarrier();
    for (var half = LANES / 2u; half > 0u; half >>= 1u) {
        if (lid < half) {
            red_a[lid] += red_a[lid + half];
            red_b[lid] += red_b[lid + half];
            red_c[lid] += red_c[lid + half];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let total = red_a[0];
        var cx = 0.0;
        var cy = 0.0;
        if (total > 0u) {
            cx = mean_coordinate(red_b[0], total);
            cy = mean_coordinate(red_c[0], total);
        }
        let o = cz.out_offset + b * 4u;
        out_u32[o] = total;
        out_u32[o + 1u] = bitcast<u32>(cx);
        out_u32[o + 2u] = bitcast<u32>(cy);
        out_u32[o + 3u] = 0u;
    }
}

// The workgroup's `neighbours` smallest keys of the lanes' SLOTS keys each, ascending, written
// as (d key, index) pairs from `at` on. Keys with d key NONE never count.
fn select_smallest(kd: ptr<function, array<u32, 16>>, ki: ptr<function, array<u32, 16>>, lid: u32, at: u32) {
    var last_d = 0u;
    var last_i = 0u;
    for (var round = 0u; round < cz.neighbours; round++) {
        var bd = NONE;
        var bi = NONE;
        for (var j = 0u; j < SLOTS; j++) {
            let d = (*kd)[j];
            let i = (*ki)[j];
            let after = d > last_d || (d == last_d && i > last_i);
            let better = d < bd || (d == bd && i < bi);
            if (d != NONE && after && better) {
                bd = d;
                bi = i;
            }
        }
        red_a[lid] = bd;
        red_b[lid] = bi;
        workgroupBarrier();
        for (var half = LANES / 2u; half > 0u; half >>= 1u) {
            if (lid < half) {
                let od = red_a[lid + half];
                let oi = red_b[lid + half];
                if (od < red_a[lid] || (od == red_a[lid] && oi < red_b[lid])) {
                    red_a[lid] = od;
                    red_b[lid] = oi;
                }
            }
            workgroupBarrier();
        }
        last_d = red_a[0];
        last_i = red_b[0];
        if (lid == 0u) {
            out_u32[at + 2u * round] = last_d;
            out_u32[at + 2u * round + 1u] = last_i;
        }
        workgroupBarrier();
    }
}

// ---- colorize_candidates: a = mask, b = depth (B, H, W), c = centroids (B, 4);
// out = (B, tiles, K, 2).
@compute @workgroup_size(256)
fn colorize_candidates(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let g = min(workgroup_index(wid, nwg), cz.batch * cz.lists - 1u);
    let b = g / cz.lists;
    let tile = g % cz.lists;
    let hw = cz.height * cz.width;
    let c = cz.c_offset + b * 4u;
    let cx = bitcast<f32>(c_u32[c + 1u]);
    let cy = bitcast<f32>(c_u32[c + 2u]);
    var kd: array<u32, 16>;
    var ki: array<u32, 16>;
    for (var j = 0u; j < SLOTS; j++) {
        let p = tile * TILE + j * LANES + lid;
        kd[j] = NONE;
        ki[j] = NONE;
        if (p < hw) {
            let m = a_f32[cz.a_offset + b * hw + p];
            let d = depth[cz.b_offset + b * hw + p];
            if (m > cz.mask_threshold && valid_depth(d)) {
                let dx = f32(p % cz.width) - cx;
                let dy = f32(p / cz.width) - cy;
                let sx = bitcast<f32>(bitcast<u32>(dx * dx) ^ cz.opaque);
                let sy = bitcast<f32>(bitcast<u32>(dy * dy) ^ cz.opaque);
                kd[j] = bitcast<u32>(sx + sy) + 1u;
                ki[j] = p;
            }
        }
    }
    select_smallest(&kd, &ki, lid, cz.out_offset + g * cz.neighbours * 2u);
}

// ---- colorize_merge: a = lists (B, L, K, 2); out = (B, groups, K, 2), group j of image b
// the smallest keys of lists j·per_group .. (j + 1)·per_group.
@compute @workgroup_size(256)
fn colorize_merge(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let g = min(workgroup_index(wid, nwg), cz.batch * cz.groups - 1u);
    let b = g / cz.groups;
    let group = g % cz.groups;
    let first = group * cz.per_group;
    let count = (min(first + cz.per_group, cz.lists) - first) * cz.neighbours;
    let base = cz.a_offset + (b * cz.lists + first) * cz.neighbours * 2u;
    var kd: array<u32, 16>;
    var ki: array<u32, 16>;
    for (var j = 0u; j < SLOTS; j++) {
        let s = j * LANES + lid;
        kd[j] = NONE;
        ki[j] = NONE;
        if (s < count) {
            kd[j] = a_u32[base + 2u * s];
            ki[j] = a_u32[base + 2u * s + 1u];
        }
    }
    select_smallest(&kd, &ki, lid, cz.out_offset + g * cz.neighbours * 2u);
}

// ---- colorize_reference: a = the final lists (B, 1, K, 2), b = depth; out = (B, 2) f32.
@compute @workgroup_size(64)
fn colorize_reference(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let b = invocation_index(wid, nwg, lid, 64u);
    if (b >= cz.batch) {
        return;
    }
    let hw = cz.height * cz.width;
    let base = cz.a_offset + b * cz.neighbours * 2u;
    var sum = 0.0;
    var count = 0u;
    for (var r = 0u; r < cz.neighbours; r++) {
        if (a_u32[base + 2u * r] != NONE) {
            sum += depth[cz.b_offset + b * hw + a_u32[base + 2u * r + 1u]];
            count += 1u;
        }
    }
    var reference = 0.0;
    if (count > 0u) {
        // sum / f32(count), correctly rounded: sum = m · 2^e exactly.
        let bits = bitcast<u32>(sum);
        let field = (bits >> 23u) & 0xffu;
        var m = bits & 0x7fffffu;
        var e = -149;
        if (field != 0u) {
            m |= 0x800000u;
            e = i32(field) - 150;
        }
        reference = quotient_rne(m, count, e);
    }
    out_f32[cz.out_offset + b * 2u] = reference;
    out_f32[cz.out_offset + b * 2u + 1u] = select(0.0, 1.0, count > 0u);
}

// ---- colorize_map: a = the jet table (256, 3) RGB / 255, b = depth (B, H, W), c = the
// references (B, 2); out = (B, 3, H, W).
@compute @workgroup_size(256)
fn colorize_map(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    let hw = cz.height * cz.width;
    if (i >= cz.batch * hw) {
        return;
    }
    let b = i / hw;
    let p = i % hw;
    var d = depth[cz.b_offset + i];
    if (!valid_depth(d)) {
        d = 0.0;
    }
    let reference = c_f32[cz.c_offset + b * 2u];
    let relative = clamp(d - reference, -cz.half, cz.diameter);
    let level = u32(clamp(round((relative + cz.half) * cz.scale), 0.0, 255.0));
    for (var c = 0u; c < 3u; c++) {
        out_f32[cz.out_offset + (b * 3u + c) * hw + p] = a_f32[cz.a_offset + level * 3u + c];
    }
}
