//! 6-D object pose from an RGB-D frame and the object's mask (or box) with the dense-fusion
//! networks: DenseFusion (with its iterative refiner when the config asks) or DTTDNet.
//!
//! The host prepares the inputs as DenseFusion's LINEMOD loader does
//! ([`posefuse_models::object_input`]): the crop around the mask's box (sides multiples of
//! 40), `choose` from the mask pixels that have depth (subsampled by a documented hash, not
//! `np.random`; kept in increasing index order, which DTTDNet's filter expects; fewer pixels
//! than N are wrap-padded), the points back-projected in metres, the crop normalised. One
//! graph per (crop size, N) compiles on first use and is kept, as
//! [`ObjectPoseEstimator`](crate::object::ObjectPoseEstimator) keeps one per frame size; the
//! graph selects the most confident point's pose, the host runs DenseFusion's refinement.

use std::collections::HashMap;
use std::time::Instant;

use glam::{DMat3, DVec3};
use posefuse_engine::{CompiledGraph, Gpu, MemoryBudget, Weights};
use posefuse_models::object_input::{self, CropBox};
use posefuse_models::{densefusion, dttdnet, pose_math};

use crate::object::ObjectError;
use crate::rgbd::DepthMap;

/// Which dense-fusion network, and how many points it takes.
#[derive(Clone, Debug, PartialEq)]
pub enum DenseNetwork {
    /// DenseFusion (`refine_iterations` > 0: the `refiner.*` weights run after it).
    DenseFusion {
        /// The runner's config.
        config: densefusion::Config,
        /// Points N sampled from the mask (LINEMOD 500, YCB-Video 1000).
        num_points: usize,
    },
    /// DTTDNet (N is its config's `num_points`: the filter's weight is sized for it).
    DttdNet(dttdnet::Config),
}

impl DenseNetwork {
    /// The model's runner name (`densefusion`, `dttdnet`).
    pub fn name(&self) -> &'static str {
        match self {
            DenseNetwork::DenseFusion { .. } => "densefusion",
            DenseNetwork::DttdNet(_) => "dttdnet",
        }
    }

    /// Objects O the heads predict.
    pub fn num_obj(&self) -> usize {
        match self {
            DenseNetwork::DenseFusion { config, .. } => config.num_obj,
            DenseNetwork::DttdNet(c) => c.num_obj,
        }
    }

    /// Points N sampled per estimate.
    pub fn num_points(&self) -> usize {
        match self {
            DenseNetwork::DenseFusion { num_points, .. } => *num_points,
            DenseNetwork::DttdNet(c) => c.num_points,
        }
    }
}

/// Where the object is in the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ObjectRegion<'a> {
    /// Its segmentation, row-major `height · width` (the crop is the mask's box).
    Mask(&'a [bool]),
    /// A box `[x0, y0, x1, y1)` in pixels (exclusive far edges); the mask is the box.
    Box([usize; 4]),
}

/// An RGB-D frame with the object's region.
pub struct DenseFrame<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes, RGB.
    pub rgb: &'a [u8],
    /// The registered depth in metres (0: no depth), the frame's size.
    pub depth: &'a DepthMap,
    /// fx, fy, cx, cy in pixels.
    pub intrinsics: [f32; 4],
    /// The object's mask or box.
    pub region: ObjectRegion<'a>,
    /// The object's index in the network's objects (`obj` of the repos' loaders).
    pub object: usize,
}

/// The host-prepared inputs of one estimate (the runner's tensors at B = 1).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseInputs {
    /// The crop.
    pub crop: CropBox,
    /// `image_crop (1, 3, h, w)`, ImageNet-normalised 0–255 values.
    pub image_crop: Vec<f32>,
    /// `points (1, N, 3)` in metres, camera frame.
    pub points: Vec<f32>,
    /// `choose (1, N)`: row-major indices into the crop.
    pub choose: Vec<i32>,
    /// Mask pixels with depth inside the crop (fewer than N: `choose` is wrap-padded).
    pub mask_pixels: usize,
}

