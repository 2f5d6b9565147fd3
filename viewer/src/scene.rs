//! The viewer's inputs, read from files: the frame, an optional depth PNG and point cloud.

use std::path::Path;

use posefuse::pose::Frame;

/// An error reading an input: one line, and the exit code the binary uses for it.
#[derive(Debug)]
pub struct InputError {
    /// The message (the path and what is wrong).
    pub message: String,
    /// 66 when the file is missing, 65 when it cannot be decoded.
    pub code: i32,
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for InputError {}

fn missing_or_bad(path: &Path, e: impl std::fmt::Display) -> InputError {
    let code = if path.is_file() { 65 } else { 66 };
    InputError {
        message: format!("{}: {e}", path.display()),
        code,
    }
}

/// An RGB frame: the 8-bit pixels (for the texture) and the engine's [`Frame`].
#[derive(Clone, Debug)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// Reads a PNG or JPEG.
    pub fn read(path: &Path) -> Result<Self, InputError> {
        Ok(Image::from_decoded(
            image::open(path).map_err(|e| missing_or_bad(path, e))?,
        ))
    }

    /// A decoded image as 8-bit RGB.
    pub fn from_decoded(img: image::DynamicImage) -> Self {
        let img = img.to_rgb8();
        let (w, h) = img.dimensions();
        Image {
            width: w as usize,
            height: h as usize,
            rgb: img.into_raw(),
        }
    }

    /// The frame BlazePose takes (8-bit values as f32).
    pub fn frame(&self) -> Frame {
        Frame {
            width: self.width,
            height: self.height,
            rgb: self.rgb.iter().map(|&v| v as f32).collect(),
        }
    }
}

/// A depth map in metres (0: no depth).
#[derive(Clone, Debug)]
pub struct Depth {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major depths in metres.
    pub metres: Vec<f32>,
}

impl Depth {
    /// Reads a 16-bit single-channel PNG with `units_per_metre` units per metre (1000: mm),
    /// like `posefuse pose-rgbd`; anything else is refused.
    pub fn read(path: &Path, units_per_metre: f32) -> Result<Self, InputError> {
        let img = image::open(path).map_err(|e| missing_or_bad(path, e))?;
        Depth::from_decoded(path, img, units_per_metre)
    }

    /// A decoded 16-bit single-channel image read from `path` (named in the error).
    pub fn from_decoded(path: &Path, img: image::DynamicImage, units_per_metre: f32) -> Result<Self, InputError> {
        if img.color() != image::ColorType::L16 {
            return Err(InputError {
                message: format!(
                    "{}: expected a 16-bit single-channel depth PNG, found {:?}",
                    path.display(),
                    img.color()
                ),
                code: 65,
            });
        }
        let img = img.to_luma16();
        let (w, h) = img.dimensions();
        let metres = img.as_raw().iter().map(|&v| v as f32 / units_per_metre).collect();
        Ok(Depth {
            width: w as usize,
            height: h as usize,
            metres,
        })
    }

    /// The smallest and largest valid (finite, > 0) depth, `None` without one.
    pub fn range(&self) -> Option<(f32, f32)> {
        let valid = self.metres.iter().copied().filter(|d| d.is_finite() && *d > 0.0);
        valid.fold(None, |r, d| match r {
            None => Some((d, d)),
            Some((lo, hi)) => Some((lo.min(d), hi.max(d))),
        })
    }

    /// The depth coloured with OpenCV's jet ([`posefuse::engine::jet_colormap`], as mm-PVNet
    /// colourises depth), near blue to far red over the valid range; no depth is black.
    /// Row-major RGB bytes.
    pub fn colourise(&self) -> Vec<u8> {
        let map = posefuse::engine::jet_colormap();
        let (lo, hi) = self.range().unwrap_or((0.0, 1.0));
        let span = (hi - lo).max(f32::MIN_POSITIVE);
        let mut out = Vec::with_capacity(self.metres.len() * 3);
        for &d in &self.metres {
            if d.is_finite() && d > 0.0 {
                let i = (((d - lo) / span) * 255.0).round().clamp(0.0, 255.0) as usize;
                out.extend_from_slice(&map[i]);
            } else {
                out.extend_from_slice(&[0, 0, 0]);
            }
        }
        out
    }
}

/// Reads a point cloud (`.ply`, KITTI `.bin`, `.npy`) with `posefuse::lidar`.
pub fn read_points(path: &Path) -> Result<Vec<[f32; 3]>, InputError> {
    let cloud = posefuse::lidar::read_point_cloud(path).map_err(|e| {
        let code = if path.is_file() { 65 } else { 66 };
        InputError {
            message: e.to_string(),
            code,
        }
    })?;
    Ok(cloud.points)
}
