//! LIF-Net from a camera frame, a detection box and a LiDAR cloud to an SMPL body: the
//! pipeline behind `posefuse pose`, for apps that estimate pose frame after frame.
//!
//! [`PoseEstimator`] compiles the model once (batch 1) on the device it is handed and a small
//! crop graph per frame size and blur radius (cached); each [`estimate`](PoseEstimator::estimate)
//! crops the person on the GPU ([`models::box_crop`](crate::models::box_crop): HMR2's
//! ViTDetDataset crop), preprocesses the points ([`crate::lidar::preprocess`]: camera frame,
//! root-centred, sampled or padded to 512), runs the model and, with an SMPL model among the
//! weights, returns the mesh and joints in the frame's camera (HMR2's `cam_crop_to_full`).

use std::collections::HashMap;

use glam::{Mat3, Vec2, Vec3};
use posefuse_engine::{wgpu, CompiledGraph, ExecError, Gpu, MemoryBudget, Tensor, Weights};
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

/// One model output read back: shape and values.
pub type Output = (Vec<usize>, Vec<f32>);

/// What one estimate returns.
#[derive(Clone, Debug)]
pub struct PoseEstimate {
    /// Every model output by name (`global_orient`, `body_pose`, `betas`, `pred_cam`,
    /// `pred_cam_t`, `pred_pose_6d`, and with SMPL `vertices`, `joints`, `keypoints2d`, …).
    pub outputs: HashMap<String, Output>,
    /// The crop, when the modality reads the image.
    pub crop: Option<BoxCrop>,
    /// HMR2's focal length for the frame (`5000 / 256 · max(W, H)`), with the image.
    pub focal_length: Option<f64>,
    /// The body's translation in the frame's camera (`cam_crop_to_full`), with the image.
    pub camera_translation: Option<[f64; 3]>,
    /// The root subtracted from the points, with LiDAR.
    pub lidar_root: Option<[f32; 3]>,
    /// LiDAR points padded (0 when sampled down), with LiDAR.
    pub lidar_padded: usize,
}

impl PoseEstimate {
    /// `name (1, …)` as a flat slice.
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.outputs.get(name).map(|(_, v)| v.as_slice())
    }

    /// Points `(1, N, 3)` of `name` (vertices, joints) moved into the frame's camera by
    /// [`camera_translation`](Self::camera_translation); `None` without the image or output.
    pub fn in_camera(&self, name: &str) -> Option<Vec<[f32; 3]>> {
        let t = self.camera_translation?;
        let v = self.get(name)?;
        Some(
            v.chunks_exact(3)
                .map(|p| [p[0] + t[0] as f32, p[1] + t[1] as f32, p[2] + t[2] as f32])
                .collect(),
        )
    }

    /// The joints projected into the frame in pixels (focal [`focal_length`](Self::focal_length),
    /// principal point the frame centre, as HMR2 renders), given the frame size.
    pub fn joints_in_frame(&self, frame_size: [usize; 2]) -> Option<Vec<[f32; 2]>> {
        let f = self.focal_length?;
        let (cx, cy) = (frame_size[0] as f64 / 2.0, frame_size[1] as f64 / 2.0);
        let joints = self.in_camera("joints")?;
        Some(
            joints
                .iter()
                .map(|p| {
                    let z = p[2] as f64;
                    [(f * p[0] as f64 / z + cx) as f32, (f * p[1] as f64 / z + cy) as f32]
                })
                .collect(),
        )
    }
}

/// One person's body from a [`PoseEstimate`], typed: what an application draws or tracks.
/// Points are in the frame's camera (metres) when the image was used, else in the body frame
/// (`in_camera` says which); matrices are rotations (glam's column-major `Mat3`).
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
    /// The joints projected into the frame, pixels (empty without the image or frame size).
    pub keypoints2d: Vec<Vec2>,
    /// The body's translation in the frame's camera (`cam_crop_to_full`), with the image.
    pub camera_translation: Option<Vec3>,
    /// Whether the points are in the frame's camera (else the body frame).
    pub in_camera: bool,
}

