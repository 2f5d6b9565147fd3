//! 6-D object pose from an RGB(-D) frame: PVNet (RGB) or mm-PVNet (RGB + depth), the RANSAC
//! voting of its keypoints in the same graph, then PnP on the host (seed 003, section 3).
//!
//! One compiled graph per frame size does everything on the GPU: normalisation is the host's
//! (a frame is uploaded once, as f32 NCHW), the network, for mm-PVNet the RGB network's mask,
//! the depth colourisation and the fusion network, then the voting with its covariances. The
//! host reads back only the keypoints, their covariances, inlier counts and flags (and, if
//! asked, the segmentation for an overlay) and solves PnP against the object's 3-D keypoints:
//! clean-pvnet's uncertainty PnP by default, `solvePnP(ITERATIVE)`'s method otherwise.
//!
//! A keypoint enters PnP only if its voting found at least one inlier (`valid`); fewer than
//! four such keypoints, or (mm-PVNet) a mask with no depth, is "no object found", not an error.

use std::collections::HashMap;
use std::time::Instant;

use glam::{DMat3, DVec2, DVec3, Vec3};
use posefuse_engine::{CompiledGraph, ExecError, Gpu, MemoryBudget, Weights};
use posefuse_geometry::pnp::{self, Intrinsics, Method, PnpError};
use posefuse_models::{mm_pvnet, pvnet, ModelError};

use crate::rgbd::DepthMap;

/// Errors of the object pose pipeline.
#[derive(Debug, thiserror::Error)]
pub enum ObjectError {
    /// The config, weights or an input does not fit the network.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Compiling or running on the device failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
    /// PnP refused its input (other than too few keypoints, which is "not found").
    #[error(transparent)]
    Pnp(#[from] PnpError),
    /// An input is malformed.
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

fn input_error(what: &str, expected: impl Into<String>, found: impl Into<String>) -> ObjectError {
    ObjectError::Input {
        what: what.into(),
        expected: expected.into(),
        found: found.into(),
    }
}

/// Which network.
#[derive(Clone, Debug, PartialEq)]
pub enum ObjectNetwork {
    /// PVNet on the RGB frame (clean-pvnet's checkpoints). `decode` is set by the estimator.
    Pvnet(pvnet::Config),
    /// mm-PVNet on RGB + depth (its config holds the object's diameter).
    MmPvnet(mm_pvnet::Config),
}

impl ObjectNetwork {
    fn num_keypoints(&self) -> usize {
        match self {
            ObjectNetwork::Pvnet(c) => c.num_keypoints,
            ObjectNetwork::MmPvnet(c) => c.num_keypoints,
        }
    }

    fn uncertainty(&self) -> bool {
        match self {
            ObjectNetwork::Pvnet(c) => c.voting.uncertainty,
            ObjectNetwork::MmPvnet(c) => c.voting.uncertainty,
        }
    }
}

/// How the pose is solved from the voted keypoints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PnpChoice {
    /// clean-pvnet's uncertainty PnP when the voting estimates covariances, else iterative.
    Auto,
    /// EPnP then Levenberg–Marquardt (OpenCV's `SOLVEPNP_ITERATIVE` method).
    Iterative,
    /// Uncertainty PnP (needs the voting's `uncertainty`).
    Uncertainty,
}

/// A frame: 8-bit RGB, row-major `height · width · 3`, its camera and (mm-PVNet) depth.
pub struct ObjectFrame<'a> {
    /// Width in pixels (a multiple of 8).
    pub width: usize,
    /// Height in pixels (a multiple of 8).
    pub height: usize,
    /// `height · width · 3` bytes, RGB.
    pub rgb: &'a [u8],
    /// The registered depth map (mm-PVNet; ignored by PVNet).
    pub depth: Option<&'a DepthMap>,
    /// The pinhole camera.
    pub intrinsics: Intrinsics,
}

