//! SMPL body model forward (`smplx.lbs.lbs`) as a graph: shape blend shapes, joints
//! regressed from the shaped mesh, rotations, pose blend shapes, the kinematic chain and
//! linear blend skinning, all on the GPU.
//!
//! The model file is a safetensors file written by `tools/convert_smpl.py` with keys
//! `v_template (V, 3)`, `shapedirs (V, 3, Bs)`, `posedirs (V, 3, 9(J−1))`,
//! `J_regressor (J, V)`, `weights (V, J)`, `parents (J,)` (i32, root −1) and `faces (F, 3)`
//! (i32, for export; the graph does not read it), optionally `J_regressor_extra (J', V)`
//! (e.g. SPIN's H36M regressor). Nothing assumes 6890 vertices or 24 joints.
//!
//! `posedirs` is optional: a file without it has no pose blend shapes (`v_posed` is the shaped
//! mesh, and the pose feature and its matmul columns are skipped), as for body models without
//! pose correctives (`tools/convert_anny.py`, whose 104 joints would make a zero tensor of
//! V · 3 · 927 floats).
//!
//! # Outputs
//! - `vertices (B, V, 3)`: skinned, plus `transl`.
//! - `joints (B, J + E, 3)`: the chain's posed joints followed by `E` vertex joints (smplx's
//!   `vertex_joint_selector`: with the default `"smplh"` set and a 6890-vertex model, 45
//!   joints exactly as `smplx.SMPL.forward`), plus `transl`.
//! - `keypoints_coco17 (B, 17, 3)`: COCO order, when the smplh vertex joints are present.
//! - `joints_extra (B, J', 3)`: `J_regressor_extra · vertices`, when the file has one.

use std::collections::HashMap;

use posefuse_engine::nn::WeightScope;
use posefuse_engine::{budget, Graph, MemoryBudget, Rot6dLayout, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, input_shape, ModelError, MAX_CHUNKS, MAX_CONFIG_COUNT};

/// smplx's `vertex_ids['smplh']` in `VertexJointSelector` order: nose, right eye, left eye,
/// right ear, left ear; left big toe, small toe, heel; right big toe, small toe, heel;
/// left thumb, index, middle, ring, pinky tips; right ones.
pub const SMPLH_VERTEX_JOINTS: [i32; 21] = [
    332, 6260, 2800, 4071, 583, 3216, 3226, 3387, 6617, 6624, 6787, 2746, 2319, 2445, 2556, 2673, 6191, 5782, 5905,
    6016, 6133,
];

/// COCO-17 (nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles) as indices
/// into the 45 smplx joints.
pub const COCO17_FROM_SMPL45: [i32; 17] = [24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8];

/// How poses are given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseFormat {
    /// Axis-angle: `global_orient (B, 3)`, `body_pose (B, 3(J−1))`.
    AxisAngle,
    /// Rotation matrices: `global_orient (B, 1, 3, 3)`, `body_pose (B, J−1, 3, 3)`.
    RotationMatrix,
    /// 6-D rotations: `global_orient (B, 6)`, `body_pose (B, 6(J−1))`.
    Rot6d(Rot6dLayout),
}

impl PoseFormat {
    fn width(self) -> usize {
        match self {
            PoseFormat::AxisAngle => 3,
            PoseFormat::RotationMatrix => 9,
            PoseFormat::Rot6d(_) => 6,
        }
    }
}

/// Which vertices become extra joints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum VertexJoints {
    /// [`SMPLH_VERTEX_JOINTS`] when the model has 6890 vertices, none otherwise.
    SmplhIfFits,
    /// No vertex joints (`joints` is the chain only).
    None,
    /// These vertex indices, in order.
    Custom(Vec<i32>),
}

/// SMPL configuration (the runner's JSON; every key optional, defaults in
/// [`Config::default`]).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Config {
    /// Shape coefficients used (at most the file's).
    pub num_betas: usize,
    /// Pose input format.
    pub pose_format: PoseFormat,
    /// Extra vertex joints.
    pub vertex_joints: VertexJoints,
    /// Most bytes of the blended per-vertex transforms (`12 V B` floats) at once; larger
    /// batches are skinned in chunks. `None`: the graph's budget
    /// ([`Graph::memory_budget`], the device's).
    pub chunk_bytes: Option<u64>,
}

