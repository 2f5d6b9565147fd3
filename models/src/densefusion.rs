//! DenseFusion (j96w/DenseFusion `lib/network.py`: `PoseNet(num_points, num_obj)` and
//! `PoseRefineNet(num_points, num_obj)`): per-point 6-DoF object pose from an RGB crop and
//! the object's depth points, fused pixel by pixel.
//!
//! - Colour: the PSPNet image branch ([`crate::psp`], DenseFusion's widths), gathered at
//!   `choose` → `emb (B, N, 32)` (log-probabilities).
//! - `PoseNetFeat`: conv1 3 → 64 ∥ e_conv1 32 → 64 (`pf1`, 128), conv2 64 → 128 ∥ e_conv2
//!   64 → 128 (`pf2`, 256), conv5 256 → 512, conv6 → 1024, mean over the points; per point
//!   `cat[pf1, pf2, pooled]` (1408). Every Conv1d is 1×1: a linear layer over point rows.
//! - Heads r / t / c: 1408 → 640 → 256 → 128 (ReLU) → 4·O / 3·O / O (sigmoid on c); each
//!   row's own object slice (the original takes batch row 0's object for every row; the same
//!   at B = 1, its only batch size).
//! - Selection (`tools/eval_linemod.py`), in the graph: the most confident point (first on
//!   ties), its quaternion normalised, `t = point + offset`.
//! - Refinement: `PoseRefineNet` (keys under `refiner.`: its names clash with the
//!   estimator's) in its own graph ([`build_refiner_graph`]), iterated on the host by
//!   [`refine_poses`] (LINEMOD 4 times, YCB 2).
//!
//! Keys are the released checkpoints' (`cnn.model.module.*`: the branch sits in
//! `nn.DataParallel`; `feat.*`; `conv{1..4}_{r,t,c}.*`; `refiner.feat.*`,
//! `refiner.conv{1..3}_{r,t}.*`), the PSP `classifier.*` included (read, never run).
//! `AvgPool1d(num_points)` is the mean over all N points, N taken from the inputs (the
//! original runs only N = num_points).

use posefuse_engine::nn::{Conv, Linear, WeightScope};
use posefuse_engine::{ConvOptions, Graph, GraphError, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::psp::{PspConfig, PspNet};
use crate::{check_size, input_shape, ModelError};

const NAME: &str = "densefusion";

/// DenseFusion configuration (every key optional; defaults: [`Config::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Objects O (`num_obj`): LINEMOD 13, YCB-Video 21.
    pub num_obj: usize,
    /// Refinement iterations run by [`refine_poses`] (LINEMOD 4, YCB 2); with more than 0 the
    /// `refiner.*` keys are part of the parameter set.
    pub refine_iterations: usize,
    /// The image branch's widths.
    pub image: PspConfig,
}

