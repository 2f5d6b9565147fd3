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
//! batches only those through steps 3–5, in passes of at most [`Config::max_batch`] people
//! (the network's input and score volumes are whole tensors that must fit one binding: 6 at
//! S = 64, K = 18). Graphs are compiled per frame size and people count, then reused.

use std::collections::HashMap;

use posefuse_engine::{
    wgpu, CompileOptions, CompiledGraph, DType, ExecError, Gpu, MemoryBudget, NodeTiming, Tensor, Weights,
};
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
        Self::from_u16(width, height, mm, 1000.0)
    }

    /// From a 16-bit depth image of `units_per_metre` units (1000: millimetres; 0 = no depth).
    pub fn from_u16(width: usize, height: usize, values: &[u16], units_per_metre: f32) -> Result<Self, RgbdError> {
        if width == 0 || height == 0 || width.checked_mul(height) != Some(values.len()) {
            return Err(RgbdError::Input {
                what: "depth".into(),
                expected: "a non-empty width × height image".into(),
                found: format!("{} values for {width} × {height}", values.len()),
            });
        }
        if !(units_per_metre.is_finite() && units_per_metre > 0.0) {
            return Err(RgbdError::Input {
                what: "depth scale".into(),
                expected: "a positive number of units per metre".into(),
                found: units_per_metre.to_string(),
            });
        }
        Ok(DepthMap {
            width,
            height,
            metres: values.iter().map(|&v| v as f32 / units_per_metre).collect(),
        })
    }
}

