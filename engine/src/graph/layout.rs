//! Views and data movement: reshape, permute, transpose, expand, narrow, concat, pad,
//! index_select (`kernels/layout.rs`, `shaders/layout_*.wgsl`).

use super::{broadcast, dims_string, CopyPiece, Graph, GraphError, Op, Value, ValueKind};
use crate::tensor::{DType, Shape};

/// A build-time constant: a weight's values, or the name of a missing one.
pub(super) enum Constant {
    Data(Vec<f32>),
    Missing(String),
}

/// The offset of the element at linear offset `offset` of a `dims` tensor laid out with
/// `from` strides, in a layout with `to` strides.
fn restride(offset: usize, dims: &[usize], from: &[usize], to: &[usize]) -> usize {
    (0..dims.len())
        .map(|k| (offset / from[k].max(1)) % dims[k].max(1) * to[k])
        .sum()
}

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
    /// contiguous (every dim before `dim` has size 1), a new weight cut at build time when `x`
    /// is a weight, otherwise a copy.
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
        // A slice of a weight is cut once at build time.
        match self.constant_of(x) {
            Some(Constant::Data(data)) => {
                let inner: usize = dims[d + 1..].iter().product();
                let row = dims[d] * inner;
                let sliced = data
                    .chunks(row)
                    .flat_map(|r| r[start * inner..(start + length) * inner].iter().copied())
                    .collect();
                let name = self.values[x.0].name.clone();
                return self.weight(&name, &out, sliced);
            }
            Some(Constant::Missing(name)) => return self.weight_or_placeholder(&name, &out, None),
            None => {}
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
        let mut inputs = Vec::new();
        let mut at = 0;
        for &x in xs {
            let s = self.shape(x).to_vec();
            let base = at * dst_strides[d];
            if let Some((inner_pieces, inner_inputs)) = self.copy_pieces_of(x) {
                // A part that is itself a copy (a concat, a padded row, a permute) writes its
                // pieces straight into this output: its own node becomes dead unless
                // something else reads it, and a padded concat stays one copy.
                let inner_strides = Shape::from_vec_unchecked(s.clone()).strides();
                for p in inner_pieces {
                    pieces.push(CopyPiece {
                        input: inputs.len() + p.input,
                        dst_offset: base + restride(p.dst_offset, &s, &inner_strides, &dst_strides),
                        dst_strides: dst_strides.clone(),
                        ..p
                    });
                }
                inputs.extend(inner_inputs);
            } else {
                pieces.push(CopyPiece {
                    input: inputs.len(),
                    shape: s.clone(),
                    src_offset: 0,
                    src_strides: Shape::from_vec_unchecked(s.clone()).strides(),
                    dst_offset: base,
                    dst_strides: dst_strides.clone(),
                });
                inputs.push(x);
            }
            at += s[d];
        }
        self.push_node("concat", Op::Copy { pieces }, inputs, out, info.dtype)
    }

    /// The pieces and inputs of the copy node that produces `x`, when every piece writes in
    /// `x`'s own contiguous layout (so they can be re-aimed at a larger output).
    fn copy_pieces_of(&self, x: Value) -> Option<(Vec<CopyPiece>, Vec<Value>)> {
        let ValueKind::Node(id) = self.values[x.0].kind else {
            return None;
        };
        let node = &self.nodes[id];
        let Op::Copy { pieces } = &node.op else {
            return None;
        };
        let strides = self.values[x.0].shape.strides();
        pieces
            .iter()
            .all(|p| p.dst_strides == strides)
            .then(|| (pieces.clone(), node.inputs.clone()))
    }

    /// Pads `dim` with `before` and `after` entries of `value` (`torch.nn.functional.pad`,
    /// constant mode, one dimension). A weight is padded once at build time; anything else is
    /// one copy, merged into the copy that produced `x` when there is one (see
    /// [`Graph::concat`]).
    ///
    /// # Shapes
    /// `(.., D, ..)` → `(.., before + D + after, ..)`.
    pub fn pad(&mut self, x: Value, dim: isize, before: usize, after: usize, value: f32) -> Result<Value, GraphError> {
        self.require_f32("pad", "x", x)?;
        let dims = self.check(x)?.shape.dims().to_vec();
        let d = self.resolve_dim("pad", dim, dims.len())?;
        self.require_finite("pad", value)?;
        if before == 0 && after == 0 {
            return Ok(x);
        }
        let mut out = dims.clone();
        out[d] = dims[d].saturating_add(before).saturating_add(after);
        match self.constant_of(x) {
            Some(Constant::Data(data)) => {
                let inner: usize = dims[d + 1..].iter().product();
                let (row, padded_row) = (dims[d] * inner, out[d] * inner);
                let mut padded = Vec::with_capacity(data.len() / row.max(1) * padded_row);
                for r in data.chunks(row.max(1)) {
                    padded.resize(padded.len() + before * inner, value);
                    padded.extend_from_slice(r);
                    padded.resize(padded.len() + after * inner, value);
                }
                let name = self.values[x.0].name.clone();
                return self.weight(&name, &out, padded);
            }
            Some(Constant::Missing(name)) => return self.weight_or_placeholder(&name, &out, None),
            None => {}
        }
        // A reshape of a copy that keeps its rows (the same last dimension) pads the copy's
        // rows and reshapes back, so the padding merges into that copy.
        let (base, offset) = self.storage_of(x);
        let base_dims = self.values[base.0].shape.dims().to_vec();
        let whole = offset == 0 && base_dims.iter().product::<usize>() == dims.iter().product::<usize>();
        let rows_kept = base != x && whole && base_dims.last() == dims.last();
        if d + 1 == dims.len() && rows_kept && self.copy_pieces_of(base).is_some() {
            let padded = self.pad(base, -1, before, after, value)?;
            let target: Vec<isize> = out.iter().map(|&n| n as isize).collect();
            return self.reshape(padded, &target);
        }
        self.push_scope("pad");
        let padded = self.pad_by_copy(x, d, before, after, value);
        self.pop_scope();
        padded
    }

    fn pad_by_copy(
        &mut self,
        x: Value,
        d: usize,
        before: usize,
        after: usize,
        value: f32,
    ) -> Result<Value, GraphError> {
        let dims = self.shape(x).to_vec();
        let mut parts = Vec::with_capacity(3);
        for (n, is_x) in [(before, false), (0, true), (after, false)] {
            if is_x {
                parts.push(x);
            } else if n > 0 {
                let mut s = dims.clone();
                s[d] = n;
                parts.push(self.full(&s, value)?);
            }
        }
        self.concat(&parts, d as isize)
    }

    /// `x`'s data when it is a weight (or a view of one) known at build time.
    pub(super) fn constant_of(&self, x: Value) -> Option<Constant> {
        let info = &self.values[x.0];
        if info.dtype != DType::F32 {
            return None;
        }
        let (base, offset) = self.storage_of(x);
        match &self.values[base.0].kind {
            ValueKind::Weight(words) => {
                let words = words.get(offset..offset + info.shape.numel())?;
                Some(Constant::Data(words.iter().map(|&w| f32::from_bits(w)).collect()))
            }
            ValueKind::MissingWeight(name) => Some(Constant::Missing(name.clone())),
            _ => None,
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The copy nodes some output depends on (what the plan would schedule).
    fn live_copies(g: &Graph, out: Value) -> Vec<usize> {
        let mut stack = vec![out];
        let mut live = Vec::new();
        while let Some(v) = stack.pop() {
            let root = g.storage_of(v).0;
            if let ValueKind::Node(id) = g.values[root.0].kind {
                if matches!(g.nodes[id].op, Op::Copy { .. }) && !live.contains(&id) {
                    live.push(id);
                }
                stack.extend(g.nodes[id].inputs.iter().copied());
            }
        }
        live
    }

    #[test]
    fn padding_a_concat_or_its_reshape_is_one_copy() {
        let mut g = Graph::new();
        let a = g.input("a", &[2, 9, 3]).unwrap();
        let b = g.input("b", &[2, 9, 6]).unwrap();
        let cat = g.concat(&[a, b], -1).unwrap();
        let padded = g.pad(cat, -1, 0, 3, 0.0).unwrap();
        assert_eq!(g.shape(padded), [2, 9, 12]);
        assert_eq!(live_copies(&g, padded).len(), 1);
        let r = g.reshape(cat, &[2, 1, 9, 9]).unwrap();
        let padded = g.pad(r, -1, 0, 3, 0.0).unwrap();
        assert_eq!(g.shape(padded), [2, 1, 9, 12]);
        assert_eq!(live_copies(&g, padded).len(), 1);
        // A view of part of a concat is padded on its own (not through the concat).
        let part = g.narrow(r, 0, 0, 1).unwrap();
        let part = g.narrow(part, 2, 0, 4).unwrap();
        let padded = g.pad(part, -1, 0, 3, 0.0).unwrap();
        assert_eq!(g.shape(padded), [1, 1, 4, 12]);
        // Padding a plain input is one copy too; padding nothing is the value itself.
        let p = g.pad(a, 1, 1, 1, 2.0).unwrap();
        assert_eq!((g.shape(p), live_copies(&g, p).len()), (&[2, 11, 3][..], 1));
        assert_eq!(g.pad(a, 0, 0, 0, 0.0).unwrap(), a);
    }

    #[test]
    fn weights_are_cut_and_padded_at_build_time() {
        let mut g = Graph::new();
        let w = g.weight("w", &[2, 3], vec![1., 2., 3., 4., 5., 6.]).unwrap();
        let cut = g.narrow(w, 1, 1, 2).unwrap();
        let padded = g.pad(cut, 1, 1, 1, 0.0).unwrap();
        let ValueKind::Weight(words) = &g.values[padded.0].kind else {
            panic!("a padded weight is a weight");
        };
        let data: Vec<f32> = words.iter().map(|&w| f32::from_bits(w)).collect();
        assert_eq!(data, [0., 2., 3., 0., 0., 5., 6., 0.]);
        assert!(g.nodes.is_empty());
        // A missing weight stays missing, at its new shape.
        let m = g.weight_or_placeholder("m", &[2, 3], None).unwrap();
        let m = g.pad(m, 1, 0, 1, 0.0).unwrap();
        assert!(matches!(&g.values[m.0].kind, ValueKind::MissingWeight(n) if n == "m"));
        assert_eq!(g.shape(m), [2, 4]);
    }

    #[test]
    fn linear_pads_k_to_a_multiple_of_4_for_constant_weights() {
        let mut g = Graph::new();
        let x = g.input("x", &[5, 7]).unwrap();
        let w = g.weight("w", &[3, 7], vec![0.5; 21]).unwrap();
        let y = g.linear(x, w, None, crate::UnaryOp::None).unwrap();
        assert_eq!(g.shape(y), [5, 3]);
        let ValueKind::Node(id) = g.values[y.0].kind else {
            panic!()
        };
        assert!(matches!(g.nodes[id].op, Op::Matmul { k: 8, .. }));
        // A weight computed at run time is not padded (that would cost a copy per run).
        let wx = g.input("wx", &[3, 7]).unwrap();
        let y = g.linear(x, wx, None, crate::UnaryOp::None).unwrap();
        let ValueKind::Node(id) = g.values[y.0].kind else {
            panic!()
        };
        assert!(matches!(g.nodes[id].op, Op::Matmul { k: 7, .. }));
    }

    #[test]
    fn pad_refuses_a_non_finite_value() {
        let mut g = Graph::new();
        let a = g.input("a", &[2]).unwrap();
        assert!(matches!(g.pad(a, 0, 1, 0, f32::NAN), Err(GraphError::Value { what, .. }) if what == "value"));
        assert!(matches!(g.full(&[2], f32::INFINITY), Err(GraphError::Value { what, .. }) if what == "value"));
    }
}