/// The graph's per-point outputs of the last estimate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PerPoint {
    /// `(N, 4)` raw quaternions (w, x, y, z).
    pub quaternions: Vec<f32>,
    /// `(N, 3)` offsets from each point to the object's origin, metres.
    pub translations: Vec<f32>,
    /// `(N)` confidences.
    pub confidences: Vec<f32>,
}

/// One object pose.
#[derive(Clone, Debug, PartialEq)]
pub struct DensePose {
    /// Object → camera rotation (of `quaternion`).
    pub rotation: DMat3,
    /// Unit quaternion (w, x, y, z) of `rotation`.
    pub quaternion: [f64; 4],
    /// Object → camera translation in metres.
    pub translation: DVec3,
    /// The selected (most confident) point's confidence.
    pub confidence: f32,
    /// The selected point's index into `choose`.
    pub index: usize,
    /// The selected point in metres, camera frame.
    pub point: [f32; 3],
    /// The network's pose before DenseFusion's refinement (equal to the pose without it).
    pub estimate: pose_math::Pose,
    /// Refinement iterations run (0 for DTTDNet, or DenseFusion without the refiner).
    pub refine_iterations: usize,
    /// The crop.
    pub crop: CropBox,
    /// Mask pixels with depth inside the crop.
    pub mask_pixels: usize,
    /// Milliseconds: host preparation, estimator graph (upload, run, read-back), refinement.
    pub timings: [f64; 3],
}

/// DenseFusion or DTTDNet compiled on a device.
pub struct DensePoseEstimator {
    gpu: Gpu,
    network: DenseNetwork,
    weights: Weights,
    seed: u32,
    graphs: HashMap<(usize, usize, usize), CompiledGraph>,
    refiner: Option<CompiledGraph>,
    per_point: Option<PerPoint>,
}

fn input_error(what: &str, expected: impl Into<String>, found: impl Into<String>) -> ObjectError {
    ObjectError::Input {
        what: what.into(),
        expected: expected.into(),
        found: found.into(),
    }
}

impl DensePoseEstimator {
    /// Validates the config and checks the weights (every key and shape, the refiner's with
    /// `refine_iterations` > 0) by building the graphs at the smallest crop; graphs compile
    /// per (crop, N) on first use. `seed` keys the `choose` subsampling.
    ///
    /// # Errors
    /// [`ObjectError::Model`] for a bad config or weights; [`ObjectError::Input`] for N = 0.
    pub fn new(gpu: &Gpu, network: DenseNetwork, weights: Weights, seed: u32) -> Result<Self, ObjectError> {
        if network.num_points() == 0 {
            return Err(input_error("num_points", "N ≥ 1", "0"));
        }
        let est = DensePoseEstimator {
            gpu: gpu.clone(),
            network,
            weights,
            seed,
            graphs: HashMap::new(),
            refiner: None,
            per_point: None,
        };
        est.build(40, 40)?;
        if let Some(cfg) = est.refiner_config() {
            est.build_refiner(cfg)?;
        }
        Ok(est)
    }

    /// The network.
    pub fn network(&self) -> &DenseNetwork {
        &self.network
    }

    /// The last estimate's per-point outputs.
    pub fn per_point(&self) -> Option<&PerPoint> {
        self.per_point.as_ref()
    }

    fn refiner_config(&self) -> Option<&densefusion::Config> {
        match &self.network {
            DenseNetwork::DenseFusion { config, .. } if config.refine_iterations > 0 => Some(config),
            _ => None,
        }
    }