impl Default for Config {
    /// smplx's `SMPL`: 10 betas, axis-angle poses, the smplh vertex joints when they fit, and
    /// chunks of the device's budget.
    fn default() -> Self {
        Config {
            num_betas: 10,
            pose_format: PoseFormat::AxisAngle,
            vertex_joints: VertexJoints::SmplhIfFits,
            chunk_bytes: None,
        }
    }
}

/// The JSON form, read as written and converted by [`Config::from_json`]: `pose_format` and
/// `rot6d_layout` are two keys for one [`PoseFormat`], and `vertex_joints` is a name or a
/// list, so a bad value is an error on its own key rather than serde's message. A key left
/// out (or `null`) takes its value from [`Config::default`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigJson {
    num_betas: Option<usize>,
    pose_format: Option<String>,
    rot6d_layout: Option<String>,
    vertex_joints: Option<serde_json::Value>,
    chunk_bytes: Option<u64>,
}

fn config_error(what: &str, expected: &str, found: impl Into<String>) -> ModelError {
    ModelError::config("smpl", what, expected, found)
}

impl Config {
    /// Parses `{"num_betas": 10, "pose_format": "axis_angle" | "rotmat" | "rot6d",
    /// "rot6d_layout": "hmr2" | "spin", "vertex_joints": "smplh" | "none" | [ids],
    /// "chunk_bytes": n}` and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let raw: ConfigJson = crate::deserialize("smpl", "JSON", "the smpl config", v)?;
        let default = Config::default();
        let layout = match raw.rot6d_layout.as_deref() {
            None | Some("hmr2") => Rot6dLayout::Hmr2,
            Some("spin") => Rot6dLayout::Spin,
            Some(other) => return Err(config_error("rot6d_layout", "\"hmr2\" or \"spin\"", other)),
        };
        let pose_format = match raw.pose_format.as_deref() {
            None => default.pose_format,
            Some("axis_angle") => PoseFormat::AxisAngle,
            Some("rotmat") => PoseFormat::RotationMatrix,
            Some("rot6d") => PoseFormat::Rot6d(layout),
            Some(other) => {
                return Err(config_error(
                    "pose_format",
                    "\"axis_angle\", \"rotmat\" or \"rot6d\"",
                    other,
                ))
            }
        };
        let vertex_joints = match &raw.vertex_joints {
            None => default.vertex_joints,
            Some(serde_json::Value::String(s)) if s == "smplh" => VertexJoints::SmplhIfFits,
            Some(serde_json::Value::String(s)) if s == "none" => VertexJoints::None,
            Some(v @ serde_json::Value::Array(_)) => VertexJoints::Custom(crate::deserialize(
                "smpl",
                "vertex_joints",
                "a list of vertex indices",
                v,
            )?),
            Some(other) => {
                return Err(config_error(
                    "vertex_joints",
                    "\"smplh\", \"none\" or a list of vertex indices",
                    other.to_string(),
                ))
            }
        };
        let cfg = Config {
            num_betas: raw.num_betas.unwrap_or(default.num_betas),
            pose_format,
            vertex_joints,
            chunk_bytes: raw.chunk_bytes.or(default.chunk_bytes),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json) and [`Smpl::new`] call it): `num_betas` 1 to
    /// [`MAX_CONFIG_COUNT`] (and at most the model file's, checked when the model is loaded).
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size("smpl", "num_betas", self.num_betas, 1, MAX_CONFIG_COUNT)?;
        Ok(())
    }
}

/// Sizes read from a model file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModelSize {
    /// Vertices.
    pub vertices: usize,
    /// Skeleton joints.
    pub joints: usize,
    /// Shape components in the file.
    pub shape_components: usize,
}

fn weights_error(what: &str, expected: impl Into<String>, found: impl Into<String>) -> ModelError {
    ModelError::model_file("smpl", what, expected, found)
}