impl PoseEstimate {
    /// The body as typed values ([`BodyPose`]); `frame_size` (W, H) adds the 2-D keypoints.
    /// `None` when the model gave no pose (no `global_orient`).
    pub fn body(&self, frame_size: Option<[usize; 2]>) -> Option<BodyPose> {
        // Row-major 3 × 3 blocks, as the model writes them.
        let matrices = |name: &str| -> Vec<Mat3> {
            self.get(name)
                .map(|v| {
                    v.chunks_exact(9)
                        .map(|m| Mat3::from_cols_slice(m).transpose())
                        .collect()
                })
                .unwrap_or_default()
        };
        let points = |name: &str| -> Vec<Vec3> {
            match self.in_camera(name) {
                Some(p) => p.into_iter().map(Vec3::from_array).collect(),
                None => self
                    .get(name)
                    .map(|v| v.chunks_exact(3).map(Vec3::from_slice).collect())
                    .unwrap_or_default(),
            }
        };
        let global_orient = *matrices("global_orient").first()?;
        Some(BodyPose {
            betas: self.get("betas").map(<[f32]>::to_vec).unwrap_or_default(),
            global_orient,
            body_pose: matrices("body_pose"),
            vertices: points("vertices"),
            joints: points("joints"),
            keypoints_coco17: points("keypoints_coco17"),
            keypoints2d: frame_size
                .and_then(|size| self.joints_in_frame(size))
                .map(|j| j.into_iter().map(Vec2::from_array).collect())
                .unwrap_or_default(),
            camera_translation: self
                .camera_translation
                .map(|t| Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32)),
            in_camera: self.camera_translation.is_some(),
        })
    }

    /// The estimate as JSON: the crop, the camera (`focal_length`, `camera_translation`),
    /// `pred_cam`, `pred_cam_t`, `betas`, `global_orient` (3 × 3), `body_pose` (J − 1 of
    /// 3 × 3), and with SMPL `joints` and `keypoints_coco17` (metres, in the frame's camera
    /// when the image is used, else in the body frame) and `joints2d` (frame pixels).
    pub fn to_json(&self, frame_size: Option<[usize; 2]>) -> serde_json::Value {
        let rows = |name: &str, width: usize| -> serde_json::Value {
            match self.get(name) {
                Some(v) => v.chunks(width).map(|r| r.to_vec()).collect::<Vec<_>>().into(),
                None => serde_json::Value::Null,
            }
        };
        let matrices = |name: &str| -> serde_json::Value {
            match self.get(name) {
                Some(v) => v
                    .chunks(9)
                    .map(|m| m.chunks(3).map(|r| r.to_vec()).collect::<Vec<_>>())
                    .collect::<Vec<_>>()
                    .into(),
                None => serde_json::Value::Null,
            }
        };
        let points = |name: &str| -> serde_json::Value {
            match self.in_camera(name) {
                Some(p) => p.iter().map(|v| v.to_vec()).collect::<Vec<_>>().into(),
                None => rows(name, 3),
            }
        };
        let flat = |name: &str| -> serde_json::Value { self.get(name).map_or(serde_json::Value::Null, |v| v.into()) };
        let mut out = serde_json::json!({
            "pred_cam": flat("pred_cam"),
            "pred_cam_t": flat("pred_cam_t"),
            "betas": flat("betas"),
            "global_orient": matrices("global_orient"),
            "body_pose": matrices("body_pose"),
            "joints": points("joints"),
            "keypoints_coco17": points("keypoints_coco17"),
            "joints_frame": if self.camera_translation.is_some() { "camera" } else { "body" },
        });
        if let Some(c) = &self.crop {
            out["crop"] = serde_json::json!({"center": c.center, "size": c.size, "blur_sigma": c.blur_sigma});
            out["focal_length"] = self.focal_length.into();
            out["camera_translation"] = self.camera_translation.map(|t| t.to_vec()).into();
        }
        if let Some(size) = frame_size {
            if let Some(j) = self.joints_in_frame(size) {
                out["joints2d"] = j.iter().map(|v| v.to_vec()).collect::<Vec<_>>().into();
            }
        }
        if let Some(r) = self.lidar_root {
            out["lidar"] = serde_json::json!({"root": r, "padded": self.lidar_padded});
        }
        out
    }
}