/// One object pose.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectPose {
    /// Whether a pose was solved (enough valid keypoints; mm-PVNet: the mask had depth).
    pub found: bool,
    /// Object → camera rotation (when found).
    pub rotation: Option<DMat3>,
    /// Object → camera translation in the 3-D keypoints' units (when found).
    pub translation: Option<DVec3>,
    /// Voted 2-D keypoints `(K)` in pixels (zero where not valid).
    pub keypoints2d: Vec<[f32; 2]>,
    /// Per-keypoint 2 × 2 covariance (row-major), with the voting's uncertainty.
    pub covariance: Option<Vec<[[f32; 2]; 2]>>,
    /// Inlier votes per keypoint.
    pub inlier_counts: Vec<i32>,
    /// Whether each keypoint's vote is usable.
    pub valid: Vec<bool>,
    /// Reprojection error per keypoint in pixels (when found).
    pub reprojection_error: Option<Vec<f64>>,
    /// mm-PVNet: the colourisation's reference depth in metres (when its mask had depth).
    pub reference_depth: Option<f32>,
    /// Which PnP solved it (`"uncertainty"`, `"iterative"`).
    pub pnp: &'static str,
    /// Milliseconds: `gpu` (upload, network, voting, read-back; a batch's share), `pnp` (host).
    pub timings: [f64; 2],
}

/// Optional read-backs for display.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectMaps {
    /// The foreground mask `(H · W)` (the final network's seg argmax).
    pub mask: Vec<bool>,
    /// mm-PVNet: the colourised depth, RGB bytes `(H · W · 3)`.
    pub depth_color: Option<Vec<u8>>,
    /// The final network's vector field `(2K, H, W)`: per keypoint k, channels `2k` and
    /// `2k + 1` are the x and y of the unit vector each pixel votes along (what the RANSAC
    /// voting tests its hypotheses against).
    pub vertex: Vec<f32>,
}

/// PVNet or mm-PVNet compiled on a device, for one object.
pub struct ObjectPoseEstimator {
    gpu: Gpu,
    network: ObjectNetwork,
    weights: Weights,
    keypoints3d: Vec<DVec3>,
    pnp: PnpChoice,
    graphs: HashMap<(usize, usize, usize), CompiledGraph>,
    maps: Option<ObjectMaps>,
    keep_maps: bool,
}

impl ObjectPoseEstimator {
    /// Checks the network's config against the object's 3-D keypoints (K must agree) and the
    /// weights against the network (every key and shape, reported at once); graphs compile
    /// per frame size on first use.
    pub fn new(
        gpu: &Gpu,
        network: ObjectNetwork,
        weights: Weights,
        keypoints3d: &[Vec3],
        pnp: PnpChoice,
    ) -> Result<Self, ObjectError> {
        let k = network.num_keypoints();
        if keypoints3d.len() != k {
            return Err(input_error(
                "keypoints3d",
                format!("{k} 3-D keypoints (the network's num_keypoints)"),
                format!("{}", keypoints3d.len()),
            ));
        }
        if let Some(i) = keypoints3d.iter().position(|p| !p.is_finite()) {
            return Err(input_error(
                "keypoints3d",
                "finite coordinates",
                format!("{:?} at {i}", keypoints3d[i]),
            ));
        }
        if pnp == PnpChoice::Uncertainty && !network.uncertainty() {
            return Err(input_error(
                "pnp",
                "the voting's uncertainty (voting.uncertainty: true) for uncertainty PnP",
                "voting without covariances",
            ));
        }
        let network = match network {
            ObjectNetwork::Pvnet(mut c) => {
                c.decode = true;
                c.validate()?;
                ObjectNetwork::Pvnet(c)
            }
            ObjectNetwork::MmPvnet(c) => {
                c.validate()?;
                ObjectNetwork::MmPvnet(c)
            }
        };
        let est = ObjectPoseEstimator {
            gpu: gpu.clone(),
            network,
            weights,
            keypoints3d: keypoints3d.iter().map(|p| p.as_dvec3()).collect(),
            pnp,
            graphs: HashMap::new(),
            maps: None,
            keep_maps: false,
        };
        // Checks the weights now (at a small size) rather than at the first frame.
        est.build(1, 8, 8)?;
        Ok(est)
    }

    /// Also read back the mask (and mm-PVNet's colourised depth) of each estimate.
    pub fn keep_maps(&mut self, keep: bool) {
        self.keep_maps = keep;
    }

    /// The last estimate's maps, with [`keep_maps`](Self::keep_maps).
    pub fn maps(&self) -> Option<&ObjectMaps> {
        self.maps.as_ref()
    }

    /// The voting's inlier threshold: a pixel's vote supports a hypothesis when the cosine
    /// between its vector and the direction to the hypothesis exceeds it.
    pub fn inlier_threshold(&self) -> f32 {
        match &self.network {
            ObjectNetwork::Pvnet(c) => c.voting.inlier_threshold,
            ObjectNetwork::MmPvnet(c) => c.voting.inlier_threshold,
        }
    }

