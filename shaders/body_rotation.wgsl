// Rotation parameterisations → row-major 3×3 matrices, one invocation per rotation.
// requires: common.wgsl

struct RotationParams {
    count: u32,
    src_offset: u32,
    dst_offset: u32,
    _pad: u32,
}

// rot6d only. 0: a1 = x[0..3], a2 = x[3..6] (4D-Humans' reshape(-1, 2, 3).permute(0, 2, 1));
// 1: a1 = x[0, 2, 4], a2 = x[1, 3, 5] (SPIN's reshape(-1, 3, 2)).
override LAYOUT: u32 = 0u;

@group(0) @binding(0) var<uniform> params: RotationParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn store(r: u32, m: mat3x3<f32>) {
    // m is column-major; dst is row-major.
    let o = params.dst_offset + r * 9u;
    for (var i = 0u; i < 3u; i = i + 1u) {
        for (var j = 0u; j < 3u; j = j + 1u) {
            dst[o + i * 3u + j] = m[j][i];
        }
    }
}

// smplx's batch_rodrigues: the 1e-8 is added to every component before the norm, so a zero
// vector yields the identity instead of NaN.
@compute @workgroup_size(256)
fn axis_angle_to_matrix(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let r = invocation_index(wid, nwg, lid, 256u);
    if (r >= params.count) {
        return;
    }
    let s = params.src_offset + r * 3u;
    let v = vec3<f32>(src[s], src[s + 1u], src[s + 2u]);
    let e = v + vec3<f32>(1e-8);
    let angle = sqrt(e.x * e.x + e.y * e.y + e.z * e.z);
    let d = v / angle;
    let c = cos(angle);
    let sn = sin(angle);
    // K = [[0, -z, y], [z, 0, -x], [-y, x, 0]] (constructor takes columns).
    let k = mat3x3<f32>(vec3<f32>(0.0, d.z, -d.y), vec3<f32>(-d.z, 0.0, d.x), vec3<f32>(d.y, -d.x, 0.0));
    let identity = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    store(r, identity + sn * k + (1.0 - c) * (k * k));
}

fn normalized(a: vec3<f32>) -> vec3<f32> {
    // F.normalize: x / max(|x|, 1e-12).
    return a / max(length(a), 1e-12);
}

// Gram–Schmidt of the two 3-vectors; the matrix columns are (b1, b2, b1 × b2).
@compute @workgroup_size(256)
fn rot6d_to_matrix(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let r = invocation_index(wid, nwg, lid, 256u);
    if (r >= params.count) {
        return;
    }
    let s = params.src_offset + r * 6u;
    var a1: vec3<f32>;
    var a2: vec3<f32>;
    if (LAYOUT == 0u) {
        a1 = vec3<f32>(src[s], src[s + 1u], src[s + 2u]);
        a2 = vec3<f32>(src[s + 3u], src[s + 4u], src[s + 5u]);
    } else {
        a1 = vec3<f32>(src[s], src[s + 2u], src[s + 4u]);
        a2 = vec3<f32>(src[s + 1u], src[s + 3u], src[s + 5u]);
    }
    let b1 = normalized(a1);
    let b2 = normalized(a2 - dot(b1, a2) * b1);
    store(r, mat3x3<f32>(b1, b2, cross(b1, b2)));
}

struct BlendInputParams {
    batch: u32,
    betas: u32,
    joints: u32,
    // Row length: betas + 9 (joints - 1), rounded up to a multiple of 4 (zeros after).
    width: u32,
    betas_offset: u32,
    rotations_offset: u32,
    out_offset: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> blend: BlendInputParams;
@group(0) @binding(1) var<storage, read> blend_betas: array<f32>;
@group(0) @binding(2) var<storage, read> blend_rotations: array<f32>;
@group(0) @binding(3) var<storage, read_write> blend_out: array<f32>;

// One row per batch element of [betas | (R_1 − I, …, R_{J−1} − I) row-major | 0…]: the input
// of the fused shape + pose blend-shape product (smplx's pose feature skips the root).
@compute @workgroup_size(256)
fn blend_shape_input(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= blend.batch * blend.width) {
        return;
    }
    let b = i / blend.width;
    let e = i % blend.width;
    var v = 0.0;
    if (e < blend.betas) {
        v = blend_betas[blend.betas_offset + b * blend.betas + e];
    } else if (e < blend.betas + 9u * (blend.joints - 1u)) {
        let f = e - blend.betas;
        let entry = f % 9u;
        v = blend_rotations[blend.rotations_offset + (b * blend.joints + 1u + f / 9u) * 9u + entry];
        if (entry % 4u == 0u) {
            v = v - 1.0;
        }
    }
    blend_out[blend.out_offset + i] = v;
}
