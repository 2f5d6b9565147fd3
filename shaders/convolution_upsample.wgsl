// Bilinear upsampling of the convolution family (FCN decoders, VoxelPoseNet's side outputs).
//
// upsample_bilinear: F.interpolate(mode="bilinear") to a given size on NCHW planes. With
// align_corners the corners map onto each other (src = dst · (in − 1) / (out − 1)); without,
// pixel centres do (src = (dst + 0.5) · in / out − 0.5, clamped at 0).
// requires: common.wgsl
struct UpsampleParams {
    planes: u32,
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    align_corners: u32,
    x_offset: u32,
    out_offset: u32,
}

@group(0) @binding(0) var<uniform> upsample: UpsampleParams;
@group(0) @binding(1) var<storage, read> low: array<f32>;
@group(0) @binding(2) var<storage, read_write> high: array<f32>;

fn source_coordinate(dst: u32, in_len: u32, out_len: u32) -> f32 {
    if (upsample.align_corners != 0u) {
        if (out_len <= 1u) {
            return 0.0;
        }
        return f32(dst) * f32(in_len - 1u) / f32(out_len - 1u);
    }
    return max((f32(dst) + 0.5) * f32(in_len) / f32(out_len) - 0.5, 0.0);
}

@compute @workgroup_size(256)
fn upsample_bilinear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    let count = upsample.planes * upsample.out_h * upsample.out_w;
    if (i >= count) {
        return;
    }
    let x = i % upsample.out_w;
    let y = (i / upsample.out_w) % upsample.out_h;
    let plane = i / (upsample.out_w * upsample.out_h);
    let sy = source_coordinate(y, upsample.in_h, upsample.out_h);
    let sx = source_coordinate(x, upsample.in_w, upsample.out_w);
    let y0 = min(u32(floor(sy)), upsample.in_h - 1u);
    let x0 = min(u32(floor(sx)), upsample.in_w - 1u);
    let y1 = min(y0 + 1u, upsample.in_h - 1u);
    let x1 = min(x0 + 1u, upsample.in_w - 1u);
    let ly = sy - f32(y0);
    let lx = sx - f32(x0);
    let base = upsample.x_offset + plane * upsample.in_h * upsample.in_w;
    let top = low[base + y0 * upsample.in_w + x0] * (1.0 - lx) + low[base + y0 * upsample.in_w + x1] * lx;
    let bottom = low[base + y1 * upsample.in_w + x0] * (1.0 - lx) + low[base + y1 * upsample.in_w + x1] * lx;
    high[upsample.out_offset + i] = top * (1.0 - ly) + bottom * ly;
}
