// Convolutions over NC(D)HW tensors; 2-D runs as 3-D with D = 1.
//
// convolution / conv_transpose: an implicit GEMM with a 1 × CO_BLOCK register tile. The 64
// lanes of a workgroup are 64 output positions of one batch element and one block of
// CO_BLOCK output channels, so every weight read is the same address for all lanes (a
// uniform load: one scalar load on llvmpipe, a broadcast from cache on a GPU) and each
// gathered input value feeds CO_BLOCK FMAs. Nothing returns early: an early return makes
// the loads below it non-uniform.
//
// conv_transpose splits the output into stride phases (o = q·s + phase per axis) and gives
// each workgroup one phase, so the kernel taps a lane needs are uniform too:
// k ≡ (phase + padding) mod s, input i = q + (phase + padding − k) / s.
// requires: elementwise_activation.wgsl, common.wgsl

struct ConvParams {
    batch: u32,
    in_channels: u32,
    out_channels: u32,
    groups: u32,
    in_size: vec4<u32>,   // (D, H, W, ·)
    out_size: vec4<u32>,  // (D, H, W, ·)
    kernel: vec4<u32>,
    stride: vec4<u32>,
    padding: vec4<u32>,
    dilation: vec4<u32>,
    x_offset: u32,
    w_offset: u32,
    b_offset: u32,
    out_offset: u32,
    has_bias: u32,
    co_blocks: u32,
    pos_blocks: u32,
    phases: u32,
    // conv_transpose: the phase grid ceil(out / stride) per axis.
    phase_size: vec4<u32>,
}

override CO_BLOCK: u32 = 16u;
// 0: none, 1: ReLU, 2: ReLU6; depthwise_conv also 3: exact GELU (MBConv's).
override ACT: u32 = 0u;
// depthwise_conv: the stride (1 or 2) of a 3 × 3, dilation-1 kernel, 0 for any other. Each
// input row's window (3·stride + 3 values for the lane's 4 outputs) is then loaded once, in
// unrolled loops, instead of once per tap and output (36 gathers).
override DW_3X3_STRIDE: u32 = 0u;

@group(0) @binding(0) var<uniform> conv: ConvParams;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> output: array<f32>;

struct Tile {
    a0: vec4<f32>,
    a1: vec4<f32>,
    a2: vec4<f32>,
    a3: vec4<f32>,
}

// Adds v · weight[k + j · ws] for the block's channels j.
fn accumulate(t: ptr<function, Tile>, v: f32, k: u32, ws: u32) {
    if (CO_BLOCK == 1u) {
        (*t).a0.x += v * weight[k];
        return;
    }
    (*t).a0 += v * vec4(weight[k], weight[k + ws], weight[k + 2u * ws], weight[k + 3u * ws]);
    if (CO_BLOCK > 4u) {
        let k4 = k + 4u * ws;
        (*t).a1 += v * vec4(weight[k4], weight[k4 + ws], weight[k4 + 2u * ws], weight[k4 + 3u * ws]);
    }
    if (CO_BLOCK > 8u) {
        let k8 = k + 8u * ws;
        let k12 = k + 12u * ws;
        (*t).a2 += v * vec4(weight[k8], weight[k8 + ws], weight[k8 + 2u * ws], weight[k8 + 3u * ws]);
        (*t).a3 += v * vec4(weight[k12], weight[k12 + ws], weight[k12 + 2u * ws], weight[k12 + 3u * ws]);
    }
}

fn tile_value(t: Tile, j: u32) -> f32 {
    let q = j / 4u;
    var v = t.a0;
    if (q == 1u) {
        v = t.a1;
    } else if (q == 2u) {
        v = t.a2;
    } else if (q == 3u) {
        v = t.a3;
    }
    let r = j % 4u;
    if (r == 0u) {
        return v.x;
    } else if (r == 1u) {
        return v.y;
    } else if (r == 2u) {
        return v.z;
    }
    return v.w;
}

