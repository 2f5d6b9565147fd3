//! 2-D and 3-D body keypoints from a camera frame with MediaPipe's BlazePose (the models in
//! `assets/blazepose`, converted from npm `@mediapipe/pose`): the pipeline behind
//! `posefuse keypoints`, the person box of `posefuse pose` and the 2-D keypoints of
//! `posefuse pose-rgbd`.
//!
//! [`BlazePose`] compiles the detector and the landmark model once per frame size (cached)
//! on the device it is handed. [`estimate`](BlazePose::estimate) uploads the frame once, runs
//! the detector (letterbox crop and network on the GPU; anchors, decoding and weighted NMS on
//! the host), crops the first person's rotated ROI and runs the landmark model, then refines
//! and projects the landmarks ([`posefuse_models::blazepose`]). Like MediaPipe's legacy Pose
//! solution it reports one person: the detection with the highest score.

use std::collections::HashMap;
use std::path::Path;

use glam::{Vec2, Vec3};
use posefuse_engine::{CompiledGraph, ExecError, Gpu, MemoryReport, Tensor, Weights};
use posefuse_models::blazepose::{self, detect, landmarks, Options, TfliteModel};
use posefuse_models::{tflite, ModelError};

use crate::pose::Frame;

pub use posefuse_models::blazepose::detect::{Detection, Roi};
pub use posefuse_models::blazepose::landmarks::Landmark;

/// Errors of the keypoint pipeline.
#[derive(Debug, thiserror::Error)]
pub enum KeypointError {
    /// A model file is missing, malformed or not the model expected.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Compiling or running on the device failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
    /// A model's graph file could not be read.
    #[error("{path}: {source} (the lite model and the detector are in assets/blazepose; make full and heavy with tools/fetch_blazepose.py and tools/convert_tflite.py, see assets/blazepose/README.md)")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A model's graph file is not JSON (or repeats a key).
    #[error("{path}: {what}")]
    Parse {
        /// The file.
        path: std::path::PathBuf,
        /// The parser's message.
        what: String,
    },
    /// The frame is malformed.
    #[error("{what}: expected {expected}, found {found}")]
    Input {
        /// The input.
        what: String,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
}

/// BlazePose's landmark models.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LandmarkModel {
    /// `pose_landmark_lite` (committed in `assets/blazepose`).
    Lite,
    /// `pose_landmark_full` (made by `tools/fetch_blazepose.py` + `tools/convert_tflite.py`).
    Full,
    /// `pose_landmark_heavy` (likewise).
    Heavy,
}

impl LandmarkModel {
    /// The converted files' stem.
    pub fn stem(self) -> &'static str {
        match self {
            LandmarkModel::Lite => "pose_landmark_lite",
            LandmarkModel::Full => "pose_landmark_full",
            LandmarkModel::Heavy => "pose_landmark_heavy",
        }
    }
}

/// Reads a converted TFLite model (`STEM.json` + `STEM.safetensors`) from `dir`.
pub fn load_model(dir: &Path, stem: &str) -> Result<TfliteModel, KeypointError> {
    let json_path = dir.join(format!("{stem}.json"));
    let text = std::fs::read_to_string(&json_path).map_err(|source| KeypointError::Read {
        path: json_path.clone(),
        source,
    })?;
    let json: serde_json::Value = crate::json::from_str(&text).map_err(|e| KeypointError::Parse {
        path: json_path.clone(),
        what: e.to_string(),
    })?;
    let config = tflite::Config::from_json(&json)?;
    let weights = Weights::open(dir.join(format!("{stem}.safetensors"))).map_err(ModelError::from)?;
    Ok(TfliteModel { config, weights })
}

/// The directory of the committed models (`assets/blazepose` of this crate's source).
pub fn default_model_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets").join("blazepose")
}