/// Reads and checks the model file's sizes and kinematic tree.
pub fn model_size(weights: &Weights) -> Result<(ModelSize, Vec<i32>), ModelError> {
    let shape = |k: &str| -> Result<Vec<usize>, ModelError> {
        weights
            .shape(k)
            .map(<[usize]>::to_vec)
            .ok_or_else(|| weights_error(k, "a tensor in the SMPL model file (tools/convert_smpl.py)", "missing"))
    };
    let vt = shape("v_template")?;
    let jr = shape("J_regressor")?;
    let sd = shape("shapedirs")?;
    if vt.len() != 2 || vt[1] != 3 || jr.len() != 2 || jr[1] != vt[0] || sd.len() != 3 || sd[..2] != vt[..] {
        return Err(weights_error(
            "v_template / J_regressor / shapedirs",
            "(V, 3) / (J, V) / (V, 3, Bs)",
            format!("{vt:?} / {jr:?} / {sd:?}"),
        ));
    }
    let size = ModelSize {
        vertices: vt[0],
        joints: jr[0],
        shape_components: sd[2],
    };
    // The pose feature has 9 (J − 1) numbers and `body_pose` J − 1 rotations: a model needs a
    // root and at least one body joint (a one-joint file panicked on the empty pose basis).
    if size.vertices == 0 || size.joints < 2 || size.shape_components == 0 {
        return Err(weights_error(
            "v_template / J_regressor / shapedirs",
            "V ≥ 1 vertices, J ≥ 2 joints (a root and at least one body joint), Bs ≥ 1 shape components",
            format!(
                "V = {}, J = {}, Bs = {} ({vt:?} / {jr:?} / {sd:?})",
                size.vertices, size.joints, size.shape_components
            ),
        ));
    }
    let (ps, parents) = weights.i32("parents")?;
    if ps != [size.joints] {
        return Err(weights_error(
            "parents",
            format!("({},)", size.joints),
            format!("{ps:?}"),
        ));
    }
    for (i, &p) in parents.iter().enumerate() {
        let ok = if i == 0 { p == -1 } else { p >= 0 && (p as usize) < i };
        if !ok {
            return Err(weights_error(
                "parents",
                "root −1 at index 0 and every other parent before its child",
                format!("parents[{i}] = {p}"),
            ));
        }
    }
    Ok((size, parents))
}

/// The loaded body model.
pub struct Smpl {
    size: ModelSize,
    chunk_bytes: Option<u64>,
    blend_basis: Value,
    pose_blend_shapes: bool,
    template: Value,
    joint_template: Value,
    joint_shape_basis: Value,
    skin_weights: Value,
    parents: Value,
    vertex_joints: Option<Value>,
    vertex_joint_count: usize,
    coco: Option<Value>,
    extra_regressor: Option<(Value, usize)>,
}

