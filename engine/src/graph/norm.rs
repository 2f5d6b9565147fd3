//! Normalisation: softmax (scaled, masked) and layer norm over the last dimension
//! (`kernels/norm.rs`, `shaders/norm_*.wgsl`).

use super::{broadcast, dims_string, Graph, GraphError, MaskLayout, Op, Value};
use crate::tensor::DType;

impl Graph {
    /// Softmax over the last dimension (max-subtracted: stable for large logits).
    ///
    /// # Shapes
    /// Output shape equals input shape.
    pub fn softmax(&mut self, x: Value) -> Result<Value, GraphError> {
        self.softmax_scaled(x, 1.0, None)
    }

    /// `softmax(scale · x + mask)` over the last dimension; `mask` broadcasts against `x`
    /// (at most 4-D after broadcasting, last dimension of size 1 or full).
    ///
    /// # Shapes
    /// `x (..., L)` (rank ≤ 4 with a mask) → same shape; `mask` broadcasts to `x`.
    pub fn softmax_scaled(&mut self, x: Value, scale: f32, mask: Option<Value>) -> Result<Value, GraphError> {
        self.require_f32("softmax", "x", x)?;
        let dims = self.shape(x).to_vec();
        let len = *dims.last().unwrap_or(&1);
        let rows = dims.iter().product::<usize>() / len;
        let mask_layout = self.mask_layout("softmax", &dims, mask)?;
        let mut inputs = vec![x];
        inputs.extend(mask);
        self.push_node(
            "softmax",
            Op::Softmax {
                rows,
                len,
                scale,
                mask: mask_layout,
            },
            inputs,
            dims,
            DType::F32,
        )
    }

    /// How an additive mask broadcasts over logits of shape `dims` (rank ≤ 4, viewed as
    /// (i0, i1, i2, column)).
    pub(super) fn mask_layout(
        &self,
        op: &str,
        dims: &[usize],
        mask: Option<Value>,
    ) -> Result<Option<MaskLayout>, GraphError> {
        let Some(mv) = mask else { return Ok(None) };
        self.require_f32(op, "mask", mv)?;
        let sm = self.shape(mv).to_vec();
        let strides = match broadcast(dims, &sm) {
            Some((o, _, ms)) if o == dims && dims.len() <= 4 => ms,
            _ => {
                return Err(self.shape_err(
                    op,
                    "mask",
                    format!("broadcastable to {dims:?} (rank ≤ 4)"),
                    dims_string(&sm),
                ))
            }
        };
        let mut pd = vec![1; 4 - dims.len()];
        pd.extend_from_slice(dims);
        let mut ps = vec![0; 4 - strides.len()];
        ps.extend_from_slice(&strides);
        Ok(Some(MaskLayout {
            value: mv,
            dim1: pd[1],
            dim2: pd[2],
            strides: [ps[0], ps[1], ps[2]],
            col_stride: ps[3],
        }))
    }

    /// LayerNorm over the last dimension (biased variance, like PyTorch).
    ///
    /// # Shapes
    /// `x (..., C)`, `weight (C,)`, `bias (C,)` → `(..., C)`.
    pub fn layer_norm(
        &mut self,
        x: Value,
        weight: Option<Value>,
        bias: Option<Value>,
        eps: f32,
    ) -> Result<Value, GraphError> {
        self.require_f32("layer_norm", "x", x)?;
        self.require_eps("layer_norm", eps)?;
        let dims = self.shape(x).to_vec();
        let len = *dims.last().unwrap_or(&1);
        let rows = dims.iter().product::<usize>() / len;
        let mut inputs = vec![x];
        let affine = match (weight, bias) {
            (Some(w), Some(b)) => {
                for (what, v) in [("weight", w), ("bias", b)] {
                    let s = self.check(v)?.shape.dims().to_vec();
                    if s != [len] {
                        return Err(self.shape_err("layer_norm", what, format!("[{len}]"), dims_string(&s)));
                    }
                }
                inputs.extend([w, b]);
                Some((w, b))
            }
            (None, None) => None,
            _ => {
                return Err(self.shape_err(
                    "layer_norm",
                    "affine parameters",
                    "both weight and bias, or neither",
                    "only one",
                ))
            }
        };
        self.push_node(
            "layer_norm",
            Op::LayerNorm { rows, len, eps, affine },
            inputs,
            dims,
            DType::F32,
        )
    }
}