/// One person's pose, as MediaPipe's Pose solution reports it.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct PoseLandmarks {
    /// The detection (normalised to the frame) the ROI came from.
    pub detection: Detection,
    /// The landmark model's crop (normalised to the frame).
    pub roi: Roi,
    /// The 33 body landmarks then the 6 auxiliary points, normalised to the frame (x, y in
    /// [0, 1] inside it; z in x's units), with visibility and presence.
    pub landmarks: Vec<Landmark>,
    /// The same points in metres about the hips (the world landmarks).
    pub world: Vec<Vec3>,
    /// The presence flag (the probability that a person is in the ROI).
    pub presence: f32,
    /// The frame size (W, H) the landmarks are normalised to.
    pub frame_size: [usize; 2],
    /// With [`Options::segmentation`]: the probability that each frame pixel shows the person,
    /// row-major H × W (0 outside the ROI).
    pub mask: Option<Vec<f32>>,
}

impl PoseLandmarks {
    /// The landmarks in frame pixels.
    pub fn pixels(&self) -> Vec<Vec2> {
        let [w, h] = self.frame_size.map(|v| v as f32);
        self.landmarks.iter().map(|l| Vec2::new(l.x * w, l.y * h)).collect()
    }

    /// The detection's box in frame pixels `[x0, y0, x1, y1]`.
    pub fn bbox(&self) -> [f64; 4] {
        let [w, h] = self.frame_size.map(|v| v as f64);
        let d = &self.detection;
        [
            d.xmin as f64 * w,
            d.ymin as f64 * h,
            (d.xmin + d.width) as f64 * w,
            (d.ymin + d.height) as f64 * h,
        ]
    }
}

/// What one frame gives: the detections (after NMS, normalised to the frame) and the pose of
/// the first, when its presence passes.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct KeypointEstimate {
    /// Every detection after NMS, best first.
    pub detections: Vec<Detection>,
    /// The first detection's pose; `None` without a detection or when the landmark model's
    /// presence flag is below [`Options::min_presence`].
    pub pose: Option<PoseLandmarks>,
}

/// BlazePose compiled on a device.
pub struct BlazePose {
    gpu: Gpu,
    detector: TfliteModel,
    landmark_model: TfliteModel,
    options: Options,
    anchors: Vec<detect::Anchor>,
    /// (H, W) → the compiled graphs and the frame buffer they read.
    graphs: HashMap<(usize, usize), FrameGraphs>,
}

/// The graphs of one frame size and the device copy of the frame both read (written each
/// frame, allocated once).
struct FrameGraphs {
    detector: CompiledGraph,
    landmarks: CompiledGraph,
    frame: Tensor,
}

impl BlazePose {
    /// The pipeline from the committed detector and `model` in `dir`.
    pub fn open(gpu: &Gpu, dir: &Path, model: LandmarkModel, options: Options) -> Result<Self, KeypointError> {
        let detector = load_model(dir, "pose_detection")?;
        let landmark_model = load_model(dir, model.stem())?;
        Self::new(gpu, detector, landmark_model, options)
    }

    /// The pipeline from loaded models (checked now: inputs, output names and shapes).
    pub fn new(
        gpu: &Gpu,
        detector: TfliteModel,
        landmark_model: TfliteModel,
        options: Options,
    ) -> Result<Self, KeypointError> {
        // Build once at a small size so a wrong model fails here, not at the first frame.
        blazepose::detector_graph(&detector, [8, 8])?;
        blazepose::landmark_graph(&landmark_model, [8, 8], options.segmentation)?;
        Ok(BlazePose {
            gpu: gpu.clone(),
            detector,
            landmark_model,
            options,
            anchors: detect::ssd_anchors(&detect::AnchorOptions::pose_detector()),
            graphs: HashMap::new(),
        })
    }

    /// The options.
    pub fn options(&self) -> &Options {
        &self.options
    }

    /// The engine's memory reports of the detector and the landmark graph compiled for a
    /// `width` × `height` frame; `None` before the first frame of that size.
    pub fn memory_reports(&self, width: usize, height: usize) -> Option<[MemoryReport; 2]> {
        let g = self.graphs.get(&(height, width))?;
        Some([g.detector.report().clone(), g.landmarks.report().clone()])
    }

