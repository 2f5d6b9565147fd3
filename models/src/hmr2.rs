//! HMR2.0's SMPL regression head (4D-Humans `hmr2/models/heads/smpl_head.py`,
//! `SMPLTransformerDecoderHead`, with `components/pose_transformer.py`'s
//! `TransformerDecoder`), and HMR2.0 itself: the ViTPose backbone ([`crate::vit`],
//! variant `vitpose`) followed by this head.
//!
//! The head decodes one token: the zero input `(B, 1, 1)` through `to_token_embedding`
//! (Linear 1 → dim, so the bias) plus `pos_embedding`, then `depth` layers of
//! `x += SelfAttn(LN x); x += CrossAttn(LN x, context); x += FeedForward(LN x)` (no final
//! norm; q/k/v without bias; exact GELU), and `decpose`/`decshape`/`deccam` added to the
//! mean-parameter buffers `init_body_pose`/`init_betas`/`init_cam` (one iteration, HMR2's
//! `IEF_ITERS = 1`). Poses are 6-D, converted as 4D-Humans' `rot6d_to_rotmat`
//! (`reshape(-1, 2, 3).permute(0, 2, 1)`; joint 0 is the global orientation). The camera
//! translation is `[c1, c2, 2·f / (S·c0 + 1e-9)]` with HMR2's focal length f = 5000 and crop
//! size S = 256.
//!
//! Keys, under `smpl_head.`: `transformer.to_token_embedding.{weight,bias}`,
//! `transformer.pos_embedding`, `transformer.transformer.layers.{i}.0.{norm.*,fn.to_qkv.weight,
//! fn.to_out.0.*}`, `….1.{norm.*,fn.to_q.weight,fn.to_kv.weight,fn.to_out.0.*}`,
//! `….2.{norm.*,fn.net.0.*,fn.net.3.*}`, `decpose.*`, `decshape.*`, `deccam.*`,
//! `init_body_pose`, `init_betas`, `init_cam`.

use std::collections::HashMap;

use posefuse_engine::nn::{merge_heads, split_heads, LayerNorm, Linear, WeightScope};
use posefuse_engine::{Graph, MemoryBudget, Rot6dLayout, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::vit::{self, VisionTransformer};
use crate::{check_size, checked_product, input_shape, ModelError, MAX_CONFIG_COUNT, MAX_CONFIG_DEPTH};

/// Head configuration (HMR2's `MODEL.SMPL_HEAD.TRANSFORMER_DECODER`); every key optional,
/// defaults are HMR2's ([`HeadConfig::default`]) except `context_dim`, which
/// [`Config::from_json`] sets to the backbone's width.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct HeadConfig {
    /// Token width.
    pub dim: usize,
    /// Decoder layers.
    pub depth: usize,
    /// Attention heads.
    pub heads: usize,
    /// Width per head (inner width = heads · dim_head).
    pub dim_head: usize,
    /// Feed-forward hidden width.
    pub mlp_dim: usize,
    /// Width of the context tokens (the backbone's D).
    pub context_dim: usize,
    /// LayerNorm epsilon (PyTorch's default).
    pub ln_eps: f32,
    /// Body joints + 1 (the 6-D pose has `6 · joints` numbers).
    pub joints: usize,
    /// Focal length (pixels) for `pred_cam_t`.
    pub focal_length: f32,
    /// Crop size (pixels) for `pred_cam_t`.
    pub crop_size: f32,
}

impl Default for HeadConfig {
    /// HMR2's head on its ViT-H backbone: width 1024, 6 layers of 8 heads × 64, feed-forward
    /// 1024, context 1280, LayerNorm ε 1e-5, 24 joints, focal length 5000 on a 256-pixel crop.
    fn default() -> Self {
        HeadConfig {
            dim: 1024,
            depth: 6,
            heads: 8,
            dim_head: 64,
            mlp_dim: 1024,
            context_dim: 1280,
            ln_eps: 1e-5,
            joints: 24,
            focal_length: 5000.0,
            crop_size: 256.0,
        }
    }
}

