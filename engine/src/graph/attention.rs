//! Scaled-dot-product attention: two passes (scores matmul, masked softmax, value matmul)
//! or the fused online-softmax kernel (`kernels/attention.rs`, `shaders/attention.wgsl`).

use super::{Graph, GraphError, MatOperand, Op, Value};
use crate::tensor::DType;

/// Which implementation [`Graph::scaled_dot_product_attention`] uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AttentionKernel {
    /// Two-pass while the score blocks of all heads take at most
    /// [`FLASH_ATTENTION_THRESHOLD_BYTES`], the fused online-softmax kernel beyond, and for
    /// at most [`FLASH_ATTENTION_MAX_KEYS_SHORT`] keys.
    #[default]
    Auto,
    /// Scores matmul, masked softmax, value matmul: fastest for short sequences (it uses the
    /// tuned matmul), materialises one (Nq × Nk) score block per head.
    TwoPass,
    /// Fused online-softmax kernel: no score matrix in memory at all.
    Flash,
}

/// Score bytes (B·H·Nq·Nk·4) above which [`AttentionKernel::Auto`] switches to the fused kernel.
/// Half of the 128 MiB binding every adapter grants, so the score block always fits one
/// binding; up to it the two passes on the tuned matmul are far faster on lavapipe (DTTDNet's
/// 4 heads × 2000² scores, 64 MB: 0.38 s per encoder layer with its FFN against 2.1 s for the
/// fused attention alone; benches/RESULTS.md).
pub const FLASH_ATTENTION_THRESHOLD_BYTES: usize = 64 << 20;

/// Up to this many keys [`AttentionKernel::Auto`] also uses the fused kernel: one dispatch
/// beats three when there is almost nothing to reduce (cross-attention to one LiDAR token:
/// 1.2 ms against 1.8 ms on lavapipe for 8 heads × 192 queries).
pub const FLASH_ATTENTION_MAX_KEYS_SHORT: usize = 2;

/// Largest head dimension the fused attention kernel holds in registers.
pub const FLASH_ATTENTION_MAX_HEAD_DIM: usize = 256;

impl Graph {
    /// `F.scaled_dot_product_attention(q, k, v, attn_mask)`: `softmax(q kᵀ · scale + mask) v`.
    /// `scale` defaults to `1/√d`. `mask` is additive (use `-inf` to exclude) and broadcasts
    /// to `(B, H, Nq, Nk)`.
    ///
    /// Runs as two passes (scores matmul, masked softmax, value matmul): one (Nq × Nk) score
    /// block per head is materialised at a time.
    ///
    /// # Shapes
    /// `q (B, H, Nq, d)`, `k (B, H, Nk, d)`, `v (B, H, Nk, dv)` → `(B, H, Nq, dv)`; any
    /// leading batch dims that broadcast, `Nq ≠ Nk` and `Nk = 1` allowed.
    pub fn scaled_dot_product_attention(
        &mut self,
        q: Value,
        k: Value,
        v: Value,
        mask: Option<Value>,
        scale: Option<f32>,
    ) -> Result<Value, GraphError> {
        let sq = self.check(q)?.shape.dims().to_vec();
        let sk = self.check(k)?.shape.dims().to_vec();
        let sv = self.check(v)?.shape.dims().to_vec();
        if sq.len() < 2 || sk.len() != sq.len() || sv.len() != sq.len() || sk[sk.len() - 2] != sv[sv.len() - 2] {
            return Err(self.shape_err(
                "attention",
                "q, k, v",
                "q (.., Nq, d), k (.., Nk, d), v (.., Nk, dv)",
                format!("{sq:?}, {sk:?}, {sv:?}"),
            ));
        }
        let d = *sq.last().unwrap_or(&1);
        let scale = scale.unwrap_or(1.0 / (d as f32).sqrt());
        let rank = sq.len();
        let (nq, nk, dv) = (sq[rank - 2], sk[rank - 2], sv[rank - 1]);
        let batch = &sq[..rank - 2];
        let same_batch = sk[..rank - 2] == *batch && sv[..rank - 2] == *batch;
        let score_bytes = batch.iter().product::<usize>() * nq * nk * 4;
        let fits = d <= FLASH_ATTENTION_MAX_HEAD_DIM && dv <= FLASH_ATTENTION_MAX_HEAD_DIM && sk[rank - 1] == d;
        let flash = same_batch
            && fits
            && match self.attention_kernel {
                AttentionKernel::Flash => true,
                AttentionKernel::TwoPass => false,
                AttentionKernel::Auto => {
                    nk <= FLASH_ATTENTION_MAX_KEYS_SHORT || score_bytes > FLASH_ATTENTION_THRESHOLD_BYTES
                }
            };
        if flash {
            let mut logits = batch.to_vec();
            logits.extend_from_slice(&[nq, nk]);
            let mask_layout = self.mask_layout("attention", &logits, mask)?;
            for (what, v) in [("q", q), ("k", k), ("v", v)] {
                self.require_f32("attention", what, v)?;
            }
            let rows = batch.iter().product::<usize>() * nq;
            let mut out = batch.to_vec();
            out.extend_from_slice(&[nq, dv]);
            let mut inputs = vec![q, k, v];
            inputs.extend(mask);
            // Keys past one dispatch's bound carry (running max, sum) per row between dispatches.
            if nk > crate::bounds::flash_keys_per_dispatch(d, dv) {
                inputs.push(self.push_node("attention_state", Op::Scratch, vec![], vec![rows, 2], DType::F32)?);
            }
            let op = Op::FlashAttention {
                rows,
                nq,
                nk,
                head_dim: d,
                value_dim: dv,
                scale,
                mask: mask_layout,
            };
            return self.push_node("attention", op, inputs, out, DType::F32);
        }
        self.scoped("attention", |g| {
            let scores = g.matmul_transposed(q, k, 1.0)?;
            let probs = g.softmax_scaled(scores, scale, mask)?;
            g.matmul(probs, v)
        })
    }
}

