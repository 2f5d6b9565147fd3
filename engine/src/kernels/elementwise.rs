//! Elementwise kernels (`shaders/elementwise.wgsl`): constants, activations and broadcasting
//! binary ops.

use super::{
    collapse, groups_for, lanes, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering,
    ParamBlock, U_RR_W,
};
use crate::bounds::looped;
use crate::graph::Op;

params! {
    /// `unary` and `binary`: shapes and strides of the broadcast (binary only).
    ElementwiseParams {
        shape: [u32; 8],
        a_strides: [u32; 8],
        b_strides: [u32; 8],
        rank: u32,
        count: u32,
        a_offset: u32,
        b_offset: u32,
        out_offset: u32,
        param: f32,
        row_tiles: u32,
        _pad1: u32,
    }
}

const fn kernel(entry: &'static str) -> Kernel {
    Kernel {
        file: "elementwise.wgsl",
        entry,
        bindings: U_RR_W,
        params: ElementwiseParams::layout,
    }
}
pub(super) static FILL: Kernel = kernel("fill");
pub(super) static UNARY: Kernel = kernel("unary");
pub(super) static BINARY: Kernel = kernel("binary");
pub(super) static BINARY_ROWS: Kernel = kernel("binary_rows");

/// Rows of at least this many elements (the collapsed shape's last dimension) run
/// `binary_rows`; shorter ones keep `binary`'s per-element index loop (a 64-lane workgroup
/// per row would mostly idle).
const BINARY_ROWS_MIN: usize = 32;

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let out = cx.out();
    let count = cx.numel(out);
    match op {
        Op::Fill { value } => {
            let params = ElementwiseParams {
                count: cx.u(count),
                out_offset: cx.off(out),
                param: *value,
                ..Default::default()
            };
            vec![cx.spec(
                KernelKey::new(KernelId::Fill),
                params,
                vec![Bind::Dummy, Bind::Dummy, Bind::Value(out)],
                groups_for(count, KernelId::Fill),
                0,
            )]
        }
        Op::Unary { act } => {
            let (code, param) = act.code();
            let x = cx.input(0);
            let params = ElementwiseParams {
                count: cx.u(count),
                a_offset: cx.off(x),
                out_offset: cx.off(out),
                param,
                ..Default::default()
            };
            vec![cx.spec(
                KernelKey::new(KernelId::Unary).with("OP", code),
                params,
                vec![Bind::Value(x), Bind::Dummy, Bind::Value(out)],
                groups_for(count, KernelId::Unary),
                0,
            )]
        }
        Op::Binary {
            op,
            shape,
            a_strides,
            b_strides,
            contiguous,
        } => {
            let (a, b) = (cx.input(0), cx.input(1));
            let (shape, a_strides, b_strides) = collapse(shape, a_strides, b_strides);
            let inner = *shape.last().unwrap_or(&1);
            // binary_rows: 4 elements per lane.
            let row_tiles = inner.div_ceil(4 * lanes(KernelId::BinaryRows));
            let params = ElementwiseParams {
                shape: cx.dims8(&shape),
                a_strides: cx.dims8(&a_strides),
                b_strides: cx.dims8(&b_strides),
                rank: cx.u(shape.len()),
                count: cx.u(count),
                a_offset: cx.off(a),
                b_offset: cx.off(b),
                out_offset: cx.off(out),
                row_tiles: cx.u(row_tiles),
                ..Default::default()
            };
            if !contiguous && inner >= BINARY_ROWS_MIN {
                return vec![cx.spec(
                    KernelKey::new(KernelId::BinaryRows)
                        .with("OP", *op as u32)
                        .with("RANK", shape.len() as u32),
                    params,
                    vec![Bind::Value(a), Bind::Value(b), Bind::Value(out)],
                    (count / inner * row_tiles) as u64,
                    looped(shape.len() as u64, 0) + looped(4, 0),
                )];
            }
            vec![cx.spec(
                KernelKey::new(KernelId::Binary)
                    .with("OP", *op as u32)
                    .with("CONTIGUOUS", *contiguous as u32),
                params,
                vec![Bind::Value(a), Bind::Value(b), Bind::Value(out)],
                groups_for(count, KernelId::Binary),
                looped(shape.len() as u64, 0),
            )]
        }
        other => misrouted("elementwise", other),
    }
}
