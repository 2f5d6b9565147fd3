//! LIF-Net from a camera frame, a detection box and a LiDAR cloud to an SMPL body: the
//! pipeline behind `posefuse pose`, for apps that estimate pose frame after frame.
//!
//! [`PoseEstimator`] compiles the model once (batch 1) on the device it is handed and a small
//! crop graph per frame size and blur radius (cached); each [`estimate`](PoseEstimator::estimate)
//! crops the person on the GPU ([`models::box_crop`](crate::models::box_crop): HMR2's
//! ViTDetDataset crop), preprocesses the points ([`crate::lidar::preprocess`]: camera frame,
//! root-centred, sampled or padded to 512), runs the model and, with an SMPL model among the
//! weights, returns the mesh and joints in the frame's camera (HMR2's `cam_crop_to_full`).
//!
//! [`submit`](PoseEstimator::submit) is the same estimate without blocking: the crop, the copy
//! of the crop into the model's input and the model's run are queued on the device and the
//! [`PendingPose`] is polled from a frame loop; [`estimate`](PoseEstimator::estimate) is
//! `submit` then [`PendingPose::wait`].

use std::collections::HashMap;

use glam::{Mat3, Vec2, Vec3};
use posefuse_engine::{
    wgpu, CompileOptions, CompiledGraph, ExecError, Gpu, MemoryBudget, PendingRun, RunOutputs, Tensor, Weights,
};
use posefuse_models::box_crop::{crop_graph, frame_focal_length, BoxCrop};
use posefuse_models::lifnet::{self, Modality};
use posefuse_models::ModelError;

use crate::lidar::{self, PointCloudError, Preprocess};

/// Errors of the pose pipeline.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// The config, weights or an input does not fit the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Compiling or running on the device failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
    /// The point cloud could not be preprocessed (e.g. no finite point).
    #[error(transparent)]
    Points(#[from] PointCloudError),
    /// An input the modality needs is missing or malformed.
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

/// An RGB frame, row-major `(height, width, 3)`, values 0..255.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` values.
    pub rgb: Vec<f32>,
}

impl Frame {
    /// A frame from 8-bit RGB pixels.
    pub fn from_rgb8(width: usize, height: usize, rgb: &[u8]) -> Result<Frame, PoseError> {
        let want = width.checked_mul(height).and_then(|n| n.checked_mul(3));
        if width == 0 || height == 0 || want != Some(rgb.len()) {
            return Err(PoseError::Input {
                what: "frame".into(),
                expected: match want {
                    Some(n) => format!("{width} × {height} × 3 = {n} bytes, W, H ≥ 1"),
                    None => format!("{width} × {height} × 3 bytes (overflows)"),
                },
                found: format!("{} bytes", rgb.len()),
            });
        }
        Ok(Frame {
            width,
            height,
            rgb: rgb.iter().map(|&v| f32::from(v)).collect(),
        })
    }
}

/// Checks that a person box `[x0, y0, x1, y1]` (frame pixels) overlaps the `width × height`
/// frame: a box entirely outside it (or only touching its edge) crops nothing of the frame.
pub fn check_box(bbox: [f64; 4], width: usize, height: usize) -> Result<(), PoseError> {
    let [x0, y0, x1, y1] = bbox;
    let (w, h) = (width as f64, height as f64);
    if x1 > 0.0 && y1 > 0.0 && x0 < w && y0 < h {
        return Ok(());
    }
    Err(PoseError::Input {
        what: format!("bbox {x0},{y0},{x1},{y1}"),
        expected: format!("a box overlapping the {width} × {height} frame (x in [0, {width}], y in [0, {height}])"),
        found: if bbox.iter().all(|v| v.is_finite()) {
            "a box entirely outside it".into()
        } else {
            "non-finite coordinates".into()
        },
    })
}