impl Default for Config {
    /// The released LINEMOD estimator: 13 objects, DenseFusion's image branch, no refiner.
    fn default() -> Self {
        Config {
            num_obj: 13,
            refine_iterations: 0,
            image: PspConfig::default(),
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(NAME, "JSON", "num_obj, refine_iterations, image", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// `num_obj` 1 to 2^16 (its heads have 4·O rows), `refine_iterations` at most 64, the
    /// image widths 1 to [`MAX_CONFIG_COUNT`](crate::MAX_CONFIG_COUNT).
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size(NAME, "num_obj", self.num_obj, 1, 1 << 16)?;
        check_size(NAME, "refine_iterations", self.refine_iterations, 0, 64)?;
        self.image.validate(NAME)
    }
}

/// A `Conv1d(cin, cout, 1)` (keys `weight (cout, cin, 1)`, `bias`) as the linear layer over
/// point rows it is.
pub(crate) fn pointwise(mut w: WeightScope, cin: usize, cout: usize) -> Result<Linear, GraphError> {
    let conv = Conv::load(w.by_ref(), cin, cout, &[1], ConvOptions::conv2d([1, 1], [0, 0]), true)?;
    conv.pointwise(w.graph())
}

/// The point and colour-embedding MLPs both nets start with.
struct PointFeat {
    conv1: Linear,
    conv2: Linear,
    e_conv1: Linear,
    e_conv2: Linear,
    conv5: Linear,
    conv6: Linear,
}

impl PointFeat {
    /// `feat.*` (`conv5_in` 256 for `PoseNetFeat`, 384 for `PoseRefineNetFeat`).
    fn new(mut w: WeightScope, emb: usize, conv5_in: usize) -> Result<Self, GraphError> {
        Ok(PointFeat {
            conv1: pointwise(w.pp("conv1"), 3, 64)?,
            conv2: pointwise(w.pp("conv2"), 64, 128)?,
            e_conv1: pointwise(w.pp("e_conv1"), emb, 64)?,
            e_conv2: pointwise(w.pp("e_conv2"), 64, 128)?,
            conv5: pointwise(w.pp("conv5"), conv5_in, 512)?,
            conv6: pointwise(w.pp("conv6"), 512, 1024)?,
        })
    }

    /// `(pf1 (B, N, 128), pf2 (B, N, 256), pooled (B, 1, 1024))`; `refine` feeds conv5
    /// `cat[pf1, pf2]` (PoseRefineNetFeat), else `pf2` (PoseNetFeat).
    fn forward(&self, g: &mut Graph, x: Value, emb: Value, refine: bool) -> Result<[Value; 3], GraphError> {
        let x = self.conv1.forward_act(g, x, UnaryOp::Relu)?;
        let e = self.e_conv1.forward_act(g, emb, UnaryOp::Relu)?;
        let pf1 = g.concat(&[x, e], -1)?;
        let x = self.conv2.forward_act(g, x, UnaryOp::Relu)?;
        let e = self.e_conv2.forward_act(g, e, UnaryOp::Relu)?;
        let pf2 = g.concat(&[x, e], -1)?;
        let input = if refine { g.concat(&[pf1, pf2], -1)? } else { pf2 };
        let h = self.conv5.forward_act(g, input, UnaryOp::Relu)?;
        let h = self.conv6.forward_act(g, h, UnaryOp::Relu)?;
        let pooled = g.mean(h, 1, true)?;
        Ok([pf1, pf2, pooled])
    }
}

/// `x (B, N, O·k)` (or `(B, O·k)` with `n = 1`) → the rows' own object slice `(B, N, k)`.
pub(crate) fn select_object(g: &mut Graph, x: Value, object: Value, k: usize) -> Result<Value, GraphError> {
    let s = g.shape(x).to_vec();
    let (b, n, ok) = if s.len() == 2 {
        (s[0], 1, s[1])
    } else {
        (s[0], s[1], s[2])
    };
    let o = ok / k;
    let x = g.reshape(x, &[b as isize, n as isize, o as isize, k as isize])?;
    let x = g.permute(x, &[0, 2, 1, 3])?;
    let x = g.reshape(x, &[b as isize, o as isize, (n * k) as isize])?;
    let picked = g.gather_rows(x, object)?;
    g.reshape(picked, &[b as isize, n as isize, k as isize])
}

/// A pose head: three ReLU 1×1 layers and the output layer (sigmoid on the confidence).
pub(crate) struct Head {
    pub(crate) layers: [Linear; 4],
    pub(crate) sigmoid: bool,
}

impl Head {
    pub(crate) fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let mut h = x;
        for l in &self.layers[..3] {
            h = l.forward_act(g, h, UnaryOp::Relu)?;
        }
        let act = if self.sigmoid { UnaryOp::Sigmoid } else { UnaryOp::None };
        self.layers[3].forward_act(g, h, act)
    }
}

/// The loaded estimator (`PoseNet`).
pub struct PoseNet {
    cnn: PspNet,
    feat: PointFeat,
    heads: [Head; 3],
}

/// The estimator's outputs.
pub struct PoseNetOutput {
    /// Raw per-point quaternions `(B, N, 4)` (w, x, y, z; PyTorch's `pred_r`).
    pub quaternions: Value,
    /// Per-point translation offsets `(B, N, 3)` (`pred_t`, relative to the point).
    pub translations: Value,
    /// Per-point confidences `(B, N)`.
    pub confidences: Value,
    /// The gathered colour embedding `(B, N, 32)`, the refiner's input.
    pub embedding: Value,
}

const HEAD_WIDTHS: [usize; 4] = [1408, 640, 256, 128];

impl PoseNet {
    /// Loads the estimator's keys from the root `w`.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, GraphError> {
        let cnn = PspNet::new(w.pp("cnn.model.module"), &cfg.image)?;
        let feat = PointFeat::new(w.pp("feat"), cfg.image.out_dim, 256)?;
        // The checkpoint's order: conv1_r, conv1_t, conv1_c, conv2_r, ...
        let mut layers: [Vec<Linear>; 3] = Default::default();
        for i in 0..4 {
            for (j, (k, o)) in [("r", 4), ("t", 3), ("c", 1)].into_iter().enumerate() {
                let cout = if i == 3 { o * cfg.num_obj } else { HEAD_WIDTHS[i + 1] };
                layers[j].push(pointwise(
                    w.pp(format_args!("conv{}_{k}", i + 1)),
                    HEAD_WIDTHS[i],
                    cout,
                )?);
            }
        }
        let mut heads = layers.map(|l| Head {
            sigmoid: false,
            layers: l.try_into().unwrap_or_else(|_| unreachable!("four layers per head")),
        });
        heads[2].sigmoid = true;
        Ok(PoseNet { cnn, feat, heads })
    }

