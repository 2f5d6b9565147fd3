//! Matrix products: matmul (batched, broadcast batch dims), matmul with a transposed B, and
//! linear with a fused bias and activation (`kernels/linalg.rs`, `shaders/linalg_*.wgsl`).

use super::{broadcast, dims_string, Graph, GraphError, MatOperand, Op, UnaryOp, Value};
use crate::tensor::{DType, Shape};

/// The row width [`Graph::linear`] gives `x (.., k)` when its weight is a build-time constant:
/// `k` rounded up to a multiple of 4 for the vector kernels when `k > 4` (shorter rows gain
/// nothing), else `k`. For memory budgets of models whose rows are large.
pub fn linear_row_width(k: usize) -> usize {
    if k > 4 {
        k.next_multiple_of(4)
    } else {
        k
    }
}

impl Graph {
    /// `torch.matmul` for operands of rank ≥ 2 with broadcast batch dimensions.
    ///
    /// # Shapes
    /// `a (..., M, K)`, `b (..., K, N)` → `(broadcast(...), M, N)`.
    pub fn matmul(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.matmul_general("matmul", a, b, false, 1.0)
    }

    /// `alpha · a · bᵀ` (attention scores): `a (..., M, K)`, `b (..., N, K)` → `(..., M, N)`.
    ///
    /// # Shapes
    /// Batch dimensions broadcast as in [`Graph::matmul`].
    pub fn matmul_transposed(&mut self, a: Value, b: Value, alpha: f32) -> Result<Value, GraphError> {
        self.matmul_general("matmul_nt", a, b, true, alpha)
    }

    fn matmul_general(&mut self, op: &str, a: Value, b: Value, trans_b: bool, alpha: f32) -> Result<Value, GraphError> {
        self.require_f32(op, "a", a)?;
        self.require_f32(op, "b", b)?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        if sa.len() < 2 || sb.len() < 2 {
            return Err(self.shape_err(op, "operand rank", "rank ≥ 2", format!("{sa:?} and {sb:?}")));
        }
        let (m, k) = (sa[sa.len() - 2], sa[sa.len() - 1]);
        let (kb, n) = if trans_b {
            (sb[sb.len() - 1], sb[sb.len() - 2])
        } else {
            (sb[sb.len() - 2], sb[sb.len() - 1])
        };
        if k != kb {
            return Err(self.shape_err(
                op,
                "inner dimensions",
                format!("{sa:?} and a matching K"),
                format!("{sb:?}"),
            ));
        }
        let (ba, bb) = (&sa[..sa.len() - 2], &sb[..sb.len() - 2]);
        let Some((batch, a_bs, b_bs)) = broadcast(ba, bb) else {
            return Err(self.shape_err(op, "batch broadcast", dims_string(ba), dims_string(bb)));
        };
        // Batch strides in elements: broadcast() gave strides over the batch shape in units of
        // batch items; scale by the matrix size.
        let a_mat = m * k;
        let b_mat = sb[sb.len() - 2] * sb[sb.len() - 1];
        let c_mat = m * n;
        let c_bs = Shape::from_vec_unchecked(batch.clone()).strides();
        let mut groups: Vec<(usize, usize, usize, usize)> = Vec::new(); // (size, a, b, c) strides
        for i in 0..batch.len() {
            if batch[i] == 1 {
                continue;
            }
            let g = (batch[i], a_bs[i] * a_mat, b_bs[i] * b_mat, c_bs[i] * c_mat);
            if let Some(last) = groups.last_mut() {
                if last.1 == g.1 * g.0 && last.2 == g.2 * g.0 && last.3 == g.3 * g.0 {
                    *last = (last.0 * g.0, g.1, g.2, g.3);
                    continue;
                }
            }
            groups.push(g);
        }
        if groups.len() > 2 {
            return Err(self.shape_err(
                op,
                "batch layout",
                "batch dims that collapse to at most two broadcast groups",
                format!("{sa:?} and {sb:?}"),
            ));
        }
        while groups.len() < 2 {
            groups.insert(0, (1, 0, 0, 0));
        }
        let (g0, g1) = (groups[0], groups[1]);
        let (_, oa) = self.storage_of(a);
        let (_, ob) = self.storage_of(b);
        let mut out = batch.clone();
        out.extend_from_slice(&[m, n]);
        let op_desc = Op::Matmul {
            m,
            n,
            k,
            batch0: g0.0,
            batch1: g1.0,
            a: MatOperand {
                value: a,
                offset: oa,
                ld: k,
                stride0: g0.1,
                stride1: g1.1,
            },
            b: MatOperand {
                value: b,
                offset: ob,
                ld: sb[sb.len() - 1],
                stride0: g0.2,
                stride1: g1.2,
            },
            c_ld: n,
            c_stride0: g0.3,
            c_stride1: g1.3,
            trans_b,
            alpha,
            act: UnaryOp::None,
            bias: None,
            bias_rows: false,
        };
        self.push_node(op, op_desc, vec![a, b], out, DType::F32)
    }

    /// `nn.Linear`: `x · Wᵀ + b`, then an optional fused activation.
    ///
    /// # Shapes
    /// `x (..., K)`, `weight (N, K)`, `bias (N,)` → `(..., N)`.
    pub fn linear(&mut self, x: Value, weight: Value, bias: Option<Value>, act: UnaryOp) -> Result<Value, GraphError> {
        self.require_f32("linear", "x", x)?;
        self.require_f32("linear", "weight", weight)?;
        let (sx, sw) = (self.shape(x).to_vec(), self.shape(weight).to_vec());
        let k = *sx.last().unwrap_or(&0);
        if sw.len() != 2 || sw[1] != k {
            return Err(self.shape_err("linear", "weight", format!("(N, {k})"), dims_string(&sw)));
        }
        // The tile kernels load rows as vec4s when K is a multiple of 4 (3 + C point rows and
        // SMPL's 217-wide blend rows are not): zero columns are appended to a constant weight
        // at build time and to x by a copy (merged into the copy that produced x, if any).
        // Short rows (K < 4) gain nothing from it.
        let pad = linear_row_width(k) - k;
        if pad > 0 && self.constant_of(weight).is_some() {
            let weight = self.pad(weight, 1, 0, pad, 0.0)?;
            let x = self.pad(x, -1, 0, pad, 0.0)?;
            return self.linear(x, weight, bias, act);
        }
        let n = sw[0];
        if let Some(bv) = bias {
            let sbias = self.check(bv)?.shape.dims().to_vec();
            if sbias != [n] {
                return Err(self.shape_err("linear", "bias", format!("[{n}]"), dims_string(&sbias)));
            }
        }
        let m = sx.iter().product::<usize>() / k;
        let (_, ox) = self.storage_of(x);
        let (_, ow) = self.storage_of(weight);
        let mut out = sx.clone();
        *out.last_mut().unwrap_or(&mut 0) = n;
        let mut inputs = vec![x, weight];
        inputs.extend(bias);
        let op = Op::Matmul {
            m,
            n,
            k,
            batch0: 1,
            batch1: 1,
            a: MatOperand {
                value: x,
                offset: ox,
                ld: k,
                stride0: 0,
                stride1: 0,
            },
            b: MatOperand {
                value: weight,
                offset: ow,
                ld: k,
                stride0: 0,
                stride1: 0,
            },
            c_ld: n,
            c_stride0: 0,
            c_stride1: 0,
            trans_b: true,
            alpha: 1.0,
            act,
            bias,
            bias_rows: false,
        };
        self.push_node("linear", op, inputs, out, DType::F32)
    }
}