    /// The detections and the first person's landmarks in `frame` (8-bit values as f32).
    /// Blocks until both models are read back (bounded by the compile options' wait).
    pub fn estimate(&mut self, frame: &Frame) -> Result<KeypointEstimate, KeypointError> {
        let (w, h) = (frame.width, frame.height);
        if w == 0 || h == 0 || w.checked_mul(h).and_then(|n| n.checked_mul(3)) != Some(frame.rgb.len()) {
            return Err(KeypointError::Input {
                what: "frame".into(),
                expected: "width · height · 3 values, W, H ≥ 1".into(),
                found: format!("{} for {w} × {h}", frame.rgb.len()),
            });
        }
        if let Some(i) = frame.rgb.iter().position(|v| !(0.0..=255.0).contains(v)) {
            return Err(KeypointError::Input {
                what: "frame".into(),
                expected: "8-bit values 0 to 255".into(),
                found: format!("{} at index {i}", frame.rgb[i]),
            });
        }
        if !self.graphs.contains_key(&(h, w)) {
            let detector = CompiledGraph::compile(&self.gpu, &blazepose::detector_graph(&self.detector, [h, w])?)?;
            let g = blazepose::landmark_graph(&self.landmark_model, [h, w], self.options.segmentation)?;
            let landmarks = CompiledGraph::compile(&self.gpu, &g)?;
            let frame = Tensor::upload(&self.gpu, &[h, w, 3], &frame.rgb).map_err(ExecError::from)?;
            self.graphs.insert(
                (h, w),
                FrameGraphs {
                    detector,
                    landmarks,
                    frame,
                },
            );
        }
        let graphs = self.graphs.get_mut(&(h, w)).expect("inserted above");
        let t = &graphs.frame;
        self.gpu
            .queue()
            .write_buffer(t.buffer(), t.offset(), bytemuck::cast_slice(&frame.rgb));
        Self::run(graphs, [w, h], &self.anchors, &self.options)
    }

    fn run(
        graphs: &mut FrameGraphs,
        size: [usize; 2],
        anchors: &[detect::Anchor],
        opts: &Options,
    ) -> Result<KeypointEstimate, KeypointError> {
        let FrameGraphs {
            detector: det_graph,
            landmarks: lm_graph,
            frame: pixels,
        } = graphs;
        let (matrix, padding) = blazepose::letterbox_matrix(size);
        det_graph.set_input_tensor("frame", pixels)?;
        det_graph.set_input("matrix", &matrix)?;
        let out = det_graph.run_and_read(&["Identity", "Identity_1"])?;
        let (boxes, scores) = (
            out.f32("Identity").unwrap_or_default(),
            out.f32("Identity_1").unwrap_or_default(),
        );
        let mut decode = detect::DecodeOptions::pose_detector();
        decode.min_score = opts.min_detection_score;
        let detections: Vec<Detection> =
            detect::weighted_nms(detect::decode(&boxes, &scores, anchors, &decode), opts.nms_iou)
                .iter()
                .map(|d| detect::remove_letterbox(d, padding))
                .collect();
        let Some(first) = detections.first().copied() else {
            return Ok(KeypointEstimate { detections, pose: None });
        };
        let roi = detect::roi_from_detection(&first, size);
        let crop = blazepose::roi_matrix(&roi, size);
        lm_graph.set_input_tensor("frame", pixels)?;
        lm_graph.set_input("matrix", &crop)?;
        let mut names = vec!["Identity", "Identity_1", "Identity_3", "Identity_4"];
        if opts.segmentation {
            lm_graph.set_input("mask_transform", &blazepose::mask_transform(&crop)?)?;
            names.push("mask");
        }
        let out = lm_graph.run_and_read(&names)?;
        let get = |n: &str| out.f32(n).unwrap_or_default();
        let presence = get("Identity_1").first().copied().unwrap_or(0.0);
        if presence.is_nan() || presence < opts.min_presence {
            return Ok(KeypointEstimate { detections, pose: None });
        }
        let side = blazepose::LANDMARK_SIZE;
        let mut lms = landmarks::decode(&get("Identity"), [side, side]);
        landmarks::refine_from_heatmap(
            &mut lms,
            &get("Identity_3"),
            [64, 64],
            opts.refine_kernel,
            opts.min_refine_confidence,
        );
        let projected = landmarks::project(&lms, &roi);
        let world = landmarks::world(&get("Identity_4"), &roi)
            .into_iter()
            .map(Vec3::from_array)
            .collect();
        Ok(KeypointEstimate {
            detections,
            pose: Some(PoseLandmarks {
                detection: first,
                roi,
                landmarks: projected,
                world,
                presence,
                frame_size: size,
                mask: out.f32("mask"),
            }),
        })
    }
}

