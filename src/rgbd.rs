//! VoxelPoseNet-SE's RGB-D pipeline (seed 003, section 2): depth map + 2-D keypoints of each
//! person → 3-D keypoints, on the GPU.
//!
//! 1. Root joint: the first of neck, right hip, left hip whose 2-D confidence is ≥ 0.5; none
//!    → the person is not found and no volume is built.
//! 2. Root depth: the nearest pixel with a valid depth within `root_search_radius` pixels;
//!    the root is the root keypoint back-projected at that depth.
//! 3. Occupancy grid (S³, voxel v) around the root; 4. each keypoint's 2-D Gaussian (σ 3
//!    voxels) at its back-projection's (x, y) voxel, tiled along z.
//! 5. The network, then per keypoint the argmax voxel centre p3D with score C3D; the keypoint
//!    is p3D if C3D ≥ its 2-D confidence, else the 2-D keypoint back-projected to p3D's depth.
//!
//! [`VoxelPoseEstimator`] runs steps 1–2 for all people, reads back which were found, and
//! batches only those through steps 3–5 (graphs are compiled per frame size and people count,
//! then reused).

use std::collections::HashMap;

use posefuse_engine::{CompiledGraph, ExecError, Gpu, Weights};
use posefuse_models::voxelposenet::{self, Config};
use posefuse_models::ModelError;

/// Errors of the RGB-D pipeline.
#[derive(Debug, thiserror::Error)]
pub enum RgbdError {
    /// The config, weights or an input does not fit the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Compiling or running on the device failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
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

/// A depth map in metres, row-major; 0 (or non-finite) = no depth.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width` depths.
    pub metres: Vec<f32>,
}

impl DepthMap {
    /// From a 16-bit depth image in millimetres (0 = no depth).
    pub fn from_millimetres(width: usize, height: usize, mm: &[u16]) -> Result<Self, RgbdError> {
        if width == 0 || height == 0 || width.checked_mul(height) != Some(mm.len()) {
            return Err(RgbdError::Input {
                what: "depth".into(),
                expected: "a non-empty width × height image".into(),
                found: format!("{} values for {width} × {height}", mm.len()),
            });
        }
        Ok(DepthMap {
            width,
            height,
            metres: mm.iter().map(|&v| v as f32 / 1000.0).collect(),
        })
    }
}

/// One person's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    /// Whether a root with a valid depth was found (else the keypoints are zero).
    pub found: bool,
    /// 3-D keypoints (metres, camera frame).
    pub keypoints3d: Vec<[f32; 3]>,
    /// C3D per keypoint: the peak of its score volume.
    pub confidence3d: Vec<f32>,
    /// The root `[depth, x, y, z]` when found.
    pub root: Option<[f32; 4]>,
}

/// VoxelPoseNet-SE compiled on a device.
pub struct VoxelPoseEstimator {
    gpu: Gpu,
    cfg: Config,
    weights: Weights,
    roots: HashMap<(usize, usize, usize), CompiledGraph>,
    nets: HashMap<(usize, usize, usize), CompiledGraph>,
    /// Also return the network inputs (for parity checks).
    keep_volumes: bool,
    volumes: Option<Vec<f32>>,
}

