//! Camera localisation from visible + infrared frames with VIFPE (seed 001): preprocessing,
//! batches on the GPU, and the pose as position, log-quaternion, quaternion and 4 × 4 matrix
//! for the fused regressor and the two per-modality ones.
//!
//! Preprocessing (the paper's, as torchvision would do it): 8-bit → /255, a one-channel
//! infrared frame replicated to 3 channels, [`crate::resize::resize_antialiased`] to the
//! model's input size (224: bilinear, antialiased), then the ImageNet mean/std, for both
//! modalities. Graphs are compiled per batch size and reused.

use std::collections::HashMap;

use glam::{DMat4, DQuat, DVec3};
use posefuse_engine::{CompiledGraph, ExecError, Gpu, MemoryBudget, Weights};
use posefuse_geometry::quaternion::{exp_quaternion, pose_matrix, QuaternionError};
use posefuse_models::vifpe::{self, Config};
use posefuse_models::ModelError;

use crate::resize::{resize_antialiased, ResizeError};

/// Errors of the localisation.
#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    /// The config or weights do not fit VIFPE.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Compiling or running on the device failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
    /// A frame cannot be resized.
    #[error(transparent)]
    Resize(#[from] ResizeError),
    /// A frame is malformed.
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

/// An 8-bit frame, row-major, 1 (infrared) or 3 (RGB) channels interleaved.
pub struct Frame<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// 1 or 3.
    pub channels: usize,
    /// `height · width · channels` bytes.
    pub data: &'a [u8],
}

/// One regressor's pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadPose {
    /// Position (the training trajectory's units, metres).
    pub position: DVec3,
    /// The regressed log-quaternion.
    pub log_quaternion: DVec3,
    /// `exp` of it (w ≥ 0).
    pub quaternion: DQuat,
    /// The 4 × 4 camera-to-world matrix.
    pub matrix: DMat4,
}

/// One frame pair's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// The fused regressor's pose: the prediction.
    pub fused: HeadPose,
    /// The infrared regressor's.
    pub ir: HeadPose,
    /// The visible regressor's.
    pub rgb: HeadPose,
    /// Whether every regressed number is finite (non-finite ones are reported, not hidden:
    /// their pose is the identity at the origin).
    pub finite: bool,
}

/// VIFPE compiled on a device.
pub struct Localizer {
    gpu: Gpu,
    cfg: Config,
    weights: Weights,
    graphs: HashMap<usize, CompiledGraph>,
}

impl Localizer {
    /// Checks the weights against the config now (every key and shape at once).
    pub fn new(gpu: &Gpu, cfg: Config, weights: Weights) -> Result<Self, LocalizeError> {
        cfg.validate()?;
        let s = cfg.input_size;
        let shapes = HashMap::from([
            ("ir".to_string(), vec![1, 3, s, s]),
            ("rgb".to_string(), vec![1, 3, s, s]),
        ]);
        vifpe::build_graph(&cfg, &weights, &shapes, MemoryBudget::of(gpu))?;
        Ok(Localizer {
            gpu: gpu.clone(),
            cfg,
            weights,
            graphs: HashMap::new(),
        })
    }

    /// The model's input side (224).
    pub fn input_size(&self) -> usize {
        self.cfg.input_size
    }

    /// A frame as the network's input `(3, S, S)`: /255, one channel replicated, resized,
    /// normalised.
    ///
    /// # Errors
    /// [`LocalizeError::Input`] for 0 or 2+ channels other than 3, or data of another length.
    pub fn prepare(&self, frame: &Frame) -> Result<Vec<f32>, LocalizeError> {
        let (w, h, c) = (frame.width, frame.height, frame.channels);
        if !(c == 1 || c == 3)
            || w == 0
            || h == 0
            || w.checked_mul(h).and_then(|n| n.checked_mul(c)) != Some(frame.data.len())
        {
            return Err(LocalizeError::Input {
                what: "frame".into(),
                expected: "width · height · channels bytes, 1 (infrared) or 3 (RGB) channels".into(),
                found: format!("{} bytes for {w} × {h} × {c}", frame.data.len()),
            });
        }
        let plane = w * h;
        let mut planar = vec![0f32; 3 * plane];
        for p in 0..plane {
            for k in 0..3 {
                let v = frame.data[p * c + if c == 1 { 0 } else { k }];
                planar[k * plane + p] = v as f32 / 255.0;
            }
        }
        let s = self.cfg.input_size;
        let mut out = resize_antialiased(&planar, 3, h, w, s, s)?;
        for (k, chunk) in out.chunks_mut(s * s).enumerate() {
            let (m, sd) = (posefuse_models::IMAGENET_MEAN[k], posefuse_models::IMAGENET_STD[k]);
            chunk.iter_mut().for_each(|v| *v = (*v - m) / sd);
        }
        Ok(out)
    }