    /// # Shapes
    /// `image (B, 3, H, W)`, `points (B, N, 3)`, i32 `choose (B, N)`, i32 `object (B, 1)` →
    /// [`PoseNetOutput`].
    pub fn forward(
        &self,
        g: &mut Graph,
        image: Value,
        points: Value,
        choose: Value,
        object: Value,
    ) -> Result<PoseNetOutput, GraphError> {
        let emb = g.scoped("cnn", |g| self.cnn.forward(g, image, choose))?;
        let [pf1, pf2, pooled] = g.scoped("feat", |g| self.feat.forward(g, points, emb, false))?;
        let s = g.shape(points).to_vec();
        let pooled = g.expand(pooled, &[s[0], s[1], 1024])?;
        let ap = g.concat(&[pf1, pf2, pooled], -1)?;
        let mut out = Vec::new();
        for (head, (name, k)) in self.heads.iter().zip([("r", 4), ("t", 3), ("c", 1)]) {
            let h = g.scoped(format_args!("head_{name}"), |g| head.forward(g, ap))?;
            out.push(select_object(g, h, object, k)?);
        }
        let confidences = g.reshape(out[2], &[s[0] as isize, s[1] as isize])?;
        Ok(PoseNetOutput {
            quaternions: out[0],
            translations: out[1],
            confidences,
            embedding: emb,
        })
    }
}

/// The most confident point's pose, in the graph, from `quaternions (B, N, 4)`,
/// `translations (B, N, 3)` (offsets), `confidences (B, N)`, `points (B, N, 3)`:
/// `[rotation (B, 4) normalised (w, x, y, z), translation (B, 3) = point + offset,
/// confidence (B,), index (B,) i32]` (the first maximum on ties, as `torch.max`).
pub(crate) fn select_pose(g: &mut Graph, per_point: [Value; 3], points: Value) -> Result<[Value; 4], GraphError> {
    let [quaternions, translations, confidences] = per_point;
    let s = g.shape(points).to_vec();
    let b = s[0] as isize;
    let index = g.argmax(confidences, 1, true)?;
    let q = g.gather_rows(quaternions, index)?;
    let sq = g.mul(q, q)?;
    let norm2 = g.reduce(posefuse_engine::ReduceOp::Sum, sq, -1, true)?;
    let inv = g.activation(norm2, UnaryOp::Rsqrt)?;
    let q = g.mul(q, inv)?;
    let rotation = g.reshape(q, &[b, 4])?;
    let t = g.add(points, translations)?;
    let t = g.gather_rows(t, index)?;
    let translation = g.reshape(t, &[b, 3])?;
    let c = g.reshape(confidences, &[b, s[1] as isize, 1])?;
    let c = g.gather_rows(c, index)?;
    let confidence = g.reshape(c, &[b])?;
    let index = g.reshape(index, &[b])?;
    Ok([rotation, translation, confidence, index])
}

/// The loaded refiner (`PoseRefineNet`).
pub struct PoseRefineNet {
    feat: PointFeat,
    r: [Linear; 3],
    t: [Linear; 3],
}