impl HeadConfig {
    /// HMR2's head for a backbone of width `context_dim`.
    pub fn hmr2(context_dim: usize) -> Self {
        HeadConfig {
            context_dim,
            ..Self::default()
        }
    }

    fn inner(&self) -> usize {
        self.heads * self.dim_head
    }

    /// Checks every value ([`Config::validate`] and [`SmplHead::new`] call it): `dim`,
    /// `heads`, `dim_head`, `mlp_dim`, `context_dim` and the inner width `heads · dim_head` 1
    /// to [`MAX_CONFIG_COUNT`]; `depth` at most [`MAX_CONFIG_DEPTH`]; `joints` 2 (the root and
    /// one body joint) to [`MAX_CONFIG_COUNT`] / 6; `focal_length` and `crop_size` normal
    /// positive numbers (`pred_cam_t` divides by them).
    pub fn validate(&self) -> Result<(), ModelError> {
        let m = "hmr2";
        check_size(m, "head.dim", self.dim, 1, MAX_CONFIG_COUNT)?;
        check_size(m, "head.heads", self.heads, 1, MAX_CONFIG_COUNT)?;
        check_size(m, "head.dim_head", self.dim_head, 1, MAX_CONFIG_COUNT)?;
        check_size(m, "head.mlp_dim", self.mlp_dim, 1, MAX_CONFIG_COUNT)?;
        check_size(m, "head.context_dim", self.context_dim, 1, MAX_CONFIG_COUNT)?;
        check_size(m, "head.depth", self.depth, 0, MAX_CONFIG_DEPTH)?;
        check_size(m, "head.joints", self.joints, 2, MAX_CONFIG_COUNT / 6)?;
        checked_product(
            m,
            "head inner width (heads · dim_head)",
            &[self.heads, self.dim_head],
            MAX_CONFIG_COUNT,
            "the attention's projections",
        )?;
        for (what, v) in [
            ("head.focal_length", self.focal_length),
            ("head.crop_size", self.crop_size),
        ] {
            if !(v.is_normal() && v > 0.0) {
                return Err(ModelError::config(
                    m,
                    what,
                    "a normal positive number of pixels",
                    v.to_string(),
                ));
            }
        }
        Ok(())
    }
}

/// Multi-head attention with separate `to_q`/`to_kv` or fused `to_qkv` projections (no
/// bias) and `to_out.0` (with bias), as pose_transformer.py's `Attention`/`CrossAttention`.
struct HeadAttention {
    heads: usize,
    to_q: Option<Linear>,
    to_kv: Option<Linear>,
    to_qkv: Option<Linear>,
    to_out: Linear,
}

impl HeadAttention {
    fn load(mut w: WeightScope, cfg: &HeadConfig, cross: bool) -> Result<Self, ModelError> {
        let inner = cfg.inner();
        let (to_q, to_kv, to_qkv) = if cross {
            (
                Some(Linear::load(w.pp("to_q"), cfg.dim, inner, false)?),
                Some(Linear::load(w.pp("to_kv"), cfg.context_dim, 2 * inner, false)?),
                None,
            )
        } else {
            (
                None,
                None,
                Some(Linear::load(w.pp("to_qkv"), cfg.dim, 3 * inner, false)?),
            )
        };
        Ok(HeadAttention {
            heads: cfg.heads,
            to_q,
            to_kv,
            to_qkv,
            to_out: Linear::load(w.pp("to_out.0"), inner, cfg.dim, true)?,
        })
    }

