//! HMR2.0's person crop (4D-Humans `hmr2/datasets/vitdet_dataset.py`, `ViTDetDataset`): the
//! geometry on the host, the pixels on the GPU.
//!
//! For a detection box `(x0, y0, x1, y1)` in a frame: centre = the box centre; the box is
//! widened or heightened to the 192:256 aspect (`expand_to_aspect_ratio`) and the larger side
//! is the square crop size `s`; the square maps onto a 256 × 256 patch
//! (`gen_trans_from_patch_cv` with scale 1, no rotation, no flip). When `s / 256 / 2 > 1.1`
//! the frame is first blurred with a Gaussian of σ = `(s / 256 / 2 − 1) / 2` (skimage's
//! `gaussian`, truncate 4, border `nearest`), as HMR2 does against aliasing. The patch is
//! sampled bilinearly with a zero border (`cv2.warpAffine`), normalised with ImageNet's
//! mean and standard deviation (scaled by 255) and cut to columns 32..224, the 256 × 192
//! backbone input. The frame is RGB here (HMR2 reads BGR and flips the patch: the same).
//!
//! One difference, by design: HMR2 warps an unblurred `uint8` frame with OpenCV's
//! fixed-point interpolation (source positions rounded to 1/32 pixel, the patch rounded to
//! integers); this crop interpolates exactly in f32 (OpenCV 5's float path). The README gives
//! the measured difference.

use posefuse_engine::{gaussian_radius, gaussian_taps, invert_affine, Graph, Value};

use crate::ModelError;

/// The patch side HMR2 crops to.
pub const PATCH: usize = 256;
/// The backbone input width: the patch's columns `CUT..PATCH − CUT`.
pub const WIDTH: usize = 192;
/// Columns cut on each side of the patch.
pub const CUT: usize = 32;

/// The crop of one detection box.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxCrop {
    /// Box centre in frame pixels.
    pub center: [f64; 2],
    /// Side of the square crop in frame pixels (HMR2's `box_size`).
    pub size: f64,
    /// Frame → patch transform (`cv2.getAffineTransform` layout, row-major 2 × 3).
    pub transform: [f64; 6],
    /// Patch → frame: the six numbers [`crop_graph`]'s `inverse_transform` input takes.
    pub inverse_transform: [f32; 6],
    /// σ of the anti-alias blur in pixels; 0 when HMR2 would not blur.
    pub blur_sigma: f64,
}

/// Largest box coordinate magnitude [`BoxCrop::hmr2`] takes (2^24 pixels).
pub const MAX_COORDINATE: f64 = 16_777_216.0;

impl BoxCrop {
    /// HMR2's crop of `bbox = [x0, y0, x1, y1]` (frame pixels; the box may leave the frame).
    pub fn hmr2(bbox: [f64; 4]) -> Result<BoxCrop, ModelError> {
        let [x0, y0, x1, y1] = bbox;
        // Beyond 2^24 f32 pixel coordinates (the patch transform's) are no longer exact.
        if bbox.iter().any(|v| !v.is_finite() || v.abs() > MAX_COORDINATE) || x1 <= x0 || y1 <= y0 {
            return Err(ModelError::input(
                "hmr2 crop",
                "bbox",
                format!("x0,y0,x1,y1 with x1 > x0, y1 > y0, all within ±{MAX_COORDINATE}"),
                format!("{bbox:?}"),
            ));
        }
        let center = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
        let (w, h) = (x1 - x0, y1 - y0);
        // expand_to_aspect_ratio(wh, [192, 256]).max()
        let (w, h) = if h / w < 256.0 / 192.0 {
            (w, (w * 256.0 / 192.0).max(h))
        } else {
            ((h * 192.0 / 256.0).max(w), h)
        };
        let size = w.max(h);
        // gen_trans_from_patch_cv: centre → patch centre, the half-extents → half the patch.
        let p = PATCH as f64;
        let k = p / size;
        let transform = [k, 0.0, p / 2.0 - k * center[0], 0.0, k, p / 2.0 - k * center[1]];
        // A box so small that 256 / size overflows (sides below ~1e-306 pixels) has no
        // finite transform.
        let inverse = invert_affine(transform)
            .filter(|m| {
                transform
                    .iter()
                    .chain(m)
                    .all(|v| v.is_finite() && (*v as f32).is_finite())
            })
            .ok_or_else(|| {
                ModelError::input(
                    "hmr2 crop",
                    "bbox",
                    "a box whose crop transform (256 / side) is finite and invertible",
                    format!("{bbox:?} (crop side {size:e} pixels)"),
                )
            })?;
        let downsampling = size / p / 2.0;
        let blur_sigma = if downsampling > 1.1 {
            (downsampling - 1.0) / 2.0
        } else {
            0.0
        };
        Ok(BoxCrop {
            center,
            size,
            transform,
            inverse_transform: inverse.map(|v| v as f32),
            blur_sigma,
        })
    }

