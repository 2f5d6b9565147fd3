//! DTTDNet (augcog/DTTD2 `model/posefusion.py`, `PoseNet(num_points, num_obj, base_latent,
//! embedding_dim, fusion_block_num = 1, layer_num_m, layer_num_p, filter_enhance)`; the
//! released `m8p4_filter.pth` is 1000 points, 20 objects, 256 / 512, 8 + 4 layers, filter):
//! per-point 6-DoF object pose from an RGB crop and depth points, fused by transformers.
//!
//! - Colour: the PSPNet image branch ([`crate::psp`], DTTDNet's widths 512, 256, 256 →
//!   `base_latent`) at prefix `cnn.model.` (no DataParallel), gathered at `choose`: `rgb`.
//! - Points (`ptnet`, PointCloudAE): Conv1d 3 → 64 → 128 (ReLU), cat with its max over the
//!   points (256: `x0`), Conv1d → 1024 (ReLU), max, Linear → 256 (`emb`); `ptfeat` Conv1d
//!   512 → `base_latent` on `cat[x0, emb]`, no activation: `pt`. The decoder (`ptnet.decoder.*`)
//!   only reconstructs the cloud for a training loss: its keys are read, never run.
//! - [`FilterLayer`] on `pt` (`filter_enhance.*`, optional: `m8p4.pth` has none).
//! - Modality fusion: tokens `cat[rgb, pt]` along the sequence (2N, RGB first) → Conv1d →
//!   `nn.TransformerEncoder` (4 heads, FFN 512, exact GELU, post-norm) → LayerNorm, rearranged
//!   `b (k n) d → b n (k d)`: `cross` (N, 2·base_latent) = [rgb_i; pt_i]. Point-wise fusion:
//!   `cat[rgb, pt, cross]` → Conv1d → `embedding_dim` → encoder (8 heads) → LayerNorm:
//!   `global`. Heads `posepred.conv_{r,t,c}.mlp.{0,2,4,6}` on `cat[cross, global]`
//!   (4·base_latent) → 640 → 256 → 128 → 4·O / 3·O / O, sigmoid on c; each row's own object
//!   (the original takes row 0's for every row; the same at B = 1).
//! - Selection as `eval/dttd_iphone/eval.py` (and DenseFusion): in the graph.
//!
//! Dropout (0.1 in the encoders) is inactive at inference. One fusion block only: the
//! original's heads take 4·base_latent channels, which more blocks would not give.

use posefuse_engine::nn::{Linear, MultiheadAttention, MultiheadAttentionConfig, WeightScope};
use posefuse_engine::{Graph, GraphError, MemoryBudget, ReduceOp, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::densefusion::{check_inputs, declare_inputs, output_poses, pointwise, select_object, Head};
use crate::psp::{PspConfig, PspNet};
use crate::{check_size, ModelError, MAX_CONFIG_COUNT, MAX_CONFIG_DEPTH};

pub use crate::spectral::FilterLayer;

const NAME: &str = "dttdnet";
/// Feed-forward width of every encoder layer (`Transformer(feedforward_dim=512)`).
const FFN: usize = 512;
/// The most points the filter takes: its forward DFT matrix, (N + 2) × N f32, must fit the
/// portable 128 MiB binding (4098 · 4096 · 4 B = 64 MiB; 8192 points would need 256 MiB).
pub const MAX_FILTER_POINTS: usize = 4096;
/// `nn.LayerNorm`'s default ε (encoder layers and BaseFormer's final norm).
const LN_EPS: f32 = 1e-5;

/// DTTDNet configuration (every key optional; defaults: the released `m8p4_filter.pth`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Points N (baked into the filter's weight and the decoder's keys; the input's N must
    /// equal it).
    pub num_points: usize,
    /// Objects O.
    pub num_obj: usize,
    /// Width of the colour and point embeddings.
    pub base_latent: usize,
    /// Width of the point-wise fusion (2 · base_latent, as the original asserts).
    pub embedding_dim: usize,
    /// Modality-fusion encoder layers (≥ 1).
    pub layer_num_m: usize,
    /// Point-wise-fusion encoder layers (≥ 1).
    pub layer_num_p: usize,
    /// Whether `filter_enhance.*` exists and runs (`m8p4_filter.pth`: yes, `m8p4.pth`: no).
    pub filter_enhance: bool,
}