    /// `x (B, N, dim)`, `context (B, M, context_dim)` (cross) → `(B, N, dim)`.
    fn forward(&self, g: &mut Graph, x: Value, context: Option<Value>) -> Result<Value, ModelError> {
        let (q, k, v) = match (&self.to_qkv, &self.to_q, &self.to_kv, context) {
            (Some(qkv), _, _, _) => {
                let t = qkv.forward(g, x)?;
                let w = g.shape(t)[2] / 3;
                // .chunk(3, dim=-1): q, k, v are consecutive column blocks.
                (g.narrow(t, 2, 0, w)?, g.narrow(t, 2, w, w)?, g.narrow(t, 2, 2 * w, w)?)
            }
            (None, Some(to_q), Some(to_kv), Some(ctx)) => {
                let q = to_q.forward(g, x)?;
                let kv = to_kv.forward(g, ctx)?;
                let w = g.shape(kv)[2] / 2;
                (q, g.narrow(kv, 2, 0, w)?, g.narrow(kv, 2, w, w)?)
            }
            _ => unreachable!("cross-attention always gets a context"),
        };
        let (q, k, v) = (
            split_heads(g, q, self.heads)?,
            split_heads(g, k, self.heads)?,
            split_heads(g, v, self.heads)?,
        );
        let o = g.scaled_dot_product_attention(q, k, v, None, None)?;
        let o = merge_heads(g, o)?;
        Ok(self.to_out.forward(g, o)?)
    }
}

struct DecoderLayer {
    norm_self: LayerNorm,
    self_attn: HeadAttention,
    norm_cross: LayerNorm,
    cross_attn: HeadAttention,
    norm_ff: LayerNorm,
    ff_in: Linear,
    ff_out: Linear,
}

