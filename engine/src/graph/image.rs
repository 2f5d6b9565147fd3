//! Image ops on channels-last frames: the affine warp of a person crop and the separable
//! Gaussian blur with its taps (`kernels/image.rs`, `shaders/image.wgsl`).

use super::{dims_string, Graph, GraphError, ImageAxis, Op, Value};
use crate::tensor::DType;

impl Graph {
    /// OpenCV's `warpAffine(INTER_LINEAR, BORDER_CONSTANT 0)` of a float image (exact
    /// bilinear weights, as OpenCV 5 computes them for float images; OpenCV 4 rounds source
    /// positions to 1/32 pixel), then `(v − mean[c]) / std[c]`: an image crop such as HMR2's
    /// bounding-box patch, on the GPU. `inverse_transform` maps destination to source pixels
    /// ([`invert_affine`] of `cv2.getAffineTransform`'s matrix) and is an input, so a new box
    /// per frame only rewrites six numbers. Output column `x` is destination column
    /// `x + x_shift` (HMR2 keeps columns 32..224 of its 256 patch).
    ///
    /// # Shapes
    /// `image (H, W, C)`, `inverse_transform (6,)`, `mean_std (2C)` (means, then standard
    /// deviations) → `(C, out_h, out_w)`.
    pub fn warp_affine(
        &mut self,
        image: Value,
        inverse_transform: Value,
        mean_std: Value,
        out_size: [usize; 2],
        x_shift: usize,
    ) -> Result<Value, GraphError> {
        let op = "warp_affine";
        self.require_f32(op, "image", image)?;
        let di = self.shape(image).to_vec();
        if di.len() != 3 {
            return Err(self.shape_err(op, "image", "(H, W, C)", dims_string(&di)));
        }
        let (h, w, c) = (di[0], di[1], di[2]);
        self.require_f32(op, "inverse_transform", inverse_transform)?;
        if self.shape(inverse_transform) != [6] {
            return Err(self.shape_err(
                op,
                "inverse_transform",
                "(6,)",
                dims_string(self.shape(inverse_transform)),
            ));
        }
        self.require_f32(op, "mean_std", mean_std)?;
        if self.shape(mean_std) != [2 * c] {
            return Err(self.shape_err(
                op,
                "mean_std",
                format!("({},)", 2 * c),
                dims_string(self.shape(mean_std)),
            ));
        }
        let [out_h, out_w] = out_size;
        if out_h == 0 || out_w == 0 {
            return Err(self.shape_err(op, "out_size", "positive", format!("{out_size:?}")));
        }
        self.push_node(
            op,
            Op::WarpAffine {
                height: h,
                width: w,
                channels: c,
                out_h,
                out_w,
                x_shift,
            },
            vec![image, inverse_transform, mean_std],
            vec![c, out_h, out_w],
            DType::F32,
        )
    }

    /// OpenCV 4's `warpPerspective(INTER_LINEAR)` of an 8-bit image, computed as its
    /// fixed-point path does (source positions rounded to 1/32 pixel, 15-bit integer bilinear
    /// weights, the result rounded to 0..255), then `v · scale + offset`: MediaPipe's crops
    /// (`ImageToTensorCalculator` on the CPU). `matrix` maps destination to source pixels (the
    /// inverse of the matrix given to `warpPerspective`; row-major 3 × 3) and is an input, so a
    /// new region per frame rewrites nine numbers. `replicate` chooses `BORDER_REPLICATE` over
    /// `BORDER_CONSTANT` 0. The image holds integers 0..255 (an 8-bit frame as f32).
    ///
    /// # Shapes
    /// `image (H, W, C)`, `matrix (9,)` → `(out_h, out_w, C)`.
    #[allow(clippy::too_many_arguments)]
    pub fn warp_perspective_u8(
        &mut self,
        image: Value,
        matrix: Value,
        out_size: [usize; 2],
        replicate: bool,
        scale: f32,
        offset: f32,
    ) -> Result<Value, GraphError> {
        let op = "warp_perspective_u8";
        self.require_f32(op, "image", image)?;
        let di = self.shape(image).to_vec();
        if di.len() != 3 {
            return Err(self.shape_err(op, "image", "(H, W, C)", dims_string(&di)));
        }
        self.require_f32(op, "matrix", matrix)?;
        if self.shape(matrix) != [9] {
            return Err(self.shape_err(op, "matrix", "(9,)", dims_string(self.shape(matrix))));
        }
        let [out_h, out_w] = out_size;
        // Source positions in 1/32 pixel fit i32 for frames below 2^26 pixels a side.
        if out_h == 0 || out_w == 0 || di[0] >= 1 << 26 || di[1] >= 1 << 26 {
            return Err(self.shape_err(
                op,
                "sizes",
                "a positive output size and a frame below 2^26 pixels a side",
                format!("{} to {out_size:?}", dims_string(&di)),
            ));
        }
        if !(scale.is_finite() && offset.is_finite()) {
            return Err(self.shape_err(op, "scale and offset", "finite", format!("{scale}, {offset}")));
        }
        self.push_node(
            op,
            Op::WarpPerspectiveU8 {
                height: di[0],
                width: di[1],
                channels: di[2],
                out_h,
                out_w,
                replicate,
                scale,
                offset,
            },
            vec![image, matrix],
            vec![out_h, out_w, di[2]],
            DType::F32,
        )
    }

