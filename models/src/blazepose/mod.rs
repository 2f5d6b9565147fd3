//! MediaPipe BlazePose (legacy Pose, CPU graph): a person detector, then the landmark model
//! on a rotated crop around the person, both TFLite graphs ([`crate::tflite`]) behind a crop
//! on the GPU ([`Graph::warp_perspective_u8`]: OpenCV 4's fixed-point warp, as MediaPipe's
//! CPU `ImageToTensorCalculator` crops). This module holds the graphs and the host steps
//! between them; `posefuse::keypoints` runs them frame by frame.
//!
//! 1. Detector input: the frame letterboxed into 224 × 224 (zero border), values in [−1, 1].
//! 2. [`detect`]: 2254 SSD anchors, decoding, scores ≥ 0.5, weighted NMS at IoU 0.3, letterbox
//!    removal; the ROI of the first detection (keypoints 0 → 1, rotation, square, × 1.25).
//! 3. Landmark input: the ROI cropped to 256 × 256 (replicate border), values in [0, 1].
//! 4. [`landmarks`]: 39 landmarks, heatmap refinement, projection to the frame, world
//!    landmarks, the pose presence flag.

pub mod detect;
pub mod landmarks;

use std::collections::HashMap;

use posefuse_engine::{Graph, MemoryBudget, Weights};

use crate::tflite;
use crate::ModelError;
use detect::Roi;

/// The model in error messages.
pub const NAME: &str = "blazepose";

/// The detector's input side.
pub const DETECTOR_SIZE: usize = 224;

/// The landmark model's input side.
pub const LANDMARK_SIZE: usize = 256;

/// A TFLite model: its converted graph and weights.
pub struct TfliteModel {
    /// The graph (`tools/convert_tflite.py`'s JSON).
    pub config: tflite::Config,
    /// Its constants.
    pub weights: Weights,
}

/// What each model must provide: input side and output tensor names with their shapes.
const DETECTOR_OUTPUTS: [(&str, &[usize]); 2] = [("Identity", &[1, 2254, 12]), ("Identity_1", &[1, 2254, 1])];
const LANDMARK_OUTPUTS: [(&str, &[usize]); 5] = [
    ("Identity", &[1, 195]),
    ("Identity_1", &[1, 1]),
    ("Identity_2", &[1, 256, 256, 1]),
    ("Identity_3", &[1, 64, 64, 39]),
    ("Identity_4", &[1, 117]),
];

/// Checks that `m` is the model BlazePose expects here: one `(1, side, side, 3)` input and the
/// named outputs.
fn check_model(what: &str, m: &tflite::Config, side: usize, outputs: &[(&str, &[usize])]) -> Result<(), ModelError> {
    let input = match m.inputs.as_slice() {
        [i] => &m.tensors[*i],
        _ => {
            return Err(ModelError::config(
                NAME,
                format!("{what} inputs"),
                "one",
                m.inputs.len().to_string(),
            ))
        }
    };
    if input.shape != [1, side, side, 3] {
        return Err(ModelError::config(
            NAME,
            format!("{what} input {:?}", input.name),
            format!("(1, {side}, {side}, 3)"),
            format!("{:?}", input.shape),
        ));
    }
    for (name, shape) in outputs {
        let found = m.outputs.iter().map(|&i| &m.tensors[i]).find(|t| t.name == *name);
        match found {
            Some(t) if t.shape == *shape => {}
            Some(t) => {
                return Err(ModelError::config(
                    NAME,
                    format!("{what} output {name}"),
                    format!("{shape:?}"),
                    format!("{:?}", t.shape),
                ))
            }
            None => {
                return Err(ModelError::config(
                    NAME,
                    format!("{what} outputs"),
                    format!("one named {name} {shape:?}"),
                    "none",
                ))
            }
        }
    }
    Ok(())
}

