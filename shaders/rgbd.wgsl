// VoxelPoseNet's RGB-D pipeline around the network: root depth, voxelisation (occupancy +
// tiled keypoint scoremaps) and keypoint decoding. Pixel (x, y) is the point (x, y) of the
// pinhole model: X = (x − cx) / fx · Z. Volumes are (D, H, W) = camera (z, y, x); voxel
// (k, j, i) of a person covers root + ((i, j, k) − S/2 + 0.5) · voxel. Non-finite keypoint
// coordinates or confidences count as confidence 0.
// requires: common.wgsl

struct RgbdParams {
    height: u32,
    width: u32,
    people: u32,
    keypoints: u32,
    grid: u32,
    radius: u32,
    depth_offset: u32,
    keypoints_offset: u32,
    intrinsics_offset: u32,
    roots_offset: u32,
    out_offset: u32,
    count: u32,
    voxel: f32,
    sigma: f32,
    root_threshold: f32,
    _pad: u32,
    // Root candidates in order (e.g. neck, right hip, left hip); .w = how many.
    root_joints: vec4<u32>,
}

@group(0) @binding(0) var<uniform> rgbd: RgbdParams;
@group(0) @binding(1) var<storage, read> depth: array<f32>;
@group(0) @binding(2) var<storage, read> keypoints: array<f32>;
@group(0) @binding(3) var<storage, read> intrinsics: array<f32>;
@group(0) @binding(4) var<storage, read> roots: array<f32>;
@group(0) @binding(5) var<storage, read_write> result: array<f32>;

fn keypoint(person: u32, k: u32) -> vec3<f32> {
    let at = rgbd.keypoints_offset + (person * rgbd.keypoints + k) * 3u;
    let kp = vec3(keypoints[at], keypoints[at + 1u], keypoints[at + 2u]);
    if (!(is_finite(kp.x) && is_finite(kp.y) && is_finite(kp.z))) {
        return vec3(0.0, 0.0, 0.0);
    }
    return kp;
}

fn valid_depth(d: f32) -> bool {
    return is_finite(d) && d > 0.0;
}

// (fx, fy, cx, cy)
fn camera() -> vec4<f32> {
    let o = rgbd.intrinsics_offset;
    return vec4(intrinsics[o], intrinsics[o + 1u], intrinsics[o + 2u], intrinsics[o + 3u]);
}

fn back_project(u: f32, v: f32, d: f32) -> vec3<f32> {
    let c = camera();
    return vec3((u - c.z) / c.x * d, (v - c.w) / c.y * d, d);
}

// The voxel index along one axis of a camera-frame coordinate (may be outside [0, S)).
fn voxel_index(p: f32, root: f32) -> i32 {
    return i32(floor((p - root) / rgbd.voxel + f32(rgbd.grid) * 0.5));
}

// Per person: [found, root depth, root x, y, z]. The root is the first candidate joint with
// confidence ≥ root_threshold; its depth that of the nearest pixel with a valid depth within
// `radius` (Euclidean, around the rounded 2-D location; ties go to the first in row-major
// order). One workgroup per person: the window, clamped to the image, is shared among the
// lanes (an invocation's loop iterations are bounded; engine/src/bounds.rs), whose nearest
// pixels are then reduced as (squared distance, row-major index) pairs.
var<workgroup> root_d2: array<u32, 256>;

@compute @workgroup_size(256)
fn root_depth(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let p = workgroup_index(wid, nwg);
    if (p >= rgbd.people) {
        return;
    }
    var root = 0xffffffffu;
    for (var j = 0u; j < rgbd.root_joints.w; j++) {
        let k = rgbd.root_joints[j];
        if (root == 0xffffffffu && k < rgbd.keypoints && keypoint(p, k).z >= rgbd.root_threshold) {
            root = k;
        }
    }
    let out = rgbd.out_offset + p * 5u;
    // Uniform across the workgroup (one person), so the barriers below are in uniform control.
    if (root == 0xffffffffu) {
        if (lid == 0u) {
            for (var i = 0u; i < 5u; i++) {
                result[out + i] = 0.0;
            }
        }
        return;
    }
    let kp = keypoint(p, root);
    // The window in pixels, clamped to the image (coordinates far outside give an empty one).
    let r = f32(rgbd.radius);
    let cu = floor(kp.x + 0.5);
    let cv = floor(kp.y + 0.5);
    let x0 = u32(clamp(cu - r, 0.0, f32(rgbd.width)));
    let x1 = u32(clamp(cu + r + 1.0, 0.0, f32(rgbd.width)));
    let y0 = u32(clamp(cv - r, 0.0, f32(rgbd.height)));
    let y1 = u32(clamp(cv + r + 1.0, 0.0, f32(rgbd.height)));
    let ww = x1 - x0;
    let area = ww * (y1 - y0);
    // A non-empty window has |cu| ≤ width + radius (< 2^24), so the offsets are exact.
    let r2 = rgbd.radius * rgbd.radius;
    var best = 0xffffffffu;
    var best_at = 0xffffffffu;
    for (var t = lid; t < area; t += 256u) {
        let x = x0 + t % ww;
        let y = y0 + t / ww;
        let dx = u32(abs(f32(x) - cu));
        let dy = u32(abs(f32(y) - cv));
        let d2 = dx * dx + dy * dy;
        let at = y * rgbd.width + x;
        if (d2 <= r2 && d2 < best && valid_depth(depth[rgbd.depth_offset + at])) {
            best = d2;
            best_at = at;
        }
    }
    root_d2[lid] = best;
    best_index[lid] = best_at;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half >>= 1u) {
        if (lid < half) {
            let od = root_d2[lid + half];
            let oi = best_index[lid + half];
            if (od < root_d2[lid] || (od == root_d2[lid] && oi < best_index[lid])) {
                root_d2[lid] = od;
                best_index[lid] = oi;
            }
        }
        workgroupBarrier();
    }
    if (lid != 0u) {
        return;
    }
    if (best_index[0] == 0xffffffffu) {
        for (var i = 0u; i < 5u; i++) {
            result[out + i] = 0.0;
        }
        return;
    }
    let d_root = depth[rgbd.depth_offset + best_index[0]];
    let b = back_project(kp.x, kp.y, d_root);
    result[out] = 1.0;
    result[out + 1u] = d_root;
    result[out + 2u] = b.x;
    result[out + 3u] = b.y;
    result[out + 4u] = b.z;
}