impl Smpl {
    /// Loads the model's tensors from the module `w` is at (the root of the converted model
    /// file, which `weights` is).
    pub fn new(mut w: WeightScope, weights: &Weights, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let (size, parents) = model_size(weights)?;
        let ModelSize {
            vertices: v,
            joints: j,
            shape_components: bs,
        } = size;
        if cfg.num_betas > bs {
            return Err(config_error(
                "num_betas",
                &format!("at most the model's {bs} shape components"),
                cfg.num_betas.to_string(),
            ));
        }
        let nb = cfg.num_betas;
        w.ignore_prefix("faces");
        w.ignore_prefix("parents");
        // Pose blend shapes only when the file has them (read from the file itself, as the
        // sizes are, so that `expected_weights` lists what this file needs).
        let pose_blend_shapes = weights.shape("posedirs").is_some();
        let p = if pose_blend_shapes { 9 * (j - 1) } else { 0 };
        let shapedirs = w.read("shapedirs", &[v, 3, bs]);
        let template = w.read("v_template", &[v, 3]);
        let regressor = w.read("J_regressor", &[j, v]);
        let posedirs = if pose_blend_shapes {
            w.read("posedirs", &[v, 3, p])
        } else {
            Some(Vec::new())
        };
        // One linear for both blend shapes: rows [shapedirs[.., :nb] | posedirs] against
        // [betas | pose feature], the template as its bias (rows shapedirs[.., :nb] against
        // betas without posedirs).
        let width = nb + p;
        let blend = match (&shapedirs, &posedirs) {
            (Some(sd), Some(pd)) => {
                let mut out = Vec::with_capacity(v * 3 * width);
                for (i, srow) in sd.chunks(bs).enumerate() {
                    out.extend_from_slice(&srow[..nb]);
                    out.extend_from_slice(&pd[i * p..(i + 1) * p]);
                }
                Some(out)
            }
            _ => None,
        };
        let key = if pose_blend_shapes {
            "shapedirs|posedirs"
        } else {
            "shapedirs"
        };
        let blend_basis = w.weight_or_placeholder(key, &[v * 3, width], blend)?;
        // Joints are linear in the shaped mesh, so J_regressor folds into the template and
        // shape basis at load: J = (R·T) + (R·S)·β, in f64 (a (J, V) × (V, 3) product per
        // batch element would dominate the forward pass otherwise).
        let folded = match (&regressor, &template, &shapedirs) {
            (Some(reg), Some(t), Some(sd)) => {
                let mut jt = vec![0f64; j * 3];
                let mut js = vec![0f64; j * 3 * nb];
                for ji in 0..j {
                    for vi in 0..v {
                        let w = reg[ji * v + vi] as f64;
                        if w == 0.0 {
                            continue;
                        }
                        for k in 0..3 {
                            jt[ji * 3 + k] += w * t[vi * 3 + k] as f64;
                            let row = &sd[(vi * 3 + k) * bs..(vi * 3 + k) * bs + nb];
                            for (l, x) in row.iter().enumerate() {
                                js[(ji * 3 + k) * nb + l] += w * *x as f64;
                            }
                        }
                    }
                }
                let f = |x: Vec<f64>| x.into_iter().map(|y| y as f32).collect::<Vec<f32>>();
                Some((f(jt), f(js)))
            }
            _ => None,
        };
        let (jt, js) = folded.unzip();
        let joint_template = w.weight_or_placeholder("J_regressor·v_template", &[j * 3], jt)?;
        let joint_shape_basis = w.weight_or_placeholder("J_regressor·shapedirs", &[j * 3, nb], js)?;
        let template = w.weight_or_placeholder("v_template", &[v * 3], template)?;
        let skin = w.read("weights", &[v, j]);
        let skin_weights = w.weight_or_placeholder("weights", &[v, j], skin)?;
        let parents = w.graph().constant_i32("parents", &[j], parents)?;

        let ids: Vec<i32> = match &cfg.vertex_joints {
            VertexJoints::SmplhIfFits if v == 6890 => SMPLH_VERTEX_JOINTS.to_vec(),
            VertexJoints::SmplhIfFits | VertexJoints::None => Vec::new(),
            VertexJoints::Custom(ids) => ids.clone(),
        };
        if let Some(bad) = ids.iter().find(|&&i| i < 0 || i as usize >= v) {
            return Err(config_error(
                "vertex_joints",
                &format!("vertex indices in [0, {v})"),
                bad.to_string(),
            ));
        }
        let smplh = v == 6890 && ids == SMPLH_VERTEX_JOINTS;
        let vertex_joint_count = ids.len();
        let g = w.graph();
        let vertex_joints = (!ids.is_empty())
            .then(|| g.constant_i32("vertex_joints", &[ids.len()], ids))
            .transpose()?;
        let coco = (smplh && j == 24)
            .then(|| g.constant_i32("coco17", &[17], COCO17_FROM_SMPL45.to_vec()))
            .transpose()?;
        let extra_key = w.key("J_regressor_extra");
        let extra_regressor = match w.reader().shape_of(&extra_key).map(<[usize]>::to_vec) {
            Some(s) => {
                if s.len() != 2 || s[0] == 0 {
                    return Err(weights_error(
                        "J_regressor_extra",
                        format!("(J' ≥ 1, {v})"),
                        format!("{s:?}"),
                    ));
                }
                let rows = s[0];
                let data = w.read("J_regressor_extra", &[rows, v]);
                Some((
                    w.weight_or_placeholder("J_regressor_extra", &[rows.max(1), v], data)?,
                    rows,
                ))
            }
            None => None,
        };
        Ok(Smpl {
            size,
            chunk_bytes: cfg.chunk_bytes,
            blend_basis,
            pose_blend_shapes,
            template,
            joint_template,
            joint_shape_basis,
            skin_weights,
            parents,
            vertex_joints,
            vertex_joint_count,
            coco,
            extra_regressor,
        })
    }

