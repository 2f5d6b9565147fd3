// Linear blend skinning over a kinematic tree (smplx's batch_rigid_transform and lbs).
// Transforms are 4×4 row-major; only the top 3×4 is computed, the last row is (0, 0, 0, 1).
// requires: common.wgsl

struct RigidParams {
    batch: u32,
    joints: u32,
    rotations_offset: u32,
    joints_offset: u32,
    parents_offset: u32,
    out_offset: u32,
    _pad0: u32,
    _pad1: u32,
}

// 0: the top three rows of the skinning transforms A_i (translation t_i - R_i J_i), laid out
// (J, B, 12) as the right operand of the weights product; 1: posed joints (B, J, 3).
override MODE: u32 = 0u;

@group(0) @binding(0) var<uniform> rigid: RigidParams;
@group(0) @binding(1) var<storage, read> rotations: array<f32>;
@group(0) @binding(2) var<storage, read> rest_joints: array<f32>;
@group(0) @binding(3) var<storage, read> parents: array<i32>;
@group(0) @binding(4) var<storage, read_write> rigid_out: array<f32>;

fn parent_of(j: u32) -> i32 {
    return parents[rigid.parents_offset + j];
}

fn rest_joint(b: u32, j: u32) -> vec3<f32> {
    let o = rigid.joints_offset + (b * rigid.joints + j) * 3u;
    return vec3<f32>(rest_joints[o], rest_joints[o + 1u], rest_joints[o + 2u]);
}

// One invocation per (batch, joint) recomposes its chain from the root, multiplying in the
// same order as the sequential loop (G_i = G_parent · T_i), so no joint waits for another.
@compute @workgroup_size(64)
fn rigid_transform(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let t = invocation_index(wid, nwg, lid, 64u);
    if (t >= rigid.batch * rigid.joints) {
        return;
    }
    let b = t / rigid.joints;
    let j = t % rigid.joints;
    var depth = 0u;
    var walk = parent_of(j);
    while (walk >= 0) {
        depth = depth + 1u;
        walk = parent_of(u32(walk));
    }
    var g = mat3x3<f32>();
    var gt = vec3<f32>();
    for (var level = 0u; level <= depth; level = level + 1u) {
        // The ancestor of j at this level.
        var a = j;
        for (var up = level; up < depth; up = up + 1u) {
            a = u32(parent_of(a));
        }
        let ro = rigid.rotations_offset + (b * rigid.joints + a) * 9u;
        // Rows in, columns for mat3x3.
        let r = transpose(mat3x3<f32>(
            vec3<f32>(rotations[ro], rotations[ro + 1u], rotations[ro + 2u]),
            vec3<f32>(rotations[ro + 3u], rotations[ro + 4u], rotations[ro + 5u]),
            vec3<f32>(rotations[ro + 6u], rotations[ro + 7u], rotations[ro + 8u])));
        var rel = rest_joint(b, a);
        let p = parent_of(a);
        if (p >= 0) {
            rel = rel - rest_joint(b, u32(p));
        }
        if (level == 0u) {
            g = r;
            gt = rel;
        } else {
            gt = g * rel + gt;
            g = g * r;
        }
    }
    if (MODE == 1u) {
        let o = rigid.out_offset + t * 3u;
        rigid_out[o] = gt.x;
        rigid_out[o + 1u] = gt.y;
        rigid_out[o + 2u] = gt.z;
        return;
    }
    let at = gt - g * rest_joint(b, j);
    let o = rigid.out_offset + (j * rigid.batch + b) * 12u;
    for (var i = 0u; i < 3u; i = i + 1u) {
        rigid_out[o + i * 4u] = g[0][i];
        rigid_out[o + i * 4u + 1u] = g[1][i];
        rigid_out[o + i * 4u + 2u] = g[2][i];
        rigid_out[o + i * 4u + 3u] = at[i];
    }
}

struct ApplyParams {
    batch: u32,
    vertices: u32,
    has_translation: u32,
    // Workgroups per batch element (256 vertices each).
    groups_per_batch: u32,
    vertices_offset: u32,
    blended_offset: u32,
    translation_offset: u32,
    out_offset: u32,
}

@group(0) @binding(0) var<uniform> apply: ApplyParams;
@group(0) @binding(1) var<storage, read> posed: array<f32>;
@group(0) @binding(2) var<storage, read> blended: array<f32>;
@group(0) @binding(3) var<storage, read> translation: array<f32>;
@group(0) @binding(4) var<storage, read_write> skinned: array<f32>;

// v' = T_bv · [v; 1] + transl with T_bv = Σ_j w_vj A_bj already blended (V, B, 12) by a
// matmul; one invocation per (b, v), a workgroup covering 256 vertices of one element.
@compute @workgroup_size(256)
fn apply_blended_transforms(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                            @builtin(local_invocation_index) lid: u32) {
    // The batch element comes from the workgroup (one scalar division), not from a per-lane
    // division of the flat index, which CPU drivers emulate lane by lane.
    let g = workgroup_index(wid, nwg);
    let b = g / apply.groups_per_batch;
    let v = (g - b * apply.groups_per_batch) * 256u + lid;
    if (b >= apply.batch || v >= apply.vertices) {
        return;
    }
    let i = b * apply.vertices + v;
    let to = apply.blended_offset + (v * apply.batch + b) * 12u;
    let r0 = vec4<f32>(blended[to], blended[to + 1u], blended[to + 2u], blended[to + 3u]);
    let r1 = vec4<f32>(blended[to + 4u], blended[to + 5u], blended[to + 6u], blended[to + 7u]);
    let r2 = vec4<f32>(blended[to + 8u], blended[to + 9u], blended[to + 10u], blended[to + 11u]);
    let po = apply.vertices_offset + i * 3u;
    let p = vec4<f32>(posed[po], posed[po + 1u], posed[po + 2u], 1.0);
    var t = vec3<f32>();
    if (apply.has_translation == 1u) {
        let tt = apply.translation_offset + b * 3u;
        t = vec3<f32>(translation[tt], translation[tt + 1u], translation[tt + 2u]);
    }
    let o = apply.out_offset + i * 3u;
    skinned[o] = dot(r0, p) + t.x;
    skinned[o + 1u] = dot(r1, p) + t.y;
    skinned[o + 2u] = dot(r2, p) + t.z;
}
