//! Normalisation kernels (`shaders/norm_softmax.wgsl`, `shaders/norm_layer_norm.wgsl`): masked scaled
//! softmax and layer norm over the last dimension.

use super::{
    groups_for, lanes, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_RRR_W, U_RR_W,
};
use crate::bounds::{self, ceil_div, looped};
use crate::graph::{MaskLayout, Op};

params! {
    /// `softmax`, `softmax_rows`: rows of `len` logits, an optional broadcast additive mask.
    SoftmaxParams {
        rows: u32,
        len: u32,
        src_offset: u32,
        dst_offset: u32,
        scale: f32,
        has_mask: u32,
        mask_offset: u32,
        dim1: u32,
        dim2: u32,
        mask_stride0: u32,
        mask_stride1: u32,
        mask_stride2: u32,
        mask_stride_col: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
    /// `layer_norm`: rows of `len`, optionally affine.
    LayerNormParams {
        rows: u32,
        len: u32,
        src_offset: u32,
        dst_offset: u32,
        weight_offset: u32,
        bias_offset: u32,
        eps: f32,
        affine: u32,
    }
}

/// Rows from which one invocation per row beats a workgroup per row.
const SOFTMAX_ROWS_PER_INVOCATION_FROM: usize = 512;

pub(super) static SOFTMAX: Kernel = Kernel {
    file: "norm_softmax.wgsl",
    entry: "softmax",
    bindings: U_RR_W,
    params: SoftmaxParams::layout,
};
pub(super) static SOFTMAX_ROWS: Kernel = Kernel {
    file: "norm_softmax.wgsl",
    entry: "softmax_rows",
    bindings: U_RR_W,
    params: SoftmaxParams::layout,
};
pub(super) static LAYER_NORM: Kernel = Kernel {
    file: "norm_layer_norm.wgsl",
    entry: "layer_norm",
    bindings: U_RRR_W,
    params: LayerNormParams::layout,
};
pub(super) static LAYER_NORM_ROWS: Kernel = Kernel {
    file: "norm_layer_norm.wgsl",
    entry: "layer_norm_rows",
    bindings: U_RRR_W,
    params: LayerNormParams::layout,
};

/// Rows from which the one-invocation-per-row layer norm runs (rows of at most
/// [`bounds::LAYER_NORM_ROW_MAX_LEN`]): MaxViT's token rows of 64 to 512 channels took a
/// workgroup each, mostly in barriers.
const LAYER_NORM_ROWS_PER_INVOCATION_FROM: usize = 256;

/// The mask fields norm_softmax.wgsl and attention.wgsl share: has_mask, offset, the broadcast
/// row decomposition (`row = (i0 · dim1 + i1) · dim2 + i2`) and strides.
pub(super) struct MaskFields {
    pub has_mask: u32,
    pub mask_offset: u32,
    pub dim1: u32,
    pub dim2: u32,
    pub strides: [u32; 3],
    pub col_stride: u32,
}

/// The mask's fields and binding (a dummy when there is none).
pub(super) fn mask_fields(cx: &Lowering, mask: &Option<MaskLayout>) -> (MaskFields, Bind) {
    match mask {
        Some(m) => (
            MaskFields {
                has_mask: 1,
                mask_offset: cx.off(m.value),
                dim1: cx.u(m.dim1),
                dim2: cx.u(m.dim2),
                strides: [cx.u(m.strides[0]), cx.u(m.strides[1]), cx.u(m.strides[2])],
                col_stride: cx.u(m.col_stride),
            },
            Bind::Value(m.value),
        ),
        None => (
            MaskFields {
                has_mask: 0,
                mask_offset: 0,
                dim1: 1,
                dim2: 1,
                strides: [0; 3],
                col_stride: 0,
            },
            Bind::Dummy,
        ),
    }
}

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let out = cx.out();
    match op {
        Op::Softmax { rows, len, scale, mask } => {
            let x = cx.input(0);
            let (m, mask_bind) = mask_fields(cx, mask);
            let params = SoftmaxParams {
                rows: cx.u(*rows),
                len: cx.u(*len),
                src_offset: cx.off(x),
                dst_offset: cx.off(out),
                scale: *scale,
                has_mask: m.has_mask,
                mask_offset: m.mask_offset,
                dim1: m.dim1,
                dim2: m.dim2,
                mask_stride0: m.strides[0],
                mask_stride1: m.strides[1],
                mask_stride2: m.strides[2],
                mask_stride_col: m.col_stride,
                ..Default::default()
            };
            // Many rows: one invocation per row (no barriers); few or long rows: a workgroup
            // each (its lanes share the row's three passes).
            let (kernel, groups, trips) =
                if *rows >= SOFTMAX_ROWS_PER_INVOCATION_FROM && *len <= bounds::SOFTMAX_ROW_MAX_LEN {
                    let trips = 3 * looped(*len as u64, 0);
                    (KernelId::SoftmaxRows, groups_for(*rows, KernelId::SoftmaxRows), trips)
                } else {
                    let lanes = lanes(KernelId::Softmax);
                    let trips = 3 * looped(ceil_div(*len, lanes), 0) + 2 * looped(lanes.ilog2() as u64, 0);
                    (KernelId::Softmax, *rows as u64, trips)
                };
            vec![cx.spec(
                KernelKey::new(kernel),
                params,
                vec![Bind::Value(x), mask_bind, Bind::Value(out)],
                groups,
                trips,
            )]
        }
        Op::LayerNorm { rows, len, eps, affine } => {
            let x = cx.input(0);
            let (wb, bb) = match affine {
                Some((w, b)) => (Bind::Value(*w), Bind::Value(*b)),
                None => (Bind::Dummy, Bind::Dummy),
            };
            let params = LayerNormParams {
                rows: cx.u(*rows),
                len: cx.u(*len),
                src_offset: cx.off(x),
                dst_offset: cx.off(out),
                weight_offset: cx.off_or_zero(affine.map(|a| a.0)),
                bias_offset: cx.off_or_zero(affine.map(|a| a.1)),
                eps: *eps,
                affine: affine.is_some() as u32,
            };
            // Many short rows: one invocation per row; else a workgroup each.
            let (kernel, groups, trips) =
                if *rows >= LAYER_NORM_ROWS_PER_INVOCATION_FROM && *len <= bounds::LAYER_NORM_ROW_MAX_LEN {
                    let trips = 3 * looped(*len as u64, 0);
                    (
                        KernelId::LayerNormRows,
                        groups_for(*rows, KernelId::LayerNormRows),
                        trips,
                    )
                } else {
                    let lanes = lanes(KernelId::LayerNorm);
                    let trips = 3 * looped(ceil_div(*len, lanes), 0) + 2 * looped(lanes.ilog2() as u64, 0);
                    (KernelId::LayerNorm, *rows as u64, trips)
                };
            vec![cx.spec(
                KernelKey::new(kernel),
                params,
                vec![Bind::Value(x), wb, bb, Bind::Value(out)],
                groups,
                trips,
            )]
        }
        other => misrouted("norm", other),
    }
}