    /// The engine's memory report of each graph compiled so far, keyed by (batch, height,
    /// width), in key order.
    pub fn memory_reports(&self) -> Vec<((usize, usize, usize), posefuse_engine::MemoryReport)> {
        let mut r: Vec<_> = self.graphs.iter().map(|(k, g)| (*k, g.report().clone())).collect();
        r.sort_by_key(|(k, _)| *k);
        r
    }

    fn is_rgbd(&self) -> bool {
        matches!(self.network, ObjectNetwork::MmPvnet(_))
    }

    fn build(&self, batch: usize, height: usize, width: usize) -> Result<posefuse_engine::Graph, ObjectError> {
        let budget = MemoryBudget::of(&self.gpu);
        let mut shapes = HashMap::from([("image".to_string(), vec![batch, 3, height, width])]);
        Ok(match &self.network {
            ObjectNetwork::Pvnet(c) => pvnet::build_graph(c, &self.weights, &shapes, budget)?,
            ObjectNetwork::MmPvnet(c) => {
                shapes.insert("depth".into(), vec![batch, height, width]);
                mm_pvnet::build_graph(c, &self.weights, &shapes, budget)?
            }
        })
    }

    /// Estimates the object's pose in one frame.
    ///
    /// # Errors
    /// [`ObjectError::Input`] for a frame whose sides are not positive multiples of 8, an
    /// RGB buffer or depth map of another size, a missing depth for mm-PVNet, intrinsics that
    /// are not finite and positive; device errors.
    pub fn estimate(&mut self, frame: &ObjectFrame) -> Result<ObjectPose, ObjectError> {
        let (h, w) = (frame.height, frame.width);
        if h == 0 || w == 0 || h % 8 != 0 || w % 8 != 0 {
            return Err(input_error(
                "frame",
                "width and height positive multiples of 8",
                format!("{w} × {h}"),
            ));
        }
        if frame.rgb.len() != h * w * 3 {
            return Err(input_error(
                "rgb",
                format!("{} bytes ({w} × {h} × 3)", h * w * 3),
                frame.rgb.len().to_string(),
            ));
        }
        let depth = match (self.is_rgbd(), frame.depth) {
            (false, _) => None,
            (true, None) => return Err(input_error("depth", "a depth map (mm-PVNet)", "none")),
            (true, Some(d)) if (d.width, d.height) != (w, h) => {
                return Err(input_error(
                    "depth",
                    format!("{w} × {h}, the frame's size"),
                    format!("{} × {}", d.width, d.height),
                ))
            }
            (true, Some(d)) => Some(d),
        };
        let image = normalise(frame.rgb, h, w);
        let metres = depth.map(|d| d.metres.as_slice());
        let mut poses = self.estimate_batch(1, h, w, &image, metres, &[frame.intrinsics])?;
        Ok(poses.remove(0))
    }

