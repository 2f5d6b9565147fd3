// A frame the application already has on the GPU (an RGBA8 or BGRA8 texture, which
// textureLoad returns as RGBA in 0..1 whatever the storage order) into an f32 graph input:
// channels-last (H, W, 3) or planes (3, H, W), times `scale` (255 for the person crop's frame).
// requires: common.wgsl

struct TextureParams {
    height: u32,
    width: u32,
    planar: u32,
    out_offset: u32,
    scale: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> tex: TextureParams;
@group(0) @binding(1) var frame: texture_2d<f32>;
@group(0) @binding(2) var<storage, read_write> pixels: array<f32>;

@compute @workgroup_size(256)
fn texture_to_rgb(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    let n = tex.height * tex.width;
    if (i >= n) {
        return;
    }
    let rgb = textureLoad(frame, vec2<u32>(i % tex.width, i / tex.width), 0).rgb * tex.scale;
    if (tex.planar == 1u) {
        pixels[tex.out_offset + i] = rgb.r;
        pixels[tex.out_offset + n + i] = rgb.g;
        pixels[tex.out_offset + 2u * n + i] = rgb.b;
    } else {
        let o = tex.out_offset + 3u * i;
        pixels[o] = rgb.r;
        pixels[o + 1u] = rgb.g;
        pixels[o + 2u] = rgb.b;
    }
}
