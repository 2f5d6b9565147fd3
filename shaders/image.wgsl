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

// warp_perspective_u8: OpenCV 4's cv::warpPerspective(INTER_LINEAR) of an 8-bit image as its
// fixed-point path computes it (MediaPipe's crops go through it): each destination pixel's
// source position M·(x, y, 1) is rounded (half to even) to 1/32 pixel, the four taps weighted
// by 15-bit integers (32 − a)·(32 − b)·32 ... that sum to 2^15, the sum rounded and saturated
// to 0..255; then v · scale + offset. Border: constant 0, or replicate (taps clamped). Image
// channels-last (H, W, C) holding 0..255; output channels-last (out_h, out_w, C). M (9,) maps
// destination to source (the inverse of the matrix warpPerspective is given); f32 here where
// OpenCV uses f64, which moves a position only when it lies within ~1e-3 of a 1/32 tie.
struct WarpPerspectiveParams {
    height: u32,
    width: u32,
    channels: u32,
    out_h: u32,
    out_w: u32,
    replicate: u32,
    image_offset: u32,
    matrix_offset: u32,
    out_offset: u32,
    count: u32,
    scale: f32,
    offset: f32,
}

@group(0) @binding(0) var<uniform> persp: WarpPerspectiveParams;
@group(0) @binding(1) var<storage, read> frame: array<f32>;
@group(0) @binding(2) var<storage, read> matrix: array<f32>;
@group(0) @binding(3) var<storage, read_write> crop: array<f32>;

fn frame_tap(x: i32, y: i32, c: u32) -> i32 {
    var sx = x;
    var sy = y;
    if (persp.replicate != 0u) {
        sx = clamp(x, 0, i32(persp.width) - 1);
        sy = clamp(y, 0, i32(persp.height) - 1);
    } else if (x < 0 || y < 0 || x >= i32(persp.width) || y >= i32(persp.height)) {
        return 0;
    }
    return i32(round(frame[persp.image_offset + (u32(sy) * persp.width + u32(sx)) * persp.channels + c]));
}

@compute @workgroup_size(256)
fn warp_perspective_u8(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= persp.count) {
        return;
    }
    let c = i % persp.channels;
    let pixel = i / persp.channels;
    let x = f32(pixel % persp.out_w);
    let y = f32(pixel / persp.out_w);
    let m = persp.matrix_offset;
    let w = matrix[m + 6u] * x + matrix[m + 7u] * y + matrix[m + 8u];
    let inv = select(0.0, 32.0 / w, w != 0.0);
    // Clamped into i32 as OpenCV clamps into int before rounding.
    let fx = clamp((matrix[m] * x + matrix[m + 1u] * y + matrix[m + 2u]) * inv, -2147483520.0, 2147483520.0);
    let fy = clamp((matrix[m + 3u] * x + matrix[m + 4u] * y + matrix[m + 5u]) * inv, -2147483520.0, 2147483520.0);
    let qx = i32(round(fx));
    let qy = i32(round(fy));
    let sx = qx >> 5u;
    let sy = qy >> 5u;
    let ax = qx & 31;
    let ay = qy & 31;
    let top = (32 - ax) * frame_tap(sx, sy, c) + ax * frame_tap(sx + 1, sy, c);
    let bottom = (32 - ax) * frame_tap(sx, sy + 1, c) + ax * frame_tap(sx + 1, sy + 1, c);
    let v = clamp(((32 - ay) * top + ay * bottom) * 32 + 16384, 0, 255 << 15u) >> 15u;
    crop[persp.out_offset + i] = f32(v) * persp.scale + persp.offset;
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
