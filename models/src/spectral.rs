//! DTTDNet's `FilterLayer` (augcog/DTTD2 `model/model_utils.py`, after FMLP-Rec,
//! arXiv 2202.13556): a learnt filter along the point axis,
//! `LN(irfft(rfft(x, ortho) · W, n = N, ortho) + x)` with a TF-style LayerNorm (biased
//! variance, ε 1e-12).
//!
//! The engine has no FFT; the real DFT and its inverse are two matmuls with constant cos / sin
//! matrices built once when the graph is built (K = N/2 + 1 bins; 2K × N and N × 2K, 8 MB at
//! N = 1000): `[Re X; −Im X] = [C; S] x`, the complex product with `W = a + ib` per bin and
//! channel (`Re Z = a·Re X − b·Im X`, `Im Z = b·Re X + a·Im X`), and
//! `y = [C'  −S'] [Re Z; Im Z]` with the Hermitian weights `m_k` (1 for the DC bin and, for
//! even N, the Nyquist bin; 2 for the others). The inverse's sine column is exactly 0 at the
//! DC and Nyquist bins, which drops their imaginary parts as `irfft` does. Angles are reduced
//! `k·n mod N` in integers and evaluated in f64. Cost: 4·N·K·C multiply-adds per cloud (about
//! 0.5 GFLOP at N = 1000, C = 256), small beside the 2N-token encoder that follows.

use posefuse_engine::nn::WeightScope;
use posefuse_engine::{Graph, GraphError, Value};

/// TF-style LayerNorm ε of the filter (`LayerNorm(hidden_size, eps=1e-12)`).
const TF_LN_EPS: f32 = 1e-12;

/// The loaded filter.
pub struct FilterLayer {
    n: usize,
    re: Value,
    im: Value,
    ln_weight: Value,
    ln_bias: Value,
    forward_dft: Value,
    inverse_dft: Value,
}

impl FilterLayer {
    /// Loads `complex_weight (1, N/2 + 1, channels, 2)` and `LayerNorm.{weight,bias}` of the
    /// module `w` is at, and builds the DFT matrices for `n` points.
    pub fn load(mut w: WeightScope, n: usize, channels: usize) -> Result<Self, GraphError> {
        let k = n / 2 + 1;
        let (re, im) = match w.read("complex_weight", &[1, k, channels, 2]) {
            Some(data) => {
                let (re, im): (Vec<f32>, Vec<f32>) = data.chunks(2).map(|p| (p[0], p[1])).unzip();
                (Some(re), Some(im))
            }
            None => (None, None),
        };
        let re = w.weight_or_placeholder("complex_weight[re]", &[k, channels], re)?;
        let im = w.weight_or_placeholder("complex_weight[im]", &[k, channels], im)?;
        let mut ln = w.pp("LayerNorm");
        let ln_weight = ln.get("weight", &[channels])?;
        let ln_bias = ln.get("bias", &[channels])?;
        drop(ln);
        let (fwd, inv) = dft_matrices(n);
        let g = w.graph();
        let forward_dft = g.weight(&format!("rfft_ortho_{n}"), &[2 * k, n], fwd)?;
        let inverse_dft = g.weight(&format!("irfft_ortho_{n}"), &[n, 2 * k], inv)?;
        Ok(FilterLayer {
            n,
            re,
            im,
            ln_weight,
            ln_bias,
            forward_dft,
            inverse_dft,
        })
    }

    /// # Shapes
    /// `x (B, N, C)` (points along axis 1) → `(B, N, C)`.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let s = g.shape(x).to_vec();
        if s.len() != 3 || s[1] != self.n {
            return Err(GraphError::Shape {
                node: "filter_enhance".into(),
                what: "x".into(),
                expected: format!("(B, {}, C)", self.n),
                found: format!("{s:?}"),
            });
        }
        let k = self.n / 2 + 1;
        // [Re X; −Im X] (B, 2K, C).
        let spec = g.matmul(self.forward_dft, x)?;
        let p = g.narrow(spec, 1, 0, k)?;
        let q = g.narrow(spec, 1, k, k)?;
        // Z = X · W with X = p − i q, W = a + i b: Re Z = a p + b q, Im Z = b p − a q.
        let ap = g.mul(p, self.re)?;
        let bq = g.mul(q, self.im)?;
        let re = g.add(ap, bq)?;
        let bp = g.mul(p, self.im)?;
        let aq = g.mul(q, self.re)?;
        let im = g.sub(bp, aq)?;
        let z = g.concat(&[re, im], 1)?;
        let y = g.matmul(self.inverse_dft, z)?;
        let y = g.add(y, x)?;
        g.layer_norm(y, Some(self.ln_weight), Some(self.ln_bias), TF_LN_EPS)
    }
}

/// `(forward (2K, N), inverse (N, 2K))`, orthonormal scaling `1/√N` on both.
fn dft_matrices(n: usize) -> (Vec<f32>, Vec<f32>) {
    let k = n / 2 + 1;
    let scale = 1.0 / (n as f64).sqrt();
    let mut fwd = vec![0f32; 2 * k * n];
    let mut inv = vec![0f32; n * 2 * k];
    for b in 0..k {
        // The Hermitian weight: the DC and (even N) Nyquist bins appear once in the spectrum.
        let self_conjugate = b == 0 || 2 * b == n;
        let m = if self_conjugate { 1.0 } else { 2.0 };
        for t in 0..n {
            let angle = 2.0 * std::f64::consts::PI * ((b * t) % n) as f64 / n as f64;
            let (sin, cos) = if self_conjugate {
                (0.0, angle.cos())
            } else {
                angle.sin_cos()
            };
            fwd[b * n + t] = (cos * scale) as f32;
            fwd[(k + b) * n + t] = (sin * scale) as f32;
            inv[t * 2 * k + b] = (m * cos * scale) as f32;
            inv[t * 2 * k + k + b] = (-m * sin * scale) as f32;
        }
    }
    (fwd, inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The matrices against a direct f64 rfft → irfft with a unit weight: the round trip is
    /// the identity (even and odd N).
    #[test]
    fn unit_weight_round_trips() {
        for n in [7usize, 8, 64, 63] {
            let (fwd, inv) = dft_matrices(n);
            let k = n / 2 + 1;
            let x: Vec<f64> = (0..n).map(|i| ((i * 37 % 11) as f64 - 5.0) / 3.0).collect();
            let spec: Vec<f64> = (0..2 * k)
                .map(|r| (0..n).map(|t| fwd[r * n + t] as f64 * x[t]).sum())
                .collect();
            // Unit weight: Re Z = p, Im Z = −q.
            let z: Vec<f64> = (0..2 * k).map(|r| if r < k { spec[r] } else { -spec[r] }).collect();
            for t in 0..n {
                let y: f64 = (0..2 * k).map(|r| inv[t * 2 * k + r] as f64 * z[r]).sum();
                assert!((y - x[t]).abs() < 1e-5, "n {n}, t {t}: {y} vs {}", x[t]);
            }
        }
    }
}
