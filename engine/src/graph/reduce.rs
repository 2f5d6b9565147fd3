//! Reductions along one dimension: sum, mean, max, min, argmax (`kernels/reduce.rs`,
//! `shaders/reduce.wgsl`).

use super::{Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Reductions along one dimension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    /// Sum.
    Sum,
    /// Arithmetic mean.
    Mean,
    /// Maximum (NaN propagates).
    Max,
    /// Minimum (NaN propagates).
    Min,
}

impl Graph {
    /// Reduces along `dim` (sum, mean, max, min).
    ///
    /// # Shapes
    /// `(.., D, ..)` → `(.., 1, ..)` if `keepdim`, else the dim is removed (a rank-1 input
    /// reduces to shape `(1,)`).
    pub fn reduce(&mut self, op: ReduceOp, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        let name = format!("{op:?}").to_lowercase();
        self.require_f32(&name, "x", x)?;
        let (outer, len, inner, out) = self.reduce_layout(&name, x, dim, keepdim)?;
        let mut inputs = vec![x];
        // Past one invocation's bound the dimension is reduced in chunks, then over them.
        if len > crate::bounds::REDUCE_CHUNK {
            let chunks = len.div_ceil(crate::bounds::REDUCE_CHUNK);
            inputs.push(self.push_node(
                "reduce_chunks",
                Op::Scratch,
                vec![],
                vec![outer, chunks, inner],
                DType::F32,
            )?);
        }
        self.push_node(&name, Op::Reduce { op, outer, len, inner }, inputs, out, DType::F32)
    }

    /// Mean along `dim`.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn mean(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.reduce(ReduceOp::Mean, x, dim, keepdim)
    }

    /// Max along `dim`.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn max(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.reduce(ReduceOp::Max, x, dim, keepdim)
    }

    /// Index of the maximum along `dim` (first one on ties), as i32.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn argmax(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.require_f32("argmax", "x", x)?;
        let (outer, len, inner, out) = self.reduce_layout("argmax", x, dim, keepdim)?;
        let mut inputs = vec![x];
        if len > crate::bounds::REDUCE_CHUNK {
            let partial = vec![outer, len.div_ceil(crate::bounds::REDUCE_CHUNK), inner];
            inputs.push(self.push_node("argmax_values", Op::Scratch, vec![], partial.clone(), DType::F32)?);
            inputs.push(self.push_node("argmax_indices", Op::Scratch, vec![], partial, DType::I32)?);
        }
        self.push_node("argmax", Op::Argmax { outer, len, inner }, inputs, out, DType::I32)
    }

    fn reduce_layout(
        &self,
        op: &str,
        x: Value,
        dim: isize,
        keepdim: bool,
    ) -> Result<(usize, usize, usize, Vec<usize>), GraphError> {
        let dims = self.check(x)?.shape.dims().to_vec();
        let d = self.resolve_dim(op, dim, dims.len())?;
        let outer = dims[..d].iter().product();
        let inner = dims[d + 1..].iter().product();
        let mut out = dims.clone();
        if keepdim {
            out[d] = 1;
        } else {
            out.remove(d);
            if out.is_empty() {
                out.push(1);
            }
        }
        Ok((outer, dims[d], inner, out))
    }
}