/// What one estimate returns: the body, typed, and what it was estimated from.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct PoseEstimate {
    /// The body in the frame's camera (with the image) or the body frame.
    pub body: BodyPose,
    /// HMR2's weak-perspective camera of the crop `(s, tx, ty)`.
    pub pred_cam: Vec3,
    /// HMR2's translation for the crop's own camera (`pred_cam_t`).
    pub pred_cam_t: Vec3,
    /// The predicted rotations in the 6-D representation, 6 per joint (root first).
    pub pred_pose_6d: Vec<f32>,
    /// The crop, when the modality reads the image.
    pub crop: Option<BoxCrop>,
    /// HMR2's focal length for the frame (`5000 / 256 · max(W, H)`), with the image.
    pub focal_length: Option<f64>,
    /// How the LiDAR cloud went in, with LiDAR.
    pub lidar: Option<LidarUsed>,
}

/// How a LiDAR cloud went into an estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct LidarUsed {
    /// The root subtracted from the points (camera frame).
    pub root: Vec3,
    /// Points padded to the model's count (0 when sampled down).
    pub padded: usize,
}

/// One person's body, typed: what an application draws or tracks. Points are in the frame's
/// camera (metres) when the image was used, else in the body frame (`in_camera` says which);
/// matrices are rotations (glam's column-major `Mat3`).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct BodyPose {
    /// SMPL shape coefficients.
    pub betas: Vec<f32>,
    /// The root's rotation.
    pub global_orient: Mat3,
    /// The body joints' rotations relative to their parents (23 for SMPL).
    pub body_pose: Vec<Mat3>,
    /// Mesh vertices (empty without an SMPL model file).
    pub vertices: Vec<Vec3>,
    /// Joints (smplx's 45 with the smplh vertex joints; empty without SMPL).
    pub joints: Vec<Vec3>,
    /// COCO-17 keypoints (empty without SMPL or the smplh set).
    pub keypoints_coco17: Vec<Vec3>,
    /// The joints projected into the frame in pixels (focal length
    /// [`PoseEstimate::focal_length`], principal point the frame centre, as HMR2 renders);
    /// empty without the image or SMPL.
    pub keypoints2d: Vec<Vec2>,
    /// The body's translation in the frame's camera (`cam_crop_to_full`), with the image.
    pub camera_translation: Option<Vec3>,
    /// Whether the points are in the frame's camera (else the body frame).
    pub in_camera: bool,
}

/// The model outputs an estimate reads: the head's always, SMPL's when the weights hold it.
const HEAD_OUTPUTS: [&str; 6] = [
    "global_orient",
    "body_pose",
    "betas",
    "pred_cam",
    "pred_cam_t",
    "pred_pose_6d",
];
const BODY_OUTPUTS: [&str; 3] = ["vertices", "joints", "keypoints_coco17"];

impl PoseEstimate {
    /// The estimate as JSON: the crop, the camera (`focal_length`, `camera_translation`),
    /// `pred_cam`, `pred_cam_t`, `betas`, `global_orient` (3 × 3), `body_pose` (J − 1 of
    /// 3 × 3), and with SMPL `joints` and `keypoints_coco17` (metres, in the frame's camera
    /// when the image is used, else in the body frame) and `joints2d` (frame pixels).
    pub fn to_json(&self) -> serde_json::Value {
        let b = &self.body;
        // Row-major rows, as the model writes them.
        let matrix =
            |m: &Mat3| -> serde_json::Value { (0..3).map(|r| m.row(r).to_array().to_vec()).collect::<Vec<_>>().into() };
        let points = |p: &[Vec3]| -> serde_json::Value {
            if p.is_empty() {
                serde_json::Value::Null
            } else {
                p.iter().map(|v| v.to_array().to_vec()).collect::<Vec<_>>().into()
            }
        };
        let mut out = serde_json::json!({
            "pred_cam": self.pred_cam.to_array(),
            "pred_cam_t": self.pred_cam_t.to_array(),
            "betas": b.betas,
            "global_orient": matrix(&b.global_orient),
            "body_pose": b.body_pose.iter().map(matrix).collect::<Vec<_>>(),
            "joints": points(&b.joints),
            "keypoints_coco17": points(&b.keypoints_coco17),
            "joints_frame": if b.in_camera { "camera" } else { "body" },
        });
        if let Some(c) = &self.crop {
            out["crop"] = serde_json::json!({"center": c.center, "size": c.size, "blur_sigma": c.blur_sigma});
            out["focal_length"] = self.focal_length.into();
            out["camera_translation"] = b.camera_translation.map(|t| t.to_array().to_vec()).into();
        }
        if !b.keypoints2d.is_empty() {
            out["joints2d"] = b
                .keypoints2d
                .iter()
                .map(|v| v.to_array().to_vec())
                .collect::<Vec<_>>()
                .into();
        }
        if let Some(l) = &self.lidar {
            out["lidar"] = serde_json::json!({"root": l.root.to_array(), "padded": l.padded});
        }
        out
    }
}

