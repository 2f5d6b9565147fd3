//! PVNet / mm-PVNet (`posefuse pose-object`) on a worker thread, with the estimator's maps kept
//! (the mask and the vector field) for the overlays, and the RANSAC inlier heat map computed
//! there from them.

use std::time::Instant;

use posefuse::engine::{Gpu, Weights};
use posefuse::geometry::pnp::Intrinsics;
use posefuse::object::{ObjectFrame, ObjectMaps, ObjectNetwork, ObjectPose, ObjectPoseEstimator, PnpChoice};
use posefuse::object_model::ObjectModel;
use posefuse::rgbd::DepthMap;

use super::{RunReport, Stages};
use crate::worker::Job;

/// The network and inputs besides the frame and depth, as `posefuse pose-object` takes them.
#[derive(Clone)]
pub struct ObjectSpec {
    /// PVNet or mm-PVNet with its config (K agreeing with the object file).
    pub network: ObjectNetwork,
    /// The network's weights.
    pub weights: Weights,
    /// The object file: 3-D keypoints, corners, diameter.
    pub object: ObjectModel,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// How the pose is solved.
    pub pnp: PnpChoice,
}

/// A finished object pose run.
pub struct ObjectResult {
    /// The pose and the votes.
    pub pose: ObjectPose,
    /// The mask and vector field of the frame.
    pub maps: ObjectMaps,
    /// Per pixel (row-major), how many keypoints' voted positions its vote supports
    /// ([`inlier_heat`]).
    pub heat: Vec<u8>,
    /// The object file (for the projected box and keypoints).
    pub object: ObjectModel,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Wall times and memory.
    pub report: RunReport,
}

/// Starts the object estimator on the frame (8-bit RGB, `width × height`) and, for mm-PVNet,
/// the registered depth.
pub fn spawn(
    gpu: &Gpu,
    spec: ObjectSpec,
    frame: (usize, usize, Vec<u8>),
    depth: Option<DepthMap>,
    on_done: impl FnOnce() + Send + 'static,
) -> Job<ObjectResult> {
    let gpu = gpu.clone();
    Job::spawn("pvnet", move || run(&gpu, spec, frame, depth.as_ref()), on_done)
}

fn run(
    gpu: &Gpu,
    spec: ObjectSpec,
    (width, height, rgb): (usize, usize, Vec<u8>),
    depth: Option<&DepthMap>,
) -> Result<ObjectResult, String> {
    let t = Instant::now();
    let mut est = ObjectPoseEstimator::new(gpu, spec.network, spec.weights, &spec.object.keypoints3d, spec.pnp)
        .map_err(|e| format!("object estimator: {e}"))?;
    est.keep_maps(true);
    let load = t.elapsed();
    let t = Instant::now();
    let frame = ObjectFrame {
        width,
        height,
        rgb: &rgb,
        depth,
        intrinsics: spec.intrinsics,
    };
    let pose = est.estimate(&frame).map_err(|e| format!("object estimator: {e}"))?;
    let estimate = t.elapsed();
    let maps = est.maps().cloned().unwrap_or_default();
    let heat = inlier_heat(&maps, &pose, width, height, est.inlier_threshold());
    let memory = est
        .memory_reports()
        .into_iter()
        .map(|((b, h, w), r)| (format!("graph {b}x{h}x{w}"), r))
        .collect();
    Ok(ObjectResult {
        heat,
        maps,
        object: spec.object,
        intrinsics: spec.intrinsics,
        report: RunReport {
            wall: vec![
                ("load + check weights".into(), load),
                ("compile + estimate".into(), estimate),
                (
                    "of which GPU (upload, network, voting, read-back)".into(),
                    ms(pose.timings[0]),
                ),
                ("of which PnP".into(), ms(pose.timings[1])),
            ],
            stages: Stages::NotExposed,
            memory,
        },
        pose,
    })
}

fn ms(v: f64) -> std::time::Duration {
    std::time::Duration::from_secs_f64((v / 1e3).max(0.0))
}

/// The RANSAC inlier votes per pixel: for each foreground pixel `p` and each valid keypoint
/// `k`, clean-pvnet's inlier test of `p`'s vote (its vector `v_k(p)` in `maps.vertex`) against
/// the keypoint's voted position `h_k`: `cos(v_k(p), h_k − p) > threshold`. The count of
/// keypoints it supports (0 to K) per pixel, row-major; zeros off the mask. The voted
/// position stands in for the winning hypothesis (which the voting refines into it and does not
/// read back).
pub fn inlier_heat(maps: &ObjectMaps, pose: &ObjectPose, width: usize, height: usize, threshold: f32) -> Vec<u8> {
    let plane = width * height;
    let k = pose.keypoints2d.len();
    let mut heat = vec![0u8; plane];
    if maps.mask.len() != plane || maps.vertex.len() != 2 * k * plane {
        return heat;
    }
    for (i, h) in heat.iter_mut().enumerate() {
        if !maps.mask[i] {
            continue;
        }
        let (x, y) = ((i % width) as f32, (i / width) as f32);
        let mut n = 0u8;
        for (j, kp) in pose.keypoints2d.iter().enumerate() {
            if !pose.valid.get(j).copied().unwrap_or(false) {
                continue;
            }
            let (vx, vy) = (maps.vertex[2 * j * plane + i], maps.vertex[(2 * j + 1) * plane + i]);
            let (dx, dy) = (kp[0] - x, kp[1] - y);
            let norm = (vx * vx + vy * vy).sqrt() * (dx * dx + dy * dy).sqrt();
            if norm > 0.0 && (vx * dx + vy * dy) / norm > threshold {
                n = n.saturating_add(1);
            }
        }
        *h = n;
    }
    heat
}