impl VoxelPoseEstimator {
    /// The pipeline for `config` (the `voxelposenet` runner's JSON) and the network weights.
    pub fn new(gpu: &Gpu, config: &serde_json::Value, weights: Weights) -> Result<Self, RgbdError> {
        let cfg = Config::from_json(config)?;
        // Check the weights now (keys and shapes, no data), not at the first found person.
        let mut r = posefuse_engine::WeightReader::new(&weights, "voxelposenet");
        for (k, s) in &voxelposenet::expected_weights(&cfg)? {
            r.check(k, s);
        }
        r.finish().map_err(ModelError::from)?;
        Ok(VoxelPoseEstimator {
            gpu: gpu.clone(),
            cfg,
            weights,
            roots: HashMap::new(),
            nets: HashMap::new(),
            keep_volumes: false,
            volumes: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Keep the found people's network inputs `(F, 1 + K, S, S, S)` of each estimate.
    pub fn keep_volumes(&mut self, keep: bool) {
        self.keep_volumes = keep;
    }

    /// The volumes of the last estimate (with [`keep_volumes`](Self::keep_volumes)).
    pub fn volumes(&self) -> Option<&[f32]> {
        self.volumes.as_deref()
    }

    /// 3-D keypoints of every person: `keypoints[p]` holds K (u, v, confidence) rows;
    /// `intrinsics` = fx, fy, cx, cy. No people → an empty result, no GPU work.
    pub fn estimate(
        &mut self,
        depth: &DepthMap,
        keypoints: &[Vec<[f32; 3]>],
        intrinsics: [f32; 4],
    ) -> Result<Vec<Person>, RgbdError> {
        let k = self.cfg.num_keypoints;
        let (h, w) = (depth.height, depth.width);
        if w == 0 || h == 0 || w.checked_mul(h) != Some(depth.metres.len()) {
            return Err(RgbdError::Input {
                what: "depth".into(),
                expected: "a non-empty width × height map".into(),
                found: format!("{} values for {w} × {h}", depth.metres.len()),
            });
        }
        if intrinsics.iter().any(|v| !v.is_finite()) || intrinsics[0] <= 0.0 || intrinsics[1] <= 0.0 {
            return Err(RgbdError::Input {
                what: "intrinsics".into(),
                expected: "finite fx, fy > 0, cx, cy".into(),
                found: format!("{intrinsics:?}"),
            });
        }
        if let Some((p, person)) = keypoints.iter().enumerate().find(|(_, p)| p.len() != k) {
            return Err(RgbdError::Input {
                what: format!("keypoints of person {p}"),
                expected: format!("{k} keypoints (u, v, confidence)"),
                found: person.len().to_string(),
            });
        }
        self.volumes = None;
        let people = keypoints.len();
        if people == 0 {
            return Ok(Vec::new());
        }
        let flat: Vec<f32> = keypoints.iter().flatten().flatten().copied().collect();
        let key = (h, w, people);
        if !self.roots.contains_key(&key) {
            let g = voxelposenet::roots_graph(&self.cfg, h, w, people)?;
            self.roots.insert(key, CompiledGraph::compile(&self.gpu, &g)?);
        }
        let c = self.roots.get_mut(&key).expect("inserted above");
        c.set_input("depth", &depth.metres)?;
        c.set_input("keypoints2d", &flat)?;
        c.set_input("intrinsics", &intrinsics)?;
        c.run()?;
        let roots = c.read_output("roots")?;
        let found: Vec<usize> = (0..people).filter(|&p| roots[p * 5] == 1.0).collect();
        let mut out: Vec<Person> = (0..people)
            .map(|_| Person {
                found: false,
                keypoints3d: vec![[0.0; 3]; k],
                confidence3d: vec![0.0; k],
                root: None,
            })
            .collect();
        if found.is_empty() {
            return Ok(out);
        }
        let f = found.len();
        let key = (h, w, f);
        if !self.nets.contains_key(&key) {
            let g = voxelposenet::keypoints_graph(&self.cfg, &self.weights, h, w, f, self.keep_volumes)?;
            self.nets.insert(key, CompiledGraph::compile(&self.gpu, &g)?);
        }
        let c = self.nets.get_mut(&key).expect("inserted above");
        let kp: Vec<f32> = found
            .iter()
            .flat_map(|&p| flat[p * k * 3..(p + 1) * k * 3].to_vec())
            .collect();
        let rows: Vec<f32> = found.iter().flat_map(|&p| roots[p * 5..p * 5 + 5].to_vec()).collect();
        c.set_input("depth", &depth.metres)?;
        c.set_input("keypoints2d", &kp)?;
        c.set_input("intrinsics", &intrinsics)?;
        c.set_input("roots", &rows)?;
        c.run()?;
        let xyz = c.read_output("keypoints3d")?;
        let conf = c.read_output("confidence3d")?;
        if c.outputs().any(|(n, _, _)| n == "volume") {
            self.volumes = Some(c.read_output("volume")?);
        }
        for (i, &p) in found.iter().enumerate() {
            out[p] = Person {
                found: true,
                keypoints3d: (0..k)
                    .map(|j| {
                        let a = (i * k + j) * 3;
                        [xyz[a], xyz[a + 1], xyz[a + 2]]
                    })
                    .collect(),
                confidence3d: conf[i * k..(i + 1) * k].to_vec(),
                root: Some([roots[p * 5 + 1], roots[p * 5 + 2], roots[p * 5 + 3], roots[p * 5 + 4]]),
            };
        }
        Ok(out)
    }
}