/// The typed estimate from the model's outputs (`outputs` holds [`HEAD_OUTPUTS`] and, with
/// SMPL, [`BODY_OUTPUTS`]); `frame` (W, H) and the crop place the body in the frame's camera.
fn assemble(
    outputs: &HashMap<&str, Vec<f32>>,
    crop: Option<BoxCrop>,
    frame: Option<[usize; 2]>,
    lidar: Option<LidarUsed>,
) -> PoseEstimate {
    let get = |name: &str| outputs.get(name).map(Vec::as_slice).unwrap_or_default();
    let vec3 = |name: &str| Vec3::from_slice(get(name));
    // Row-major 3 × 3 blocks, as the model writes them.
    let matrices = |name: &str| -> Vec<Mat3> {
        get(name)
            .chunks_exact(9)
            .map(|m| Mat3::from_cols_slice(m).transpose())
            .collect()
    };
    let pred_cam = vec3("pred_cam");
    let focal_length = frame.filter(|_| crop.is_some()).map(frame_focal_length);
    let camera_translation = match (&crop, focal_length, frame) {
        (Some(c), Some(f), Some(size)) => {
            let t = c.camera_translation_in_frame(pred_cam.to_array(), size, f);
            Some(Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32))
        }
        _ => None,
    };
    let t = camera_translation.unwrap_or(Vec3::ZERO);
    // The same f32 sum the vertex buffer plus the translation gives.
    let points = |name: &str| -> Vec<Vec3> {
        get(name)
            .chunks_exact(3)
            .map(|p| Vec3::new(p[0] + t.x, p[1] + t.y, p[2] + t.z))
            .collect()
    };
    let joints = points("joints");
    let keypoints2d = match (focal_length, frame, camera_translation) {
        (Some(f), Some([w, h]), Some(_)) => {
            let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
            joints
                .iter()
                .map(|p| {
                    let z = p.z as f64;
                    Vec2::new((f * p.x as f64 / z + cx) as f32, (f * p.y as f64 / z + cy) as f32)
                })
                .collect()
        }
        _ => Vec::new(),
    };
    PoseEstimate {
        body: BodyPose {
            betas: get("betas").to_vec(),
            global_orient: matrices("global_orient").first().copied().unwrap_or(Mat3::IDENTITY),
            body_pose: matrices("body_pose"),
            vertices: points("vertices"),
            joints,
            keypoints_coco17: points("keypoints_coco17"),
            keypoints2d,
            camera_translation,
            in_camera: camera_translation.is_some(),
        },
        pred_cam,
        pred_cam_t: vec3("pred_cam_t"),
        pred_pose_6d: get("pred_pose_6d").to_vec(),
        crop,
        focal_length,
        lidar,
    }
}

/// How the LiDAR cloud is prepared.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarSettings {
    /// Extrinsic, sampling and noise ([`Preprocess::root`] is replaced as below).
    pub preprocess: Preprocess,
    /// The person's root in the camera frame; `None`: the centroid of the transformed cloud.
    pub root: Option<Vec3>,
}

