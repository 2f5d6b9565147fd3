//! Layout kernels (`shaders/layout_copy.wgsl`, `shaders/layout_gather.wgsl`): strided copies (permute, narrow,
//! expand, concat pieces) and index_select.

use super::{
    collapse, groups_for, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_RR_W, U_R_W,
};
use crate::bounds::{self, looped};
use crate::graph::Op;

params! {
    /// `strided_copy`: one invocation per `part_len` elements of an innermost run.
    CopyParams {
        shape: [u32; 8],
        src_strides: [u32; 8],
        dst_strides: [u32; 8],
        rank: u32,
        count: u32,
        src_offset: u32,
        dst_offset: u32,
        part_len: u32,
        parts: u32,
        _pad0: u32,
        _pad1: u32,
    }
    /// `gather`: `(outer, src_len, inner)` → `(outer, index_count, inner)`.
    GatherParams {
        outer: u32,
        src_len: u32,
        index_count: u32,
        inner: u32,
        src_offset: u32,
        index_offset: u32,
        dst_offset: u32,
        count: u32,
    }
}

pub(super) static STRIDED_COPY: Kernel = Kernel {
    file: "layout_copy.wgsl",
    entry: "strided_copy",
    bindings: U_R_W,
    params: CopyParams::layout,
};
pub(super) static GATHER: Kernel = Kernel {
    file: "layout_gather.wgsl",
    entry: "gather",
    bindings: U_RR_W,
    params: GatherParams::layout,
};

/// A copy piece's index space as the kernel walks it: size-1 dimensions dropped, adjacent
/// ones merged where source and destination both continue, and as the run (the innermost,
/// one invocation each) the longest dimension that is contiguous in the source or the
/// destination when that is longer than the last one. A copy visits every index once in any
/// order; the index arithmetic is paid per run, and MaxViT's departitions (runs of 7 along
/// the window's width) otherwise paid it every 7 elements instead of every C.
fn copy_order(shape: &[usize], src: &[usize], dst: &[usize]) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let (mut n, mut s, mut d) = collapse(shape, src, dst);
    let last = n.len() - 1;
    let best = (0..n.len())
        .filter(|&i| s[i] == 1 || d[i] == 1)
        .max_by_key(|&i| (n[i], i))
        .unwrap_or(last);
    if n[best] > n[last] {
        for v in [&mut n, &mut s, &mut d] {
            let x = v.remove(best);
            v.push(x);
        }
    }
    (n, s, d)
}

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let out = cx.out();
    match op {
        Op::Copy { pieces } => pieces
            .iter()
            .map(|p| {
                let src = cx.input(p.input);
                let count: usize = p.shape.iter().product();
                let (shape, src_strides, dst_strides) = copy_order(&p.shape, &p.src_strides, &p.dst_strides);
                let run = shape.last().copied().unwrap_or(1).max(1);
                let parts = run.div_ceil(bounds::COPY_RUN);
                let part_len = run.div_ceil(parts);
                let invocations = count / run * parts;
                let params = CopyParams {
                    shape: cx.dims8(&shape),
                    src_strides: cx.dims8(&src_strides),
                    dst_strides: cx.dims8(&dst_strides),
                    rank: cx.u(shape.len()),
                    count: cx.u(invocations),
                    src_offset: cx.u(cx.offset(src) + p.src_offset),
                    dst_offset: cx.u(cx.offset(out) + p.dst_offset),
                    part_len: cx.u(part_len),
                    parts: cx.u(parts),
                    ..Default::default()
                };
                cx.spec(
                    KernelKey::new(KernelId::StridedCopy),
                    params,
                    vec![Bind::Value(src), Bind::Value(out)],
                    groups_for(invocations, KernelId::StridedCopy),
                    looped(shape.len() as u64, 0) + looped(part_len as u64, 0),
                )
            })
            .collect(),
        Op::Gather {
            outer,
            src_len,
            index_count,
            inner,
        } => {
            let (x, idx) = (cx.input(0), cx.input(1));
            let count = cx.numel(out);
            let params = GatherParams {
                outer: cx.u(*outer),
                src_len: cx.u(*src_len),
                index_count: cx.u(*index_count),
                inner: cx.u(*inner),
                src_offset: cx.off(x),
                index_offset: cx.off(idx),
                dst_offset: cx.off(out),
                count: cx.u(count),
            };
            vec![cx.spec(
                KernelKey::new(KernelId::Gather),
                params,
                vec![Bind::Value(x), Bind::Value(idx), Bind::Value(out)],
                groups_for(count, KernelId::Gather),
                0,
            )]
        }
        other => misrouted("layout", other),
    }
}