    /// Model sizes.
    pub fn size(&self) -> ModelSize {
        self.size
    }

    /// Whether the file has pose blend shapes (`posedirs`).
    pub fn has_pose_blend_shapes(&self) -> bool {
        self.pose_blend_shapes
    }

    /// Joints in the `joints` output (chain + vertex joints).
    pub fn output_joints(&self) -> usize {
        self.size.joints + self.vertex_joint_count
    }

    /// The forward pass. `rotations (B, J, w)` holds the global orientation followed by the
    /// body pose in `format` (`w` = 3, 9 or 6).
    pub fn forward(
        &self,
        g: &mut Graph,
        betas: Value,
        rotations: Value,
        format: PoseFormat,
        translation: Option<Value>,
    ) -> Result<SmplOutput, ModelError> {
        let ModelSize {
            vertices: v, joints: j, ..
        } = self.size;
        let batch = g.shape(betas)[0];
        let (b, vi, ji) = (batch as isize, v as isize, j as isize);
        let none = posefuse_engine::UnaryOp::None;
        let rest_joints = g.linear(betas, self.joint_shape_basis, Some(self.joint_template), none)?;
        let rest_joints = g.reshape(rest_joints, &[b, ji, 3])?;
        let rot = match format {
            PoseFormat::AxisAngle => g.axis_angle_to_matrix(rotations)?,
            PoseFormat::Rot6d(layout) => g.rot6d_to_matrix(rotations, layout)?,
            PoseFormat::RotationMatrix => g.reshape(rotations, &[b, ji, 3, 3])?,
        };
        // v_posed = v_template + shapedirs·β + posedirs·feature, one matmul (without posedirs,
        // v_template + shapedirs·β).
        let blend_input = if self.pose_blend_shapes {
            g.blend_shape_input(betas, rot)?
        } else {
            betas
        };
        let posed = g.linear(blend_input, self.blend_basis, Some(self.template), none)?;
        let posed = g.reshape(posed, &[b, vi, 3])?;
        // Skinned in batch chunks whose blended transforms (V, 12 nb) fit the budget.
        let per_element = (v as u64).saturating_mul(12 * 4);
        let budget = self.chunk_bytes.map_or(g.memory_budget(), MemoryBudget::new);
        let chunks = budget::chunks(batch, 1, per_element, budget, MAX_CHUNKS).map_err(|e| {
            ModelError::input(
                "smpl",
                "betas",
                format!("a batch whose blended transforms ({v} vertices × 48 bytes each) split into at most {MAX_CHUNKS} chunks of {} bytes", budget.bytes()),
                e.to_string(),
            )
        })?;
        let mut parts = Vec::new();
        for c in chunks {
            let (b0, nb) = (c.outer.start, c.outer.len());
            let r = g.narrow(rot, 0, b0, nb)?;
            let jn = g.narrow(rest_joints, 0, b0, nb)?;
            let p = g.narrow(posed, 0, b0, nb)?;
            let t = translation.map(|t| g.narrow(t, 0, b0, nb)).transpose()?;
            let transforms = g.skinning_transforms(r, jn, self.parents)?;
            parts.push(g.skin_vertices(p, self.skin_weights, transforms, t)?);
        }
        let vertices = if parts.len() == 1 {
            parts[0]
        } else {
            g.concat(&parts, 0)?
        };
        let mut joints = g.posed_joints(rot, rest_joints, self.parents)?;
        if let Some(t) = translation {
            let t = g.reshape(t, &[b, 1, 3])?;
            joints = g.add(joints, t)?;
        }
        if let Some(ids) = self.vertex_joints {
            let extra = g.index_select(vertices, 1, ids)?;
            joints = g.concat(&[joints, extra], 1)?;
        }
        let coco = self.coco.map(|ids| g.index_select(joints, 1, ids)).transpose()?;
        // (J', V) · (V, 3B) as one matmul instead of B products with 3 columns each.
        let extra = match self.extra_regressor {
            Some((reg, rows)) => {
                let by_vertex = g.permute(vertices, &[1, 0, 2])?;
                let by_vertex = g.reshape(by_vertex, &[vi, 3 * b])?;
                let e = g.matmul(reg, by_vertex)?;
                let e = g.reshape(e, &[rows as isize, b, 3])?;
                Some(g.permute(e, &[1, 0, 2])?)
            }
            None => None,
        };
        Ok(SmplOutput {
            vertices,
            joints,
            coco17: coco,
            joints_extra: extra,
        })
    }
}