/// LIF-Net compiled on a device, ready for frame after frame.
pub struct PoseEstimator {
    gpu: Gpu,
    modality: Modality,
    num_points: usize,
    model: CompiledGraph,
    /// (height, width, blur radius) → compiled crop graph.
    crops: HashMap<(usize, usize, usize), CompiledGraph>,
    /// The SMPL model file's faces as a u32 index buffer, and its index count.
    faces: Option<(wgpu::Buffer, u32)>,
}

/// The body of the last [`PoseEstimator::estimate`], on the GPU, for an application's render
/// pass (the same numbers the host estimate holds, never copied to the host).
pub struct MeshBuffers<'a> {
    /// `vertices (1, V, 3)` f32 in the engine's output buffer (`VERTEX` and `STORAGE` usage):
    /// bind `buffer().slice(offset()..offset() + size())` as a vertex buffer of stride 12.
    /// SMPL's frame, metres: add the estimate's `camera_translation` to place the body in the
    /// camera.
    pub vertices: Tensor,
    /// The model file's faces as u32 triangle indices (`INDEX` usage).
    pub indices: &'a wgpu::Buffer,
    /// Indices to draw (3 per face).
    pub index_count: u32,
}

impl PoseEstimator {
    /// Compiles LIF-Net for batch 1 and `num_points` LiDAR points (1 to
    /// [`lidar::MAX_POINTS`]) on `gpu`. An SMPL model file among `weights` adds the body. The
    /// `lifnet` runner's JSON reads with `lifnet::Config::from_json`; a config built in Rust is
    /// validated here.
    pub fn new(gpu: &Gpu, config: &lifnet::Config, weights: &Weights, num_points: usize) -> Result<Self, PoseError> {
        Self::with_options(gpu, config, weights, num_points, CompileOptions::default())
    }

    /// [`new`](Self::new) with the model compiled with `options` (e.g. `profile: true` for
    /// per-node GPU times through [`model`](Self::model)`().timings()`).
    pub fn with_options(
        gpu: &Gpu,
        config: &lifnet::Config,
        weights: &Weights,
        num_points: usize,
        options: CompileOptions,
    ) -> Result<Self, PoseError> {
        check_num_points(num_points)?;
        config.validate()?;
        let cfg = config;
        let modality = cfg.fusion.modality;
        // The LiDAR encoder's chunks are bindings of up to chunk_bytes on this device (the
        // device's own budget when the config gives none).
        let budget = MemoryBudget::of(gpu);
        let explicit = cfg.pointnet2.chunk_bytes.filter(|&b| b > budget.bytes());
        if let (true, Some(bytes)) = (modality != Modality::Image, explicit) {
            return Err(PoseError::Input {
                what: "config pointnet2.chunk_bytes".into(),
                expected: format!("at most what this device binds at once, {} bytes", budget.bytes()),
                found: bytes.to_string(),
            });
        }
        let mut shapes = HashMap::new();
        if modality != Modality::Lidar {
            let [h, w] = cfg.hmr2.vit.img_size;
            shapes.insert("image".to_string(), vec![1, 3, h, w]);
        }
        if modality != Modality::Image {
            shapes.insert("points".to_string(), vec![1, num_points, 3]);
        }
        let graph = lifnet::build_graph(cfg, weights, &shapes, budget)?;
        let model = CompiledGraph::compile_with(gpu, &graph, options)?;
        let body = model.outputs().find(|(n, _, _)| *n == "vertices").map(|(_, s, _)| s[1]);
        let faces = match (weights.i32("faces"), body) {
            (Ok((_, faces)), Some(vertices)) => Some(index_buffer(gpu, &faces, vertices)?),
            _ => None,
        };
        Ok(PoseEstimator {
            gpu: gpu.clone(),
            modality,
            num_points,
            model,
            crops: HashMap::new(),
            faces,
        })
    }

