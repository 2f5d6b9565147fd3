//! Overlays: boxes, skeletons and joints drawn on a frame, PNG-encoded.

use image::{Rgb, RgbImage};
use posefuse::keypoints::KeypointEstimate;
use posefuse::models::blazepose::landmarks::{BODY_LANDMARKS, CONNECTIONS};

use super::error::{CliError, Result};

/// A pixel, if inside.
fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u64) < img.width() as u64 && (y as u64) < img.height() as u64 {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

/// A line of `width` pixels between two points (non-finite ends draw nothing).
pub fn line(img: &mut RgbImage, a: [f32; 2], b: [f32; 2], c: [u8; 3], width: i64) {
    if !a.iter().chain(&b).all(|v| v.is_finite()) {
        return;
    }
    let steps = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as i64).clamp(1, 1 << 16);
    let r = width / 2;
    for s in 0..=steps {
        let t = s as f32 / steps as f32;
        let (x, y) = (
            (a[0] + (b[0] - a[0]) * t).round() as i64,
            (a[1] + (b[1] - a[1]) * t).round() as i64,
        );
        for dy in -r..=r {
            for dx in -r..=r {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

/// A filled square dot of side `2 r + 1`.
pub fn dot(img: &mut RgbImage, p: [f32; 2], r: i64, c: [u8; 3]) {
    if !(p[0].is_finite() && p[1].is_finite()) {
        return;
    }
    let (x, y) = (p[0].round() as i64, p[1].round() as i64);
    for dy in -r..=r {
        for dx in -r..=r {
            put(img, x + dx, y + dy, c);
        }
    }
}

/// An axis-aligned box `[x0, y0, x1, y1]`.
pub fn rect(img: &mut RgbImage, b: [f64; 4], c: [u8; 3]) {
    let [x0, y0, x1, y1] = b.map(|v| v as f32);
    for (p, q) in [
        ([x0, y0], [x1, y0]),
        ([x1, y0], [x1, y1]),
        ([x1, y1], [x0, y1]),
        ([x0, y1], [x0, y0]),
    ] {
        line(img, p, q, c, 1);
    }
}

/// Visibility 0 → red, 1 → green.
fn visibility_colour(v: f32) -> [u8; 3] {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    [((1.0 - v) * 255.0) as u8, (v * 255.0) as u8, 0]
}

/// BlazePose's result on the frame: each detection's box (blue), the ROI (yellow), the
/// skeleton (white) and the joints coloured by visibility (red → green).
pub fn keypoints(mut img: RgbImage, est: &KeypointEstimate) -> RgbImage {
    let (w, h) = (img.width() as f64, img.height() as f64);
    for d in &est.detections {
        let b = [
            d.xmin as f64 * w,
            d.ymin as f64 * h,
            (d.xmin + d.width) as f64 * w,
            (d.ymin + d.height) as f64 * h,
        ];
        rect(&mut img, b, [0, 128, 255]);
    }
    if let Some(p) = &est.pose {
        // The ROI's corners, rotated.
        let (cx, cy) = (p.roi.x_center * w as f32, p.roi.y_center * h as f32);
        let (hw, hh) = (p.roi.width * w as f32 / 2.0, p.roi.height * h as f32 / 2.0);
        let (s, c) = p.roi.rotation.sin_cos();
        let corner = |u: f32, v: f32| [cx + u * c - v * s, cy + u * s + v * c];
        let corners = [corner(-hw, -hh), corner(hw, -hh), corner(hw, hh), corner(-hw, hh)];
        for i in 0..4 {
            line(&mut img, corners[i], corners[(i + 1) % 4], [255, 220, 0], 1);
        }
        let px = p.pixels();
        let thick = ((w.max(h) / 300.0).round() as i64).max(1);
        for [a, b] in CONNECTIONS {
            line(&mut img, px[a].to_array(), px[b].to_array(), [255, 255, 255], thick);
        }
        for (i, q) in px.iter().enumerate().take(BODY_LANDMARKS) {
            dot(
                &mut img,
                q.to_array(),
                thick + 1,
                visibility_colour(p.landmarks[i].visibility),
            );
        }
    }
    img
}

/// HMR2-style: the box (green, the pixel rectangle of its rounded corners) and the 2-D joints
/// (red 5 × 5 squares).
pub fn box_and_joints(mut img: RgbImage, bbox: [f64; 4], joints: &[[f32; 2]]) -> RgbImage {
    let side = img.width().max(img.height()) as f64 + 1.0;
    let [x0, y0, x1, y1] = bbox.map(|v| v.round().clamp(-1.0, side) as i64);
    let green = [0, 255, 0];
    for x in x0..=x1 {
        put(&mut img, x, y0, green);
        put(&mut img, x, y1, green);
    }
    for y in y0..=y1 {
        put(&mut img, x0, y, green);
        put(&mut img, x1, y, green);
    }
    for j in joints {
        dot(&mut img, *j, 2, [255, 0, 0]);
    }
    img
}

/// PNG bytes of an image.
pub fn png(img: impl Into<image::DynamicImage>) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    img.into()
        .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| CliError::Internal {
            what: format!("encoding a PNG: {e}"),
        })?;
    Ok(bytes)
}

/// A probability mask (row-major H × W) as an 8-bit grey PNG.
pub fn mask_png(mask: &[f32], width: u32, height: u32) -> Result<Vec<u8>> {
    let grey: Vec<u8> = mask
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let img = image::GrayImage::from_raw(width, height, grey).ok_or_else(|| CliError::Internal {
        what: format!("a {width} × {height} mask of {} values", mask.len()),
    })?;
    png(img)
}