    /// [`estimate`](Self::estimate) on tensors, a batch at once: `image (B, 3, H, W)` already
    /// normalised ([`normalise`]), `depth (B, H, W)` metres for mm-PVNet (≤ 0 or non-finite:
    /// no depth), one camera per image. The `posefuse run mm-pvnet` runner. Maps are kept for
    /// the last image with [`keep_maps`](Self::keep_maps).
    ///
    /// # Errors
    /// As [`estimate`](Self::estimate), for tensors of the wrong length.
    pub fn estimate_batch(
        &mut self,
        batch: usize,
        height: usize,
        width: usize,
        image: &[f32],
        depth: Option<&[f32]>,
        intrinsics: &[Intrinsics],
    ) -> Result<Vec<ObjectPose>, ObjectError> {
        let (b, h, w) = (batch, height, width);
        let plane = h * w;
        if b == 0 || h == 0 || w == 0 || h % 8 != 0 || w % 8 != 0 {
            return Err(input_error(
                "image",
                "(B ≥ 1, 3, H, W) with H and W positive multiples of 8",
                format!("({b}, 3, {h}, {w})"),
            ));
        }
        if Some(image.len()) != b.checked_mul(3 * plane) {
            return Err(input_error(
                "image",
                format!("{} values ({b}, 3, {h}, {w})", b * 3 * plane),
                image.len().to_string(),
            ));
        }
        if intrinsics.len() != b {
            return Err(input_error(
                "intrinsics",
                format!("{b} cameras, one per image"),
                intrinsics.len().to_string(),
            ));
        }
        for k in intrinsics {
            if ![k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) || k.fx <= 0.0 || k.fy <= 0.0 {
                return Err(input_error("intrinsics", "finite fx, fy > 0, cx, cy", format!("{k:?}")));
            }
        }
        let rgbd = self.is_rgbd();
        match (rgbd, depth) {
            (true, None) => return Err(input_error("depth", "a depth map (mm-PVNet)", "none")),
            (true, Some(d)) if d.len() != b * plane => {
                return Err(input_error(
                    "depth",
                    format!("{} values ({b}, {h}, {w})", b * plane),
                    d.len().to_string(),
                ))
            }
            _ => {}
        }
        let t0 = Instant::now();
        if !self.graphs.contains_key(&(b, h, w)) {
            let g = self.build(b, h, w)?;
            self.graphs.insert((b, h, w), CompiledGraph::compile(&self.gpu, &g)?);
        }
        let c = self.graphs.get_mut(&(b, h, w)).expect("compiled above");
        c.set_input("image", image)?;
        if let (true, Some(d)) = (rgbd, depth) {
            // As is: the colourisation reads non-finite and non-positive depths as none.
            c.set_input("depth", d)?;
        }
        let uncertainty = self.network.uncertainty();
        let mut names = vec!["keypoints", "inlier_counts", "valid"];
        if uncertainty {
            names.push("covariance");
        }
        if rgbd {
            names.extend(["found", "reference_depth"]);
        }
        if self.keep_maps {
            names.extend(["seg", "vertex"]);
            if rgbd {
                names.push("depth_color");
            }
        }
        let out = c.run_and_read(&names)?;
        // Every name was asked for above, so each read succeeds; a miss is reported, not a panic.
        let f32s = |name: &str| {
            out.f32(name)
                .ok_or_else(|| input_error(name, "an output of the graph", "missing"))
        };
        let i32s = |name: &str| {
            out.i32(name)
                .ok_or_else(|| input_error(name, "an output of the graph", "missing"))
        };
        let kp = f32s("keypoints")?;
        let inlier_counts = i32s("inlier_counts")?;
        let valid: Vec<bool> = i32s("valid")?.iter().map(|&v| v != 0).collect();
        let covariance: Option<Vec<[[f32; 2]; 2]>> = if uncertainty {
            Some(
                f32s("covariance")?
                    .chunks_exact(4)
                    .map(|m| [[m[0], m[1]], [m[2], m[3]]])
                    .collect(),
            )
        } else {
            None
        };
        let (found, reference) = if rgbd {
            (f32s("found")?, f32s("reference_depth")?)
        } else {
            (vec![1.0; b], vec![0.0; b])
        };
        if self.keep_maps {
            let seg = f32s("seg")?;
            let last = &seg[(b - 1) * 2 * plane..];
            let mask = (0..plane).map(|p| last[plane + p] > last[p]).collect();
            let depth_color = if rgbd {
                let dc = &f32s("depth_color")?[(b - 1) * 3 * plane..];
                Some(
                    (0..plane * 3)
                        .map(|i| (dc[(i % 3) * plane + i / 3] * 255.0).round().clamp(0.0, 255.0) as u8)
                        .collect(),
                )
            } else {
                None
            };
            let nk = self.keypoints3d.len();
            let vertex = f32s("vertex")?[(b - 1) * 2 * nk * plane..].to_vec();
            self.maps = Some(ObjectMaps {
                mask,
                depth_color,
                vertex,
            });
        }
        let gpu_ms = t0.elapsed().as_secs_f64() * 1e3;
        let use_uncertainty = match self.pnp {
            PnpChoice::Auto => uncertainty,
            PnpChoice::Iterative => false,
            PnpChoice::Uncertainty => true,
        };
        let nk = self.keypoints3d.len();
        let mut poses = Vec::with_capacity(b);
        for i in 0..b {
            let t1 = Instant::now();
            let keypoints2d: Vec<[f32; 2]> = kp[i * 2 * nk..(i + 1) * 2 * nk]
                .chunks_exact(2)
                .map(|p| [p[0], p[1]])
                .collect();
            let cov = covariance.as_ref().map(|c| c[i * nk..(i + 1) * nk].to_vec());
            let ok = valid[i * nk..(i + 1) * nk].to_vec();
            let mask_found = found[i] != 0.0;
            let pose = if mask_found {
                solve_votes(
                    &self.keypoints3d,
                    &keypoints2d,
                    cov.as_deref(),
                    &ok,
                    &intrinsics[i],
                    use_uncertainty,
                )?
            } else {
                None
            };
            let pnp_ms = t1.elapsed().as_secs_f64() * 1e3;
            poses.push(ObjectPose {
                found: pose.is_some(),
                rotation: pose.as_ref().map(|p| p.0.rotation),
                translation: pose.as_ref().map(|p| p.0.translation),
                reprojection_error: pose.map(|p| p.1),
                keypoints2d,
                covariance: cov,
                inlier_counts: inlier_counts[i * nk..(i + 1) * nk].to_vec(),
                valid: ok,
                reference_depth: (rgbd && mask_found).then_some(reference[i]),
                pnp: if use_uncertainty { "uncertainty" } else { "iterative" },
                timings: [gpu_ms / b as f64, pnp_ms],
            });
        }
        Ok(poses)
    }
}