/// The crop of a TFLite model's input from a frame, then the model.
fn crop_then_model(
    m: &TfliteModel,
    frame: [usize; 2],
    side: usize,
    replicate: bool,
    range: (f32, f32),
    outputs: &[(&str, &[usize])],
) -> Result<(Graph, HashMap<String, posefuse_engine::Value>), ModelError> {
    let [h, w] = frame;
    let mut g = Graph::for_budget(MemoryBudget::PORTABLE);
    let image = g.input("frame", &[h, w, 3])?;
    let matrix = g.input("matrix", &[9])?;
    // MediaPipe's GetValueRangeTransformation from [0, 255].
    let scale = (range.1 - range.0) / 255.0;
    let crop = g.warp_perspective_u8(image, matrix, [side, side], replicate, scale, range.0)?;
    let x = g.reshape(crop, &[1, side as isize, side as isize, 3])?;
    let input = m.config.tensors[m.config.inputs[0]].name.clone();
    let outs = g.scoped("model", |g| {
        tflite::forward(g, &m.config, &m.weights, &HashMap::from([(input, x)]))
    })?;
    for (name, _) in outputs {
        g.output(name, outs[*name])?;
    }
    g.output("crop", crop)?;
    Ok((g, outs))
}

/// The detector on a `(H, W, 3)` 8-bit frame: inputs `frame` and `matrix`
/// ([`letterbox_matrix`]), outputs `Identity (1, 2254, 12)` boxes, `Identity_1 (1, 2254, 1)`
/// score logits and `crop` (224, 224, 3) in [−1, 1].
pub fn detector_graph(m: &TfliteModel, frame: [usize; 2]) -> Result<Graph, ModelError> {
    check_model("detector", &m.config, DETECTOR_SIZE, &DETECTOR_OUTPUTS)?;
    Ok(crop_then_model(m, frame, DETECTOR_SIZE, false, (-1.0, 1.0), &DETECTOR_OUTPUTS)?.0)
}

/// The landmark model on a `(H, W, 3)` 8-bit frame: inputs `frame` and `matrix`
/// ([`roi_matrix`]), outputs `Identity (1, 195)` landmarks, `Identity_1 (1, 1)` presence,
/// `Identity_2 (1, 256, 256, 1)` segmentation logits, `Identity_3 (1, 64, 64, 39)` heatmap,
/// `Identity_4 (1, 117)` world landmarks and `crop` (256, 256, 3) in [0, 1]. With
/// `segmentation`, also input `mask_transform` (6,) ([`mask_transform`]) and output `mask`
/// (1, H, W): the sigmoid of the logits warped back into the frame (bilinear, zero outside
/// the ROI), the legacy solution's `segmentation_mask`.
pub fn landmark_graph(m: &TfliteModel, frame: [usize; 2], segmentation: bool) -> Result<Graph, ModelError> {
    check_model("landmark model", &m.config, LANDMARK_SIZE, &LANDMARK_OUTPUTS)?;
    let (mut g, outs) = crop_then_model(m, frame, LANDMARK_SIZE, true, (0.0, 1.0), &LANDMARK_OUTPUTS)?;
    if segmentation {
        let logits = outs["Identity_2"];
        let probability = g.sigmoid(logits)?;
        let side = LANDMARK_SIZE as isize;
        let plane = g.reshape(probability, &[side, side, 1])?;
        let transform = g.input("mask_transform", &[6])?;
        let identity = g.weight("mask_identity_norm", &[2], vec![0.0, 1.0])?;
        let mask = g.warp_affine(plane, transform, identity, frame, 0)?;
        g.output("mask", mask)?;
    }
    Ok(g)
}

/// The frame → crop pixel map of the mask warp: the inverse of [`roi_matrix`]'s affine part
/// (computed in f64), as `warp_affine`'s `inverse_transform`.
pub fn mask_transform(crop_matrix: &[f32; 9]) -> Result<[f32; 6], ModelError> {
    let m = crop_matrix.map(f64::from);
    posefuse_engine::graph::invert_affine([m[0], m[1], m[2], m[3], m[4], m[5]])
        .map(|inv| inv.map(|v| v as f32))
        .ok_or_else(|| {
            ModelError::input(
                NAME,
                "roi",
                "a region of positive size",
                format!("crop matrix {crop_matrix:?}"),
            )
        })
}

