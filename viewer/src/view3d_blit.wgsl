// The blit of the offscreen target into egui's pass: one triangle over the callback's viewport.
struct Blit {
    // The view's top-left corner in framebuffer pixels (xy): egui clamps the viewport to the
    // screen, so the texel is found from the framebuffer position, not the viewport's UV.
    origin: vec4<f32>,
};
@group(0) @binding(0) var<uniform> blit: Blit;
@group(0) @binding(1) var scene: texture_2d<f32>;

@vertex
fn vs_blit(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn fs_blit(@builtin(position) position: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(scene));
    let texel = clamp(vec2<i32>(floor(position.xy - blit.origin.xy)), vec2<i32>(0), size - 1);
    // Premultiplied: the offscreen target is cleared to transparent, so egui's background
    // shows where nothing was drawn.
    return textureLoad(scene, texel, 0);
}