impl DecoderLayer {
    /// Loads layer `w` (`….layers.{i}`): `0` self-attention, `1` cross-attention, `2`
    /// feed-forward, each `norm` + `fn`.
    fn load(mut w: WeightScope, cfg: &HeadConfig) -> Result<Self, ModelError> {
        let d = cfg.dim;
        Ok(DecoderLayer {
            norm_self: LayerNorm::load(w.pp("0.norm"), d, cfg.ln_eps)?,
            self_attn: HeadAttention::load(w.pp("0.fn"), cfg, false)?,
            norm_cross: LayerNorm::load(w.pp("1.norm"), d, cfg.ln_eps)?,
            cross_attn: HeadAttention::load(w.pp("1.fn"), cfg, true)?,
            norm_ff: LayerNorm::load(w.pp("2.norm"), d, cfg.ln_eps)?,
            ff_in: Linear::load(w.pp("2.fn.net.0"), d, cfg.mlp_dim, true)?,
            ff_out: Linear::load(w.pp("2.fn.net.3"), cfg.mlp_dim, d, true)?,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value, context: Value) -> Result<Value, ModelError> {
        let h = self.norm_self.forward(g, x)?;
        let h = g.scoped("self_attn", |g| self.self_attn.forward(g, h, None))?;
        let x = g.add(h, x)?;
        let h = self.norm_cross.forward(g, x)?;
        let h = g.scoped("cross_attn", |g| self.cross_attn.forward(g, h, Some(context)))?;
        let x = g.add(h, x)?;
        let h = self.norm_ff.forward(g, x)?;
        let h = self.ff_in.forward_act(g, h, UnaryOp::Gelu)?;
        let h = self.ff_out.forward(g, h)?;
        Ok(g.add(h, x)?)
    }
}

/// What the head predicts.
pub struct HeadOutput {
    /// `(B, 6J)`: the 6-D pose (mean + decoded).
    pub pose_6d: Value,
    /// `(B, J, 3, 3)`: rotation matrices, joint 0 the global orientation.
    pub rotations: Value,
    /// `(B, 10)`.
    pub betas: Value,
    /// `(B, 3)`: weak-perspective camera `(s, tx, ty)`.
    pub cam: Value,
    /// `(B, 3)`: `[tx, ty, 2f / (S·s + 1e-9)]`.
    pub cam_t: Value,
}

/// The loaded head.
pub struct SmplHead {
    cfg: HeadConfig,
    token: Value,
    layers: Vec<DecoderLayer>,
    decpose: Linear,
    decshape: Linear,
    deccam: Linear,
    init_pose: Value,
    init_betas: Value,
    init_cam: Value,
}

impl SmplHead {
    /// Loads the head's keys in the module `w` is at (`smpl_head` in an HMR2 checkpoint).
    pub fn new(mut w: WeightScope, cfg: &HeadConfig) -> Result<Self, ModelError> {
        cfg.validate()?;
        let d = cfg.dim;
        let (token, layers) = {
            let mut t = w.pp("transformer");
            // to_token_embedding(zeros (B, 1, 1)) is its bias exactly; + pos_embedding.
            let _ = t.get("to_token_embedding.weight", &[d, 1])?;
            let bias = t.read("to_token_embedding.bias", &[d]);
            let pos = t.read("pos_embedding", &[1, 1, d]);
            let token = bias
                .zip(pos)
                .map(|(b, p)| b.iter().zip(&p).map(|(x, y)| x + y).collect());
            let token = t.weight_or_placeholder("to_token_embedding.bias+pos_embedding", &[1, 1, d], token)?;
            let layers = (0..cfg.depth)
                .map(|i| DecoderLayer::load(t.pp(format_args!("transformer.layers.{i}")), cfg))
                .collect::<Result<Vec<_>, _>>()?;
            (token, layers)
        };
        let np = 6 * cfg.joints;
        Ok(SmplHead {
            cfg: cfg.clone(),
            token,
            layers,
            decpose: Linear::load(w.pp("decpose"), d, np, true)?,
            decshape: Linear::load(w.pp("decshape"), d, 10, true)?,
            deccam: Linear::load(w.pp("deccam"), d, 3, true)?,
            init_pose: w.get("init_body_pose", &[1, np])?,
            init_betas: w.get("init_betas", &[1, 10])?,
            init_cam: w.get("init_cam", &[1, 3])?,
        })
    }

    /// `context (B, M, context_dim)` (the backbone's tokens in row-major grid order). Nodes
    /// are named under `head.`.
    pub fn forward(&self, g: &mut Graph, context: Value) -> Result<HeadOutput, ModelError> {
        g.scoped("head", |g| {
            let b = g.shape(context)[0];
            let mut x = g.expand(self.token, &[b, 1, self.cfg.dim])?;
            for (i, layer) in self.layers.iter().enumerate() {
                x = g.scoped(format_args!("layers.{i}"), |g| layer.forward(g, x, context))?;
            }
            let token = g.reshape(x, &[b as isize, self.cfg.dim as isize])?;
            let pose = self.decpose.forward(g, token)?;
            let pose_6d = g.add(pose, self.init_pose)?;
            let betas = self.decshape.forward(g, token)?;
            let betas = g.add(betas, self.init_betas)?;
            let cam = self.deccam.forward(g, token)?;
            let cam = g.add(cam, self.init_cam)?;
            let j = self.cfg.joints as isize;
            let r6 = g.reshape(pose_6d, &[b as isize, j, 6])?;
            let rotations = g.rot6d_to_matrix(r6, Rot6dLayout::Hmr2)?;
            let cam_t = camera_translation(g, cam, self.cfg.focal_length, self.cfg.crop_size)?;
            Ok(HeadOutput {
                pose_6d,
                rotations,
                betas,
                cam,
                cam_t,
            })
        })
    }
}

/// When `weights` also hold an SMPL model file (`v_template`, … as written by
/// tools/convert_smpl.py), skins the predicted body and adds the outputs `vertices (B, V, 3)`,
/// `joints (B, J', 3)` (the 24 chain joints + smplh vertex joints), `keypoints_coco17` when
/// available, and `keypoints2d (B, J', 2)`: the joints moved by `pred_cam_t` and projected
/// as HMR2 does (focal f / S, centre 0: normalised crop coordinates).
pub(crate) fn add_smpl_outputs(
    g: &mut Graph,
    r: &mut WeightReader,
    weights: &Weights,
    out: &HeadOutput,
    head: &HeadConfig,
) -> Result<(), ModelError> {
    if !weights.contains("v_template") {
        return Ok(());
    }
    let cfg = crate::smpl::Config {
        pose_format: crate::smpl::PoseFormat::RotationMatrix,
        ..Default::default()
    };
    // The model file's keys are not under a prefix; its nodes are named under `smpl.`.
    g.scoped("smpl", |g| {
        let model = crate::smpl::Smpl::new(WeightScope::new(r, g), weights, &cfg)?;
        if model.size().joints != head.joints {
            return Err(ModelError::config(
                "hmr2",
                "SMPL model joints",
                format!("the head's {}", head.joints),
                model.size().joints.to_string(),
            ));
        }
        let body = model.forward(g, out.betas, out.rotations, cfg.pose_format, None)?;
        let b = g.shape(out.cam_t)[0] as isize;
        let t = g.reshape(out.cam_t, &[b, 1, 3])?;
        let moved = g.add(body.joints, t)?;
        let xy = g.narrow(moved, 2, 0, 2)?;
        let z = g.narrow(moved, 2, 2, 1)?;
        let projected = g.div(xy, z)?;
        let keypoints = g.activation(projected, UnaryOp::Scale(head.focal_length / head.crop_size))?;
        g.output("vertices", body.vertices)?;
        g.output("joints", body.joints)?;
        if let Some(c) = body.coco17 {
            g.output("keypoints_coco17", c)?;
        }
        g.output("keypoints2d", keypoints)?;
        Ok(())
    })
}

/// `[c1, c2, 2f / (S·c0 + 1e-9)]` from `cam (B, 3)`.
fn camera_translation(g: &mut Graph, cam: Value, focal: f32, crop: f32) -> Result<Value, ModelError> {
    let s = g.narrow(cam, 1, 0, 1)?;
    let txy = g.narrow(cam, 1, 1, 2)?;
    let denom = g.activation(s, UnaryOp::Scale(crop))?;
    let denom = g.activation(denom, UnaryOp::AddScalar(1e-9))?;
    let b = g.shape(cam)[0];
    let numerator = g.full(&[b, 1], 2.0 * focal)?;
    let z = g.div(numerator, denom)?;
    Ok(g.concat(&[txy, z], 1)?)
}

/// HMR2.0 configuration: the backbone and the head.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Config {
    /// The ViTPose backbone (`variant: "vitpose"`, keys under `backbone.`).
    pub vit: vit::Config,
    /// The head (keys under `smpl_head.`).
    pub head: HeadConfig,
}

/// The JSON form: `vit` is a size name (HMR2's ViTPose preset) or a vit config whose
/// `variant` and `prefix` default to `"vitpose"` and `"backbone"`, and `head` (optional)
/// takes the backbone's width as its `context_dim` default, so both are read as JSON and
/// converted by [`Config::from_json`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigJson {
    vit: serde_json::Value,
    head: Option<serde_json::Value>,
}