impl KeypointEstimate {
    /// The estimate as JSON, in frame pixels: `detections` (score, `box` [x0, y0, x1, y1],
    /// `keypoints` 4 × [x, y]) and `pose` (null when absent): `presence`, `roi` (`center`,
    /// `size` in pixels, `rotation` in radians), `landmarks` (33 body landmarks by name then
    /// the 6 auxiliary points: `x`, `y` pixels, `z` in x's pixel scale, `visibility`,
    /// `presence`) and `world_landmarks` (39 × [x, y, z] metres about the hips).
    pub fn to_json(&self, frame_size: [usize; 2]) -> serde_json::Value {
        let [w, h] = frame_size.map(|v| v as f64);
        let px = |x: f32, y: f32| [x as f64 * w, y as f64 * h];
        let detections: Vec<serde_json::Value> = self
            .detections
            .iter()
            .map(|d| {
                let [x0, y0] = px(d.xmin, d.ymin);
                let [x1, y1] = px(d.xmin + d.width, d.ymin + d.height);
                serde_json::json!({
                    "score": d.score,
                    "box": [x0, y0, x1, y1],
                    "keypoints": d.keypoints.iter().map(|k| px(k[0], k[1])).collect::<Vec<_>>(),
                })
            })
            .collect();
        let pose = self.pose.as_ref().map(|p| {
            let names = landmarks::NAMES.iter().map(|n| n.to_string());
            let aux = (0..landmarks::LANDMARKS - landmarks::BODY_LANDMARKS).map(|i| format!("auxiliary_{i}"));
            // The pixels as PoseLandmarks::pixels gives them (f32), so that a file of them
            // round-trips to the same numbers.
            let lms: Vec<serde_json::Value> = p
                .landmarks
                .iter()
                .zip(p.pixels())
                .zip(names.chain(aux))
                .map(|((l, q), name)| {
                    serde_json::json!({
                        "name": name, "x": q.x, "y": q.y, "z": l.z * w as f32,
                        "visibility": l.visibility, "presence": l.presence,
                    })
                })
                .collect();
            serde_json::json!({
                "presence": p.presence,
                "roi": {
                    "center": px(p.roi.x_center, p.roi.y_center),
                    "size": px(p.roi.width, p.roi.height),
                    "rotation": p.roi.rotation,
                },
                "landmarks": lms,
                "world_landmarks": p.world.iter().map(|v| v.to_array()).collect::<Vec<_>>(),
            })
        });
        serde_json::json!({
            "frame_size": frame_size,
            "detections": detections,
            "pose": pose,
        })
    }
}

impl PoseLandmarks {
    /// A person box `[x0, y0, x1, y1]` in frame pixels for models that crop one (HMR2,
    /// LIF-Net): the bounding box of the 33 body landmarks, clipped to the frame. (The
    /// detector's own box covers the face, not the body.)
    pub fn body_box(&self) -> [f64; 4] {
        let [w, h] = self.frame_size.map(|v| v as f64);
        let px = self.pixels();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in px.iter().take(landmarks::BODY_LANDMARKS) {
            let (x, y) = (p.x as f64, p.y as f64);
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
        [x0.clamp(0.0, w), y0.clamp(0.0, h), x1.clamp(0.0, w), y1.clamp(0.0, h)]
    }

    /// OpenPose's COCO-18 keypoints `(x, y, confidence)` in frame pixels (the input of
    /// VoxelPoseNet-SE): [`landmarks::coco18`], confidence the visibility.
    pub fn coco18(&self) -> Vec<[f32; 3]> {
        let px: Vec<[f32; 2]> = self.pixels().iter().map(|p| p.to_array()).collect();
        let vis: Vec<f32> = self.landmarks.iter().map(|l| l.visibility).collect();
        landmarks::coco18(&px, &vis)
    }
}
