//! Fused scaled-dot-product attention (`shaders/attention.wgsl`): an online softmax over key
//! ranges of at most [`bounds::flash_keys_per_dispatch`] keys per dispatch.

use super::norm::mask_fields;
use super::{
    lanes, misrouted, params, Bind, BindingKind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
};
use crate::bounds;
use crate::graph::Op;

params! {
    /// `flash_attention`: rows of queries against keys `[key_begin, key_end)`; `stage_flags`
    /// bit 0 = first range (no carried state), bit 1 = last (normalise).
    AttentionParams {
        rows: u32,
        nq: u32,
        nk: u32,
        head_dim: u32,
        value_dim: u32,
        q_offset: u32,
        k_offset: u32,
        v_offset: u32,
        out_offset: u32,
        scale: f32,
        has_mask: u32,
        mask_offset: u32,
        dim1: u32,
        dim2: u32,
        mask_stride0: u32,
        mask_stride1: u32,
        mask_stride2: u32,
        mask_stride_col: u32,
        key_begin: u32,
        key_end: u32,
        stage_flags: u32,
        state_offset: u32,
    }
}

pub(super) static FLASH_ATTENTION: Kernel = Kernel {
    file: "attention.wgsl",
    entry: "flash_attention",
    // q, k, v, mask, output, then the (max, sum) carried between key ranges.
    bindings: &[
        (0, BindingKind::Uniform),
        (1, BindingKind::Read),
        (2, BindingKind::Read),
        (3, BindingKind::Read),
        (4, BindingKind::Read),
        (5, BindingKind::Write),
        (6, BindingKind::Write),
    ],
    params: AttentionParams::layout,
};

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let Op::FlashAttention {
        rows,
        nq,
        nk,
        head_dim,
        value_dim,
        scale,
        mask,
    } = op
    else {
        misrouted("attention", op)
    };
    let (q, k, v, out) = (cx.input(0), cx.input(1), cx.input(2), cx.out());
    let state = cx.node.inputs.get(3 + mask.is_some() as usize).copied();
    let (m, mask_bind) = mask_fields(cx, mask);
    let groups = (rows / nq) * nq.div_ceil(lanes(KernelId::FlashAttention));
    // Without a state scratch (short sequences) one dispatch takes every key.
    let per_dispatch = if state.is_some() {
        bounds::flash_keys_per_dispatch(*head_dim, *value_dim).max(4)
    } else {
        (*nk).max(1)
    };
    let passes = nk.div_ceil(per_dispatch).max(1);
    (0..passes)
        .map(|p| {
            let (begin, end) = (p * per_dispatch, ((p + 1) * per_dispatch).min(*nk));
            let flags = (p == 0) as u32 | (((p + 1 == passes) as u32) << 1);
            let params = AttentionParams {
                rows: cx.u(*rows),
                nq: cx.u(*nq),
                nk: cx.u(*nk),
                head_dim: cx.u(*head_dim),
                value_dim: cx.u(*value_dim),
                q_offset: cx.off(q),
                k_offset: cx.off(k),
                v_offset: cx.off(v),
                out_offset: cx.off(out),
                scale: *scale,
                has_mask: m.has_mask,
                mask_offset: m.mask_offset,
                dim1: m.dim1,
                dim2: m.dim2,
                mask_stride0: m.strides[0],
                mask_stride1: m.strides[1],
                mask_stride2: m.strides[2],
                mask_stride_col: m.col_stride,
                key_begin: cx.u(begin),
                key_end: cx.u(end),
                stage_flags: flags,
                state_offset: cx.off_or_zero(state),
            };
            cx.spec(
                KernelKey::new(KernelId::FlashAttention),
                params,
                vec![
                    Bind::Value(q),
                    Bind::Value(k),
                    Bind::Value(v),
                    mask_bind,
                    Bind::Value(out),
                    state.map_or(Bind::Dummy, Bind::Value),
                ],
                groups as u64,
                bounds::flash_trips(*head_dim, *value_dim, end - begin),
            )
        })
        .collect()
}