    fn build(&self, h: usize, w: usize) -> Result<posefuse_engine::Graph, ObjectError> {
        let n = self.network.num_points();
        let shapes = HashMap::from([
            ("image_crop".to_string(), vec![1, 3, h, w]),
            ("points".to_string(), vec![1, n, 3]),
            ("choose".to_string(), vec![1, n]),
            ("object".to_string(), vec![1]),
        ]);
        let budget = MemoryBudget::of(&self.gpu);
        Ok(match &self.network {
            DenseNetwork::DenseFusion { config, .. } => {
                densefusion::build_graph(config, &self.weights, &shapes, budget)?
            }
            DenseNetwork::DttdNet(c) => dttdnet::build_graph(c, &self.weights, &shapes, budget)?,
        })
    }

    fn build_refiner(&self, cfg: &densefusion::Config) -> Result<posefuse_engine::Graph, ObjectError> {
        let budget = MemoryBudget::of(&self.gpu);
        Ok(densefusion::build_refiner_graph(
            cfg,
            &self.weights,
            1,
            self.network.num_points(),
            budget,
        )?)
    }

    /// The runner's inputs for `frame`: the crop of the region's box, `choose` from the
    /// region's pixels with depth inside it, the points in metres, the normalised crop.
    ///
    /// # Errors
    /// [`ObjectError::Input`] for buffers of another size than the frame, intrinsics not
    /// finite with fx, fy > 0, an empty mask, a box outside the frame or empty, an object
    /// index ≥ O, a crop whose sides are not multiples of 8 (frames under 40 pixels a side);
    /// [`ObjectError::Model`] (`mask`) when no region pixel inside the crop has depth.
    pub fn prepare(&self, frame: &DenseFrame) -> Result<DenseInputs, ObjectError> {
        let (h, w) = (frame.height, frame.width);
        check_frame(frame)?;
        let num_obj = self.network.num_obj();
        if frame.object >= num_obj {
            return Err(input_error(
                "object index",
                format!("0 to {} (the network's {num_obj} objects)", num_obj - 1),
                frame.object.to_string(),
            ));
        }
        let (mask, bbox) = region_mask(frame.region, w, h)?;
        let crop = object_input::crop_box(bbox, h, w)?;
        let (ch, cw) = crop.size();
        if ch == 0 || cw == 0 || ch % 8 != 0 || cw % 8 != 0 {
            return Err(input_error(
                "crop",
                "sides positive multiples of 8 (the crop's sides are multiples of 40 clamped to the frame: frames of at least 40 × 40)",
                format!("{cw} × {ch} in a {w} × {h} frame"),
            ));
        }
        // DenseFusion's `mask_depth * mask_label`: a pixel counts only where it has depth.
        let depth = &frame.depth.metres;
        let in_crop: Vec<bool> = (crop.rmin..crop.rmax)
            .flat_map(|y| (crop.cmin..crop.cmax).map(move |x| y * w + x))
            .map(|i| mask[i] && depth[i] > 0.0 && depth[i].is_finite())
            .collect();
        let mask_pixels = in_crop.iter().filter(|&&m| m).count();
        let choose = object_input::sample_choose(&in_crop, self.network.num_points(), self.seed)?;
        let points = object_input::back_project(depth, w, &crop, &choose, frame.intrinsics, 1.0);
        let image_crop = object_input::normalize_crop(frame.rgb, w, &crop);
        Ok(DenseInputs {
            crop,
            image_crop,
            points,
            choose,
            mask_pixels,
        })
    }

    /// Estimates the object's pose in one frame ([`prepare`](Self::prepare), then
    /// [`estimate_inputs`](Self::estimate_inputs)).
    ///
    /// # Errors
    /// [`prepare`](Self::prepare)'s and the device's.
    pub fn estimate(&mut self, frame: &DenseFrame) -> Result<DensePose, ObjectError> {
        let start = Instant::now();
        let inputs = self.prepare(frame)?;
        let prep = start.elapsed().as_secs_f64() * 1e3;
        let mut pose = self.estimate_inputs(&inputs, frame.object)?;
        pose.timings[0] = prep;
        Ok(pose)
    }

