//! The 2-D overlays over the frame, drawn with egui painter shapes (boxes, skeletons, projected
//! 3-D keypoints, object boxes and axes) and translucent textures (segmentation masks, the
//! RANSAC inlier heat map), each behind a toggle ([`Toggles`]).

use eframe::egui::{self, Color32, Pos2, Rect, Stroke, StrokeKind, Vec2};
use posefuse::keypoints::KeypointEstimate;
use posefuse::models::blazepose::landmarks::{BODY_LANDMARKS, CONNECTIONS};

use crate::runs::lifnet::PoseResult;
use crate::runs::object::ObjectResult;
use crate::runs::rgbd::RgbdResult;

/// Person boxes (BlazePose's body box, LIF-Net's box).
pub const BOX: Color32 = Color32::from_rgb(0, 230, 230);
/// Bones of a skeleton.
pub const BONE: Color32 = Color32::WHITE;
/// LIF-Net's 2-D joints (the model gives no per-joint confidence).
pub const JOINT: Color32 = Color32::from_rgb(255, 150, 0);
/// Projected 3-D keypoints (rings).
pub const PROJECTED: Color32 = Color32::from_rgb(255, 0, 255);
/// An object's projected 3-D box.
pub const OBJECT_BOX: Color32 = Color32::from_rgb(40, 220, 60);
/// An object's voted 2-D keypoints.
pub const VOTE: Color32 = Color32::from_rgb(230, 40, 40);
/// The segmentation mask's tint (unmultiplied RGBA).
pub const MASK_TINT: [u8; 4] = [0, 120, 255, 110];

/// SMPL's kinematic tree: the parent of each of the 24 body joints (the first of smplx's 45).
const SMPL_PARENTS: [usize; 24] = [
    0, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];

/// Which overlays are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Toggles {
    /// Person boxes, detections, the crop and the ROI.
    pub boxes: bool,
    /// Skeletons with joint confidence.
    pub skeleton: bool,
    /// 3-D keypoints projected through the camera.
    pub projected: bool,
    /// Object poses: the projected 3-D box and axes.
    pub object: bool,
    /// The segmentation mask.
    pub mask: bool,
    /// The RANSAC inlier heat map.
    pub heat: bool,
}

impl Default for Toggles {
    fn default() -> Self {
        Toggles {
            boxes: true,
            skeleton: true,
            projected: true,
            object: true,
            mask: true,
            heat: false,
        }
    }
}

impl Toggles {
    /// A checkbox per overlay.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            ui.checkbox(&mut self.boxes, "boxes");
            ui.checkbox(&mut self.skeleton, "skeleton");
            ui.checkbox(&mut self.projected, "projected 3-D");
            ui.checkbox(&mut self.object, "object pose");
            ui.checkbox(&mut self.mask, "mask");
            ui.checkbox(&mut self.heat, "inlier heat map");
        });
    }
}

/// Where a frame of `frame_size` pixels is shown: frame pixels to screen points.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// The picture's rect on screen.
    pub rect: Rect,
    /// The frame's size in pixels.
    pub frame_size: [usize; 2],
}

impl Placement {
    /// A frame pixel `(x, y)` on screen.
    pub fn at(&self, x: f32, y: f32) -> Pos2 {
        let s = self.rect.width() / self.frame_size[0] as f32;
        self.rect.min + Vec2::new(x * s, y * s)
    }

    /// A box `[x0, y0, x1, y1]` in frame pixels on screen.
    pub fn rect_of(&self, b: [f64; 4]) -> Rect {
        Rect::from_min_max(self.at(b[0] as f32, b[1] as f32), self.at(b[2] as f32, b[3] as f32))
    }
}

/// The landmark colour for a visibility: red (0) to green (1), as `posefuse keypoints` draws.
pub fn visibility_colour(v: f32) -> Color32 {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    Color32::from_rgb(((1.0 - v) * 255.0) as u8, (v * 255.0) as u8, 0)
}

/// A pinhole projection `fx, fy, cx, cy` of a camera-frame point; `None` behind the camera.
pub fn project(k: [f64; 4], p: [f64; 3]) -> Option<[f32; 2]> {
    (p[2] > 1e-9 && p.iter().all(|v| v.is_finite()))
        .then(|| [(k[0] * p[0] / p[2] + k[2]) as f32, (k[1] * p[1] / p[2] + k[3]) as f32])
}

fn stroke_box(painter: &egui::Painter, r: Rect, colour: Color32) {
    painter.rect_stroke(r, 0.0, Stroke::new(1.5, colour), StrokeKind::Middle);
}