/// PnP on the valid votes: `keypoints3d` (K) against `keypoints2d` (K) where `valid`, with
/// their covariances for uncertainty PnP. Returns the pose and every keypoint's reprojection
/// error, or `None` when fewer than 4 votes are valid or they do not constrain a pose.
///
/// # Errors
/// [`ObjectError::Input`] when the lengths differ or uncertainty PnP has no covariances; PnP's
/// input errors (non-finite values, an invalid covariance).
pub fn solve_votes(
    keypoints3d: &[DVec3],
    keypoints2d: &[[f32; 2]],
    covariance: Option<&[[[f32; 2]; 2]]>,
    valid: &[bool],
    intrinsics: &Intrinsics,
    uncertainty: bool,
) -> Result<Option<(pnp::Pose, Vec<f64>)>, ObjectError> {
    let k = keypoints3d.len();
    if keypoints2d.len() != k || valid.len() != k || covariance.is_some_and(|c| c.len() != k) {
        return Err(input_error(
            "votes",
            format!("{k} keypoints, flags and covariances (one per 3-D keypoint)"),
            format!(
                "{} keypoints, {} flags, {:?} covariances",
                keypoints2d.len(),
                valid.len(),
                covariance.map(<[_]>::len)
            ),
        ));
    }
    if uncertainty && covariance.is_none() {
        return Err(input_error("covariance", "covariances for uncertainty PnP", "none"));
    }
    let chosen: Vec<usize> = (0..k).filter(|&i| valid[i]).collect();
    if chosen.len() < 4 {
        return Ok(None);
    }
    let p3: Vec<DVec3> = chosen.iter().map(|&i| keypoints3d[i]).collect();
    let p2: Vec<DVec2> = chosen
        .iter()
        .map(|&i| DVec2::new(keypoints2d[i][0] as f64, keypoints2d[i][1] as f64))
        .collect();
    let cov: Option<Vec<[[f64; 2]; 2]>> =
        covariance.map(|c| chosen.iter().map(|&i| c[i].map(|row| row.map(|v| v as f64))).collect());
    let method = if uncertainty {
        Method::Uncertainty
    } else {
        Method::Iterative
    };
    match pnp::solve(&p3, &p2, intrinsics, method, cov.as_deref()) {
        Ok(r) => {
            let all = pnp::reprojection_errors(&r.pose, keypoints3d, &to_points(keypoints2d), intrinsics);
            Ok(Some((r.pose, all)))
        }
        // Votes that do not constrain a pose are "not found", like too few of them.
        Err(PnpError::Degenerate { .. }) => Ok(None),
        Err(e) => Err(e.into()),
    }
}

fn to_points(kp: &[[f32; 2]]) -> Vec<DVec2> {
    kp.iter().map(|p| DVec2::new(p[0] as f64, p[1] as f64)).collect()
}

/// 8-bit RGB `(H, W, 3)` → `(1, 3, H, W)` f32, `/ 255` then the ImageNet mean/std (clean-pvnet's
/// input; no channel swap).
pub fn normalise(rgb: &[u8], height: usize, width: usize) -> Vec<f32> {
    let plane = height * width;
    let mut out = vec![0.0f32; 3 * plane];
    for (p, px) in rgb.chunks_exact(3).enumerate().take(plane) {
        for c in 0..3 {
            out[c * plane + p] =
                (px[c] as f32 / 255.0 - posefuse_models::IMAGENET_MEAN[c]) / posefuse_models::IMAGENET_STD[c];
        }
    }
    out
}
