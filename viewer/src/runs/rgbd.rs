//! VoxelPoseNet-SE (`posefuse pose-rgbd`) on a worker thread: the depth map and each person's
//! 2-D keypoints (given, or BlazePose's COCO-18 on the registered colour frame) to 3-D
//! keypoints. The estimator comes back with the result so the 3-D view can draw its keypoint
//! buffers on the shared device.

use std::time::Instant;

use posefuse::engine::{stage_times, CompileOptions, Gpu, Weights};
use posefuse::keypoints::{BlazePose, LandmarkModel};
use posefuse::models::voxelposenet::Config;
use posefuse::pose::Frame;
use posefuse::rgbd::{DepthMap, Person, VoxelPoseEstimator};

use super::{RunReport, Stages};
use crate::worker::Job;

/// VoxelPoseNet-SE's model and inputs besides the depth, as `posefuse pose-rgbd` takes them.
#[derive(Clone)]
pub struct RgbdSpec {
    /// The voxelposenet config.
    pub config: Config,
    /// The network's weights.
    pub weights: Weights,
    /// Each person's K keypoints `(u, v, confidence)` (`--keypoints`); `None`: BlazePose's on
    /// the colour frame (`--rgb`).
    pub people: Option<Vec<Vec<[f32; 3]>>>,
    /// BlazePose's models (folder, landmark model), with `--rgb`.
    pub detector: (std::path::PathBuf, LandmarkModel),
    /// The depth camera's intrinsics fx, fy, cx, cy in pixels.
    pub intrinsics: [f32; 4],
}

/// A finished VoxelPoseNet-SE run.
pub struct RgbdResult {
    /// Each person's result.
    pub people: Vec<Person>,
    /// The 2-D keypoints it ran on, per person.
    pub input: Vec<Vec<[f32; 3]>>,
    /// The intrinsics (for projecting the 3-D keypoints).
    pub intrinsics: [f32; 4],
    /// Wall times and memory.
    pub report: RunReport,
    /// The estimator, whose keypoint buffers hold the result on the GPU.
    pub estimator: VoxelPoseEstimator,
}

/// Starts VoxelPoseNet-SE on `depth` (and `frame` for BlazePose's keypoints).
pub fn spawn(
    gpu: &Gpu,
    spec: RgbdSpec,
    depth: DepthMap,
    frame: Option<Frame>,
    on_done: impl FnOnce() + Send + 'static,
) -> Job<RgbdResult> {
    let gpu = gpu.clone();
    Job::spawn("voxelposenet", move || run(&gpu, spec, &depth, frame.as_ref()), on_done)
}

fn run(gpu: &Gpu, spec: RgbdSpec, depth: &DepthMap, frame: Option<&Frame>) -> Result<RgbdResult, String> {
    let mut wall = Vec::new();
    let input = match (spec.people, frame) {
        (Some(p), _) => p,
        (None, Some(frame)) => {
            let t = Instant::now();
            let (dir, model) = &spec.detector;
            let mut bp =
                BlazePose::open(gpu, dir, *model, Default::default()).map_err(|e| format!("BlazePose: {e}"))?;
            let est = bp.estimate(frame).map_err(|e| format!("BlazePose: {e}"))?;
            wall.push(("BlazePose keypoints".to_string(), t.elapsed()));
            est.pose.iter().map(|p| p.coco18()).collect()
        }
        (None, None) => return Err("VoxelPoseNet-SE needs --keypoints or --rgb".into()),
    };
    let t = Instant::now();
    let profile = CompileOptions {
        profile: true,
        ..Default::default()
    };
    let mut estimator = VoxelPoseEstimator::with_options(gpu, &spec.config, spec.weights, profile)
        .map_err(|e| format!("VoxelPoseNet-SE: {e}"))?;
    wall.push(("load".to_string(), t.elapsed()));
    let t = Instant::now();
    let people = estimator
        .estimate(depth, &input, spec.intrinsics)
        .map_err(|e| format!("VoxelPoseNet-SE: {e}"))?;
    wall.push(("compile + estimate".to_string(), t.elapsed()));
    let memory = estimator
        .memory_reports()
        .into_iter()
        .map(|(n, r)| (n.to_string(), r))
        .collect();
    Ok(RgbdResult {
        people,
        input,
        intrinsics: spec.intrinsics,
        report: RunReport {
            wall,
            stages: match estimator.timings() {
                Ok(Some(t)) => Stages::Measured(stage_times(&t)),
                Ok(None) if !gpu.supports_timestamps() => Stages::Unsupported,
                // Nobody found: the keypoint graph did not run.
                Ok(None) => Stages::Measured(Vec::new()),
                Err(e) => Stages::Failed(e.to_string()),
            },
            memory,
        },
        estimator,
    })
}