    /// Runs the graph (compiled for this crop size on first use) on prepared inputs, then
    /// DenseFusion's refinement when the config asks.
    ///
    /// # Errors
    /// [`ObjectError::Input`] for inputs of inconsistent sizes or an object index ≥ O; the
    /// device's.
    pub fn estimate_inputs(&mut self, inputs: &DenseInputs, object: usize) -> Result<DensePose, ObjectError> {
        let (h, w) = inputs.crop.size();
        let n = self.network.num_points();
        if inputs.choose.len() != n || inputs.points.len() != 3 * n || inputs.image_crop.len() != 3 * h * w {
            return Err(input_error(
                "inputs",
                format!("N = {n} points and a 3 × {h} × {w} crop"),
                format!(
                    "{} choose, {} point values, {} crop values",
                    inputs.choose.len(),
                    inputs.points.len(),
                    inputs.image_crop.len()
                ),
            ));
        }
        let object = [object as i32];
        densefusion::check_indices(&inputs.choose, &object, h * w, self.network.num_obj())?;
        let start = Instant::now();
        if !self.graphs.contains_key(&(h, w, n)) {
            let compiled = CompiledGraph::compile(&self.gpu, &self.build(h, w)?)?;
            self.graphs.insert((h, w, n), compiled);
        }
        let mut names = vec![
            "quaternions",
            "translations",
            "confidences",
            "rotation",
            "translation",
            "confidence",
            "index",
        ];
        if self.refiner_config().is_some() {
            names.push("embedding");
        }
        let c = self.graphs.get_mut(&(h, w, n)).expect("inserted above");
        c.set_input("image_crop", &inputs.image_crop)?;
        c.set_input("points", &inputs.points)?;
        c.set_input_i32("choose", &inputs.choose)?;
        c.set_input_i32("object", &object)?;
        let out = c.run_and_read(&names)?;
        let get = |name: &str| out.f32(name).unwrap_or_default();
        let index = out.i32("index").and_then(|v| v.first().copied()).unwrap_or(0).max(0) as usize;
        let (q, t) = (get("rotation"), get("translation"));
        if q.len() != 4 || t.len() != 3 || index >= n {
            return Err(input_error(
                "graph outputs",
                "rotation (1, 4), translation (1, 3)",
                "other",
            ));
        }
        let estimate = pose_math::Pose {
            rotation: std::array::from_fn(|k| q[k] as f64),
            translation: std::array::from_fn(|k| t[k] as f64),
        };
        self.per_point = Some(PerPoint {
            quaternions: get("quaternions"),
            translations: get("translations"),
            confidences: get("confidences"),
        });
        let confidence = get("confidence").first().copied().unwrap_or(0.0);
        let embedding = get("embedding");
        let gpu_ms = start.elapsed().as_secs_f64() * 1e3;

        let start = Instant::now();
        let mut pose = estimate;
        let iterations = self.refiner_config().map_or(0, |c| c.refine_iterations);
        if let Some(cfg) = self.refiner_config().cloned() {
            if self.refiner.is_none() {
                self.refiner = Some(CompiledGraph::compile(&self.gpu, &self.build_refiner(&cfg)?)?);
            }
            let r = self.refiner.as_mut().expect("compiled above");
            refine(
                r,
                &embedding,
                &object,
                &inputs.points,
                std::slice::from_mut(&mut pose),
                iterations,
            )?;
        }
        let m = pose_math::quaternion_matrix(pose.rotation);
        let norm = pose.rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        Ok(DensePose {
            rotation: DMat3::from_cols_array_2d(&m).transpose(),
            quaternion: pose.rotation.map(|v| if norm > 0.0 { v / norm } else { v }),
            translation: DVec3::from_array(pose.translation),
            confidence,
            index,
            point: std::array::from_fn(|k| inputs.points[3 * index + k]),
            estimate,
            refine_iterations: iterations,
            crop: inputs.crop,
            mask_pixels: inputs.mask_pixels,
            timings: [0.0, gpu_ms, start.elapsed().as_secs_f64() * 1e3],
        })
    }
}