impl Config {
    /// `{"vit": "huge" | {vit config}, "head": {head config}}`: a size name gives HMR2's
    /// ViTPose preset; the head defaults to HMR2's with `context_dim` = the backbone width.
    /// [Validated](Self::validate).
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let raw: ConfigJson = crate::deserialize("hmr2", "JSON", "{\"vit\": .., \"head\": ..}", v)?;
        let vit = match &raw.vit {
            serde_json::Value::String(size) => vit::Config::vitpose_preset(size).ok_or_else(|| {
                ModelError::config("hmr2", "vit", "small, base, large, huge or a vit config", size.clone())
            })?,
            other => {
                let mut o = other.clone();
                if let Some(m) = o.as_object_mut() {
                    m.entry("variant").or_insert("vitpose".into());
                    m.entry("prefix").or_insert("backbone".into());
                }
                vit::Config::from_json(&o)?
            }
        };
        let head = match raw.head {
            None => HeadConfig::hmr2(vit.embed_dim),
            Some(mut h) => {
                if let Some(m) = h.as_object_mut() {
                    m.entry("context_dim").or_insert(vit.embed_dim.into());
                }
                crate::deserialize("hmr2", "head", "the head keys in the README", &h)?
            }
        };
        let cfg = Config { vit, head };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json) calls it): the backbone
    /// ([`vit::Config::validate`]), the head ([`HeadConfig::validate`]) and the head's
    /// `context_dim` equal to the backbone's width.
    pub fn validate(&self) -> Result<(), ModelError> {
        self.vit.validate()?;
        if self.head.context_dim != self.vit.embed_dim {
            return Err(ModelError::config(
                "hmr2",
                "head.context_dim",
                format!("the backbone width {}", self.vit.embed_dim),
                self.head.context_dim.to_string(),
            ));
        }
        self.head.validate()
    }
}