/// Values the forward pass produced.
pub struct SmplOutput {
    /// `(B, V, 3)`.
    pub vertices: Value,
    /// `(B, J + E, 3)`.
    pub joints: Value,
    /// `(B, 17, 3)` when available.
    pub coco17: Option<Value>,
    /// `(B, J', 3)` when the model file has `J_regressor_extra`.
    pub joints_extra: Option<Value>,
}

/// Checks an input's shape: leading `batch`, then `per_batch` numbers in any layout.
fn pose_input(
    inputs: &HashMap<String, Vec<usize>>,
    name: &str,
    batch: usize,
    rows: usize,
    format: PoseFormat,
    canonical: &str,
) -> Result<(), ModelError> {
    let s = input_shape("smpl", inputs, name, canonical)?;
    let per = s.iter().skip(1).try_fold(1usize, |a, &d| a.checked_mul(d));
    if s.len() < 2 || s[0] != batch || per != rows.checked_mul(format.width()) {
        return Err(ModelError::input("smpl", name, canonical, format!("{s:?}")));
    }
    Ok(())
}

fn canonical_shapes(format: PoseFormat, batch: usize, joints: usize) -> (String, String) {
    let body = joints - 1;
    match format {
        PoseFormat::AxisAngle => (format!("({batch}, 3)"), format!("({batch}, {})", 3 * body)),
        PoseFormat::RotationMatrix => (format!("({batch}, 1, 3, 3)"), format!("({batch}, {body}, 3, 3)")),
        PoseFormat::Rot6d(_) => (format!("({batch}, 6)"), format!("({batch}, {})", 6 * body)),
    }
}