    /// The body of the last [`estimate`](Self::estimate) on the GPU: the `vertices` output
    /// and the faces as an index buffer, ready to draw in the application's own pass on the
    /// same device. `None` without an SMPL model file among the weights. Before the first
    /// estimate the vertices are zeros.
    pub fn mesh_buffers(&self) -> Option<MeshBuffers<'_>> {
        let (indices, index_count) = self.faces.as_ref()?;
        let vertices = self.model.output("vertices").ok()?;
        Some(MeshBuffers {
            vertices,
            indices,
            index_count: *index_count,
        })
    }

    /// The model's modality.
    pub fn modality(&self) -> Modality {
        self.modality
    }

    /// The compiled model (for profiling and memory reports).
    pub fn model(&mut self) -> &mut CompiledGraph {
        &mut self.model
    }

    /// One person: `frame` and `bbox = [x0, y0, x1, y1]` (frame pixels, overlapping the frame:
    /// [`check_box`]) unless the modality is `lidar`, `points` (sensor frame; NaN points are
    /// dropped) unless it is `image`. Blocks until the run is read back (bounded by the
    /// compile options' wait): [`submit`](Self::submit) then [`PendingPose::wait`].
    pub fn estimate(
        &mut self,
        frame: Option<(&Frame, [f64; 4])>,
        points: Option<(&[Vec3], &LidarSettings)>,
    ) -> Result<PoseEstimate, PoseError> {
        self.submit(frame, points)?.wait()
    }

    /// [`estimate`](Self::estimate) without blocking: the inputs are checked and written, the
    /// crop, the crop's copy into the model's input (on the GPU, no host round trip) and the
    /// model's run with its read-backs are submitted, and the [`PendingPose`] is returned at
    /// once. Poll it from a frame loop ([`PendingPose::try_take`]); until it is finished or
    /// dropped the model refuses another run ([`ExecError::Busy`]).
    pub fn submit(
        &mut self,
        frame: Option<(&Frame, [f64; 4])>,
        points: Option<(&[Vec3], &LidarSettings)>,
    ) -> Result<PendingPose, PoseError> {
        let mut crop = None;
        let mut lidar_used = None;
        // Inputs are checked before anything is written: a refused call leaves the model as it was.
        let image = match self.modality {
            Modality::Lidar => None,
            _ => {
                let (frame, bbox) = frame.ok_or_else(|| missing("frame and box", self.modality))?;
                let c = BoxCrop::hmr2(bbox)?;
                check_box(bbox, frame.width, frame.height)?;
                check_frame(frame)?;
                Some((frame, c))
            }
        };
        let cloud = match self.modality {
            Modality::Image => None,
            _ => {
                let (cloud, settings) = points.ok_or_else(|| missing("points", self.modality))?;
                let cloud: &[[f32; 3]] = bytemuck::cast_slice(cloud);
                let mut pre = settings.preprocess.clone();
                pre.num_points = self.num_points;
                pre.root = match settings.root {
                    Some(r) => r.to_array(),
                    None => centroid(cloud, &pre)?,
                };
                let out = lidar::preprocess(cloud, &pre)?;
                Some((out, pre.root))
            }
        };
        if let Some((frame, c)) = image {
            let cropped = self.crop_on_gpu(frame, &c)?;
            self.model.set_input_tensor("image", &cropped)?;
            crop = Some(c);
        }
        if let Some((out, root)) = cloud {
            self.model.set_input("points", out.points.as_flattened())?;
            lidar_used = Some(LidarUsed {
                root: Vec3::from_array(root),
                padded: out.padded,
            });
        }
        let names: Vec<&'static str> = HEAD_OUTPUTS
            .iter()
            .chain(
                BODY_OUTPUTS
                    .iter()
                    .filter(|n| self.model.outputs().any(|(o, _, _)| o == **n)),
            )
            .copied()
            .collect();
        let run = self.model.submit(&names)?;
        Ok(PendingPose {
            run,
            meta: RunMeta {
                names,
                known: self.model.outputs().map(|(n, _, _)| n.to_string()).collect(),
                crop,
                frame_size: frame.map(|(fr, _)| [fr.width, fr.height]),
                lidar: lidar_used,
            },
        })
    }

    /// Runs the crop graph of `frame` and `crop` (compiled per frame size and blur radius) on
    /// the device without waiting; its `image` output, valid once the queue reaches it.
    fn crop_on_gpu(&mut self, frame: &Frame, crop: &BoxCrop) -> Result<Tensor, PoseError> {
        check_frame(frame)?;
        let radius = crop.frame_blur_radius(frame.height, frame.width);
        let key = (frame.height, frame.width, radius);
        if !self.crops.contains_key(&key) {
            let graph = crop_graph(frame.height, frame.width, radius)?;
            self.crops.insert(key, CompiledGraph::compile(&self.gpu, &graph)?);
        }
        let c = self.crops.get_mut(&key).expect("inserted above");
        c.set_input("frame", &frame.rgb)?;
        c.set_input("inverse_transform", &crop.inverse_transform)?;
        if radius > 0 {
            c.set_input("blur_taps", &crop.blur_taps(radius))?;
        }
        let mut enc = self
            .gpu
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("posefuse crop"),
            });
        c.encode(&mut enc)?;
        self.gpu.queue().submit([enc.finish()]);
        Ok(c.output("image")?)
    }

    /// The backbone input `(1, 3, 256, 192)` of one box, cropped on the GPU and read back
    /// (blocking; [`submit`](Self::submit) keeps the crop on the GPU).
    pub fn crop(&mut self, frame: &Frame, crop: &BoxCrop) -> Result<Vec<f32>, PoseError> {
        self.crop_on_gpu(frame, crop)?;
        let radius = crop.frame_blur_radius(frame.height, frame.width);
        let c = self
            .crops
            .get_mut(&(frame.height, frame.width, radius))
            .expect("compiled by crop_on_gpu");
        Ok(c.read_output("image")?)
    }
}