    /// Poses of a batch of prepared pairs (`ir`, `rgb`, each `B · 3 · S · S` values).
    ///
    /// # Errors
    /// [`LocalizeError::Input`] for inputs of another length or different batches; device
    /// errors.
    pub fn estimate_batch(&mut self, ir: &[f32], rgb: &[f32]) -> Result<Vec<CameraPose>, LocalizeError> {
        let s = self.cfg.input_size;
        let one = 3 * s * s;
        if ir.is_empty() || !ir.len().is_multiple_of(one) || rgb.len() != ir.len() {
            return Err(LocalizeError::Input {
                what: "batch".into(),
                expected: format!("the same number of prepared frames (3 · {s} · {s} values each) for ir and rgb"),
                found: format!("{} and {} values", ir.len(), rgb.len()),
            });
        }
        let b = ir.len() / one;
        if !self.graphs.contains_key(&b) {
            let shapes = HashMap::from([
                ("ir".to_string(), vec![b, 3, s, s]),
                ("rgb".to_string(), vec![b, 3, s, s]),
            ]);
            let g = vifpe::build_graph(&self.cfg, &self.weights, &shapes, MemoryBudget::of(&self.gpu))?;
            self.graphs.insert(b, CompiledGraph::compile(&self.gpu, &g)?);
        }
        let c = self.graphs.get_mut(&b).expect("compiled above");
        c.set_input("ir", ir)?;
        c.set_input("rgb", rgb)?;
        let names = [
            "position",
            "log_quaternion",
            "ir_position",
            "ir_log_quaternion",
            "rgb_position",
            "rgb_log_quaternion",
        ];
        let out = c.run_and_read(&names)?;
        let read = |n: &str| {
            out.f32(n).ok_or_else(|| LocalizeError::Input {
                what: n.into(),
                expected: "an output of the graph".into(),
                found: "missing".into(),
            })
        };
        let v: Vec<Vec<f32>> = names.iter().map(|n| read(n)).collect::<Result<_, _>>()?;
        Ok((0..b)
            .map(|i| {
                let vec3 = |t: &[f32]| DVec3::new(t[3 * i] as f64, t[3 * i + 1] as f64, t[3 * i + 2] as f64);
                let heads: Vec<(HeadPose, bool)> = (0..3).map(|h| head(vec3(&v[2 * h]), vec3(&v[2 * h + 1]))).collect();
                CameraPose {
                    fused: heads[0].0,
                    ir: heads[1].0,
                    rgb: heads[2].0,
                    finite: heads.iter().all(|h| h.1),
                }
            })
            .collect())
    }
}

/// The pose of a regressed position and log-quaternion, and whether they were finite.
fn head(position: DVec3, log_quaternion: DVec3) -> (HeadPose, bool) {
    let pose = |p: DVec3, w: DVec3| -> Result<HeadPose, QuaternionError> {
        let q = exp_quaternion(w)?;
        Ok(HeadPose {
            position: p,
            log_quaternion: w,
            quaternion: q,
            matrix: pose_matrix(p, q)?,
        })
    };
    match pose(position, log_quaternion) {
        Ok(h) => (h, true),
        Err(_) => (
            HeadPose {
                position,
                log_quaternion,
                quaternion: DQuat::IDENTITY,
                matrix: DMat4::IDENTITY,
            },
            false,
        ),
    }
}