impl PoseRefineNet {
    /// Loads `refiner.*` from the root `w`.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, GraphError> {
        let mut w = w.pp("refiner");
        let feat = PointFeat::new(w.pp("feat"), cfg.image.out_dim, 384)?;
        let mut layer = |name: &str, cin, cout| Linear::load(w.pp(name), cin, cout, true);
        let (r1, t1) = (layer("conv1_r", 1024, 512)?, layer("conv1_t", 1024, 512)?);
        let (r2, t2) = (layer("conv2_r", 512, 128)?, layer("conv2_t", 512, 128)?);
        let (r3, t3) = (
            layer("conv3_r", 128, 4 * cfg.num_obj)?,
            layer("conv3_t", 128, 3 * cfg.num_obj)?,
        );
        Ok(PoseRefineNet {
            feat,
            r: [r1, r2, r3],
            t: [t1, t2, t3],
        })
    }

    /// `(quaternion (B, 4) raw, translation (B, 3))`: the correction in the current pose's
    /// frame.
    ///
    /// # Shapes
    /// `points (B, N, 3)` (already moved into the pose's frame), `embedding (B, N, 32)`,
    /// i32 `object (B, 1)` → `((B, 4), (B, 3))`.
    pub fn forward(&self, g: &mut Graph, points: Value, emb: Value, object: Value) -> Result<[Value; 2], GraphError> {
        let [_, _, pooled] = g.scoped("feat", |g| self.feat.forward(g, points, emb, true))?;
        let b = g.shape(points)[0] as isize;
        let pooled = g.reshape(pooled, &[b, 1024])?;
        let mut out = [pooled; 2];
        for (j, (layers, k)) in [(&self.r, 4), (&self.t, 3)].into_iter().enumerate() {
            let h = layers[0].forward_act(g, pooled, UnaryOp::Relu)?;
            let h = layers[1].forward_act(g, h, UnaryOp::Relu)?;
            let h = layers[2].forward(g, h)?;
            let h = select_object(g, h, object, k)?;
            out[j] = g.reshape(h, &[b, k as isize])?;
        }
        Ok(out)
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    cfg.validate()?;
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, NAME);
    PoseNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    if cfg.refine_iterations > 0 {
        PoseRefineNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    }
    Ok(r.missing().to_vec())
}

/// The shapes of `image_crop`, `points`, `choose`, `object` (DenseFusion's and DTTDNet's):
/// `(B, H, W, N)`.
pub(crate) fn check_inputs(
    model: &'static str,
    inputs: &crate::InputShapes,
) -> Result<(usize, usize, usize, usize), ModelError> {
    let image = input_shape(model, inputs, "image_crop", "(B, 3, H, W)")?;
    if image.len() != 4 || image[0] == 0 || image[1] != 3 || image[2] == 0 || image[3] == 0 {
        return Err(ModelError::input(
            model,
            "image_crop",
            "(B ≥ 1, 3, H, W)",
            format!("{image:?}"),
        ));
    }
    let (b, h, w) = (image[0], image[2], image[3]);
    if !h.is_multiple_of(8) || !w.is_multiple_of(8) {
        return Err(ModelError::input(
            model,
            "image_crop",
            "H and W multiples of 8 (the up-blocks' ×2 steps must land on the crop)",
            format!("{image:?}"),
        ));
    }
    let points = input_shape(model, inputs, "points", "(B, N, 3)")?;
    if points.len() != 3 || points[0] != b || points[1] == 0 || points[2] != 3 {
        return Err(ModelError::input(
            model,
            "points",
            format!("({b}, N ≥ 1, 3)"),
            format!("{points:?}"),
        ));
    }
    let n = points[1];
    let choose = input_shape(model, inputs, "choose", "(B, N)")?;
    if choose != [b, n] {
        return Err(ModelError::input(
            model,
            "choose",
            format!("({b}, {n})"),
            format!("{choose:?}"),
        ));
    }
    let object = input_shape(model, inputs, "object", "(B,)")?;
    if object != [b] {
        return Err(ModelError::input(
            model,
            "object",
            format!("({b},)"),
            format!("{object:?}"),
        ));
    }
    Ok((b, h, w, n))
}

/// Checks the index inputs on the host before a run (the graph gathers zeros for an index
/// out of range, where PyTorch raises): every `choose` in `[0, pixels)` (`pixels` = H·W of
/// the crop), every `object` in `[0, num_obj)`.
pub fn check_indices(choose: &[i32], object: &[i32], pixels: usize, num_obj: usize) -> Result<(), ModelError> {
    for (name, values, bound) in [("choose", choose, pixels), ("object", object, num_obj)] {
        if let Some((i, v)) = values.iter().enumerate().find(|(_, &v)| v < 0 || v as usize >= bound) {
            return Err(ModelError::input(
                NAME,
                name,
                format!("indices in [0, {bound})"),
                format!("{v} at element {i}"),
            ));
        }
    }
    Ok(())
}