/// A LIF-Net run submitted by [`PoseEstimator::submit`], read back when ready.
///
/// Poll it from a frame loop with [`is_ready`](Self::is_ready) / [`try_take`](Self::try_take)
/// (neither blocks) or block with [`wait`](Self::wait); either gives the [`PoseEstimate`]
/// [`PoseEstimator::estimate`] gives for the same inputs.
pub struct PendingPose {
    run: PendingRun,
    meta: RunMeta,
}

/// What a submitted run's read-backs are turned into an estimate with.
struct RunMeta {
    names: Vec<&'static str>,
    known: Vec<String>,
    crop: Option<BoxCrop>,
    frame_size: Option<[usize; 2]>,
    lidar: Option<LidarUsed>,
}

impl PendingPose {
    /// Polls the device once (never blocks) and reports whether the outputs have landed.
    pub fn is_ready(&self) -> bool {
        self.run.is_ready()
    }

    /// The estimate if the run has finished, without blocking; otherwise the run back.
    #[allow(clippy::result_large_err)]
    pub fn try_take(self) -> Result<Result<PoseEstimate, PoseError>, PendingPose> {
        let PendingPose { run, meta } = self;
        match run.try_take() {
            Ok(outputs) => Ok(meta.finish(outputs)),
            Err(run) => Err(PendingPose { run, meta }),
        }
    }

    /// Blocks until the run is read back (at most the compile options' wait) and returns the
    /// estimate.
    pub fn wait(self) -> Result<PoseEstimate, PoseError> {
        self.meta.finish(self.run.wait())
    }
}

impl RunMeta {
    /// The estimate from a finished run's read-backs: every output finite, then [`assemble`].
    fn finish(self, ran: Result<RunOutputs, ExecError>) -> Result<PoseEstimate, PoseError> {
        let ran = ran?;
        let mut outputs = HashMap::new();
        for &name in &self.names {
            // submit refuses unknown names; None here is an i32 output of that name.
            let data = ran.f32(name).ok_or_else(|| ExecError::UnknownOutput {
                name: format!("{name} (as f32)"),
                known: self.known.clone(),
            })?;
            // Finite inputs can still leave f32's range; a NaN body is an error, not a result.
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(PoseError::Input {
                    what: format!("output {name}"),
                    expected: "finite values (inputs of a usual magnitude)".into(),
                    found: format!("{} at element {i}", data[i]),
                });
            }
            outputs.insert(name, data);
        }
        Ok(assemble(&outputs, self.crop, self.frame_size, self.lidar))
    }
}

