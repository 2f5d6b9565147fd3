//! Scaled-dot-product attention: two passes (scores matmul, masked softmax, value matmul)
//! or the fused online-softmax kernel (`kernels/attention.rs`, `shaders/attention.wgsl`).

use super::{Graph, GraphError, Op, Value};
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
pub const FLASH_ATTENTION_THRESHOLD_BYTES: usize = 32 << 20;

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