/// A skeleton: `bones` between `joints` (frame pixels, `None` where missing) and each joint
/// as a dot coloured by its confidence (`None`: [`JOINT`]).
pub fn draw_skeleton(
    painter: &egui::Painter,
    at: &Placement,
    joints: &[Option<[f32; 2]>],
    confidence: Option<&[f32]>,
    bones: impl IntoIterator<Item = [usize; 2]>,
) {
    let px: Vec<Option<Pos2>> = joints.iter().map(|j| j.map(|[x, y]| at.at(x, y))).collect();
    for [a, b] in bones {
        if let (Some(Some(p)), Some(Some(q))) = (px.get(a), px.get(b)) {
            painter.line_segment([*p, *q], Stroke::new(2.0, BONE));
        }
    }
    for (i, p) in px.iter().enumerate() {
        if let Some(p) = p {
            let colour = confidence.map_or(JOINT, |c| visibility_colour(c.get(i).copied().unwrap_or(0.0)));
            painter.circle_filled(*p, 3.0, colour);
        }
    }
}

/// Rings at `points` (frame pixels): projected 3-D keypoints.
pub fn draw_rings(
    painter: &egui::Painter,
    at: &Placement,
    points: impl IntoIterator<Item = [f32; 2]>,
    colour: Color32,
) {
    for [x, y] in points {
        painter.circle_stroke(at.at(x, y), 4.0, Stroke::new(1.5, colour));
    }
}

/// Draws BlazePose's estimate: with `t.boxes` each detection's box (blue), the person box from
/// the landmarks (cyan) and the ROI (yellow); with `t.skeleton` the skeleton (white) and the
/// joints coloured by visibility.
pub fn draw_keypoints(
    painter: &egui::Painter,
    rect: Rect,
    frame_size: [usize; 2],
    est: &KeypointEstimate,
    t: &Toggles,
) {
    let at = Placement { rect, frame_size };
    let (w, h) = (frame_size[0] as f64, frame_size[1] as f64);
    if t.boxes {
        for d in &est.detections {
            let (x0, y0) = (d.xmin as f64 * w, d.ymin as f64 * h);
            let b = [x0, y0, x0 + d.width as f64 * w, y0 + d.height as f64 * h];
            stroke_box(painter, at.rect_of(b), Color32::from_rgb(0, 128, 255));
        }
    }
    let Some(p) = &est.pose else { return };
    if t.boxes {
        stroke_box(painter, at.rect_of(p.body_box()), BOX);
        let (w, h) = (w as f32, h as f32);
        let (cx, cy) = (p.roi.x_center * w, p.roi.y_center * h);
        let (hw, hh) = (p.roi.width * w / 2.0, p.roi.height * h / 2.0);
        let (sn, cs) = p.roi.rotation.sin_cos();
        let corner = |u: f32, v: f32| at.at(cx + u * cs - v * sn, cy + u * sn + v * cs);
        let corners = [corner(-hw, -hh), corner(hw, -hh), corner(hw, hh), corner(-hw, hh)];
        for i in 0..4 {
            painter.line_segment(
                [corners[i], corners[(i + 1) % 4]],
                Stroke::new(1.0, Color32::from_rgb(255, 220, 0)),
            );
        }
    }
    if t.skeleton {
        let px: Vec<Pos2> = p.pixels().iter().map(|q| at.at(q.x, q.y)).collect();
        for [a, b] in CONNECTIONS {
            painter.line_segment([px[a], px[b]], Stroke::new(2.0, Color32::WHITE));
        }
        for (i, q) in px.iter().enumerate().take(BODY_LANDMARKS) {
            painter.circle_filled(*q, 3.5, visibility_colour(p.landmarks[i].visibility));
        }
    }
}

/// LIF-Net's result: the person box and the crop (boxes), the 2-D joints on SMPL's kinematic
/// tree (skeleton), the COCO-17 3-D keypoints projected through the estimate's camera
/// (focal length, principal point the frame centre, as HMR2 renders).
pub fn draw_lifnet(painter: &egui::Painter, at: &Placement, r: &PoseResult, t: &Toggles) {
    let (e, body) = (&r.estimate, &r.estimate.body);
    if t.boxes {
        if let Some(b) = r.bbox {
            stroke_box(painter, at.rect_of(b), BOX);
        }
        if let Some(c) = &e.crop {
            let h = c.size / 2.0;
            let b = [c.center[0] - h, c.center[1] - h, c.center[0] + h, c.center[1] + h];
            painter.rect_stroke(
                at.rect_of(b),
                0.0,
                Stroke::new(1.0, Color32::from_rgb(255, 220, 0)),
                StrokeKind::Middle,
            );
        }
    }
    if t.skeleton && !body.keypoints2d.is_empty() {
        let joints: Vec<Option<[f32; 2]>> = body.keypoints2d.iter().take(24).map(|p| Some([p.x, p.y])).collect();
        let bones = (1..joints.len()).map(|i| [SMPL_PARENTS[i], i]);
        draw_skeleton(painter, at, &joints, None, bones);
    }
    if let (true, Some(f)) = (t.projected && body.in_camera, e.focal_length) {
        let [w, h] = at.frame_size;
        let k = [f, f, w as f64 / 2.0, h as f64 / 2.0];
        let p = body
            .keypoints_coco17
            .iter()
            .filter_map(|p| project(k, [p.x as f64, p.y as f64, p.z as f64]));
        draw_rings(painter, at, p, PROJECTED);
    }
}

