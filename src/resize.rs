//! Antialiased bilinear resizing on the host, as torchvision's `Resize` does on tensors
//! (`F.interpolate(mode="bilinear", antialias=True, align_corners=False)`, ATen's
//! `_upsample_bilinear2d_aa`, PIL's resampling): VIFPE's 224 × 224 input (issue 17).
//!
//! Per axis, output i has the centre `c = s · (i + 0.5)` with `s = in / out`; when shrinking
//! (s ≥ 1) the triangle filter is widened to the support s and evaluated at
//! `(j − c + 0.5) / s`, when enlarging it has support 1; taps `j` run from
//! `max(⌊c − support + 0.5⌋, 0)` to `min(⌊c + support + 0.5⌋, in)` and their weights are
//! normalised to sum 1. Width is resized first, then height (ATen's order), in f64, rounded to
//! f32 once at the end.

/// Why a resize was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ResizeError {
    /// A size is zero, or the data does not hold `channels · height · width` values.
    #[error("{what}: expected {expected}, found {found}")]
    Size {
        /// Which input.
        what: &'static str,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
}

/// One output position's taps: the first input index and the normalised weights.
struct Taps {
    start: usize,
    weights: Vec<f64>,
}

fn taps(input: usize, output: usize) -> Vec<Taps> {
    let scale = input as f64 / output as f64;
    let (support, inv) = if scale >= 1.0 { (scale, 1.0 / scale) } else { (1.0, 1.0) };
    (0..output)
        .map(|i| {
            let centre = scale * (i as f64 + 0.5);
            // Truncation toward zero, as the reference's int64 cast (the bounds are ≥ −0.5).
            let lo = ((centre - support + 0.5) as i64).max(0) as usize;
            let hi = ((centre + support + 0.5) as i64).min(input as i64) as usize;
            let mut weights: Vec<f64> = (lo..hi)
                .map(|j| (1.0 - ((j as f64 - centre + 0.5) * inv).abs()).max(0.0))
                .collect();
            let total: f64 = weights.iter().sum();
            if total != 0.0 {
                weights.iter_mut().for_each(|w| *w /= total);
            }
            Taps { start: lo, weights }
        })
        .collect()
}

/// Resizes planar `(channels, height, width)` data to `(channels, out_h, out_w)`.
///
/// # Errors
/// [`ResizeError::Size`] for a zero size or data of another length.
pub fn resize_antialiased(
    data: &[f32],
    channels: usize,
    height: usize,
    width: usize,
    out_h: usize,
    out_w: usize,
) -> Result<Vec<f32>, ResizeError> {
    if [channels, height, width, out_h, out_w].contains(&0) {
        return Err(ResizeError::Size {
            what: "sizes",
            expected: "channels, height, width and the output size all ≥ 1".into(),
            found: format!("{channels} × {height} × {width} → {out_h} × {out_w}"),
        });
    }
    if channels.checked_mul(height).and_then(|n| n.checked_mul(width)) != Some(data.len()) {
        return Err(ResizeError::Size {
            what: "data",
            expected: format!("{channels} × {height} × {width} values"),
            found: data.len().to_string(),
        });
    }
    let (tx, ty) = (taps(width, out_w), taps(height, out_h));
    let mut out = Vec::with_capacity(channels * out_h * out_w);
    let mut rows = vec![0f64; height * out_w];
    for c in 0..channels {
        let plane = &data[c * height * width..(c + 1) * height * width];
        for y in 0..height {
            let src = &plane[y * width..(y + 1) * width];
            for (x, t) in tx.iter().enumerate() {
                rows[y * out_w + x] = t
                    .weights
                    .iter()
                    .enumerate()
                    .map(|(k, w)| w * src[t.start + k] as f64)
                    .sum();
            }
        }
        for t in &ty {
            for x in 0..out_w {
                let v: f64 = t
                    .weights
                    .iter()
                    .enumerate()
                    .map(|(k, w)| w * rows[(t.start + k) * out_w + x])
                    .sum();
                out.push(v as f32);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_torch_on_a_small_case_and_keeps_constants() {
        // F.interpolate(arange(12).reshape(1, 1, 3, 4), (2, 2), bilinear, antialias) =
        // [[2.2143, 3.7857], [7.2143, 8.7857]].
        let x: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let y = resize_antialiased(&x, 1, 3, 4, 2, 2).unwrap();
        for (g, w) in y.iter().zip([2.2143f32, 3.7857, 7.2143, 8.7857]) {
            assert!((g - w).abs() < 1e-4, "{y:?}");
        }
        let ones = vec![1.0f32; 3 * 7 * 5];
        assert!(resize_antialiased(&ones, 3, 7, 5, 11, 2)
            .unwrap()
            .iter()
            .all(|v| (v - 1.0).abs() < 1e-6));
        assert!(resize_antialiased(&ones, 3, 7, 5, 0, 2).is_err());
        assert!(resize_antialiased(&ones[1..], 3, 7, 5, 2, 2).is_err());
    }
}