pub(crate) fn expected_weights(weights: &Weights, cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let mut g = Graph::new();
    let empty = Weights::from_f32(Vec::new())?;
    let mut r = WeightReader::new(&empty, "smpl");
    Smpl::new(WeightScope::new(&mut r, &mut g), weights, cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: inputs `betas (B, nb)`, `global_orient`, `body_pose` (shapes per
/// format, see [`PoseFormat`]) and optional `transl (B, 3)`; outputs as in the module docs.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    // The model first: its file and the config are checked before the inputs.
    let mut g = Graph::for_budget(budget);
    let mut r = WeightReader::new(weights, "smpl");
    let model = Smpl::new(WeightScope::new(&mut r, &mut g), weights, cfg)?;
    r.finish()?;
    let size = model.size();
    let nb = cfg.num_betas;
    let bs = input_shape("smpl", inputs, "betas", &format!("(B, {nb})"))?.to_vec();
    if bs.len() != 2 || bs[1] != nb || bs[0] == 0 {
        return Err(ModelError::input(
            "smpl",
            "betas",
            format!("(B, {nb}) with B ≥ 1"),
            format!("{bs:?}"),
        ));
    }
    let batch = bs[0];
    let (go, bp) = canonical_shapes(cfg.pose_format, batch, size.joints);
    pose_input(inputs, "global_orient", batch, 1, cfg.pose_format, &go)?;
    pose_input(inputs, "body_pose", batch, size.joints - 1, cfg.pose_format, &bp)?;
    let betas = g.input("betas", &bs)?;
    let global = g.input("global_orient", &inputs["global_orient"])?;
    let body = g.input("body_pose", &inputs["body_pose"])?;
    let translation = match inputs.get("transl") {
        Some(t) if t[..] == [batch, 3] => Some(g.input("transl", t)?),
        Some(t) => {
            return Err(ModelError::input(
                "smpl",
                "transl",
                format!("({batch}, 3)"),
                format!("{t:?}"),
            ))
        }
        None => None,
    };
    let w = cfg.pose_format.width() as isize;
    let global = g.reshape(global, &[batch as isize, 1, w])?;
    let body = g.reshape(body, &[batch as isize, size.joints as isize - 1, w])?;
    let rotations = g.concat(&[global, body], 1)?;
    let out = model.forward(&mut g, betas, rotations, cfg.pose_format, translation)?;
    g.output("vertices", out.vertices)?;
    g.output("joints", out.joints)?;
    if let Some(c) = out.coco17 {
        g.output("keypoints_coco17", c)?;
    }
    if let Some(e) = out.joints_extra {
        g.output("joints_extra", e)?;
    }
    Ok(g)
}

/// SMPL's kinematic tree (`kintree_table[0]` with the root set to −1).
pub const SMPL_PARENTS: [i32; 24] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];

/// A random body model in the converted SMPL file format, for tests, demos and benchmarks
/// (SMPL itself cannot be redistributed): SMPL's kinematic tree with seeded template, blend
/// shapes, regressors and skinning weights, and `2V` random faces. `tools/ref/seeded.py`'s
/// `synthetic_smpl` builds the same tensors bit for bit. The mesh is noise, not a body.
pub fn synthetic_model(
    vertices: usize,
    seed: u64,
    shape_components: usize,
    extra_joints: usize,
) -> Result<Weights, ModelError> {
    use posefuse_engine::weights::seeded_tensor;
    let (v, j) = (vertices, SMPL_PARENTS.len());
    let scaled = |key: &str, shape: &[usize], f: &dyn Fn(f32) -> f32| -> (String, Vec<usize>, Vec<f32>) {
        (
            key.to_string(),
            shape.to_vec(),
            seeded_tensor(key, shape, seed).into_iter().map(f).collect(),
        )
    };
    let norm = 2.0f32 / ((3 * v) as f32).sqrt();
    let mut floats = vec![
        scaled("v_template", &[v, 3], &|x| x * 0.5),
        scaled("shapedirs", &[v, 3, shape_components], &|x| x * 0.1),
        scaled("posedirs", &[v, 3, 9 * (j - 1)], &|x| x * 0.1),
        scaled("J_regressor", &[j, v], &|x| x.abs() * norm),
        scaled("weights", &[v, j], &|x| x.max(0.0) * 0.5),
    ];
    if extra_joints > 0 {
        floats.push(scaled("J_regressor_extra", &[extra_joints, v], &|x| x.abs() * norm));
    }
    let faces: Vec<i32> = seeded_tensor("faces", &[2 * v, 3], seed)
        .into_iter()
        .map(|r| (((r + 1.0) * 0.5 * v as f32) as i32).clamp(0, v as i32 - 1))
        .collect();
    let ints = vec![
        ("parents".to_string(), vec![j], SMPL_PARENTS.to_vec()),
        ("faces".to_string(), vec![2 * v, 3], faces),
    ];
    Ok(Weights::from_f32_i32(floats, ints)?)
}

/// The `smpl` runner: the model built by this file.
impl crate::Model for Smpl {
    const NAME: &'static str = "smpl";
    const SUMMARY: &'static str = "SMPL body (smplx.lbs): shape and pose → vertices, joints, COCO-17 keypoints";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, weights, inputs, budget)
    }
    fn weights(
        cfg: &Config,
        _: &crate::InputShapes,
        model_file: Option<&Weights>,
    ) -> Result<crate::WeightList, ModelError> {
        match model_file {
            Some(w) => expected_weights(w, cfg),
            None => Err(ModelError::config(
                "smpl",
                "weights",
                "the converted SMPL model file (its sizes define the parameter set)",
                "none",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_errors() {
        assert_eq!(Config::from_json(&serde_json::json!({})).unwrap(), Config::default());
        let c = Config::from_json(&serde_json::json!({"pose_format": "rot6d", "rot6d_layout": "spin"})).unwrap();
        assert_eq!(c.pose_format, PoseFormat::Rot6d(Rot6dLayout::Spin));
        for (bad, key) in [
            (serde_json::json!({"pose_format": "quaternion"}), "pose_format"),
            (serde_json::json!({"rot6d_layout": "x"}), "rot6d_layout"),
            (serde_json::json!({"num_betas": 0}), "num_betas"),
            (serde_json::json!({"vertex_joints": 3}), "vertex_joints"),
            (serde_json::json!({"vertex_joints": [1.5]}), "vertex_joints"),
            (serde_json::json!({"typo": 1}), "JSON"),
        ] {
            assert!(
                matches!(Config::from_json(&bad), Err(ModelError::Config { model: "smpl", what, .. }) if what == key),
                "{bad}"
            );
        }
    }

    fn tiny_model(parents: Vec<i32>) -> Weights {
        let j = parents.len();
        let v = 5;
        Weights::from_f32_i32(
            vec![
                ("v_template".into(), vec![v, 3], vec![0.0; v * 3]),
                ("shapedirs".into(), vec![v, 3, 2], vec![0.0; v * 6]),
                ("posedirs".into(), vec![v, 3, 9 * (j - 1)], vec![0.0; v * 27 * (j - 1)]),
                ("J_regressor".into(), vec![j, v], vec![0.0; j * v]),
                ("weights".into(), vec![v, j], vec![0.0; j * v]),
            ],
            vec![("parents".into(), vec![j], parents)],
        )
        .unwrap()
    }

    #[test]
    fn a_model_needs_a_root_and_a_body_joint() {
        // One joint: the pose basis is empty (9 (J − 1) = 0 columns); this panicked.
        let err = model_size(&tiny_model(vec![-1])).unwrap_err();
        assert!(
            matches!(&err, ModelError::ModelFile { what, found, .. }
                if what == "v_template / J_regressor / shapedirs" && found.starts_with("V = 5, J = 1, Bs = 2")),
            "{err}"
        );
        let mut g = Graph::new();
        let w = tiny_model(vec![-1]);
        let mut r = WeightReader::new(&w, "smpl");
        assert!(matches!(
            Smpl::new(WeightScope::new(&mut r, &mut g), &w, &Config::default()),
            Err(ModelError::ModelFile { model: "smpl", .. })
        ));
    }

    #[test]
    fn rejects_bad_trees() {
        assert!(model_size(&tiny_model(vec![-1, 0, 1])).is_ok());
        for bad in [vec![0, 0, 1], vec![-1, 2, 0], vec![-1, -1, 0]] {
            assert!(matches!(
                model_size(&tiny_model(bad)),
                Err(ModelError::ModelFile { model: "smpl", .. })
            ));
        }
    }

    /// `tiny_model` without `posedirs`.
    fn without_posedirs(parents: Vec<i32>) -> Weights {
        let full = tiny_model(parents.clone());
        let floats = ["v_template", "shapedirs", "J_regressor", "weights"]
            .iter()
            .map(|k| {
                let (s, d) = full.f32(k).unwrap();
                (k.to_string(), s.to_vec(), d.to_vec())
            })
            .collect();
        Weights::from_f32_i32(floats, vec![("parents".into(), vec![parents.len()], parents)]).unwrap()
    }

    #[test]
    fn posedirs_are_optional_and_then_not_expected() {
        let cfg = Config {
            num_betas: 2,
            ..Config::default()
        };
        let with = expected_weights(&tiny_model(vec![-1, 0, 1]), &cfg).unwrap();
        assert!(
            with.iter().any(|(k, s)| k == "posedirs" && s[..] == [5, 3, 18]),
            "{with:?}"
        );
        let w = without_posedirs(vec![-1, 0, 1]);
        let without = expected_weights(&w, &cfg).unwrap();
        assert!(!without.iter().any(|(k, _)| k == "posedirs"), "{without:?}");
        assert_eq!(without.len() + 1, with.len());
        let mut g = Graph::new();
        let mut r = WeightReader::new(&w, "smpl");
        let model = Smpl::new(WeightScope::new(&mut r, &mut g), &w, &cfg).unwrap();
        r.finish().unwrap();
        assert!(!model.has_pose_blend_shapes());
        let shapes = crate::InputShapes::from([
            ("betas".to_string(), vec![2, 2]),
            ("global_orient".to_string(), vec![2, 3]),
            ("body_pose".to_string(), vec![2, 6]),
        ]);
        assert!(build_graph(&cfg, &w, &shapes, MemoryBudget::PORTABLE).is_ok());
    }
}
