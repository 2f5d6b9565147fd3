// PointNet++ sampling and grouping on channels-last point clouds (B, N, 3).
// Squared distances are (dx*dx + dy*dy) + dz*dz everywhere so that the three kernels agree
// with each other and with the reference on which point is nearer or inside a ball.
// requires: common.wgsl

struct SampleParams {
    batch: u32,
    n: u32,
    npoint: u32,
    // 1: distances live in workgroup memory (n <= RESIDENT_CAP); 0: in `scratch`.
    resident: u32,
    points_offset: u32,
    out_offset: u32,
    scratch_offset: u32,
    // This dispatch's sampling steps [step_begin, step_end); step 1 starts the cloud.
    step_begin: u32,
    step_end: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Invocations per workgroup (≤ 256): small clouds use fewer, so each of the npoint steps
// pays for fewer barrier rounds.
override WG: u32 = 256u;
const RESIDENT_CAP: u32 = 3072u;

@group(0) @binding(0) var<uniform> sample_params: SampleParams;
@group(0) @binding(1) var<storage, read> sample_points: array<f32>;
@group(0) @binding(2) var<storage, read_write> sample_scratch: array<f32>;
@group(0) @binding(3) var<storage, read_write> sample_out: array<i32>;

var<workgroup> resident_distance: array<f32, RESIDENT_CAP>;
var<workgroup> best_distance: array<f32, 256>;
var<workgroup> best_index: array<u32, 256>;

fn squared_distance(ax: f32, ay: f32, az: f32, bx: f32, by: f32, bz: f32) -> f32 {
    let dx = ax - bx;
    let dy = ay - by;
    let dz = az - bz;
    return (dx * dx + dy * dy) + dz * dz;
}

// One workgroup per batch element walks the steps, so the running minimum distances never
// leave the workgroup (or its scratch row). A dispatch runs steps [step_begin, step_end):
// large clouds take several dispatches (an invocation's loop iterations are bounded;
// engine/src/bounds.rs), each resuming from the scratch row and the last index written.
@compute @workgroup_size(WG)
fn farthest_point_sample(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let b = workgroup_index(wid, nwg);
    if (b >= sample_params.batch) {
        return;
    }
    let n = sample_params.n;
    let base = sample_params.points_offset + b * n * 3u;
    let scratch_base = sample_params.scratch_offset + b * n;
    let out_base = sample_params.out_offset + b * sample_params.npoint;
    let resident = sample_params.resident == 1u;
    var last = 0u;
    if (sample_params.step_begin == 1u) {
        let far = bitcast<f32>(0x7f800000u);
        for (var i = lid; i < n; i = i + WG) {
            if (resident) {
                resident_distance[i] = far;
            } else {
                sample_scratch[scratch_base + i] = far;
            }
        }
        if (lid == 0u) {
            sample_out[out_base] = 0;
        }
    } else {
        last = u32(sample_out[out_base + sample_params.step_begin - 1u]);
    }
    for (var j = sample_params.step_begin; j < sample_params.step_end; j = j + 1u) {
        let lx = sample_points[base + last * 3u];
        let ly = sample_points[base + last * 3u + 1u];
        let lz = sample_points[base + last * 3u + 2u];
        var best = -1.0;
        var best_i = 0u;
        for (var i = lid; i < n; i = i + WG) {
            let d = squared_distance(sample_points[base + i * 3u], sample_points[base + i * 3u + 1u],
                                     sample_points[base + i * 3u + 2u], lx, ly, lz);
            var m: f32;
            if (resident) {
                m = min(resident_distance[i], d);
                resident_distance[i] = m;
            } else {
                m = min(sample_scratch[scratch_base + i], d);
                sample_scratch[scratch_base + i] = m;
            }
            if (m > best) {
                best = m;
                best_i = i;
            }
        }
        best_distance[lid] = best;
        best_index[lid] = best_i;
        workgroupBarrier();
        for (var s = WG / 2u; s > 0u; s = s >> 1u) {
            if (lid < s) {
                let v = best_distance[lid + s];
                let k = best_index[lid + s];
                let mine = best_distance[lid];
                // Ties go to the lowest index; a lane that saw no point carries -1.
                if (v > mine || (v == mine && k < best_index[lid])) {
                    best_distance[lid] = v;
                    best_index[lid] = k;
                }
            }
            workgroupBarrier();
        }
        last = best_index[0];
        workgroupBarrier();
        if (lid == 0u) {
            sample_out[out_base + j] = i32(last);
        }
    }
}

struct BallQueryParams {
    n: u32,
    npoint: u32,
    nsample: u32,
    count: u32,
    points_offset: u32,
    centroids_offset: u32,
    out_offset: u32,
    radius_squared: f32,
    // This dispatch scans points [begin, end); `finish` = 1 on the last one, which pads.
    begin: u32,
    end: u32,
    finish: u32,
    state_offset: u32,
}

@group(0) @binding(0) var<uniform> ball_params: BallQueryParams;
@group(0) @binding(1) var<storage, read> ball_points: array<f32>;
@group(0) @binding(2) var<storage, read> ball_centroids: array<f32>;
@group(0) @binding(3) var<storage, read_write> ball_out: array<i32>;
// Hits so far per centroid, carried between the dispatches of a large cloud.
@group(0) @binding(4) var<storage, read_write> ball_found: array<u32>;

// One invocation per centroid scans the points in index order (the order is the contract).
// Clouds past one dispatch's loop bound (engine/src/bounds.rs) are scanned in ranges, in
// order, by successive dispatches.
@compute @workgroup_size(64)
fn ball_query(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let c = invocation_index(wid, nwg, lid, 64u);
    if (c >= ball_params.count) {
        return;
    }
    let b = c / ball_params.npoint;
    let base = ball_params.points_offset + b * ball_params.n * 3u;
    let cb = ball_params.centroids_offset + c * 3u;
    let cx = ball_centroids[cb];
    let cy = ball_centroids[cb + 1u];
    let cz = ball_centroids[cb + 2u];
    let out_base = ball_params.out_offset + c * ball_params.nsample;
    var found = 0u;
    if (ball_params.begin > 0u) {
        found = ball_found[ball_params.state_offset + c];
    }
    for (var i = ball_params.begin; i < ball_params.end && found < ball_params.nsample; i = i + 1u) {
        let d = squared_distance(ball_points[base + i * 3u], ball_points[base + i * 3u + 1u],
                                 ball_points[base + i * 3u + 2u], cx, cy, cz);
        if (d < ball_params.radius_squared) {
            ball_out[out_base + found] = i32(i);
            found = found + 1u;
        }
    }
    if (ball_params.finish == 0u) {
        ball_found[ball_params.state_offset + c] = found;
        return;
    }
    var first = 0;
    if (found > 0u) {
        first = ball_out[out_base];
    }
    for (var k = found; k < ball_params.nsample; k = k + 1u) {
        ball_out[out_base + k] = first;
    }
}

struct GroupParams {
    n: u32,
    npoint: u32,
    nsample: u32,
    feature_channels: u32,
    // 1: [xyz - centroid, features] (SSG); 0: [features, xyz - centroid] (yanx27's MSG).
    xyz_first: u32,
    count: u32,
    points_offset: u32,
    centroids_offset: u32,
    index_offset: u32,
    features_offset: u32,
    out_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> group_params: GroupParams;
@group(0) @binding(1) var<storage, read> group_xyz: array<f32>;
@group(0) @binding(2) var<storage, read> group_centroids: array<f32>;
@group(0) @binding(3) var<storage, read> group_index: array<i32>;
@group(0) @binding(4) var<storage, read> group_features: array<f32>;
@group(0) @binding(5) var<storage, read_write> group_out: array<f32>;

// out[b, s, k, :] = the channels of neighbour index[b, s, k], relative xyz not divided by the
// radius. One invocation per output element.
@compute @workgroup_size(256)
fn group_points(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= group_params.count) {
        return;
    }
    let channels = group_params.feature_channels + 3u;
    let ch = i % channels;
    let row = i / channels; // (b * npoint + s) * nsample + k
    let centroid = row / group_params.nsample;
    let b = centroid / group_params.npoint;
    let p = u32(group_index[group_params.index_offset + row]);
    var xyz_channel: i32;
    if (group_params.xyz_first == 1u) {
        xyz_channel = i32(ch);
    } else {
        xyz_channel = i32(ch) - i32(group_params.feature_channels);
    }
    var v: f32;
    if (xyz_channel >= 0 && xyz_channel < 3) {
        let c = u32(xyz_channel);
        v = group_xyz[group_params.points_offset + (b * group_params.n + p) * 3u + c]
            - group_centroids[group_params.centroids_offset + centroid * 3u + c];
    } else {
        var f = ch;
        if (group_params.xyz_first == 1u) {
            f = ch - 3u;
        }
        v = group_features[group_params.features_offset + (b * group_params.n + p) * group_params.feature_channels + f];
    }
    group_out[group_params.out_offset + i] = v;
}

struct ProjectedParams {
    n: u32,
    npoint: u32,
    nsample: u32,
    channels: u32,
    count: u32,
    points_offset: u32,
    centroids_offset: u32,
    index_offset: u32,
    bias_offset: u32,
    out_offset: u32,
    relu: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> projected_params: ProjectedParams;
@group(0) @binding(1) var<storage, read> projected_points: array<f32>;
@group(0) @binding(2) var<storage, read> projected_centroids: array<f32>;
@group(0) @binding(3) var<storage, read> projected_index: array<i32>;
@group(0) @binding(4) var<storage, read> projected_bias: array<f32>;
@group(0) @binding(5) var<storage, read_write> projected_out: array<f32>;

// The first shared-MLP layer without the grouped tensor: W·[p − c, f] = W·[p, f] − W_xyz·c,
// so out[b, s, k, o] = act(P[b, index[b, s, k], o] − C[b, s, o] + bias[o]) with P projected
// once per point and C once per centroid. A workgroup per centroid, lanes over channels: no
// per-element integer division (CPU drivers emulate vector division lane by lane).
@compute @workgroup_size(64)
fn group_projected(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let centroid = workgroup_index(wid, nwg);
    if (centroid >= projected_params.count) {
        return;
    }
    let channels = projected_params.channels;
    let b = centroid / projected_params.npoint;
    let points_base = projected_params.points_offset + b * projected_params.n * channels;
    let centroid_base = projected_params.centroids_offset + centroid * channels;
    let index_base = projected_params.index_offset + centroid * projected_params.nsample;
    let out_base = projected_params.out_offset + centroid * projected_params.nsample * channels;
    for (var k = 0u; k < projected_params.nsample; k = k + 1u) {
        let p = u32(projected_index[index_base + k]);
        for (var o = lid; o < channels; o = o + 64u) {
            var v = projected_points[points_base + p * channels + o] - projected_centroids[centroid_base + o]
                + projected_bias[projected_params.bias_offset + o];
            if (projected_params.relu == 1u) {
                v = max(v, 0.0);
            }
            projected_out[out_base + k * channels + o] = v;
        }
    }
}

struct GatherRowsParams {
    n: u32,
    rows: u32,
    channels: u32,
    count: u32,
    src_offset: u32,
    index_offset: u32,
    dst_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> rows_params: GatherRowsParams;
@group(0) @binding(1) var<storage, read> rows_src: array<f32>;
@group(0) @binding(2) var<storage, read> rows_index: array<i32>;
@group(0) @binding(3) var<storage, read_write> rows_dst: array<f32>;

// Batched: out[b, s, c] = src[b, index[b, s], c], the index read per batch element.
@compute @workgroup_size(256)
fn gather_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= rows_params.count) {
        return;
    }
    let c = i % rows_params.channels;
    let row = i / rows_params.channels;
    let b = row / rows_params.rows;
    let k = rows_index[rows_params.index_offset + row];
    var v = 0.0;
    if (k >= 0 && u32(k) < rows_params.n) {
        v = rows_src[rows_params.src_offset + (b * rows_params.n + u32(k)) * rows_params.channels + c];
    }
    rows_dst[rows_params.dst_offset + i] = v;
}