/// A rotated rectangle in pixels (centre, size, radians) onto a `side × side` tensor, as
/// MediaPipe's OpenCV crop maps it: `cv::RotatedRect`'s corners (computed in f32) onto the
/// tensor's pixel corners (0, 0) … (side, side). Returns the destination → source matrix
/// (row-major 3 × 3) [`Graph::warp_perspective_u8`] takes.
pub fn rect_matrix(center: [f32; 2], size: [f32; 2], rotation: f32, side: usize) -> [f32; 9] {
    // cv::RotatedRect::points, f32 as OpenCV computes them: 0 bottom-left, 1 top-left,
    // 2 top-right (3 bottom-right follows).
    // MediaPipe passes degrees in f32; RotatedRect::points converts back in f64.
    let degrees = rotation * 180.0 / std::f32::consts::PI;
    let angle = f64::from(degrees) * std::f64::consts::PI / 180.0;
    let b = angle.cos() as f32 * 0.5;
    let a = angle.sin() as f32 * 0.5;
    let [cx, cy] = center;
    let [w, h] = size;
    let p0 = [cx - a * h - b * w, cy + b * h - a * w];
    let p1 = [cx + a * h - b * w, cy - b * h - a * w];
    let p2 = [2.0 * cx - p0[0], 2.0 * cy - p0[1]];
    // Destination (x, y) ↦ p1 + (p2 − p1)·x/side + (p0 − p1)·y/side: the affine map
    // getPerspectiveTransform finds for these corners, inverted.
    let s = side as f64;
    let (p0, p1, p2) = (p0.map(f64::from), p1.map(f64::from), p2.map(f64::from));
    [
        ((p2[0] - p1[0]) / s) as f32,
        ((p0[0] - p1[0]) / s) as f32,
        p1[0] as f32,
        ((p2[1] - p1[1]) / s) as f32,
        ((p0[1] - p1[1]) / s) as f32,
        p1[1] as f32,
        0.0,
        0.0,
        1.0,
    ]
}

/// The detector's letterbox: the whole `frame` (W, H), padded to a square about its centre,
/// onto 224 × 224; and the padding (left, top, right, bottom) as fractions of the square.
pub fn letterbox_matrix(frame: [usize; 2]) -> ([f32; 9], [f32; 4]) {
    let [w, h] = frame.map(|v| v as f32);
    let side = w.max(h);
    let m = rect_matrix([w / 2.0, h / 2.0], [side, side], 0.0, DETECTOR_SIZE);
    (m, detect::letterbox_padding(frame, [DETECTOR_SIZE, DETECTOR_SIZE]))
}

/// The landmark crop of `roi` (normalised to `frame` (W, H)).
pub fn roi_matrix(roi: &Roi, frame: [usize; 2]) -> [f32; 9] {
    let [w, h] = frame.map(|v| v as f32);
    rect_matrix(
        [roi.x_center * w, roi.y_center * h],
        [roi.width * w, roi.height * h],
        roi.rotation,
        LANDMARK_SIZE,
    )
}

/// Values of the pipeline that are design choices, with MediaPipe's defaults.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Options {
    /// Detections below this score are dropped (0.5).
    pub min_detection_score: f32,
    /// Weighted NMS merges detections overlapping by more than this IoU (0.3).
    pub nms_iou: f32,
    /// Heatmap refinement window (9: what the released wheels do; the graph's config says 7).
    pub refine_kernel: usize,
    /// Refine only where the window's confidence reaches this (0.5).
    pub min_refine_confidence: f32,
    /// A pose is reported when the presence flag reaches this (0.5).
    pub min_presence: f32,
    /// Also compute the segmentation mask in the frame (false, as the solution's default).
    pub segmentation: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            min_detection_score: 0.5,
            nms_iou: 0.3,
            refine_kernel: 9,
            min_refine_confidence: 0.5,
            min_presence: 0.5,
            segmentation: false,
        }
    }
}