    /// The blur radius this crop needs (scipy's `int(4σ + 0.5)`; 0 for no blur).
    pub fn blur_radius(&self) -> usize {
        gaussian_radius(self.blur_sigma)
    }

    /// The blur radius a [`crop_graph`] for a `height × width` frame needs: [`blur_radius`]
    /// capped at the frame's longer side − 1, since taps beyond it read only the border pixel
    /// and [`blur_taps`](Self::blur_taps) folds them in (a huge box costs no more than the frame).
    ///
    /// [`blur_radius`]: Self::blur_radius
    pub fn frame_blur_radius(&self, height: usize, width: usize) -> usize {
        self.blur_radius().min(height.max(width).saturating_sub(1))
    }

    /// The `blur_taps` input of a [`crop_graph`] built for `radius`: zero-padded when `radius`
    /// exceeds [`blur_radius`](Self::blur_radius), folded at ±`radius` when below (exact for
    /// [`frame_blur_radius`](Self::frame_blur_radius)).
    pub fn blur_taps(&self, radius: usize) -> Vec<f32> {
        gaussian_taps(self.blur_sigma, radius)
    }

    /// HMR2's `cam_crop_to_full`: the weak-perspective crop camera `pred_cam = (s, tx, ty)`
    /// as a translation in the full frame's camera, whose focal length is
    /// `focal_length` (HMR2: `5000 / 256 · max(frame width, height)`) and whose principal
    /// point is the frame centre.
    pub fn camera_translation_in_frame(
        &self,
        pred_cam: [f32; 3],
        frame_size: [usize; 2],
        focal_length: f64,
    ) -> [f64; 3] {
        let (w2, h2) = (frame_size[0] as f64 / 2.0, frame_size[1] as f64 / 2.0);
        let bs = self.size * pred_cam[0] as f64 + 1e-9;
        [
            2.0 * (self.center[0] - w2) / bs + pred_cam[1] as f64,
            2.0 * (self.center[1] - h2) / bs + pred_cam[2] as f64,
            2.0 * focal_length / bs,
        ]
    }
}

/// HMR2's focal length for the full frame: `5000 / 256 · max(width, height)`.
pub fn frame_focal_length(frame_size: [usize; 2]) -> f64 {
    5000.0 / PATCH as f64 * frame_size[0].max(frame_size[1]) as f64
}