    /// A separable blur of a channels-last image, clamping at the border: rows first, then
    /// columns, each weighted by `taps` (tap `radius + d` for the neighbour at offset `d`).
    /// With Gaussian taps this is `scipy.ndimage.gaussian_filter(image, (σ, σ, 0),
    /// mode="nearest")`, the anti-alias blur skimage's `gaussian` applies (see
    /// [`gaussian_taps`]). Taps beyond the needed radius may be
    /// zero, so one graph serves every smaller σ.
    ///
    /// # Shapes
    /// `image (H, W, C)`, `taps (2R + 1,)` → `(H, W, C)`.
    pub fn gaussian_blur(&mut self, image: Value, taps: Value) -> Result<Value, GraphError> {
        let op = "gaussian_blur";
        self.require_f32(op, "image", image)?;
        self.require_f32(op, "taps", taps)?;
        let di = self.shape(image).to_vec();
        if di.len() != 3 || di.contains(&0) {
            return Err(self.shape_err(op, "image", "(H, W, C), all positive", dims_string(&di)));
        }
        let dt = self.shape(taps).to_vec();
        if dt.len() != 1 || dt[0].is_multiple_of(2) {
            return Err(self.shape_err(op, "taps", "(2R + 1,)", dims_string(&dt)));
        }
        let mut x = image;
        for axis in [ImageAxis::Rows, ImageAxis::Columns] {
            x = self.push_node(
                op,
                Op::BlurAxis {
                    height: di[0],
                    width: di[1],
                    channels: di[2],
                    radius: dt[0] / 2,
                    axis,
                },
                vec![x, taps],
                di.clone(),
                DType::F32,
            )?;
        }
        Ok(x)
    }
}

/// Normalised Gaussian taps of σ as scipy's `gaussian_filter1d` makes them (radius
/// [`gaussian_radius`]), centred in a `2 radius + 1` array and zero beyond; σ ≤ 0 gives the
/// identity. A `radius` below the needed one folds the kernel's tails into the end taps: with
/// [`Graph::gaussian_blur`]'s nearest border that is exact once `radius` ≥ the image's longer
/// side − 1 (every tap that far out reads the border pixel), so a blur never needs more taps
/// than the image is long.
pub fn gaussian_taps(sigma: f64, radius: usize) -> Vec<f32> {
    let needed = gaussian_radius(sigma);
    let mut taps = vec![0f32; 2 * radius + 1];
    if sigma <= 0.0 || needed == 0 {
        taps[radius] = 1.0;
        return taps;
    }
    let r = needed as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|d| (-0.5 * (d * d) as f64 / (sigma * sigma)).exp())
        .collect();
    let total: f64 = w.iter().sum();
    let mut folded = vec![0f64; 2 * radius + 1];
    for (i, v) in w.iter().enumerate() {
        let d = (i as i64 - r).clamp(-(radius as i64), radius as i64);
        folded[(d + radius as i64) as usize] += v / total;
    }
    for (t, v) in taps.iter_mut().zip(folded) {
        *t = v as f32;
    }
    taps
}

/// scipy's Gaussian radius for σ: `int(4 σ + 0.5)` (truncate 4); 0 for σ ≤ 0 or not finite.
pub fn gaussian_radius(sigma: f64) -> usize {
    if sigma > 0.0 && sigma.is_finite() {
        (4.0 * sigma + 0.5) as usize
    } else {
        0
    }
}

/// The inverse of a 2×3 affine transform, as OpenCV's `invertAffineTransform` (in f64);
/// `None` when it is singular.
pub fn invert_affine(m: [f64; 6]) -> Option<[f64; 6]> {
    let det = m[0] * m[4] - m[1] * m[3];
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let d = 1.0 / det;
    let (a11, a22) = (m[4] * d, m[0] * d);
    let (a12, a21) = (-m[1] * d, -m[3] * d);
    Some([a11, a12, -a11 * m[2] - a12 * m[5], a21, a22, -a21 * m[2] - a22 * m[5]])
}