/// The estimator graph: inputs `image_crop (B, 3, H, W)` (ImageNet-normalised 0–255 values
/// as the repos' datasets give them; H, W multiples of 8), `points (B, N, 3)`, i32
/// `choose (B, N)`, i32 `object (B,)`; outputs `quaternions (B, N, 4)`, `translations
/// (B, N, 3)`, `confidences (B, N)`, `embedding (B, N, out_dim)` and the selected `rotation
/// (B, 4)`, `translation (B, 3)`, `confidence (B,)`, `index (B,)` i32. The `refiner.*` keys
/// may be in the weights (they are not read here).
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let (b, h, w, n) = check_inputs(NAME, inputs)?;
    let mut g = Graph::for_budget(budget);
    let [image, points, choose, object] = declare_inputs(&mut g, (b, h, w, n))?;
    let mut r = WeightReader::new(weights, NAME);
    r.ignore_prefix("refiner.");
    let net = PoseNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, image, points, choose, object)?;
    output_poses(&mut g, [out.quaternions, out.translations, out.confidences], points)?;
    g.output("embedding", out.embedding)?;
    Ok(g)
}

/// Declares the inputs `image_crop (B, 3, H, W)`, `points (B, N, 3)`, i32 `choose (B, N)`,
/// i32 `object (B,)` (returned as `(B, 1)`, the gather's index) from `(B, H, W, N)`.
pub(crate) fn declare_inputs(
    g: &mut Graph,
    (b, h, w, n): (usize, usize, usize, usize),
) -> Result<[Value; 4], GraphError> {
    let image = g.input("image_crop", &[b, 3, h, w])?;
    let points = g.input("points", &[b, n, 3])?;
    let choose = g.input_i32("choose", &[b, n])?;
    let object = g.input_i32("object", &[b])?;
    let object = g.reshape(object, &[b as isize, 1])?;
    Ok([image, points, choose, object])
}

/// Marks the per-point outputs `quaternions`, `translations`, `confidences` and the selected
/// `rotation`, `translation`, `confidence`, `index` ([`select_pose`]).
pub(crate) fn output_poses(g: &mut Graph, per_point: [Value; 3], points: Value) -> Result<(), GraphError> {
    let [rotation, translation, confidence, index] = select_pose(g, per_point, points)?;
    let names = ["quaternions", "translations", "confidences"];
    for (name, v) in names.into_iter().zip(per_point) {
        g.output(name, v)?;
    }
    for (name, v) in [
        ("rotation", rotation),
        ("translation", translation),
        ("confidence", confidence),
        ("index", index),
    ] {
        g.output(name, v)?;
    }
    Ok(())
}

/// The refiner graph for [`refine_poses`]: inputs `points (B, N, 3)` (moved into the current
/// pose's frame), `embedding (B, N, out_dim)` (the estimator's), i32 `object (B,)`; outputs
/// the raw correction `quaternion (B, 4)` and `translation (B, 3)`. Reads `refiner.*` only.
pub fn build_refiner_graph(
    cfg: &Config,
    weights: &Weights,
    batch: usize,
    num_points: usize,
    budget: MemoryBudget,
) -> crate::Built {
    cfg.validate()?;
    if batch == 0 || num_points == 0 {
        return Err(ModelError::input(
            NAME,
            "points",
            "(B ≥ 1, N ≥ 1, 3)",
            format!("({batch}, {num_points}, 3)"),
        ));
    }
    let mut g = Graph::for_budget(budget);
    let points = g.input("points", &[batch, num_points, 3])?;
    let emb = g.input("embedding", &[batch, num_points, cfg.image.out_dim])?;
    let object = g.input_i32("object", &[batch])?;
    let object = g.reshape(object, &[batch as isize, 1])?;
    let mut r = WeightReader::new(weights, NAME);
    let keys: Vec<String> = weights
        .keys()
        .filter(|k| !k.starts_with("refiner."))
        .map(String::from)
        .collect();
    for k in &keys {
        r.ignore_prefix(k);
    }
    let net = PoseRefineNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let [q, t] = net.forward(&mut g, points, emb, object)?;
    g.output("quaternion", q)?;
    g.output("translation", t)?;
    Ok(g)
}

pub use crate::pose_math::{refine_poses, Pose};

/// The `densefusion` runner (the estimator and the in-graph selection; the refinement is
/// [`build_refiner_graph`] + [`refine_poses`]).
pub struct DenseFusion;

impl crate::Model for DenseFusion {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str = "DenseFusion: RGB crop + depth points → per-point and selected 6-DoF object pose";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, weights, inputs, budget)
    }
    fn weights(cfg: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        expected_weights(cfg)
    }
}
