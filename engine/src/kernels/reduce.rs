//! Reductions along one dimension (`shaders/reduce.wgsl`): sum, mean, max, min and argmax, in
//! chunks of [`bounds::REDUCE_CHUNK`] where the dimension is longer.

use super::{
    groups_for, misrouted, params, Bind, BindingKind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_R_W,
};
use crate::bounds::{self, looped};
use crate::graph::{Op, ReduceOp, Value};

params! {
    /// `reduce`, `argmax`: `(outer, len, inner)` viewed in `chunks` of `chunk` along len.
    ReduceParams {
        outer: u32,
        len: u32,
        inner: u32,
        count: u32,
        src_offset: u32,
        dst_offset: u32,
        chunk: u32,
        chunks: u32,
        divisor: f32,
        index_offset: u32,
        _pad0: u32,
        _pad1: u32,
    }
}

pub(super) static REDUCE: Kernel = Kernel {
    file: "reduce.wgsl",
    entry: "reduce",
    bindings: U_R_W,
    params: ReduceParams::layout,
};
pub(super) static ARGMAX: Kernel = Kernel {
    file: "reduce.wgsl",
    entry: "argmax",
    bindings: &[
        (0, BindingKind::Uniform),
        (1, BindingKind::Read),
        (2, BindingKind::Write),
        (3, BindingKind::Write),
        (4, BindingKind::Read),
    ],
    params: ReduceParams::layout,
};

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    match op {
        Op::Reduce { op, outer, len, inner } => reduce(cx, Some(*op), *outer, *len, *inner),
        Op::Argmax { outer, len, inner } => reduce(cx, None, *outer, *len, *inner),
        other => misrouted("reduce", other),
    }
}

/// A reduction (`op`, or argmax for `None`) along `len`: one dispatch, or, where the builder
/// added chunk scratch, a dispatch over chunks of [`bounds::REDUCE_CHUNK`] and one over them.
fn reduce(cx: &Lowering, op: Option<ReduceOp>, outer: usize, len: usize, inner: usize) -> Vec<DispatchSpec> {
    let (x, out) = (cx.input(0), cx.out());
    let key = |op: Option<ReduceOp>, stage: u32| match op {
        Some(op) => KernelKey::new(KernelId::Reduce).with("OP", op as u32),
        None => KernelKey::new(KernelId::Argmax).with("STAGE", stage),
    };
    // One pass over `span` elements of `src` in chunks of `chunk`; a mean always divides by the
    // node's whole length (its chunk pass sums).
    let pass = |key: KernelKey, src: Value, span: usize, chunk: usize, dst_offset: u32, index_offset: u32, binds| {
        let chunks = span.div_ceil(chunk).max(1);
        let count = outer * chunks * inner;
        let params = ReduceParams {
            outer: cx.u(outer),
            len: cx.u(span),
            inner: cx.u(inner),
            count: cx.u(count),
            src_offset: cx.off(src),
            dst_offset,
            chunk: cx.u(chunk),
            chunks: cx.u(chunks),
            divisor: len as f32,
            index_offset,
            ..Default::default()
        };
        cx.spec(
            key,
            params,
            binds,
            groups_for(count, KernelId::Reduce),
            looped(chunk.min(span) as u64, 0),
        )
    };
    let Some(&partial) = cx.node.inputs.get(1) else {
        let binds = match op {
            Some(_) => vec![Bind::Value(x), Bind::Value(out)],
            None => vec![Bind::Value(x), Bind::Dummy, Bind::Value(out), Bind::Dummy],
        };
        return vec![pass(key(op, 0), x, len, len.max(1), cx.off(out), cx.off(out), binds)];
    };
    let chunk = bounds::REDUCE_CHUNK;
    let chunks = len.div_ceil(chunk);
    match op {
        Some(op) => {
            // The mean's chunks are sums; the second pass divides by the whole length.
            let first = if op == ReduceOp::Mean { ReduceOp::Sum } else { op };
            vec![
                pass(
                    key(Some(first), 0),
                    x,
                    len,
                    chunk,
                    cx.off(partial),
                    0,
                    vec![Bind::Value(x), Bind::Value(partial)],
                ),
                pass(
                    key(Some(op), 0),
                    partial,
                    chunks,
                    chunks,
                    cx.off(out),
                    0,
                    vec![Bind::Value(partial), Bind::Value(out)],
                ),
            ]
        }
        None => {
            let indices = cx.input(2);
            vec![
                pass(
                    key(None, 1),
                    x,
                    len,
                    chunk,
                    cx.off(partial),
                    cx.off(indices),
                    vec![Bind::Value(x), Bind::Value(partial), Bind::Value(indices), Bind::Dummy],
                ),
                pass(
                    key(None, 2),
                    partial,
                    chunks,
                    chunks,
                    cx.off(out),
                    cx.off(indices),
                    vec![
                        Bind::Value(partial),
                        Bind::Dummy,
                        Bind::Value(out),
                        Bind::Value(indices),
                    ],
                ),
            ]
        }
    }
}
