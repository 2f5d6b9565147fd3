// im2col for 2-D convolution: (B, C, H, W) -> rows (B, OH, OW) x columns (C, KH, KW), the
// column order of `weight.reshape(O, C*KH*KW)`, so convolution becomes one matmul.
// Padding reads as zero.
// requires: common.wgsl

struct Im2colParams {
    channels: u32,
    height: u32,
    width: u32,
    kernel_h: u32,
    kernel_w: u32,
    stride_h: u32,
    stride_w: u32,
    pad_h: u32,
    pad_w: u32,
    out_h: u32,
    out_w: u32,
    count: u32,
    src_offset: u32,
    dst_offset: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Im2colParams;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(256)
fn im2col(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = invocation_index(wid, nwg, lid, 256u);
    if (i >= params.count) {
        return;
    }
    let kk = params.kernel_h * params.kernel_w;
    let cols = params.channels * kk;
    let col = i % cols;
    let row = i / cols;
    let kx = col % params.kernel_w;
    let ky = (col / params.kernel_w) % params.kernel_h;
    let c = col / kk;
    let ox = row % params.out_w;
    let oy = (row / params.out_w) % params.out_h;
    let b = row / (params.out_w * params.out_h);
    let y = i32(oy * params.stride_h + ky) - i32(params.pad_h);
    let x = i32(ox * params.stride_w + kx) - i32(params.pad_w);
    var v = 0.0;
    if (y >= 0 && x >= 0 && u32(y) < params.height && u32(x) < params.width) {
        v = src[params.src_offset + ((b * params.channels + c) * params.height + u32(y)) * params.width + u32(x)];
    }
    dst[params.dst_offset + i] = v;
}