/// The crop graph for `(height, width)` RGB frames: inputs `frame (H, W, 3)` (values
/// 0..255), `inverse_transform (6,)` ([`BoxCrop::inverse_transform`]) and, when
/// `blur_radius > 0`, `blur_taps (2 blur_radius + 1,)` ([`BoxCrop::blur_taps`]); output
/// `image (1, 3, 256, 192)`, the backbone input. Build it for the largest radius the boxes
/// need: smaller σ are zero-padded taps.
///
/// # Shapes
/// `frame (H, W, 3)` → `image (1, 3, 256, 192)`.
pub fn crop_graph(height: usize, width: usize, blur_radius: usize) -> Result<Graph, ModelError> {
    if height == 0 || width == 0 {
        return Err(ModelError::input(
            "hmr2 crop",
            "frame",
            "(H ≥ 1, W ≥ 1, 3)",
            format!("({height}, {width}, 3)"),
        ));
    }
    let mut g = Graph::new();
    let frame = g.input("frame", &[height, width, 3])?;
    let inverse = g.input("inverse_transform", &[6])?;
    let frame: Value = if blur_radius > 0 {
        let taps = g.input("blur_taps", &[2 * blur_radius + 1])?;
        g.gaussian_blur(frame, taps)?
    } else {
        frame
    };
    let mean_std = crate::IMAGENET_MEAN
        .iter()
        .chain(&crate::IMAGENET_STD)
        .map(|v| 255.0 * v)
        .collect();
    let norm = g.weight("mean_std", &[6], mean_std)?;
    let patch = g.warp_affine(frame, inverse, norm, [PATCH, WIDTH], CUT)?;
    let image = g.reshape(patch, &[1, 3, PATCH as isize, WIDTH as isize])?;
    g.output("image", image)?;
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_geometry_follows_vitdet_dataset() {
        // 60 × 90: taller than 192:256, so the width grows to 67.5; the square side is 90.
        let c = BoxCrop::hmr2([40.0, 20.0, 100.0, 110.0]).unwrap();
        assert_eq!(c.center, [70.0, 65.0]);
        assert_eq!(c.size, 90.0);
        assert_eq!(c.blur_sigma, 0.0);
        // 300 × 100: wider, so the height grows to 400.
        let c = BoxCrop::hmr2([0.0, 0.0, 300.0, 100.0]).unwrap();
        assert_eq!(c.size, 400.0);
        // A box of 1280: downsampling 2.5 → σ 0.75, radius 3.
        let c = BoxCrop::hmr2([0.0, 0.0, 960.0, 1280.0]).unwrap();
        assert!((c.blur_sigma - 0.75).abs() < 1e-12);
        assert_eq!(c.blur_radius(), 3);
        let taps = c.blur_taps(5);
        assert_eq!(taps.len(), 11);
        assert_eq!(taps[0], 0.0);
        assert!((taps.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_boxes_are_errors() {
        for b in [[0.0, 0.0, 0.0, 10.0], [5.0, 5.0, 1.0, 10.0], [f64::NAN, 0.0, 1.0, 1.0]] {
            assert!(matches!(BoxCrop::hmr2(b), Err(ModelError::Input { .. })), "{b:?}");
        }
        assert!(matches!(
            crop_graph(0, 10, 0),
            Err(ModelError::Input { name, found, .. }) if name == "frame" && found == "(0, 10, 3)"
        ));
        // A box so small its transform overflows (this panicked: "a positive scale is invertible").
        let tiny = 5e-324;
        assert!(matches!(
            BoxCrop::hmr2([0.0, 0.0, tiny, tiny]),
            Err(ModelError::Input { .. })
        ));
    }

    #[test]
    fn full_frame_camera_matches_cam_crop_to_full() {
        // A box centred in a 640 × 480 frame: only the depth changes.
        let c = BoxCrop::hmr2([270.0, 140.0, 370.0, 340.0]).unwrap();
        let t = c.camera_translation_in_frame([0.8, 0.1, -0.2], [640, 480], frame_focal_length([640, 480]));
        let bs = 200.0 * 0.8_f32 as f64 + 1e-9;
        assert!((t[0] - 0.1_f32 as f64).abs() < 1e-12 && (t[1] + 0.2_f32 as f64).abs() < 1e-12);
        assert!((t[2] - 2.0 * 5000.0 / 256.0 * 640.0 / bs).abs() < 1e-9);
    }
}
