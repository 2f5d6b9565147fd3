//! Image kernels (`shaders/image*.wgsl`): the affine warp of a person crop, OpenCV 4's
//! fixed-point perspective warp of an 8-bit frame (MediaPipe's crops), the separable
//! Gaussian blur against aliasing, and an application's texture into an f32 input
//! (`CompiledGraph::set_input_texture`, dispatched outside any graph).

use super::{
    groups_for, misrouted, params, Bind, BindingKind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_RRR_W, U_RR_W,
};
use crate::bounds::looped;
use crate::graph::Op;

params! {
    /// `warp_affine`: (H, W, C) frame → (C, out_h, out_w) patch, normalised.
    WarpParams {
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
    /// `warp_perspective_u8`: (H, W, C) 8-bit frame → (out_h, out_w, C), `v · scale + offset`.
    WarpPerspectiveParams {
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
    /// `texture_to_rgb`: an RGBA8 / BGRA8 texture's RGB into `(H, W, 3)` or `(3, H, W)` f32.
    TextureParams {
        height: u32,
        width: u32,
        planar: u32,
        out_offset: u32,
        scale: f32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
    /// `blur_axis`: one axis of a nearest-border Gaussian of `2 radius + 1` taps.
    BlurParams {
        height: u32,
        width: u32,
        channels: u32,
        radius: u32,
        image_offset: u32,
        taps_offset: u32,
        out_offset: u32,
        count: u32,
    }
}

pub(super) static WARP_AFFINE: Kernel = Kernel {
    file: "image.wgsl",
    entry: "warp_affine",
    bindings: U_RRR_W,
    params: WarpParams::layout,
};
pub(super) static WARP_PERSPECTIVE_U8: Kernel = Kernel {
    file: "image.wgsl",
    entry: "warp_perspective_u8",
    bindings: U_RR_W,
    params: WarpPerspectiveParams::layout,
};
pub(super) static TEXTURE_TO_RGB: Kernel = Kernel {
    file: "image_texture.wgsl",
    entry: "texture_to_rgb",
    bindings: &[
        (0, BindingKind::Uniform),
        (1, BindingKind::Texture),
        (2, BindingKind::Write),
    ],
    params: TextureParams::layout,
};
pub(super) static BLUR_AXIS: Kernel = Kernel {
    file: "image.wgsl",
    entry: "blur_axis",
    bindings: U_RR_W,
    params: BlurParams::layout,
};

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let out = cx.out();
    let count = cx.numel(out);
    match op {
        Op::WarpAffine {
            height,
            width,
            channels,
            out_h,
            out_w,
            x_shift,
        } => {
            let (image, transform, norm) = (cx.input(0), cx.input(1), cx.input(2));
            let params = WarpParams {
                height: cx.u(*height),
                width: cx.u(*width),
                channels: cx.u(*channels),
                out_h: cx.u(*out_h),
                out_w: cx.u(*out_w),
                x_shift: cx.u(*x_shift),
                image_offset: cx.off(image),
                transform_offset: cx.off(transform),
                norm_offset: cx.off(norm),
                out_offset: cx.off(out),
                count: cx.u(count),
                _pad: 0,
            };
            vec![cx.spec(
                KernelKey::new(KernelId::WarpAffine),
                params,
                vec![
                    Bind::Value(image),
                    Bind::Value(transform),
                    Bind::Value(norm),
                    Bind::Value(out),
                ],
                groups_for(count, KernelId::WarpAffine),
                0,
            )]
        }
        Op::WarpPerspectiveU8 {
            height,
            width,
            channels,
            out_h,
            out_w,
            replicate,
            scale,
            offset,
        } => {
            let (image, matrix) = (cx.input(0), cx.input(1));
            let params = WarpPerspectiveParams {
                height: cx.u(*height),
                width: cx.u(*width),
                channels: cx.u(*channels),
                out_h: cx.u(*out_h),
                out_w: cx.u(*out_w),
                replicate: *replicate as u32,
                image_offset: cx.off(image),
                matrix_offset: cx.off(matrix),
                out_offset: cx.off(out),
                count: cx.u(count),
                scale: *scale,
                offset: *offset,
            };
            vec![cx.spec(
                KernelKey::new(KernelId::WarpPerspectiveU8),
                params,
                vec![Bind::Value(image), Bind::Value(matrix), Bind::Value(out)],
                groups_for(count, KernelId::WarpPerspectiveU8),
                0,
            )]
        }
        Op::BlurAxis {
            height,
            width,
            channels,
            radius,
            axis,
        } => {
            let (image, taps) = (cx.input(0), cx.input(1));
            let params = BlurParams {
                height: cx.u(*height),
                width: cx.u(*width),
                channels: cx.u(*channels),
                radius: cx.u(*radius),
                image_offset: cx.off(image),
                taps_offset: cx.off(taps),
                out_offset: cx.off(out),
                count: cx.u(count),
            };
            vec![cx.spec(
                KernelKey::new(KernelId::BlurAxis).with("AXIS", axis.code()),
                params,
                vec![Bind::Value(image), Bind::Value(taps), Bind::Value(out)],
                groups_for(count, KernelId::BlurAxis),
                looped(2 * *radius as u64 + 1, 0),
            )]
        }
        other => misrouted("image", other),
    }
}
