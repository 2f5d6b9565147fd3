//! Views and data movement: reshape, permute, transpose, expand, narrow, concat,
//! index_select (`kernels/layout.rs`, `shaders/layout_*.wgsl`).

use super::{broadcast, dims_string, CopyPiece, Graph, GraphError, Op, Value, ValueKind};
use crate::tensor::{DType, Shape};

impl Graph {
    /// Reshape (a view: no kernel, no copy). One dimension may be `-1` (inferred).
    ///
    /// # Shapes
    /// The element count is unchanged.
    pub fn reshape(&mut self, x: Value, dims: &[isize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let numel = info.shape.numel();
        let known: usize = dims.iter().filter(|&&d| d >= 0).map(|&d| d as usize).product();
        let holes = dims.iter().filter(|&&d| d < 0).count();
        let mut out: Vec<usize> = Vec::with_capacity(dims.len());
        for &d in dims {
            if d >= 0 {
                out.push(d as usize);
            } else if holes == 1 && known > 0 && numel % known == 0 {
                out.push(numel / known);
            } else {
                return Err(self.shape_err(
                    "reshape",
                    "target shape",
                    format!("{numel} elements"),
                    format!("{dims:?}"),
                ));
            }
        }
        if out.iter().product::<usize>() != numel {
            return Err(self.shape_err(
                "reshape",
                "element count",
                dims_string(info.shape.dims()),
                format!("{out:?}"),
            ));
        }
        let shape = self.new_shape("reshape", out)?;
        let (base, offset) = self.storage_of(x);
        let name = self.node_name("reshape");
        Ok(self.push_value(shape, info.dtype, ValueKind::View { base, offset }, name))
    }

    /// Permutes dimensions (`torch.permute`), materialised contiguously.
    ///
    /// # Shapes
    /// `dims` is a permutation of `0..rank`; output dim `i` is input dim `dims[i]`.
    pub fn permute(&mut self, x: Value, dims: &[usize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let rank = info.shape.rank();
        let mut seen = vec![false; rank];
        if dims.len() != rank || dims.iter().any(|&d| d >= rank || std::mem::replace(&mut seen[d], true)) {
            return Err(self.shape_err(
                "permute",
                "permutation",
                format!("a permutation of 0..{rank}"),
                format!("{dims:?}"),
            ));
        }
        let in_strides = info.shape.strides();
        let out_dims: Vec<usize> = dims.iter().map(|&d| info.shape.dims()[d]).collect();
        let src_strides: Vec<usize> = dims.iter().map(|&d| in_strides[d]).collect();
        let dst_strides = Shape::from_vec_unchecked(out_dims.clone()).strides();
        let piece = CopyPiece {
            input: 0,
            shape: out_dims.clone(),
            src_offset: 0,
            src_strides,
            dst_offset: 0,
            dst_strides,
        };
        self.push_node(
            "permute",
            Op::Copy { pieces: vec![piece] },
            vec![x],
            out_dims,
            info.dtype,
        )
    }

    /// Swaps two dimensions (`torch.transpose`), materialised contiguously.
    ///
    /// # Shapes
    /// Same as the input with `d0` and `d1` exchanged.
    pub fn transpose(&mut self, x: Value, d0: isize, d1: isize) -> Result<Value, GraphError> {
        let rank = self.check(x)?.shape.rank();
        let a = self.resolve_dim("transpose", d0, rank)?;
        let b = self.resolve_dim("transpose", d1, rank)?;
        let mut perm: Vec<usize> = (0..rank).collect();
        perm.swap(a, b);
        self.permute(x, &perm)
    }

    /// `torch.expand` materialised: size-1 dimensions repeated to `dims` (leading dims may be
    /// added).
    ///
    /// # Shapes
    /// `x` must broadcast to `dims`.
    pub fn expand(&mut self, x: Value, dims: &[usize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        match broadcast(info.shape.dims(), dims) {
            Some((out, src_strides, _)) if out == dims => {
                let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
                let piece = CopyPiece {
                    input: 0,
                    shape: out.clone(),
                    src_offset: 0,
                    src_strides,
                    dst_offset: 0,
                    dst_strides,
                };
                self.push_node("expand", Op::Copy { pieces: vec![piece] }, vec![x], out, info.dtype)
            }
            _ => Err(self.shape_err(
                "expand",
                "target",
                format!("a shape {:?} broadcasts to", info.shape.dims()),
                dims_string(dims),
            )),
        }
    }

    /// `torch.narrow`: `length` entries of `dim` starting at `start`. A view when the result is
    /// contiguous (every dim before `dim` has size 1), otherwise a copy.
    ///
    /// # Shapes
    /// Input `(.., D, ..)` → `(.., length, ..)` with `start + length ≤ D`.
    pub fn narrow(&mut self, x: Value, dim: isize, start: usize, length: usize) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let dims = info.shape.dims().to_vec();
        let d = self.resolve_dim("narrow", dim, dims.len())?;
        if length == 0 || start + length > dims[d] {
            return Err(self.shape_err(
                "narrow",
                &format!("range {start}..{} of dim {d}", start + length),
                format!("within 0..{}", dims[d]),
                dims_string(&dims),
            ));
        }
        let strides = info.shape.strides();
        let mut out = dims.clone();
        out[d] = length;
        let offset = start * strides[d];
        if dims[..d].iter().all(|&s| s == 1) {
            let shape = self.new_shape("narrow", out)?;
            let (base, base_off) = self.storage_of(x);
            let name = self.node_name("narrow");
            return Ok(self.push_value(
                shape,
                info.dtype,
                ValueKind::View {
                    base,
                    offset: base_off + offset,
                },
                name,
            ));
        }
        let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
        let piece = CopyPiece {
            input: 0,
            shape: out.clone(),
            src_offset: offset,
            src_strides: strides,
            dst_offset: 0,
            dst_strides,
        };
        self.push_node("narrow", Op::Copy { pieces: vec![piece] }, vec![x], out, info.dtype)
    }

    /// Concatenates along `dim` (`torch.cat`).
    ///
    /// # Shapes
    /// All inputs share every dimension but `dim`; the output's `dim` is their sum.
    pub fn concat(&mut self, xs: &[Value], dim: isize) -> Result<Value, GraphError> {
        let Some(&first) = xs.first() else {
            return Err(self.shape_err("concat", "inputs", "at least one", "none"));
        };
        let info = self.check(first)?.clone();
        let rank = info.shape.rank();
        let d = self.resolve_dim("concat", dim, rank)?;
        let mut total = 0;
        for &x in xs {
            let s = self.check(x)?.shape.dims().to_vec();
            let ok = s.len() == rank && (0..rank).all(|i| i == d || s[i] == info.shape.dims()[i]);
            if !ok || self.dtype(x) != info.dtype {
                return Err(self.shape_err(
                    "concat",
                    &format!("operand along dim {d}"),
                    dims_string(info.shape.dims()),
                    dims_string(&s),
                ));
            }
            total += s[d];
        }
        let mut out = info.shape.dims().to_vec();
        out[d] = total;
        let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
        let mut pieces = Vec::new();
        let mut at = 0;
        for (i, &x) in xs.iter().enumerate() {
            let s = self.shape(x).to_vec();
            let src_strides = Shape::from_vec_unchecked(s.clone()).strides();
            pieces.push(CopyPiece {
                input: i,
                shape: s.clone(),
                src_offset: 0,
                src_strides,
                dst_offset: at * dst_strides[d],
                dst_strides: dst_strides.clone(),
            });
            at += s[d];
        }
        self.push_node("concat", Op::Copy { pieces }, xs.to_vec(), out, info.dtype)
    }

    /// `torch.index_select`: picks entries of `dim` by an i32 index vector. Indices outside
    /// `[0, D)` yield zeros (PyTorch raises; a shader cannot).
    ///
    /// # Shapes
    /// `x (.., D, ..)`, `index (K,)` → `(.., K, ..)`.
    pub fn index_select(&mut self, x: Value, dim: isize, index: Value) -> Result<Value, GraphError> {
        self.require_f32("index_select", "x", x)?;
        let dims = self.check(x)?.shape.dims().to_vec();
        let idx = self.check(index)?.clone();
        if idx.dtype != DType::I32 {
            return Err(GraphError::DType {
                node: self.node_name("index_select"),
                operand: "index".into(),
                expected: DType::I32,
                found: idx.dtype,
            });
        }
        if idx.shape.rank() != 1 {
            return Err(self.shape_err("index_select", "index", "a 1-D tensor", dims_string(idx.shape.dims())));
        }
        let d = self.resolve_dim("index_select", dim, dims.len())?;
        let count = idx.shape.dims()[0];
        let outer = dims[..d].iter().product();
        let inner = dims[d + 1..].iter().product();
        let mut out = dims.clone();
        out[d] = count;
        self.push_node(
            "index_select",
            Op::Gather {
                outer,
                src_len: dims[d],
                index_count: count,
                inner,
            },
            vec![x, index],
            out,
            DType::F32,
        )
    }
}