fn store_tile(t: Tile, n: u32, co0: u32, pos: u32, count: u32, valid: bool) {
    for (var j = 0u; j < CO_BLOCK; j++) {
        let co = co0 + j;
        if (valid && co < conv.out_channels) {
            var v = tile_value(t, j);
            if (conv.has_bias != 0u) {
                v += bias[conv.b_offset + co];
            }
            if (ACT == 1u) {
                v = max(v, 0.0);
            } else if (ACT == 2u) {
                v = clamp(v, 0.0, 6.0);
            }
            output[conv.out_offset + (n * conv.out_channels + co) * count + pos] = v;
        }
    }
}

fn input_index(n: u32, c: u32, z: i32, y: i32, x: i32) -> u32 {
    let d = conv.in_size;
    let zc = u32(clamp(z, 0, i32(d.x) - 1));
    let yc = u32(clamp(y, 0, i32(d.y) - 1));
    let xc = u32(clamp(x, 0, i32(d.z) - 1));
    return conv.x_offset + (((n * conv.in_channels + c) * d.x + zc) * d.y + yc) * d.z + xc;
}

@compute @workgroup_size(64)
fn convolution(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let wg = workgroup_index(wid, nwg);
    let pos_block = wg % conv.pos_blocks;
    let rest = wg / conv.pos_blocks;
    let co_block = rest % conv.co_blocks;
    let n = min(rest / conv.co_blocks, conv.batch - 1u);
    let os = conv.out_size;
    let count = os.x * os.y * os.z;
    let pos = pos_block * 64u + lid;
    let valid = pos < count && rest / conv.co_blocks < conv.batch;
    let p = min(pos, count - 1u);
    let z0 = i32((p / (os.z * os.y)) * conv.stride.x) - i32(conv.padding.x);
    let y0 = i32(((p / os.z) % os.y) * conv.stride.y) - i32(conv.padding.y);
    let x0 = i32((p % os.z) * conv.stride.z) - i32(conv.padding.z);
    let cg = conv.in_channels / conv.groups;
    let og = conv.out_channels / conv.groups;
    let co0 = co_block * CO_BLOCK;
    let c_first = (co0 / og) * cg;
    let kd = conv.kernel;
    let kvol = kd.x * kd.y * kd.z;
    let ws = cg * kvol;
    let isz = conv.in_size;
    var t = Tile(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    for (var ci = 0u; ci < cg; ci++) {
        let wb = conv.w_offset + co0 * ws + ci * kvol;
        for (var kz = 0u; kz < kd.x; kz++) {
            let z = z0 + i32(kz * conv.dilation.x);
            let z_in = z >= 0 && z < i32(isz.x);
            for (var ky = 0u; ky < kd.y; ky++) {
                let y = y0 + i32(ky * conv.dilation.y);
                let zy_in = z_in && y >= 0 && y < i32(isz.y);
                for (var kx = 0u; kx < kd.z; kx++) {
                    let x = x0 + i32(kx * conv.dilation.z);
                    let inside = zy_in && x >= 0 && x < i32(isz.z);
                    let v = select(0.0, input[input_index(n, c_first + ci, z, y, x)], inside);
                    accumulate(&t, v, wb + (kz * kd.y + ky) * kd.z + kx, ws);
                }
            }
        }
    }
    store_tile(t, n, co0, p, count, valid);
}

@compute @workgroup_size(64)
fn conv_transpose(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let wg = workgroup_index(wid, nwg);
    let pos_block = wg % conv.pos_blocks;
    var rest = wg / conv.pos_blocks;
    let phase = rest % conv.phases;
    rest = rest / conv.phases;
    let co_block = rest % conv.co_blocks;
    let n = min(rest / conv.co_blocks, conv.batch - 1u);
    let s = conv.stride;
    let pad = conv.padding;
    let ps = conv.phase_size;
    // Uniform per workgroup: this phase, its first tap and input shift per axis.
    let ph_x = phase % s.z;
    let ph_y = (phase / s.z) % s.y;
    let ph_z = phase / (s.z * s.y);
    let r_z = (ph_z + pad.x) % s.x;
    let r_y = (ph_y + pad.y) % s.y;
    let r_x = (ph_x + pad.z) % s.z;
    let base_z = i32((ph_z + pad.x - r_z) / s.x);
    let base_y = i32((ph_y + pad.y - r_y) / s.y);
    let base_x = i32((ph_x + pad.z - r_x) / s.z);
    let q = min(pos_block * 64u + lid, ps.x * ps.y * ps.z - 1u);
    let qx = q % ps.z;
    let qy = (q / ps.z) % ps.y;
    let qz = q / (ps.z * ps.y);
    let oz = qz * s.x + ph_z;
    let oy = qy * s.y + ph_y;
    let ox = qx * s.z + ph_x;
    let os = conv.out_size;
    let valid = pos_block * 64u + lid < ps.x * ps.y * ps.z && oz < os.x && oy < os.y && ox < os.z
        && rest / conv.co_blocks < conv.batch;
    let count = os.x * os.y * os.z;
    let cg = conv.in_channels / conv.groups;
    let og = conv.out_channels / conv.groups;
    let co0 = co_block * CO_BLOCK;
    let group = co0 / og;
    let kd = conv.kernel;
    let kvol = kd.x * kd.y * kd.z;
    // Weight (C_in, og, KD, KH, KW): channel j of the block is kvol further.
    let ws = kvol;
    let isz = conv.in_size;
    var t = Tile(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    for (var ci = 0u; ci < cg; ci++) {
        let c = group * cg + ci;
        let wb = conv.w_offset + (c * og + (co0 - group * og)) * kvol;
        var m_z = 0;
        for (var kz = r_z; kz < kd.x; kz += s.x) {
            let z = i32(qz) + base_z - m_z;
            m_z++;
            let z_in = z >= 0 && z < i32(isz.x);
            var m_y = 0;
            for (var ky = r_y; ky < kd.y; ky += s.y) {
                let y = i32(qy) + base_y - m_y;
                m_y++;
                let zy_in = z_in && y >= 0 && y < i32(isz.y);
                var m_x = 0;
                for (var kx = r_x; kx < kd.z; kx += s.z) {
                    let x = i32(qx) + base_x - m_x;
                    m_x++;
                    let inside = zy_in && x >= 0 && x < i32(isz.z);
                    let v = select(0.0, input[input_index(n, c, z, y, x)], inside);
                    accumulate(&t, v, wb + (kz * kd.y + ky) * kd.z + kx, ws);
                }
            }
        }
    }
    let pos = (oz * os.y + oy) * os.z + ox;
    store_tile(t, n, co0, min(pos, count - 1u), count, valid);
}

// depthwise_conv: a 2-D convolution with one input channel per output channel (groups = C_in
// = C_out, TFLite's DEPTHWISE_CONV_2D, MobileNet blocks). Each lane computes 4 neighbouring
// outputs of one row: the four share every weight (one uniform load feeds 4 FMAs) and, at
// stride 1, most of their input row; a workgroup covers 256 outputs, a quarter of the
// workgroups the implicit GEMM above launches for them (llvmpipe pays per workgroup).
fn depthwise_tap(row: u32, x: i32, inside_row: bool) -> f32 {
    let inside = inside_row && x >= 0 && x < i32(conv.in_size.z);
    return select(0.0, input[row + u32(clamp(x, 0, i32(conv.in_size.z) - 1))], inside);
}

@compute @workgroup_size(64)
fn depthwise_conv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let os = conv.out_size;
    let x_blocks = (os.z + 3u) / 4u;
    let total = conv.batch * conv.out_channels * os.y * x_blocks;
    let i = invocation_index(wid, nwg, lid, 64u);
    let e = min(i, total - 1u);
    let xb = e % x_blocks;
    let oy = (e / x_blocks) % os.y;
    let plane = e / (x_blocks * os.y);
    let c = plane % conv.out_channels;
    let ox = xb * 4u;
    let sx = i32(conv.stride.z);
    let dx = i32(conv.dilation.z);
    let x0 = i32(ox * conv.stride.z) - i32(conv.padding.z);
    let y0 = i32(oy * conv.stride.y) - i32(conv.padding.y);
    let isz = conv.in_size;
    let kd = conv.kernel;
    let in_plane = conv.x_offset + plane * isz.y * isz.z;
    let wb = conv.w_offset + c * kd.y * kd.z;
    var acc = vec4(0.0);
    if (DW_3X3_STRIDE != 0u) {
        for (var ky = 0u; ky < 3u; ky++) {
            let y = y0 + i32(ky);
            let inside_row = y >= 0 && y < i32(isz.y);
            let row = in_plane + u32(clamp(y, 0, i32(isz.y) - 1)) * isz.z;
            var win: array<f32, 9>;
            for (var m = 0u; m < 3u * DW_3X3_STRIDE + 3u; m++) {
                win[m] = depthwise_tap(row, x0 + i32(m), inside_row);
            }
            for (var kx = 0u; kx < 3u; kx++) {
                let w = weight[wb + ky * 3u + kx];
                acc += w * vec4(win[kx], win[DW_3X3_STRIDE + kx], win[2u * DW_3X3_STRIDE + kx],
                                win[3u * DW_3X3_STRIDE + kx]);
            }
        }
    }
    for (var ky = 0u; ky < select(kd.y, 0u, DW_3X3_STRIDE != 0u); ky++) {
        let y = y0 + i32(ky * conv.dilation.y);
        let inside_row = y >= 0 && y < i32(isz.y);
        let row = in_plane + u32(clamp(y, 0, i32(isz.y) - 1)) * isz.z;
        for (var kx = 0u; kx < kd.z; kx++) {
            let w = weight[wb + ky * kd.z + kx];
            let x = x0 + i32(kx) * dx;
            acc += w * vec4(
                depthwise_tap(row, x, inside_row),
                depthwise_tap(row, x + sx, inside_row),
                depthwise_tap(row, x + 2 * sx, inside_row),
                depthwise_tap(row, x + 3 * sx, inside_row),
            );
        }
    }
    if (conv.has_bias != 0u) {
        acc += vec4(bias[conv.b_offset + c]);
    }
    if (ACT == 1u) {
        acc = max(acc, vec4(0.0));
    } else if (ACT == 2u) {
        acc = clamp(acc, vec4(0.0), vec4(6.0));
    } else if (ACT == 3u) {
        // elementwise_activation.wgsl's GELU (code 2 there), as the separate pass computed it.
        acc = vec4(apply_activation(acc.x, 2u, 0.0), apply_activation(acc.y, 2u, 0.0), apply_activation(acc.z, 2u, 0.0),
                   apply_activation(acc.w, 2u, 0.0));
    }
    if (i < total) {
        let out_row = conv.out_offset + (plane * os.y + oy) * os.z;
        for (var j = 0u; j < 4u; j++) {
            if (ox + j < os.z) {
                output[out_row + ox + j] = acc[j];
            }
        }
    }
}

// pointwise_conv: a 1 × 1 convolution (stride 1, no padding, one group) as the implicit GEMM
// above without its tap loops and border tests: lane = output position, CO_BLOCK output
// channels per lane, each input value one load feeding CO_BLOCK FMAs (the weights uniform).
@compute @workgroup_size(64)
fn pointwise_conv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let wg = workgroup_index(wid, nwg);
    let pos_block = wg % conv.pos_blocks;
    let rest = wg / conv.pos_blocks;
    let co_block = rest % conv.co_blocks;
    let n = min(rest / conv.co_blocks, conv.batch - 1u);
    let os = conv.out_size;
    let count = os.x * os.y * os.z;
    let pos = pos_block * 64u + lid;
    let valid = pos < count && rest / conv.co_blocks < conv.batch;
    let p = min(pos, count - 1u);
    let co0 = co_block * CO_BLOCK;
    let cin = conv.in_channels;
    let xb = conv.x_offset + n * cin * count + p;
    let wb = conv.w_offset + co0 * cin;
    var t = Tile(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    for (var ci = 0u; ci < cin; ci++) {
        accumulate(&t, input[xb + ci * count], wb + ci, cin);
    }
    store_tile(t, n, co0, p, count, valid);
}