/// A frame's buffer fits its size and holds finite values.
fn check_frame(frame: &Frame) -> Result<(), PoseError> {
    if frame.width == 0
        || frame.height == 0
        || frame.width.checked_mul(frame.height).and_then(|n| n.checked_mul(3)) != Some(frame.rgb.len())
    {
        return Err(PoseError::Input {
            what: "frame".into(),
            expected: "width · height · 3 values".into(),
            found: format!("{} for {} × {}", frame.rgb.len(), frame.width, frame.height),
        });
    }
    if let Some(i) = frame.rgb.iter().position(|v| !v.is_finite()) {
        return Err(PoseError::Input {
            what: "frame".into(),
            expected: "finite values".into(),
            found: format!("{} at index {i}", frame.rgb[i]),
        });
    }
    Ok(())
}

/// `faces (F, 3)` i32 of a body of `vertices` as a u32 index buffer (a face past the vertices
/// is refused: a draw would read outside the vertex buffer).
fn index_buffer(gpu: &Gpu, faces: &[i32], vertices: usize) -> Result<(wgpu::Buffer, u32), PoseError> {
    if let Some(i) = faces.iter().position(|&f| f < 0 || f as usize >= vertices) {
        return Err(PoseError::Input {
            what: "model file faces".into(),
            expected: format!("vertex indices 0 to {}", vertices - 1),
            found: format!("{} at element {i}", faces[i]),
        });
    }
    let indices: Vec<u32> = faces.iter().map(|&i| i as u32).collect();
    let buffer = gpu.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some("smpl faces"),
        size: (4 * indices.len() as u64).next_multiple_of(4).max(16),
        usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    gpu.queue().write_buffer(&buffer, 0, bytemuck::cast_slice(&indices));
    Ok((buffer, indices.len() as u32))
}

/// Checks a LiDAR point count: 1 to [`lidar::MAX_POINTS`].
pub fn check_num_points(num_points: usize) -> Result<(), PoseError> {
    if (1..=lidar::MAX_POINTS).contains(&num_points) {
        return Ok(());
    }
    Err(PoseError::Input {
        what: "num_points".into(),
        expected: format!(
            "1 to {} (lidar::MAX_POINTS: (1, N, 3) f32 within the 128 MiB binding every adapter supports)",
            lidar::MAX_POINTS
        ),
        found: num_points.to_string(),
    })
}

fn missing(what: &str, modality: Modality) -> PoseError {
    PoseError::Input {
        what: what.into(),
        expected: format!("given for modality {modality:?}"),
        found: "none".into(),
    }
}

/// The mean of the finite points after the extrinsic (f64 accumulation).
fn centroid(points: &[[f32; 3]], pre: &Preprocess) -> Result<[f32; 3], PoseError> {
    let m = &pre.extrinsic;
    let mut sum = [0f64; 3];
    let mut n = 0usize;
    for p in points.iter().filter(|p| p.iter().all(|x| x.is_finite())) {
        for (i, s) in sum.iter_mut().enumerate() {
            *s += (m[i][0] * p[0] + m[i][1] * p[1]) as f64 + (m[i][2] * p[2] + m[i][3]) as f64;
        }
        n += 1;
    }
    if n == 0 {
        return Err(PoseError::Input {
            what: "points".into(),
            expected: "at least one finite point (the fusion and lidar modalities need the cloud)".into(),
            found: format!("{} points, none finite", points.len()),
        });
    }
    Ok(sum.map(|s| (s / n as f64) as f32))
}
