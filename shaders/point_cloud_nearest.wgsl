// nearest_distance: for each query point the distance to its nearest target point (ADD-S's
// nearest neighbours). Lanes are queries; the workgroup loads 64 targets at a time into
// workgroup memory, which every lane then reads at the same address (a broadcast). A
// dispatch scans targets [start, start + span); large clouds take several dispatches, the
// running minimum of squared distances carried in the output (FIRST writes it, LAST takes
// the square root).
// requires: common.wgsl

struct NearestParams {
    batch: u32,
    queries: u32,
    targets: u32,
    start: u32,
    span: u32,
    query_offset: u32,
    target_offset: u32,
    out_offset: u32,
    first: u32,
    last: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> nn: NearestParams;
@group(0) @binding(1) var<storage, read> query: array<f32>;
@group(0) @binding(2) var<storage, read> target_points: array<f32>;
@group(0) @binding(3) var<storage, read_write> nearest: array<f32>;

var<workgroup> tile: array<vec3<f32>, 64>;

@compute @workgroup_size(64)
fn nearest_distance(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let q_blocks = (nn.queries + 63u) / 64u;
    let wg = workgroup_index(wid, nwg);
    let b = min(wg / q_blocks, nn.batch - 1u);
    let qi = (wg % q_blocks) * 64u + lid;
    let valid = qi < nn.queries && wg / q_blocks < nn.batch;
    let qa = nn.query_offset + 3u * (b * nn.queries + min(qi, nn.queries - 1u));
    let q = vec3(query[qa], query[qa + 1u], query[qa + 2u]);
    let o = nn.out_offset + b * nn.queries + min(qi, nn.queries - 1u);
    var best = 3.4028235e38;
    if (nn.first == 0u) {
        best = nearest[o];
    }
    let end = min(nn.start + nn.span, nn.targets);
    for (var t0 = nn.start; t0 < end; t0 += 64u) {
        let ti = min(t0 + lid, nn.targets - 1u);
        let ta = nn.target_offset + 3u * (b * nn.targets + ti);
        tile[lid] = vec3(target_points[ta], target_points[ta + 1u], target_points[ta + 2u]);
        workgroupBarrier();
        let count = min(64u, end - t0);
        for (var j = 0u; j < count; j++) {
            let d = tile[j] - q;
            best = min(best, (d.x * d.x + d.y * d.y) + d.z * d.z);
        }
        workgroupBarrier();
    }
    if (valid) {
        nearest[o] = select(best, sqrt(best), nn.last != 0u);
    }
}