impl Graph {
    /// Multi-head attention of many short sequences straight from a fused q/k/v projection,
    /// the heads merged in the output: `qkv (N, T, 3·H·d)` holds q, k, v as `(3, H, d)` per
    /// token (torchvision's MaxViT and timm's `to_qkv` / `qkv` output); per sequence and head
    /// `softmax(scale · q kᵀ + bias[h]) v`, written as `(N, T, H·d)`. `bias` is `(H, T, T)` or
    /// `(1, H, T, T)` (MaxViT's relative-position bias), shared by every sequence.
    ///
    /// Runs as the two passes of [`Graph::scaled_dot_product_attention`] with q, k and v read
    /// in place from `qkv` (the matmuls' row and batch strides) and the value product written
    /// with the heads merged: one dispatch each for the scores, the softmax and the values
    /// over all sequences and heads (MaxViT's thousands of 49-token windows), and none of the
    /// four permutes (q, k, v split out, heads merged) the generic path copies. Under
    /// [`AttentionKernel::Flash`], or when the scores would pass
    /// [`FLASH_ATTENTION_THRESHOLD_BYTES`], it takes the permutes and
    /// [`Graph::scaled_dot_product_attention`].
    ///
    /// # Shapes
    /// `qkv (N, T, 3·H·d)`, `bias (H, T, T)` or `(1, H, T, T)` → `(N, T, H·d)`.
    pub fn packed_attention(
        &mut self,
        qkv: Value,
        heads: usize,
        bias: Option<Value>,
        scale: f32,
    ) -> Result<Value, GraphError> {
        let op = "packed_attention";
        self.require_f32(op, "qkv", qkv)?;
        let s = self.check(qkv)?.shape.dims().to_vec();
        if s.len() != 3 || heads == 0 || s[2] % (3 * heads) != 0 {
            return Err(self.shape_err(op, "qkv", format!("(N, T, 3 · {heads} · d)"), super::dims_string(&s)));
        }
        let (n, t, d) = (s[0], s[1], s[2] / (3 * heads));
        let mask = match bias {
            Some(b) => {
                self.require_f32(op, "bias", b)?;
                let sb = self.check(b)?.shape.dims().to_vec();
                if sb != [heads, t, t] && sb != [1, heads, t, t] {
                    return Err(self.shape_err(
                        op,
                        "bias",
                        format!("({heads}, {t}, {t}) or (1, {heads}, {t}, {t})"),
                        super::dims_string(&sb),
                    ));
                }
                Some(self.reshape(b, &[1, heads as isize, t as isize, t as isize])?)
            }
            None => None,
        };
        let score_bytes = n * heads * t * t * 4;
        if self.attention_kernel == AttentionKernel::Flash || score_bytes > FLASH_ATTENTION_THRESHOLD_BYTES {
            return self.scoped(op, |g| {
                let qkv = g.reshape(qkv, &[n as isize, t as isize, 3, heads as isize, d as isize])?;
                let qkv = g.permute(qkv, &[2, 0, 3, 1, 4])?;
                let dims = [n as isize, heads as isize, t as isize, d as isize];
                let mut parts = [qkv; 3];
                for (i, part) in parts.iter_mut().enumerate() {
                    let p = g.narrow(qkv, 0, i, 1)?;
                    *part = g.reshape(p, &dims)?;
                }
                let o = g.scaled_dot_product_attention(parts[0], parts[1], parts[2], mask, Some(scale))?;
                let o = g.permute(o, &[0, 2, 1, 3])?;
                g.reshape(o, &[n as isize, t as isize, (heads * d) as isize])
            });
        }
        let c = heads * d;
        let (_, base) = self.storage_of(qkv);
        // q, k or v of (sequence i0, head i1) in place: rows 3C apart, sequences T rows.
        let part = |which: usize| MatOperand {
            value: qkv,
            offset: base + which * c,
            ld: 3 * c,
            stride0: t * 3 * c,
            stride1: d,
        };
        let matmul =
            |a: MatOperand, b: MatOperand, k: usize, c_ld: usize, c_strides: (usize, usize), trans_b| Op::Matmul {
                m: t,
                n: if trans_b { t } else { d },
                k,
                batch0: n,
                batch1: heads,
                a,
                b,
                c_ld,
                c_stride0: c_strides.0,
                c_stride1: c_strides.1,
                trans_b,
                alpha: 1.0,
                act: super::UnaryOp::None,
                bias: None,
                bias_rows: false,
            };
        self.scoped(op, |g| {
            let scores_op = matmul(part(0), part(1), d, t, (heads * t * t, t * t), true);
            let scores = g.push_node("matmul_nt", scores_op, vec![qkv], vec![n, heads, t, t], DType::F32)?;
            let probs = g.softmax_scaled(scores, scale, mask)?;
            let (_, p) = g.storage_of(probs);
            let probs_operand = MatOperand {
                value: probs,
                offset: p,
                ld: t,
                stride0: heads * t * t,
                stride1: t * t,
            };
            // (N, T, H, d): the heads merged as they are written.
            let out_op = matmul(probs_operand, part(2), t, c, (t * c, d), false);
            g.push_node("matmul", out_op, vec![probs, qkv], vec![n, t, c], DType::F32)
        })
    }
}