/// DenseFusion's refinement around a compiled refiner graph ([`densefusion::build_refiner_graph`]):
/// sets its `embedding` and `object` once, then runs [`pose_math::refine_poses`] on `poses`
/// (B rows of `points (B, N, 3)`) for `iterations`.
///
/// # Errors
/// The device's, and [`ObjectError::Model`] for points that are not B clouds.
pub fn refine(
    refiner: &mut CompiledGraph,
    embedding: &[f32],
    object: &[i32],
    points: &[f32],
    poses: &mut [pose_math::Pose],
    iterations: usize,
) -> Result<(), ObjectError> {
    refiner.set_input("embedding", embedding)?;
    refiner.set_input_i32("object", object)?;
    pose_math::refine_poses(points, poses, iterations, |moved| {
        refiner.set_input("points", moved)?;
        let o = refiner.run_and_read(&["quaternion", "translation"])?;
        Ok::<_, ObjectError>((
            o.f32("quaternion").unwrap_or_default(),
            o.f32("translation").unwrap_or_default(),
        ))
    })
}

fn check_frame(frame: &DenseFrame) -> Result<(), ObjectError> {
    let (h, w) = (frame.height, frame.width);
    if h == 0 || w == 0 || frame.rgb.len() != h * w * 3 {
        return Err(input_error(
            "rgb",
            format!("{} bytes ({w} × {h} × 3, not empty)", h * w * 3),
            frame.rgb.len().to_string(),
        ));
    }
    let d = frame.depth;
    if (d.width, d.height) != (w, h) || d.metres.len() != h * w {
        return Err(input_error(
            "depth",
            format!("{w} × {h}, the frame's size"),
            format!("{} × {}", d.width, d.height),
        ));
    }
    let [fx, fy, cx, cy] = frame.intrinsics;
    if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()) {
        return Err(input_error(
            "intrinsics",
            "fx, fy finite and positive, cx, cy finite",
            format!("{:?}", frame.intrinsics),
        ));
    }
    Ok(())
}

/// The region as a full-frame mask and its `[x, y, w, h]` box (the mask's exclusive box, as
/// DTTDNet's loader takes it; LINEMOD's ground-truth boxes are the same up to a pixel).
fn region_mask(region: ObjectRegion, w: usize, h: usize) -> Result<(Vec<bool>, [i64; 4]), ObjectError> {
    let (mask, [x0, y0, x1, y1]) = match region {
        ObjectRegion::Mask(m) => {
            if m.len() != w * h {
                return Err(input_error(
                    "mask",
                    format!("{w} × {h}, the frame's size"),
                    format!("{} values", m.len()),
                ));
            }
            let mut b = [usize::MAX, usize::MAX, 0, 0];
            for (i, _) in m.iter().enumerate().filter(|(_, &on)| on) {
                let (x, y) = (i % w, i / w);
                b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
            }
            if b[0] == usize::MAX {
                return Err(input_error("mask", "at least one object pixel", "an empty mask"));
            }
            (m.to_vec(), b)
        }
        ObjectRegion::Box(b) => {
            if b[0] >= b[2] || b[1] >= b[3] || b[2] > w || b[3] > h {
                return Err(input_error(
                    "box",
                    format!("x0 < x1 ≤ {w}, y0 < y1 ≤ {h} (inside the {w} × {h} frame)"),
                    format!("{},{},{},{}", b[0], b[1], b[2], b[3]),
                ));
            }
            let mask = (0..w * h)
                .map(|i| (b[0]..b[2]).contains(&(i % w)) && (b[1]..b[3]).contains(&(i / w)))
                .collect();
            (mask, b)
        }
    };
    Ok((mask, [x0, y0, x1 - x0, y1 - y0].map(|v| v as i64)))
}