fn root_of(f: u32) -> vec4<f32> {
    let o = rgbd.roots_offset + f * 5u;
    return vec4(roots[o + 2u], roots[o + 3u], roots[o + 4u], roots[o + 1u]);
}

fn volume_len() -> u32 {
    return rgbd.grid * rgbd.grid * rgbd.grid;
}

// Channel 0 (occupancy) of every volume to zero, before occupancy_scatter.
@compute @workgroup_size(256)
fn occupancy_clear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= rgbd.count) {
        return;
    }
    let n = volume_len();
    let f = i / n;
    result[rgbd.out_offset + f * (1u + rgbd.keypoints) * n + i % n] = 0.0;
}

// One invocation per (person, pixel): a valid depth pixel marks the voxel it falls in.
@compute @workgroup_size(256)
fn occupancy_scatter(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= rgbd.count) {
        return;
    }
    let pixels = rgbd.height * rgbd.width;
    let f = i / pixels;
    let pixel = i % pixels;
    let d = depth[rgbd.depth_offset + pixel];
    if (!valid_depth(d)) {
        return;
    }
    let p = back_project(f32(pixel % rgbd.width), f32(pixel / rgbd.width), d);
    let root = root_of(f);
    let vx = voxel_index(p.x, root.x);
    let vy = voxel_index(p.y, root.y);
    let vz = voxel_index(p.z, root.z);
    let s = i32(rgbd.grid);
    if (vx < 0 || vy < 0 || vz < 0 || vx >= s || vy >= s || vz >= s) {
        return;
    }
    let n = volume_len();
    result[rgbd.out_offset + f * (1u + rgbd.keypoints) * n + (u32(vz) * rgbd.grid + u32(vy)) * rgbd.grid + u32(vx)] = 1.0;
}

// Channels 1..K: keypoint k back-projected at the root depth, its (x, y) voxel the peak of a
// 2-D Gaussian (peak 1, σ in voxels), tiled along z.
@compute @workgroup_size(256)
fn keypoint_scoremaps(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= rgbd.count) {
        return;
    }
    let s = rgbd.grid;
    let plane = s * s;
    let x = i % s;
    let y = (i / s) % s;
    let map = i / (plane * s);
    let f = map / rgbd.keypoints;
    let k = map % rgbd.keypoints;
    let kp = keypoint(f, k);
    let root = root_of(f);
    let p = back_project(kp.x, kp.y, root.w);
    let dx = f32(x) - f32(voxel_index(p.x, root.x));
    let dy = f32(y) - f32(voxel_index(p.y, root.y));
    let value = exp(-(dx * dx + dy * dy) / (2.0 * rgbd.sigma * rgbd.sigma));
    let n = plane * s;
    result[rgbd.out_offset + (f * (1u + rgbd.keypoints) + 1u + k) * n + i % n] = value;
}

var<workgroup> best_value: array<f32, 256>;
var<workgroup> best_index: array<u32, 256>;

// One workgroup per (person, keypoint): the argmax voxel of its score volume (first index on
// ties; NaN is skipped), then the keypoint: the voxel centre if its score C3D ≥ the 2-D
// confidence, else the 2-D keypoint back-projected to that centre's depth. Out: (x, y, z, C3D).
// `depth` binds the score volumes here.
@compute @workgroup_size(256)
fn decode_keypoints(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let row = min(workgroup_index(wid, nwg), rgbd.count - 1u);
    let n = volume_len();
    let base = rgbd.depth_offset + row * n;
    var v_best = -3.4028235e38;
    var i_best = 0xffffffffu;
    for (var j = lid; j < n; j += 256u) {
        let v = depth[base + j];
        if (is_finite(v) && (v > v_best || i_best == 0xffffffffu)) {
            v_best = v;
            i_best = j;
        }
    }
    best_value[lid] = v_best;
    best_index[lid] = i_best;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half >>= 1u) {
        if (lid < half) {
            let ov = best_value[lid + half];
            let oi = best_index[lid + half];
            let mine = best_index[lid];
            if (oi != 0xffffffffu && (mine == 0xffffffffu || ov > best_value[lid] || (ov == best_value[lid] && oi < mine))) {
                best_value[lid] = ov;
                best_index[lid] = oi;
            }
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let f = row / rgbd.keypoints;
        let k = row % rgbd.keypoints;
        let index = select(best_index[0], 0u, best_index[0] == 0xffffffffu);
        let c3d = best_value[0];
        let s = rgbd.grid;
        let root = root_of(f);
        let cell = vec3(f32(index % s), f32((index / s) % s), f32(index / (s * s)));
        let centre = root.xyz + (cell - vec3(f32(s) * 0.5) + vec3(0.5)) * rgbd.voxel;
        let kp = keypoint(f, k);
        var p = centre;
        if (!(c3d >= kp.z)) {
            p = back_project(kp.x, kp.y, centre.z);
        }
        let out = rgbd.out_offset + row * 4u;
        result[out] = p.x;
        result[out + 1u] = p.y;
        result[out + 2u] = p.z;
        result[out + 3u] = c3d;
    }
}