/// The people of a `keypoints2d (P, K, 3)` tensor (`posefuse run voxelposenet`'s input):
/// P people of K `(u, v, confidence)` rows. The shape must be `(P, K ≥ 1, 3)` and hold
/// `data.len()` values; P = 0 gives no people.
pub fn people_from_tensor(shape: &[usize], data: &[f32]) -> Result<Vec<Vec<[f32; 3]>>, RgbdError> {
    let bad = |found: String| RgbdError::Input {
        what: "keypoints2d".into(),
        expected: "(P, K, 3) with K ≥ 1 keypoints of (u, v, confidence) per person".into(),
        found,
    };
    let &[people, k, 3] = shape else {
        return Err(bad(format!("shape {shape:?}")));
    };
    if k == 0 {
        return Err(bad(format!("shape {shape:?}: no keypoints")));
    }
    if people.checked_mul(k).and_then(|n| n.checked_mul(3)) != Some(data.len()) {
        return Err(bad(format!("{} values for shape {shape:?}", data.len())));
    }
    Ok(data
        .chunks_exact(k * 3)
        .map(|p| p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect())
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

/// A compiled graph's frame size and people: (height, width, people).
type GraphKey = (usize, usize, usize);

/// VoxelPoseNet-SE compiled on a device.
pub struct VoxelPoseEstimator {
    gpu: Gpu,
    cfg: Config,
    weights: Weights,
    roots: HashMap<GraphKey, CompiledGraph>,
    nets: HashMap<GraphKey, CompiledGraph>,
    /// Also return the network inputs (for parity checks).
    keep_volumes: bool,
    volumes: Option<Vec<f32>>,
    /// The last estimate's keypoints on the GPU, `(P, K, 3)`, and its people count.
    keypoints: Option<GpuKeypoints>,
    /// How its graphs are compiled (profiling for [`VoxelPoseEstimator::timings`]).
    options: CompileOptions,
    /// The graphs the last estimate ran: its roots graph and its last keypoint pass.
    last_run: (Option<GraphKey>, Option<GraphKey>),
}

/// The device-side result: a buffer grown to the largest frame seen, and the bones for as
/// many people.
struct GpuKeypoints {
    buffer: wgpu::Buffer,
    capacity: usize,
    people: usize,
    bones: Option<wgpu::Buffer>,
}

/// OpenPose's COCO-18 limbs (`POSE_COCO_PAIRS` without the two ear–shoulder pairs it does not
/// render): neck–shoulders–elbows–wrists, neck–hips–knees–ankles, neck–nose–eyes–ears.
pub const COCO18_BONES: [[u32; 2]; 17] = [
    [1, 2],
    [1, 5],
    [2, 3],
    [3, 4],
    [5, 6],
    [6, 7],
    [1, 8],
    [8, 9],
    [9, 10],
    [1, 11],
    [11, 12],
    [12, 13],
    [1, 0],
    [0, 14],
    [14, 16],
    [0, 15],
    [15, 17],
];

/// The 3-D keypoints of the last [`VoxelPoseEstimator::estimate`] on the GPU, for an
/// application's render pass (the same numbers as the host result, never copied to the host).
pub struct KeypointBuffers<'a> {
    /// `keypoints3d (P, K, 3)` f32, camera frame, metres (`VERTEX`, `STORAGE` and `COPY_SRC`
    /// usage; stride 12): every person of the estimate in order, zeros for those not found
    /// (the host result's `found` says which).
    pub keypoints: Tensor,
    /// The skeleton as u32 line-list indices into `keypoints`, [`COCO18_BONES`] per person
    /// (`INDEX` usage); `None` unless K = 18.
    pub bones: Option<&'a wgpu::Buffer>,
    /// Indices to draw (2 per bone per person), 0 without bones.
    pub index_count: u32,
}

impl VoxelPoseEstimator {
    /// The pipeline for `config` (the `voxelposenet` runner's JSON) and the network weights.
    pub fn new(gpu: &Gpu, config: &Config, weights: Weights) -> Result<Self, RgbdError> {
        Self::with_options(gpu, config, weights, CompileOptions::default())
    }

    /// As [`new`](Self::new), its graphs compiled with `options` (`profile: true` for
    /// [`timings`](Self::timings)).
    pub fn with_options(
        gpu: &Gpu,
        config: &Config,
        weights: Weights,
        options: CompileOptions,
    ) -> Result<Self, RgbdError> {
        config.validate()?;
        let cfg = config.clone();
        // chunk_bytes sizes every binding of a pass; the device must bind that much. Without
        // one, passes are as large as the device binds.
        let budget = MemoryBudget::of(gpu);
        if let Some(bytes) = cfg.chunk_bytes.filter(|&b| b > budget.bytes()) {
            return Err(RgbdError::Input {
                what: "config chunk_bytes".into(),
                expected: format!("at most what this device binds at once, {} bytes", budget.bytes()),
                found: bytes.to_string(),
            });
        }
        let cfg = cfg.for_budget(budget);
        cfg.validate()?;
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
            keypoints: None,
            options,
            last_run: (None, None),
        })
    }

    /// Per-node GPU times of the last [`estimate`](Self::estimate): the roots graph's nodes
    /// (named `roots.…`), then its last keypoint pass's. `None` unless compiled with
    /// `profile` on an adapter with timestamp queries, or before an estimate with people.
    pub fn timings(&mut self) -> Result<Option<Vec<NodeTiming>>, RgbdError> {
        let (roots, net) = self.last_run;
        let mut all = Vec::new();
        if let Some(c) = roots.and_then(|k| self.roots.get_mut(&k)) {
            match c.timings()? {
                Some(t) => all.extend(t.into_iter().map(|n| NodeTiming {
                    name: format!("roots.{}", n.name),
                    ..n
                })),
                None => return Ok(None),
            }
        }
        if let Some(c) = net.and_then(|k| self.nets.get_mut(&k)) {
            match c.timings()? {
                Some(t) => all.extend(t),
                None => return Ok(None),
            }
        }
        Ok((!all.is_empty()).then_some(all))
    }

    /// The 3-D keypoints of the last [`estimate`](Self::estimate) on the GPU, with the
    /// skeleton's index buffer: ready to draw in the application's own pass on the same device.
    /// `None` before the first estimate or when it had no people.
    pub fn keypoint_buffers(&self) -> Option<KeypointBuffers<'_>> {
        let kp = self.keypoints.as_ref().filter(|k| k.people > 0)?;
        let dims = [kp.people, self.cfg.num_keypoints, 3];
        let keypoints = Tensor::from_buffer(kp.buffer.clone(), 0, &dims, DType::F32).ok()?;
        let bones = kp.bones.as_ref().filter(|_| self.cfg.num_keypoints == 18);
        Some(KeypointBuffers {
            keypoints,
            bones,
            index_count: bones.map_or(0, |_| (kp.people * 2 * COCO18_BONES.len()) as u32),
        })
    }

    /// Sizes the device-side result for `people` and clears it: people not found stay zero.
    fn reset_gpu_keypoints(&mut self, people: usize) -> Result<(), RgbdError> {
        let k = self.cfg.num_keypoints;
        let row = (k * 3 * 4) as u64;
        let bytes = row * people as u64;
        let limits = self.gpu.device().limits();
        let max = limits.max_buffer_size.min(limits.max_storage_buffer_binding_size);
        if bytes > max {
            return Err(RgbdError::Input {
                what: "people".into(),
                expected: format!(
                    "at most {} people of {k} keypoints (this device's largest buffer, {max} bytes)",
                    max / row
                ),
                found: people.to_string(),
            });
        }
        if self.keypoints.as_ref().is_none_or(|kp| kp.capacity < people) {
            let capacity = people.next_power_of_two().min((max / row) as usize);
            let device = self.gpu.device();
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("voxelposenet keypoints3d"),
                size: row * capacity as u64,
                usage: wgpu::BufferUsages::VERTEX
                    | wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let bones = (k == 18).then(|| {
                let indices: Vec<u32> = (0..capacity as u32)
                    .flat_map(|p| COCO18_BONES.iter().flat_map(move |b| b.map(|j| p * 18 + j)))
                    .collect();
                let b = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("voxelposenet bones"),
                    size: 4 * indices.len() as u64,
                    usage: wgpu::BufferUsages::INDEX | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                self.gpu.queue().write_buffer(&b, 0, bytemuck::cast_slice(&indices));
                b
            });
            self.keypoints = Some(GpuKeypoints {
                buffer,
                capacity,
                people: 0,
                bones,
            });
        }
        let kp = self.keypoints.as_mut().expect("sized above");
        kp.people = people;
        if bytes > 0 {
            let mut enc = self.gpu.device().create_command_encoder(&Default::default());
            enc.clear_buffer(&kp.buffer, 0, Some(bytes));
            self.gpu.queue().submit([enc.finish()]);
        }
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Keep the found people's network inputs `(F, 1 + K, S, S, S)` of each estimate.
    pub fn keep_volumes(&mut self, keep: bool) {
        self.keep_volumes = keep;
    }

    /// The engine's memory reports of the graphs compiled so far: the root search's and the
    /// network's, per (people, height, width) or (people, …) key, named `roots` and `network`.
    pub fn memory_reports(&self) -> Vec<(&'static str, posefuse_engine::MemoryReport)> {
        let reports = |name: &'static str, graphs: &HashMap<GraphKey, CompiledGraph>| {
            let mut keyed: Vec<_> = graphs.iter().map(|(k, g)| (*k, g.report().clone())).collect();
            keyed.sort_by_key(|(k, _)| *k);
            keyed.into_iter().map(move |(_, r)| (name, r))
        };
        reports("roots", &self.roots)
            .chain(reports("network", &self.nets))
            .collect()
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
        voxelposenet::check_intrinsics(&intrinsics)?;
        if let Some((p, person)) = keypoints.iter().enumerate().find(|(_, p)| p.len() != k) {
            return Err(RgbdError::Input {
                what: format!("keypoints of person {p}"),
                expected: format!("{k} keypoints (u, v, confidence)"),
                found: person.len().to_string(),
            });
        }
        self.volumes = None;
        let people = keypoints.len();
        self.reset_gpu_keypoints(people)?;
        if people == 0 {
            return Ok(Vec::new());
        }
        let flat: Vec<f32> = keypoints.iter().flatten().flatten().copied().collect();
        let key = (h, w, people);
        self.last_run = (Some(key), None);
        if !self.roots.contains_key(&key) {
            let g = voxelposenet::roots_graph(&self.cfg, h, w, people)?;
            self.roots
                .insert(key, CompiledGraph::compile_with(&self.gpu, &g, self.options)?);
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
        // Passes of at most max_batch people: the volume (F, 1 + K, S³) and the score volumes
        // are whole tensors within chunk_bytes.
        let per_pass = self.cfg.max_batch();
        let mut volumes = self.keep_volumes.then(Vec::new);
        for pass in found.chunks(per_pass) {
            let done = self.estimate_pass(depth, &flat, &roots, intrinsics, pass)?;
            for (&p, person) in pass.iter().zip(done.people) {
                out[p] = person;
            }
            if let (Some(all), Some(v)) = (volumes.as_mut(), done.volume) {
                all.extend(v);
            }
        }
        self.volumes = volumes;
        Ok(out)
    }

    /// Steps 3–5 for one pass: `pass` holds the indices of found people (at most
    /// [`Config::max_batch`]).
    fn estimate_pass(
        &mut self,
        depth: &DepthMap,
        flat: &[f32],
        roots: &[f32],
        intrinsics: [f32; 4],
        pass: &[usize],
    ) -> Result<Pass, RgbdError> {
        let k = self.cfg.num_keypoints;
        let (h, w) = (depth.height, depth.width);
        let f = pass.len();
        let key = (h, w, f);
        self.last_run.1 = Some(key);
        if !self.nets.contains_key(&key) {
            let g = voxelposenet::keypoints_graph(&self.cfg, &self.weights, h, w, f, self.keep_volumes)?;
            self.nets
                .insert(key, CompiledGraph::compile_with(&self.gpu, &g, self.options)?);
        }
        let c = self.nets.get_mut(&key).expect("inserted above");
        let kp: Vec<f32> = pass
            .iter()
            .flat_map(|&p| flat[p * k * 3..(p + 1) * k * 3].to_vec())
            .collect();
        let rows: Vec<f32> = pass.iter().flat_map(|&p| roots[p * 5..p * 5 + 5].to_vec()).collect();
        c.set_input("depth", &depth.metres)?;
        c.set_input("keypoints2d", &kp)?;
        c.set_input("intrinsics", &intrinsics)?;
        c.set_input("roots", &rows)?;
        c.run()?;
        // The pass's rows into the frame's device-side result, before the next pass reuses
        // this graph (queue order).
        let rows_out = c.output("keypoints3d")?;
        let row = (k * 3 * 4) as u64;
        let kp = self.keypoints.as_ref().expect("sized by estimate");
        let mut enc = self.gpu.device().create_command_encoder(&Default::default());
        for (i, &p) in pass.iter().enumerate() {
            enc.copy_buffer_to_buffer(
                rows_out.buffer(),
                rows_out.offset() + row * i as u64,
                &kp.buffer,
                row * p as u64,
                row,
            );
        }
        self.gpu.queue().submit([enc.finish()]);
        let xyz = c.read_output("keypoints3d")?;
        let conf = c.read_output("confidence3d")?;
        let volume = if c.outputs().any(|(n, _, _)| n == "volume") {
            Some(c.read_output("volume")?)
        } else {
            None
        };
        let mut people = Vec::with_capacity(f);
        for (i, &p) in pass.iter().enumerate() {
            let person = Person {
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
            // A found person's numbers are finite unless the depth or the intrinsics overflow
            // f32 in the back-projection: report that instead of returning NaN or infinity.
            let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
            if !(finite(person.keypoints3d.as_flattened())
                && finite(&person.confidence3d)
                && person.root.is_some_and(|r| finite(&r)))
            {
                return Err(RgbdError::Input {
                    what: format!("person {p}"),
                    expected: "finite 3-D keypoints (depth and intrinsics whose back-projection fits f32)".into(),
                    found: format!(
                        "root {:?}, intrinsics {intrinsics:?}: the computation overflows f32",
                        person.root.unwrap_or_default()
                    ),
                });
            }
            people.push(person);
        }
        Ok(Pass { people, volume })
    }
}

/// What one pass of steps 3–5 returns.
struct Pass {
    /// The pass's people, in order.
    people: Vec<Person>,
    /// The network input of the pass, with `keep_volumes`.
    volume: Option<Vec<f32>>,
}
