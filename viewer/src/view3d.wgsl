// The viewer's 3-D view: point clouds as screen-space quads coloured by height, and lines
// (grid, axes, skeletons) with a colour per vertex. World: z up, metres.

struct View {
    view_proj: mat4x4<f32>,
    // view_proj after the camera frame (x right, y down, z forward) turned z-up: the engine's
    // camera-frame results (VoxelPoseNet-SE's keypoints3d) drawn as they are.
    camera_view_proj: mat4x4<f32>,
    // Viewport size in pixels (x, y), point size in pixels (z), unused (w).
    viewport: vec4<f32>,
    // Height range for the colour ramp: z min (x), z max (y); point colour override (z < 0: ramp).
    ramp: vec4<f32>,
};
@group(0) @binding(0) var<uniform> view: View;

struct PointOut {
    @builtin(position) position: vec4<f32>,
    @location(0) colour: vec3<f32>,
};

fn jet(t: f32) -> vec3<f32> {
    let x = clamp(t, 0.0, 1.0);
    return clamp(vec3<f32>(1.5 - abs(4.0 * x - 3.0), 1.5 - abs(4.0 * x - 2.0), 1.5 - abs(4.0 * x - 1.0)), vec3<f32>(0.0), vec3<f32>(1.0));
}

// One instance per point (a vertex buffer with instance step: the application's cloud or the
// engine's keypoint buffer, stride 12), six vertices per quad.
@vertex
fn vs_points(@builtin(vertex_index) vi: u32, @location(0) p: vec3<f32>) -> PointOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    var clip = view.view_proj * vec4<f32>(p, 1.0);
    let offset = corners[vi] * view.viewport.z / view.viewport.xy;
    clip = vec4<f32>(clip.xy + offset * clip.w, clip.zw);
    var out: PointOut;
    out.position = clip;
    if (all(p == vec3<f32>(0.0))) {
        // A pixel without depth in the engine's back-projected cloud: dropped (outside the clip volume).
        out.position = vec4<f32>(0.0, 0.0, -2.0, 1.0);
    }
    let t = (p.z - view.ramp.x) / max(view.ramp.y - view.ramp.x, 1e-6);
    out.colour = select(jet(t), vec3<f32>(1.0, 0.85, 0.1), view.ramp.z > 0.0);
    return out;
}

// The engine's keypoints3d (P, K, 3), camera frame, one instance per joint; zeros (people
// not found) dropped.
@vertex
fn vs_joints(@builtin(vertex_index) vi: u32, @location(0) p: vec3<f32>) -> PointOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    var clip = view.camera_view_proj * vec4<f32>(p, 1.0);
    let offset = corners[vi] * 3.0 * view.viewport.z / view.viewport.xy;
    var out: PointOut;
    out.position = vec4<f32>(clip.xy + offset * clip.w, clip.zw);
    if (all(p == vec3<f32>(0.0))) {
        out.position = vec4<f32>(0.0, 0.0, -2.0, 1.0);
    }
    out.colour = vec3<f32>(1.0, 0.3, 0.9);
    return out;
}

// The skeleton: the engine's u32 line-list index buffer into keypoints3d.
@vertex
fn vs_bones(@location(0) p: vec3<f32>) -> LineOut {
    var out: LineOut;
    out.position = view.camera_view_proj * vec4<f32>(p, 1.0);
    out.colour = vec3<f32>(1.0, 0.6, 0.1);
    return out;
}

@fragment
fn fs_points(in: PointOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.colour, 1.0);
}

struct LineOut {
    @builtin(position) position: vec4<f32>,
    @location(0) colour: vec3<f32>,
};

@vertex
fn vs_lines(@location(0) p: vec3<f32>, @location(1) colour: vec3<f32>) -> LineOut {
    var out: LineOut;
    out.position = view.view_proj * vec4<f32>(p, 1.0);
    out.colour = colour;
    return out;
}

@fragment
fn fs_lines(in: LineOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.colour, 1.0);
}
