// Image preprocessing on channels-last (H, W, C) frames.
//
// warp_affine: affine image warp as OpenCV's warpAffine(INTER_LINEAR, BORDER_CONSTANT 0) computes it for
// float images (OpenCV 5: exact bilinear weights; OpenCV 4 rounds positions to 1/32 pixel),
// then (v − mean[c]) / std[c]. Image channels-last (H, W, C); output (C, out_h, out_w), its
// column x being destination column x + x_shift.
// requires: common.wgsl

struct WarpParams {
    height: u32,
    width: u32,
    channels: u32,
    out_h: u32,
    out_w: u32,
    x_shift: u32,
    image_offset: u32,
    transform_offset: u32,
    norm_offset: u32,
    out_offset: u32,
    count: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> warp: WarpParams;
@group(0) @binding(1) var<storage, read> image: array<f32>;
// Destination → source: sx = t0 x + t1 y + t2, sy = t3 x + t4 y + t5.
@group(0) @binding(2) var<storage, read> transform: array<f32>;
// mean[0..C], then std[0..C].
@group(0) @binding(3) var<storage, read> norm: array<f32>;
@group(0) @binding(4) var<storage, read_write> warped: array<f32>;

fn pixel(x: i32, y: i32, c: u32) -> f32 {
    if (x < 0 || y < 0 || x >= i32(warp.width) || y >= i32(warp.height)) {
        return 0.0;
    }
    return image[warp.image_offset + (u32(y) * warp.width + u32(x)) * warp.channels + c];
}

@compute @workgroup_size(256)
fn warp_affine(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= warp.count) {
        return;
    }
    let x = f32(i % warp.out_w + warp.x_shift);
    let y = f32((i / warp.out_w) % warp.out_h);
    let c = i / (warp.out_w * warp.out_h);
    let t = warp.transform_offset;
    let sx = transform[t] * x + transform[t + 1u] * y + transform[t + 2u];
    let sy = transform[t + 3u] * x + transform[t + 4u] * y + transform[t + 5u];
    let fx = floor(sx);
    let fy = floor(sy);
    let ax = sx - fx;
    let ay = sy - fy;
    let ix = i32(fx);
    let iy = i32(fy);
    let top = pixel(ix, iy, c) * (1.0 - ax) + pixel(ix + 1, iy, c) * ax;
    let bottom = pixel(ix, iy + 1, c) * (1.0 - ax) + pixel(ix + 1, iy + 1, c) * ax;
    let v = top * (1.0 - ay) + bottom * ay;
    warped[warp.out_offset + i] = (v - norm[warp.norm_offset + c]) / norm[warp.norm_offset + warp.channels + c];
}

// blur_axis: one pass of a separable filter along rows (AXIS 0) or columns (AXIS 1), clamping
// at the border (scipy.ndimage mode 'nearest', which skimage's gaussian uses); taps has
// 2 radius + 1 entries, tap radius + d weighting the neighbour at offset d.
override AXIS: u32 = 0u;

struct BlurParams {
    height: u32,
    width: u32,
    channels: u32,
    radius: u32,
    image_offset: u32,
    taps_offset: u32,
    out_offset: u32,
    count: u32,
}

@group(0) @binding(0) var<uniform> blur: BlurParams;
@group(0) @binding(1) var<storage, read> source: array<f32>;
@group(0) @binding(2) var<storage, read> taps: array<f32>;
@group(0) @binding(3) var<storage, read_write> blurred: array<f32>;

@compute @workgroup_size(256)
fn blur_axis(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= blur.count) {
        return;
    }
    let c = i % blur.channels;
    let pixel = i / blur.channels;
    let x = i32(pixel % blur.width);
    let y = i32(pixel / blur.width);
    let r = i32(blur.radius);
    var sum = 0.0;
    for (var d = -r; d <= r; d++) {
        var sx = x;
        var sy = y;
        if (AXIS == 0u) {
            sy = clamp(y + d, 0, i32(blur.height) - 1);
        } else {
            sx = clamp(x + d, 0, i32(blur.width) - 1);
        }
        let at = (u32(sy) * blur.width + u32(sx)) * blur.channels + c;
        sum += taps[blur.taps_offset + u32(d + r)] * source[blur.image_offset + at];
    }
    blurred[blur.out_offset + i] = sum;
}