/// How the LiDAR cloud is prepared.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LidarSettings {
    /// Extrinsic, sampling and noise ([`Preprocess::root`] is replaced as below).
    pub preprocess: Preprocess,
    /// The person's root in the camera frame; `None`: the centroid of the transformed cloud.
    pub root: Option<[f32; 3]>,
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
        let model = CompiledGraph::compile(gpu, &graph)?;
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
    /// dropped) unless it is `image`.
    pub fn estimate(
        &mut self,
        frame: Option<(&Frame, [f64; 4])>,
        points: Option<(&[[f32; 3]], &LidarSettings)>,
    ) -> Result<PoseEstimate, PoseError> {
        let mut estimate = PoseEstimate {
            outputs: HashMap::new(),
            crop: None,
            focal_length: None,
            camera_translation: None,
            lidar_root: None,
            lidar_padded: 0,
        };
        if self.modality != Modality::Lidar {
            let (frame, bbox) = frame.ok_or_else(|| missing("frame and box", self.modality))?;
            let crop = BoxCrop::hmr2(bbox)?;
            check_box(bbox, frame.width, frame.height)?;
            let image = self.crop(frame, &crop)?;
            self.model.set_input("image", &image)?;
            estimate.focal_length = Some(frame_focal_length([frame.width, frame.height]));
            estimate.crop = Some(crop);
        }
        if self.modality != Modality::Image {
            let (cloud, settings) = points.ok_or_else(|| missing("points", self.modality))?;
            let mut pre = settings.preprocess.clone();
            pre.num_points = self.num_points;
            pre.root = match settings.root {
                Some(r) => r,
                None => centroid(cloud, &pre)?,
            };
            let out = lidar::preprocess(cloud, &pre)?;
            let flat: Vec<f32> = out.points.iter().flatten().copied().collect();
            self.model.set_input("points", &flat)?;
            estimate.lidar_root = Some(pre.root);
            estimate.lidar_padded = out.padded;
        }
        self.model.run()?;
        let names: Vec<(String, Vec<usize>)> = self
            .model
            .outputs()
            .map(|(n, s, _)| (n.to_string(), s.to_vec()))
            .collect();
        for (name, shape) in names {
            let data = self.model.read_output(&name)?;
            // Finite inputs can still leave f32's range; a NaN body is an error, not a result.
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(PoseError::Input {
                    what: format!("output {name}"),
                    expected: "finite values (inputs of a usual magnitude)".into(),
                    found: format!("{} at element {i}", data[i]),
                });
            }
            estimate.outputs.insert(name, (shape, data));
        }
        let frame_size = frame.map(|(fr, _)| [fr.width, fr.height]);
        if let (Some(crop), Some(f), Some(cam), Some(size)) = (
            &estimate.crop,
            estimate.focal_length,
            estimate.get("pred_cam"),
            frame_size,
        ) {
            let cam = [cam[0], cam[1], cam[2]];
            estimate.camera_translation = Some(crop.camera_translation_in_frame(cam, size, f));
        }
        Ok(estimate)
    }

    /// The backbone input `(1, 3, 256, 192)` of one box, cropped on the GPU.
    pub fn crop(&mut self, frame: &Frame, crop: &BoxCrop) -> Result<Vec<f32>, PoseError> {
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
        c.run()?;
        Ok(c.read_output("image")?)
    }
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