/// VoxelPoseNet-SE's result: each person's input 2-D keypoints as a COCO-18 skeleton with
/// their confidences, and the found people's 3-D keypoints projected through the intrinsics.
pub fn draw_rgbd(painter: &egui::Painter, at: &Placement, r: &RgbdResult, t: &Toggles) {
    if t.skeleton {
        for person in &r.input {
            let joints: Vec<Option<[f32; 2]>> = person
                .iter()
                .map(|q| (q[0].is_finite() && q[1].is_finite() && q[2] > 0.0).then_some([q[0], q[1]]))
                .collect();
            let conf: Vec<f32> = person.iter().map(|q| q[2]).collect();
            let bones = posefuse::rgbd::COCO18_BONES.map(|[a, b]| [a as usize, b as usize]);
            draw_skeleton(painter, at, &joints, Some(&conf), bones);
        }
    }
    if t.projected {
        let k = r.intrinsics.map(f64::from);
        for p in r.people.iter().filter(|p| p.found) {
            let pts = p.keypoints3d.iter().filter_map(|q| project(k, q.map(f64::from)));
            draw_rings(painter, at, pts, PROJECTED);
        }
    }
}

/// The object pose: the projected 3-D box (green) and the object's axes (x red, y green, z
/// blue, half the diameter long) from its centre keypoint, the projected 3-D keypoints
/// (yellow rings) and the voted 2-D keypoints (red dots).
pub fn draw_object(painter: &egui::Painter, at: &Placement, r: &ObjectResult, t: &Toggles) {
    let k = [r.intrinsics.fx, r.intrinsics.fy, r.intrinsics.cx, r.intrinsics.cy];
    if let (true, Some(rot), Some(tr)) = (t.object, r.pose.rotation, r.pose.translation) {
        let proj = |p: posefuse::glam::DVec3| project(k, (rot * p + tr).to_array()).map(|[x, y]| at.at(x, y));
        let corners: Vec<Option<Pos2>> = r.object.corners3d.iter().map(|c| proj(c.as_dvec3())).collect();
        // clean-pvnet's corner order: index bits (x, y, z) = (4, 2, 1); an edge flips one bit.
        for a in 0..8usize {
            for b in (a + 1)..8 {
                if let (1, Some(p), Some(q)) = ((a ^ b).count_ones(), corners[a], corners[b]) {
                    painter.line_segment([p, q], Stroke::new(2.0, OBJECT_BOX));
                }
            }
        }
        let centre = r.object.center().as_dvec3();
        let len = r.object.diameter as f64 / 2.0;
        let axes = [
            (posefuse::glam::DVec3::X, Color32::from_rgb(255, 40, 40)),
            (posefuse::glam::DVec3::Y, Color32::from_rgb(40, 255, 40)),
            (posefuse::glam::DVec3::Z, Color32::from_rgb(60, 100, 255)),
        ];
        for (axis, colour) in axes {
            if let (Some(o), Some(e)) = (proj(centre), proj(centre + axis * len)) {
                painter.arrow(o, e - o, Stroke::new(2.0, colour));
            }
        }
    }
    if t.projected {
        if let (Some(rot), Some(tr)) = (r.pose.rotation, r.pose.translation) {
            let pts = r
                .object
                .keypoints3d
                .iter()
                .filter_map(|p| project(k, (rot * p.as_dvec3() + tr).to_array()));
            draw_rings(painter, at, pts, Color32::from_rgb(250, 220, 40));
        }
    }
    if t.skeleton {
        for (kp, &ok) in r.pose.keypoints2d.iter().zip(&r.pose.valid) {
            if ok {
                painter.circle_filled(at.at(kp[0], kp[1]), 3.0, VOTE);
            }
        }
    }
}

/// The mask as a translucent tint: [`MASK_TINT`] where set, transparent elsewhere.
pub fn mask_image(mask: &[bool], width: usize, height: usize) -> egui::ColorImage {
    let tint = Color32::from_rgba_unmultiplied(MASK_TINT[0], MASK_TINT[1], MASK_TINT[2], MASK_TINT[3]);
    let pixels = (0..width * height)
        .map(|i| {
            if mask.get(i).copied().unwrap_or(false) {
                tint
            } else {
                Color32::TRANSPARENT
            }
        })
        .collect();
    egui::ColorImage::new([width, height], pixels)
}

/// The inlier counts (0 to `max`) as a heat map: jet colours, transparent at 0.
pub fn heat_image(heat: &[u8], max: usize, width: usize, height: usize) -> egui::ColorImage {
    let max = max.max(1) as f32;
    let jet = posefuse::engine::jet_colormap();
    let pixels = (0..width * height)
        .map(|i| match heat.get(i).copied().unwrap_or(0) {
            0 => Color32::TRANSPARENT,
            n => {
                let v = (n as f32 / max).clamp(0.0, 1.0);
                let [r, g, b] = jet[(v * 255.0).round() as usize];
                Color32::from_rgba_unmultiplied(r, g, b, 170)
            }
        })
        .collect();
    egui::ColorImage::new([width, height], pixels)
}