impl Default for Config {
    /// `m8p4_filter.pth`: 1000 points, 20 objects, 256 / 512, 8 + 4 layers, with the filter.
    fn default() -> Self {
        Config {
            num_points: 1000,
            num_obj: 20,
            base_latent: 256,
            embedding_dim: 512,
            layer_num_m: 8,
            layer_num_p: 4,
            filter_enhance: true,
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let keys = "num_points, num_obj, base_latent, embedding_dim, layer_num_m, layer_num_p, filter_enhance";
        let cfg: Self = crate::deserialize(NAME, "JSON", keys, v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// `num_points` 1 to 2^20 (to [`MAX_FILTER_POINTS`] with the filter), `num_obj` 1 to 2^16, `base_latent` a positive multiple of 4
    /// (4 heads), `embedding_dim` = 2 · base_latent (a multiple of 8: 8 heads), each layer
    /// count 1 to [`MAX_CONFIG_DEPTH`].
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size(NAME, "num_points", self.num_points, 1, 1 << 20)?;
        check_size(NAME, "num_obj", self.num_obj, 1, 1 << 16)?;
        check_size(NAME, "base_latent", self.base_latent, 1, MAX_CONFIG_COUNT)?;
        check_size(NAME, "layer_num_m", self.layer_num_m, 1, MAX_CONFIG_DEPTH)?;
        check_size(NAME, "layer_num_p", self.layer_num_p, 1, MAX_CONFIG_DEPTH)?;
        if self.filter_enhance && self.num_points > MAX_FILTER_POINTS {
            return Err(ModelError::config(
                NAME,
                "num_points",
                format!(
                    "at most {MAX_FILTER_POINTS} with filter_enhance (its DFT matrices, (N + 2) · N floats, must fit one 128 MiB binding)"
                ),
                self.num_points.to_string(),
            ));
        }
        if !self.base_latent.is_multiple_of(4) {
            return Err(ModelError::config(
                NAME,
                "base_latent",
                "a multiple of 4 (the modality fusion's 4 heads)",
                self.base_latent.to_string(),
            ));
        }
        if self.embedding_dim != 2 * self.base_latent {
            return Err(ModelError::config(
                NAME,
                "embedding_dim",
                format!("2 · base_latent = {}", 2 * self.base_latent),
                self.embedding_dim.to_string(),
            ));
        }
        Ok(())
    }

    fn image(&self) -> PspConfig {
        PspConfig {
            out_dim: self.base_latent,
            ..PspConfig::dttdnet()
        }
    }
}

/// `nn.TransformerEncoderLayer(d, heads, 512, F.gelu, batch_first=True)`, post-norm:
/// `x = norm1(x + attn(x)); x = norm2(x + linear2(gelu(linear1(x))))`.
struct EncoderLayer {
    attn: MultiheadAttention,
    linear1: Linear,
    linear2: Linear,
    norm1: posefuse_engine::nn::LayerNorm,
    norm2: posefuse_engine::nn::LayerNorm,
}

impl EncoderLayer {
    fn new(mut w: WeightScope, d: usize, heads: usize) -> Result<Self, GraphError> {
        use posefuse_engine::nn::LayerNorm;
        Ok(EncoderLayer {
            attn: MultiheadAttention::load(w.pp("self_attn"), MultiheadAttentionConfig::new(d, heads))?,
            linear1: Linear::load(w.pp("linear1"), d, FFN, true)?,
            linear2: Linear::load(w.pp("linear2"), FFN, d, true)?,
            norm1: LayerNorm::load(w.pp("norm1"), d, LN_EPS)?,
            norm2: LayerNorm::load(w.pp("norm2"), d, LN_EPS)?,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let a = g.scoped("self_attn", |g| self.attn.forward(g, x, x, x, None))?;
        let x = g.add(x, a)?;
        let x = self.norm1.forward(g, x)?;
        let h = self.linear1.forward_act(g, x, UnaryOp::Gelu)?;
        let h = self.linear2.forward(g, h)?;
        let x = g.add(x, h)?;
        self.norm2.forward(g, x)
    }
}

/// `BaseFormer`: Conv1d projection → encoder layers → LayerNorm, on token rows.
struct BaseFormer {
    layers: Vec<EncoderLayer>,
    projection: Linear,
    norm: posefuse_engine::nn::LayerNorm,
}

impl BaseFormer {
    /// Loaded in the checkpoint's order: `transformer.transformer.layers.*`,
    /// `linear_projection.*`, `norm.*`.
    fn new(mut w: WeightScope, feat: usize, d: usize, heads: usize, depth: usize) -> Result<Self, GraphError> {
        let layers = {
            let mut t = w.pp("transformer.transformer.layers");
            (0..depth)
                .map(|i| EncoderLayer::new(t.pp(i), d, heads))
                .collect::<Result<Vec<_>, _>>()?
        };
        Ok(BaseFormer {
            layers,
            projection: pointwise(w.pp("linear_projection"), feat, d)?,
            norm: posefuse_engine::nn::LayerNorm::load(w.pp("norm"), d, LN_EPS)?,
        })
    }

    /// # Shapes
    /// `(B, T, feat)` → `(B, T, d)`.
    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let x = self.projection.forward(g, x)?;
        let x = self
            .layers
            .iter()
            .enumerate()
            .try_fold(x, |x, (i, l)| g.scoped(format_args!("layers.{i}"), |g| l.forward(g, x)))?;
        self.norm.forward(g, x)
    }
}

/// PointCloudAE's encoder and `ptfeat`.
struct PointBranch {
    conv1: Linear,
    conv2: Linear,
    conv3: Linear,
    fc: Linear,
    ptfeat: Linear,
}

impl PointBranch {
    /// `ptnet.*`: encoder, decoder (read, never run), ptfeat.
    fn new(mut w: WeightScope, n: usize, latent: usize) -> Result<Self, GraphError> {
        let mut e = w.pp("encoder");
        let conv1 = pointwise(e.pp("conv1"), 3, 64)?;
        let conv2 = pointwise(e.pp("conv2"), 64, 128)?;
        let conv3 = pointwise(e.pp("conv3"), 256, 1024)?;
        let fc = Linear::load(e.pp("fc"), 1024, 256, true)?;
        drop(e);
        let mut d = w.pp("decoder");
        for (name, dims) in [
            ("fc1.weight", vec![512, 256]),
            ("fc1.bias", vec![512]),
            ("fc2.weight", vec![1024, 512]),
            ("fc2.bias", vec![1024]),
            ("fc3.weight", vec![3 * n, 1024]),
            ("fc3.bias", vec![3 * n]),
            ("norm.weight", vec![3 * n]),
            ("norm.bias", vec![3 * n]),
        ] {
            d.read(name, &dims);
        }
        drop(d);
        let ptfeat = pointwise(w.pp("ptfeat"), 512, latent)?;
        Ok(PointBranch {
            conv1,
            conv2,
            conv3,
            fc,
            ptfeat,
        })
    }

    /// # Shapes
    /// `points (B, N, 3)` → `(B, N, latent)`.
    fn forward(&self, g: &mut Graph, points: Value) -> Result<Value, GraphError> {
        let s = g.shape(points).to_vec();
        let x = self.conv1.forward_act(g, points, UnaryOp::Relu)?;
        let x = self.conv2.forward_act(g, x, UnaryOp::Relu)?;
        let m = g.reduce(ReduceOp::Max, x, 1, true)?;
        let m = g.expand(m, &[s[0], s[1], 128])?;
        let x0 = g.concat(&[x, m], -1)?;
        let h = self.conv3.forward_act(g, x0, UnaryOp::Relu)?;
        let h = g.reduce(ReduceOp::Max, h, 1, true)?;
        let emb = self.fc.forward(g, h)?;
        let emb = g.expand(emb, &[s[0], s[1], 256])?;
        let x = g.concat(&[x0, emb], -1)?;
        self.ptfeat.forward(g, x)
    }
}

/// The loaded network.
pub struct DttdNet {
    cnn: PspNet,
    ptnet: PointBranch,
    filter: Option<FilterLayer>,
    modality: BaseFormer,
    point: BaseFormer,
    heads: [Head; 3],
}

impl DttdNet {
    /// Loads every key from the root `w`, in the checkpoint's order.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, GraphError> {
        let (n, c) = (cfg.num_points, cfg.base_latent);
        let cnn = PspNet::new(w.pp("cnn.model"), &cfg.image())?;
        let ptnet = PointBranch::new(w.pp("ptnet"), n, c)?;
        let filter = match cfg.filter_enhance {
            true => Some(FilterLayer::load(w.pp("filter_enhance"), n, c)?),
            false => None,
        };
        let mut f = w.pp("fusion.layers.0");
        let modality = BaseFormer::new(f.pp("modality_fusion"), c, c, 4, cfg.layer_num_m)?;
        let point = BaseFormer::new(f.pp("point_fusion"), 4 * c, cfg.embedding_dim, 8, cfg.layer_num_p)?;
        drop(f);
        let mut heads = Vec::new();
        for (k, o) in [("r", 4), ("t", 3), ("c", 1)] {
            let mut m = w.pp(format_args!("posepred.conv_{k}.mlp"));
            let widths = [4 * c, 640, 256, 128, o * cfg.num_obj];
            let layers: Vec<Linear> = (0..4)
                .map(|i| pointwise(m.pp(2 * i), widths[i], widths[i + 1]))
                .collect::<Result<_, _>>()?;
            let layers = layers
                .try_into()
                .unwrap_or_else(|_| unreachable!("four layers per head"));
            heads.push(Head {
                layers,
                sigmoid: k == "c",
            });
        }
        let heads = heads.try_into().unwrap_or_else(|_| unreachable!("three heads"));
        Ok(DttdNet {
            cnn,
            ptnet,
            filter,
            modality,
            point,
            heads,
        })
    }

    /// `[quaternions (B, N, 4), translations (B, N, 3), confidences (B, N)]`.
    ///
    /// # Shapes
    /// `image (B, 3, H, W)`, `points (B, N, 3)`, i32 `choose (B, N)`, i32 `object (B, 1)`.
    pub fn forward(
        &self,
        g: &mut Graph,
        image: Value,
        points: Value,
        choose: Value,
        object: Value,
    ) -> Result<[Value; 3], GraphError> {
        let s = g.shape(points).to_vec();
        let (b, n) = (s[0] as isize, s[1] as isize);
        let rgb = g.scoped("cnn", |g| self.cnn.forward(g, image, choose))?;
        let mut pt = g.scoped("ptnet", |g| self.ptnet.forward(g, points))?;
        if let Some(f) = &self.filter {
            pt = g.scoped("filter_enhance", |g| f.forward(g, pt))?;
        }
        let (cross, global) = g.scoped("fusion", |g| {
            let tokens = g.concat(&[rgb, pt], 1)?;
            let m = g.scoped("modality_fusion", |g| self.modality.forward(g, tokens))?;
            let d = g.shape(m)[2] as isize;
            // b (k n) d → b n (k d), k = 2.
            let m = g.reshape(m, &[b, 2, n, d])?;
            let m = g.permute(m, &[0, 2, 1, 3])?;
            let cross = g.reshape(m, &[b, n, 2 * d])?;
            let feat = g.concat(&[rgb, pt, cross], -1)?;
            let global = g.scoped("point_fusion", |g| self.point.forward(g, feat))?;
            Ok::<_, GraphError>((cross, global))
        })?;
        let feat = g.concat(&[cross, global], -1)?;
        let mut out = Vec::new();
        for (head, (name, k)) in self.heads.iter().zip([("r", 4), ("t", 3), ("c", 1)]) {
            let h = g.scoped(format_args!("posepred.conv_{name}"), |g| head.forward(g, feat))?;
            out.push(select_object(g, h, object, k)?);
        }
        let confidences = g.reshape(out[2], &[b, n])?;
        Ok([out[0], out[1], confidences])
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    cfg.validate()?;
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, NAME);
    DttdNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: inputs as `densefusion`'s (`image_crop (B, 3, H, W)` normalised 0–255
/// values, H, W multiples of 8; `points (B, N, 3)` with N = `num_points`, in the order the
/// filter was trained on: the repos sort the sampled pixel indices; i32 `choose (B, N)`,
/// i32 `object (B,)`); outputs `quaternions (B, N, 4)` raw, `translations (B, N, 3)` offsets,
/// `confidences (B, N)` and the selected `rotation (B, 4)`, `translation (B, 3)`,
/// `confidence (B,)`, `index (B,)` i32.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let (b, h, w, n) = check_inputs(NAME, inputs)?;
    if n != cfg.num_points {
        return Err(ModelError::input(
            NAME,
            "points",
            format!(
                "N = num_points = {} (the filter's weight is sized for it)",
                cfg.num_points
            ),
            format!("N = {n}"),
        ));
    }
    let mut g = Graph::for_budget(budget);
    let [image, points, choose, object] = declare_inputs(&mut g, (b, h, w, n))?;
    let mut r = WeightReader::new(weights, NAME);
    let net = DttdNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let per_point = net.forward(&mut g, image, points, choose, object)?;
    output_poses(&mut g, per_point, points)?;
    Ok(g)
}

/// The `dttdnet` runner.
pub struct DttdNetModel;

impl crate::Model for DttdNetModel {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str = "DTTDNet: RGB crop + depth points → transformer fusion → 6-DoF object pose";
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