fn load(mut w: WeightScope, cfg: &Config) -> Result<(VisionTransformer, SmplHead), ModelError> {
    let backbone = VisionTransformer::new(w.by_ref(), &cfg.vit)?;
    let head = SmplHead::new(w.pp("smpl_head"), &cfg.head)?;
    // The rest of a Lightning checkpoint: the discriminator and SMPL's own buffers.
    w.ignore_prefix("discriminator.");
    w.ignore_prefix("smpl.");
    Ok((backbone, head))
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, "hmr2");
    load(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: input `image (B, 3, 256, 192)` (normalised crop); outputs
/// `global_orient (B, 1, 3, 3)`, `body_pose (B, J − 1, 3, 3)`, `betas (B, 10)`,
/// `pred_cam (B, 3)`, `pred_cam_t (B, 3)`, `pred_pose_6d (B, 6J)` and `tokens (B, N, D)`; with
/// an SMPL model file among the weights also the body (see `add_smpl_outputs`).
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    let shape = image_shape("hmr2", &cfg.vit, inputs)?;
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", &shape)?;
    let mut r = WeightReader::new(weights, "hmr2");
    let (backbone, head) = load(WeightScope::new(&mut r, &mut g), cfg)?;
    let tokens = g.scoped("backbone", |g| backbone.forward(g, image))?;
    let out = head.forward(&mut g, tokens)?;
    add_smpl_outputs(&mut g, &mut r, weights, &out, &cfg.head)?;
    r.finish()?;
    add_head_outputs(&mut g, &out, cfg.head.joints)?;
    g.output("tokens", tokens)?;
    Ok(g)
}

/// Checks the runner's `image` input: `(B ≥ 1, 3, H, W)` at the backbone's size.
pub(crate) fn image_shape(
    model: &'static str,
    vit: &vit::Config,
    inputs: &HashMap<String, Vec<usize>>,
) -> Result<Vec<usize>, ModelError> {
    let [h, w] = vit.img_size;
    let expected = format!("(B, 3, {h}, {w})");
    let shape = input_shape(model, inputs, "image", &expected)?;
    if shape.len() != 4 || shape[0] == 0 || shape[1..] != [3, h, w] {
        return Err(ModelError::input(model, "image", expected, format!("{shape:?}")));
    }
    Ok(shape.to_vec())
}

/// The head's runner outputs: `global_orient`, `body_pose`, `betas`, `pred_cam`,
/// `pred_cam_t`, `pred_pose_6d`.
pub(crate) fn add_head_outputs(g: &mut Graph, out: &HeadOutput, joints: usize) -> Result<(), ModelError> {
    let global = g.narrow(out.rotations, 1, 0, 1)?;
    let body = g.narrow(out.rotations, 1, 1, joints - 1)?;
    g.output("global_orient", global)?;
    g.output("body_pose", body)?;
    g.output("betas", out.betas)?;
    g.output("pred_cam", out.cam)?;
    g.output("pred_cam_t", out.cam_t)?;
    g.output("pred_pose_6d", out.pose_6d)?;
    Ok(())
}

/// The `hmr2` runner.
pub struct Hmr2;

impl crate::Model for Hmr2 {
    const NAME: &'static str = "hmr2";
    const SUMMARY: &'static str =
        "HMR2.0 (ViTPose backbone + SMPL head): person crop → SMPL parameters (+ body with an SMPL file)";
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
