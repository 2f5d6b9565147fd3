//! torchvision's MaxViT-T (`maxvit_t`), checkpoint-compatible: a stem (conv 3 × 3 stride 2 +
//! BN + GELU, conv 3 × 3 with bias), then 4 stages (channels 64 / 128 / 256 / 512, 2 / 2 / 5 / 2
//! layers, head dimension 32), each layer an MBConv followed by window attention and grid
//! attention (partition 7).
//!
//! Conventions (all as torchvision 0.29's `torchvision/models/maxvit.py`):
//! - MBConv: pre-norm BN → 1 × 1 expand ×4 + BN + GELU → depthwise 3 × 3 (stride 2 in a
//!   stage's first layer) + BN + GELU → squeeze-excitation (SiLU, `int(0.25 · out)` channels,
//!   sigmoid gate) → 1 × 1 project with bias; the shortcut of a stage's first layer is
//!   `AvgPool2d(3, 2, 1)` (`count_include_pad=True`, PyTorch's default) + 1 × 1 conv with bias.
//!   Every BN (ε 1e-3) is folded at load: the pre-norm into the 1 × 1 expansion (exact for a
//!   1 × 1 convolution without padding), the others into their convolutions.
//! - Attention layers: LN (ε 1e-5) → relative-position multi-head attention → residual, LN →
//!   MLP ×4 (exact GELU) → residual. q, k, v are `to_qkv`'s output split in three along the
//!   features, then head-major (`(…, 3, heads, 32)`); the scale is `C^-0.5` with C the layer
//!   width (not the head dimension: torchvision scales `k` by `feat_dim ** -0.5`). The
//!   additive bias `(heads, 49, 49)` is `relative_position_bias_table (169, heads)` gathered by
//!   [`relative_position_index`] at load; the stored `relative_position_index` buffer (int64 in
//!   torchvision's state_dict; I32 or I64 read) must equal it.
//! - Partitions ([`Partition`]): window token (a, b) of window (i, j) is pixel
//!   (7i + a, 7j + b); grid token (i, j) of group (a, b) is pixel (i·p + a, j·p + b) with
//!   p = H / 7 (torchvision's window partition with p = H / 7, then the swap of the group and
//!   token axes). All windows (groups) of the batch run as one attention call on `to_qkv`'s
//!   `(B · groups, 49, 3 · C)` output (`Graph::packed_attention`: a workgroup per (window,
//!   head), no permutes of q, k, v or of the merged heads).
//! - Stochastic depth and dropout are identities (eval).
//!
//! Keys are exactly `maxvit_t().state_dict()`'s (582 entries less the 34
//! `num_batches_tracked`): `stem.0.{0,1}`, `stem.1.0`,
//! `blocks.{s}.layers.{l}.layers.MBconv.{proj.{0|1},layers.{pre_norm,conv_a.{0,1},conv_b.{0,1},squeeze_excitation.{fc1,fc2},conv_c}}`,
//! `blocks.{s}.layers.{l}.layers.{window,grid}_attention.{attn_layer.{0,1.to_qkv,1.merge,1.relative_position_bias_table,1.relative_position_index},mlp_layer.{0,1,3}}`,
//! `classifier.{2,3,5}` (LayerNorm, Linear 512 → 512 + tanh, Linear 512 → classes without bias).
//!
//! The input size is fixed when the model is built, as in torchvision (`input_size`, 224 by
//! default; 448 etc.): every stage's input must be divisible by 7.

use posefuse_engine::nn::{Conv, LayerNorm, Linear, WeightScope};
use posefuse_engine::{ConvOptions, Graph, GraphError, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, input_shape, ModelError, MAX_CONFIG_COUNT};

const MODEL: &str = "maxvit";

/// Channels of the stem.
pub const STEM_CHANNELS: usize = 64;
/// Channels of the four stages.
pub const CHANNELS: [usize; 4] = [64, 128, 256, 512];
/// Layers of the four stages.
pub const DEPTHS: [usize; 4] = [2, 2, 5, 2];
/// Features per attention head.
pub const HEAD_DIM: usize = 32;
/// Window and grid size (tokens per attention: 49).
pub const PARTITION: usize = 7;
const TOKENS: usize = PARTITION * PARTITION;
const BN_EPS: f32 = 1e-3;
const LN_EPS: f32 = 1e-5;
const EXPANSION: usize = 4;
const MLP_RATIO: usize = 4;

/// MaxViT configuration (every key optional; defaults: `maxvit_t()`, [`Config::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Height and width of the (square) input the model is built for.
    pub input_size: usize,
    /// Classes of the classifier's last Linear.
    pub num_classes: usize,
    /// Whether the weights hold the classifier (`classifier.{2,3,5}`) and the runner outputs
    /// `logits`; without it the classifier keys are ignored if present.
    pub classifier: bool,
}

impl Default for Config {
    /// torchvision's `maxvit_t()`: 224 × 224, 1000 classes, with its classifier.
    fn default() -> Self {
        Config {
            input_size: 224,
            num_classes: 1000,
            classifier: true,
        }
    }
}

/// torchvision's `_get_conv_output_shape` for a 3 × 3, stride 2, padding 1 convolution.
fn halve(n: usize) -> usize {
    (n + 2 - 3) / 2 + 1
}

/// The feature sizes the stages work at (after each stride-2 layer) for input `size`.
pub fn stage_sizes(size: usize) -> [usize; 4] {
    let mut s = halve(size);
    let mut out = [0; 4];
    for o in &mut out {
        s = halve(s);
        *o = s;
    }
    out
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(MODEL, "JSON", "input_size, num_classes, classifier", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value: `num_classes` 1 to [`MAX_CONFIG_COUNT`], `input_size` 32 to 8192
    /// with every stage's input divisible by 7 (torchvision's rule: 224, 448, 672, …).
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size(MODEL, "num_classes", self.num_classes, 1, MAX_CONFIG_COUNT)?;
        check_size(MODEL, "input_size", self.input_size, 32, 8192)?;
        let sizes = stage_sizes(self.input_size);
        if sizes.iter().any(|s| s % PARTITION != 0) {
            return Err(ModelError::config(
                MODEL,
                "input_size",
                "a size whose stage inputs are all divisible by 7 (224, 448, …)",
                format!("{} (stage inputs {sizes:?})", self.input_size),
            ));
        }
        Ok(())
    }
}

/// torchvision's `_get_relative_position_index(p, p)`, `(p², p²)` row-major: entry (q, k) for
/// tokens q = (qi, qj), k = (ki, kj) is `(qi − ki + p − 1)(2p − 1) + (qj − kj + p − 1)`.
pub fn relative_position_index(p: usize) -> Vec<i32> {
    let n = p * p;
    let mut out = Vec::with_capacity(n * n);
    for q in 0..n {
        for k in 0..n {
            let (qi, qj, ki, kj) = (q / p, q % p, k / p, k % p);
            out.push(((qi + p - 1 - ki) * (2 * p - 1) + (qj + p - 1 - kj)) as i32);
        }
    }
    out
}

/// How an attention layer groups the pixels of `(B, C, H, W)` into 49-token sequences.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Partition {
    /// 7 × 7 windows: group (i, j) of `(H/7, W/7)`, token (a, b) is pixel (7i + a, 7j + b).
    Window,
    /// A 7 × 7 grid dilated by p = H/7 (q = W/7): group (a, b) of `(p, q)`, token (i, j) is
    /// pixel (i·p + a, j·q + b).
    Grid,
}

impl Partition {
    /// The 6-D view of `(B, C, H, W)` and the permutation to `(B, G1, G2, T1, T2, C)` (groups,
    /// then tokens).
    pub fn view_and_permutation(self, b: usize, c: usize, h: usize, w: usize) -> ([usize; 6], [usize; 6]) {
        let (p, q) = (h / PARTITION, w / PARTITION);
        match self {
            Partition::Window => ([b, c, p, PARTITION, q, PARTITION], [0, 2, 4, 3, 5, 1]),
            Partition::Grid => ([b, c, PARTITION, p, PARTITION, q], [0, 3, 5, 2, 4, 1]),
        }
    }

    /// The pixel (y, x) of token `t` of group `g` in an `h × w` map (the documented formula).
    pub fn pixel(self, h: usize, w: usize, g: usize, t: usize) -> (usize, usize) {
        let (p, q) = (h / PARTITION, w / PARTITION);
        match self {
            Partition::Window => ((g / q) * PARTITION + t / PARTITION, (g % q) * PARTITION + t % PARTITION),
            Partition::Grid => ((t / PARTITION) * p + g / q, (t % PARTITION) * q + g % q),
        }
    }

    /// `(B, C, H, W)` → `(B · groups, 49, C)`.
    pub fn partition(self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let d = g.shape(x).to_vec();
        let (b, c, h, w) = (d[0], d[1], d[2], d[3]);
        let (view, perm) = self.view_and_permutation(b, c, h, w);
        let v = g.reshape(x, &view.map(|n| n as isize))?;
        let v = g.permute(v, &perm)?;
        let groups = (h / PARTITION) * (w / PARTITION);
        g.reshape(v, &[(b * groups) as isize, TOKENS as isize, c as isize])
    }

    /// The inverse of [`partition`](Self::partition): `(B · groups, 49, C)` → `(B, C, H, W)`.
    pub fn departition(self, g: &mut Graph, x: Value, b: usize, h: usize, w: usize) -> Result<Value, GraphError> {
        let c = *g.shape(x).last().unwrap_or(&0);
        let (view, perm) = self.view_and_permutation(b, c, h, w);
        let permuted = perm.map(|a| view[a] as isize);
        let mut inverse = [0; 6];
        for (i, &a) in perm.iter().enumerate() {
            inverse[a] = i;
        }
        let v = g.reshape(x, &permuted)?;
        let v = g.permute(v, &inverse)?;
        g.reshape(v, &[b as isize, c as isize, h as isize, w as isize])
    }
}

/// `MBConv` (module `…layers.MBconv`).
struct MbConv {
    stride: usize,
    proj: Option<Conv>,
    conv_a: Conv,
    conv_b: Conv,
    se_fc1: Linear,
    se_fc2: Linear,
    conv_c: Conv,
}

/// `conv_a` (1 × 1, no bias) with `pre_norm` before it and its BN after it folded in:
/// `W' = s2_o · W_oi · s_i`, `b' = (Σ_i W_oi t_i − μ2_o) s2_o + β2_o` with `s = γ/√(var + ε)`,
/// `t = β − μ s` of `pre_norm`.
fn load_pre_normed_expansion(w: &mut WeightScope, cin: usize, mid: usize) -> Result<Conv, ModelError> {
    let stats =
        |s: &mut WeightScope, c: usize| ["weight", "bias", "running_mean", "running_var"].map(|n| s.read(n, &[c]));
    let pre = stats(&mut w.pp("pre_norm"), cin);
    let mut a = w.pp("conv_a");
    let weight = a.pp(0).read("weight", &[mid, cin, 1, 1]);
    let post = stats(&mut a.pp(1), mid);
    let scale_shift = |[g, b, m, v]: [Option<Vec<f32>>; 4]| -> Option<(Vec<f64>, Vec<f64>)> {
        let (g, b, m, v) = (g?, b?, m?, v?);
        let s: Vec<f64> = g
            .iter()
            .zip(&v)
            .map(|(&g, &v)| g as f64 / (v as f64 + BN_EPS as f64).sqrt())
            .collect();
        let t = b
            .iter()
            .zip(&m)
            .zip(&s)
            .map(|((&b, &m), &s)| b as f64 - m as f64 * s)
            .collect();
        Some((s, t))
    };
    let folded = match (weight, scale_shift(pre), scale_shift(post)) {
        (Some(wt), Some((s1, t1)), Some((s2, t2))) => {
            let mut fw = vec![0f32; mid * cin];
            let mut fb = vec![0f32; mid];
            for o in 0..mid {
                let mut acc = 0f64;
                for i in 0..cin {
                    let v = wt[o * cin + i] as f64;
                    fw[o * cin + i] = (v * s1[i] * s2[o]) as f32;
                    acc += v * t1[i];
                }
                // t2 = β2 − μ2 s2, so (acc − μ2) s2 + β2 = acc · s2 + t2.
                fb[o] = (acc * s2[o] + t2[o]) as f32;
            }
            Some((fw, fb))
        }
        _ => None,
    };
    let (fw, fb) = folded.unzip();
    let mut c = a.pp(0);
    let weight = c.weight_or_placeholder("weight", &[mid, cin, 1, 1], fw)?;
    let bias = c.weight_or_placeholder("bias", &[mid], fb)?;
    drop(c);
    drop(a);
    Ok(Conv::from_values(
        weight,
        Some(bias),
        ConvOptions::conv2d([1, 1], [0, 0]),
        "conv_a",
    ))
}

impl MbConv {
    fn new(mut w: WeightScope, cin: usize, cout: usize, stride: usize) -> Result<Self, ModelError> {
        let (mid, sqz) = (EXPANSION * cout, cout / 4);
        let one = ConvOptions::conv2d([1, 1], [0, 0]);
        let proj = if stride != 1 || cin != cout {
            let mut p = w.pp("proj");
            let i = if stride == 2 { 1 } else { 0 };
            Some(Conv::load(p.pp(i), cin, cout, &[1, 1], one, true)?)
        } else {
            None
        };
        let mut l = w.pp("layers");
        let conv_a = load_pre_normed_expansion(&mut l, cin, mid)?;
        let dw = ConvOptions::conv2d([stride, stride], [1, 1]).groups(mid);
        let conv_b = Conv::load_with_batch_norm(l.pp("conv_b"), "0", "1", mid, mid, &[3, 3], dw, BN_EPS, false)?;
        let (se_fc1, se_fc2) = {
            let mut se = l.pp("squeeze_excitation");
            let fc1 = Conv::load(se.pp("fc1"), mid, sqz, &[1, 1], one, true)?;
            let fc2 = Conv::load(se.pp("fc2"), sqz, mid, &[1, 1], one, true)?;
            let g = se.graph();
            (fc1.pointwise(g)?, fc2.pointwise(g)?)
        };
        let conv_c = Conv::load(l.pp("conv_c"), mid, cout, &[1, 1], one, true)?;
        Ok(MbConv {
            stride,
            proj,
            conv_a,
            conv_b,
            se_fc1,
            se_fc2,
            conv_c,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, ModelError> {
        let res = match &self.proj {
            Some(p) => {
                let pooled = if self.stride == 2 {
                    g.avg_pool(x, &[3, 3], &[2, 2], &[1, 1])?
                } else {
                    x
                };
                p.forward(g, pooled, UnaryOp::None)?
            }
            None => x,
        };
        let y = self.conv_a.forward(g, x, UnaryOp::Gelu)?;
        let y = self.conv_b.forward(g, y, UnaryOp::Gelu)?;
        let y = g.scoped("squeeze_excitation", |g| -> Result<Value, GraphError> {
            let d = g.shape(y).to_vec();
            let m = g.global_avg_pool(y)?;
            let s = self.se_fc1.forward_act(g, m, UnaryOp::Silu)?;
            let s = self.se_fc2.forward_act(g, s, UnaryOp::Sigmoid)?;
            let s = g.reshape(s, &[d[0] as isize, d[1] as isize, 1, 1])?;
            g.mul(y, s)
        })?;
        let y = self.conv_c.forward(g, y, UnaryOp::None)?;
        Ok(g.add(res, y)?)
    }
}

/// `PartitionAttentionLayer` (module `…layers.window_attention` / `grid_attention`).
struct PartitionAttention {
    kind: Partition,
    channels: usize,
    heads: usize,
    norm1: LayerNorm,
    to_qkv: Linear,
    merge: Linear,
    /// `(1, heads, 49, 49)`, gathered from the table at load.
    bias: Value,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl PartitionAttention {
    fn new(mut w: WeightScope, kind: Partition, c: usize) -> Result<Self, ModelError> {
        let heads = c / HEAD_DIM;
        let table_len = (2 * PARTITION - 1) * (2 * PARTITION - 1);
        let mut a = w.pp("attn_layer");
        let norm1 = LayerNorm::load(a.pp(0), c, LN_EPS)?;
        let mut m = a.pp(1);
        let to_qkv = Linear::load(m.pp("to_qkv"), c, 3 * c, true)?;
        let merge = Linear::load(m.pp("merge"), c, c, true)?;
        let table = m.read("relative_position_bias_table", &[table_len, heads]);
        let index = relative_position_index(PARTITION);
        let key = m.key("relative_position_index");
        if let Some(stored) = m.reader().read_i32(&key, &[TOKENS, TOKENS]) {
            if let Some(n) = (0..index.len()).find(|&n| stored[n] != index[n]) {
                return Err(GraphError::Value {
                    node: key,
                    what: format!("entry ({}, {})", n / TOKENS, n % TOKENS),
                    expected: format!("{} (torchvision's _get_relative_position_index)", index[n]),
                    found: stored[n].to_string(),
                }
                .into());
            }
        }
        let bias = table.map(|t| {
            (0..heads)
                .flat_map(|h| index.iter().map(move |&i| (i as usize, h)))
                .map(|(i, h)| t[i * heads + h])
                .collect()
        });
        let bias = m.weight_or_placeholder("relative_position_bias", &[1, heads, TOKENS, TOKENS], bias)?;
        drop(m);
        drop(a);
        let mut l = w.pp("mlp_layer");
        let norm2 = LayerNorm::load(l.pp(0), c, LN_EPS)?;
        let fc1 = Linear::load(l.pp(1), c, MLP_RATIO * c, true)?;
        let fc2 = Linear::load(l.pp(3), MLP_RATIO * c, c, true)?;
        Ok(PartitionAttention {
            kind,
            channels: c,
            heads,
            norm1,
            to_qkv,
            merge,
            bias,
            norm2,
            fc1,
            fc2,
        })
    }

    /// `(B, C, H, W)` → the same shape.
    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let d = g.shape(x).to_vec();
        let (b, h, w) = (d[0], d[2], d[3]);
        let t = self.kind.partition(g, x)?;
        let (c, heads) = (self.channels, self.heads);
        let y = self.norm1.forward(g, t)?;
        let attn = g.scoped("attention", |g| -> Result<Value, GraphError> {
            let qkv = self.to_qkv.forward(g, y)?;
            // One dispatch for all windows and heads, straight from to_qkv's (…, 3, heads, 32)
            // features to merge's input (engine::Graph::packed_attention).
            let scale = 1.0 / (c as f32).sqrt();
            let o = g.packed_attention(qkv, heads, Some(self.bias), scale)?;
            self.merge.forward(g, o)
        })?;
        let t = g.add(t, attn)?;
        let y = self.norm2.forward(g, t)?;
        let y = self.fc1.forward_act(g, y, UnaryOp::Gelu)?;
        let y = self.fc2.forward(g, y)?;
        let t = g.add(t, y)?;
        self.kind.departition(g, t, b, h, w)
    }
}

/// `MaxVitLayer`: MBConv → window attention → grid attention.
struct Layer {
    mbconv: MbConv,
    window: PartitionAttention,
    grid: PartitionAttention,
}

/// The classifier after the pooling: LayerNorm → Linear + tanh → Linear (no bias).
struct Classifier {
    norm: LayerNorm,
    pre_logits: Linear,
    fc: Linear,
}

/// The loaded network.
pub struct MaxVit {
    stem: (Conv, Conv),
    stages: Vec<Vec<Layer>>,
    classifier: Option<Classifier>,
}

/// The network's outputs.
pub struct MaxVitOutput {
    /// The last stage's output `(B, 512, S/32, S/32)`.
    pub features: Value,
    /// The classifier's average pooling of `features` (before its LayerNorm), `(B, 512)`.
    pub pooled: Value,
    /// `(B, num_classes)`, with the classifier.
    pub logits: Option<Value>,
}

impl MaxVit {
    /// Loads every key of the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        w.ignore_suffix("num_batches_tracked");
        let stem = {
            let mut s = w.pp("stem");
            let k3 = |st: usize| ConvOptions::conv2d([st, st], [1, 1]);
            let c1 = Conv::load_with_batch_norm(s.pp(0), "0", "1", 3, STEM_CHANNELS, &[3, 3], k3(2), BN_EPS, false)?;
            let mut s1 = s.pp(1);
            let c2 = Conv::load(s1.pp(0), STEM_CHANNELS, STEM_CHANNELS, &[3, 3], k3(1), true)?;
            (c1, c2)
        };
        let mut stages = Vec::new();
        let mut cin = STEM_CHANNELS;
        let mut blocks = w.pp("blocks");
        for (s, (&c, &depth)) in CHANNELS.iter().zip(&DEPTHS).enumerate() {
            let mut stage = Vec::new();
            let mut block = blocks.pp(s);
            let mut layers = block.pp("layers");
            for l in 0..depth {
                let mut layer = layers.pp(l);
                let mut inner = layer.pp("layers");
                let stride = if l == 0 { 2 } else { 1 };
                stage.push(Layer {
                    mbconv: MbConv::new(inner.pp("MBconv"), cin, c, stride)?,
                    window: PartitionAttention::new(inner.pp("window_attention"), Partition::Window, c)?,
                    grid: PartitionAttention::new(inner.pp("grid_attention"), Partition::Grid, c)?,
                });
                cin = c;
            }
            stages.push(stage);
        }
        drop(blocks);
        let classifier = if cfg.classifier {
            let mut h = w.pp("classifier");
            Some(Classifier {
                norm: LayerNorm::load(h.pp(2), cin, LN_EPS)?,
                pre_logits: Linear::load(h.pp(3), cin, cin, true)?,
                fc: Linear::load(h.pp(5), cin, cfg.num_classes, false)?,
            })
        } else {
            w.ignore_prefix("classifier.");
            None
        };
        Ok(MaxVit {
            stem,
            stages,
            classifier,
        })
    }

    /// `image (B, 3, S, S)` (S the configured `input_size`) → features, pooled, logits.
    pub fn forward(&self, g: &mut Graph, image: Value) -> Result<MaxVitOutput, ModelError> {
        let mut x = g.scoped("stem", |g| {
            let x = self.stem.0.forward(g, image, UnaryOp::Gelu)?;
            self.stem.1.forward(g, x, UnaryOp::None)
        })?;
        for (s, stage) in self.stages.iter().enumerate() {
            for (l, layer) in stage.iter().enumerate() {
                x = g.scoped(
                    format_args!("blocks.{s}.layers.{l}"),
                    |g| -> Result<Value, ModelError> {
                        let y = g.scoped("MBconv", |g| layer.mbconv.forward(g, x))?;
                        let y = g.scoped("window_attention", |g| layer.window.forward(g, y))?;
                        Ok(g.scoped("grid_attention", |g| layer.grid.forward(g, y))?)
                    },
                )?;
            }
        }
        let pooled = g.global_avg_pool(x)?;
        let logits = match &self.classifier {
            Some(c) => Some(g.scoped("classifier", |g| -> Result<Value, GraphError> {
                let y = c.norm.forward(g, pooled)?;
                let y = c.pre_logits.forward_act(g, y, UnaryOp::Tanh)?;
                c.fc.forward(g, y)
            })?),
            None => None,
        };
        Ok(MaxVitOutput {
            features: x,
            pooled,
            logits,
        })
    }
}

/// Seeded weights for a key list that holds MaxViT encoders (`maxvit`, `vifpe`): every float
/// tensor from [`posefuse_engine::weights::seeded_tensor`] (the reference scripts' seeded.py),
/// every `relative_position_index` buffer torchvision's index, as the loader requires.
pub fn seeded_weights(specs: &[(String, Vec<usize>)], seed: u64) -> Result<Weights, ModelError> {
    let (ints, floats): (Vec<_>, Vec<_>) = specs.iter().partition(|(k, _)| k.ends_with("relative_position_index"));
    let index = relative_position_index(PARTITION);
    Ok(Weights::from_f32_i32(
        floats
            .into_iter()
            .map(|(k, s)| {
                (
                    k.clone(),
                    s.clone(),
                    posefuse_engine::weights::seeded_tensor(k, s, seed),
                )
            })
            .collect(),
        ints.into_iter()
            .map(|(k, s)| (k.clone(), s.clone(), index.clone()))
            .collect(),
    )?)
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, MODEL);
    MaxVit::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: input `image (B, 3, S, S)` with S the configured `input_size` (224);
/// outputs `features` (the last stage), `pooled` and, with the classifier, `logits`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let shape = input_shape(MODEL, inputs, "image", "(B, 3, S, S)")?.to_vec();
    let s = cfg.input_size;
    if shape.len() != 4 || shape[0] == 0 || shape[1] != 3 || shape[2] != s || shape[3] != s {
        return Err(ModelError::input(
            MODEL,
            "image",
            format!("(B ≥ 1, 3, {s}, {s}) (the input size is fixed when the model is built: config input_size)"),
            format!("{shape:?}"),
        ));
    }
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", &shape)?;
    let mut r = WeightReader::new(weights, MODEL);
    let net = MaxVit::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, image)?;
    g.output("features", out.features)?;
    g.output("pooled", out.pooled)?;
    if let Some(logits) = out.logits {
        g.output("logits", logits)?;
    }
    Ok(g)
}

/// The `maxvit` runner.
pub struct MaxVitT;

impl crate::Model for MaxVitT {
    const NAME: &'static str = "maxvit";
    const SUMMARY: &'static str = "torchvision MaxViT-T: image → features, pooled features and logits";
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_position_index_is_torchvisions() {
        let idx = relative_position_index(7);
        assert_eq!(idx.len(), 49 * 49);
        assert_eq!(idx[0], 84);
        assert_eq!(idx[1], 83);
        assert_eq!(idx.iter().copied().max(), Some(168));
        assert_eq!(idx.iter().copied().min(), Some(0));
        // Diagonal: no offset; (q = 48, k = 0): offsets (6, 6) → 12 · 13 + 12.
        assert!((0..49).all(|q| idx[q * 49 + q] == 84));
        assert_eq!(idx[48 * 49], 168);
        assert_eq!(idx[48], 0);
    }

    /// Applies the view + permutation of a partition to pixel indices on the host, as the
    /// graph does, and checks the documented pixel formula and that departition inverts it.
    #[test]
    fn partitions_round_trip() {
        for (h, w) in [(56, 56), (14, 14), (7, 7), (28, 14)] {
            for kind in [Partition::Window, Partition::Grid] {
                let (b, c) = (2, 3);
                let (view, perm) = kind.view_and_permutation(b, c, h, w);
                assert_eq!(view.iter().product::<usize>(), b * c * h * w);
                let strides = {
                    let mut s = [1usize; 6];
                    for i in (0..5).rev() {
                        s[i] = s[i + 1] * view[i + 1];
                    }
                    s
                };
                let pd = perm.map(|a| view[a]);
                let groups = pd[1] * pd[2];
                assert_eq!(pd[3] * pd[4], 49);
                let mut seen = vec![false; b * c * h * w];
                // Walk the permuted tensor in row-major order: (bb, g1, g2, t1, t2, cc).
                let mut flat = 0;
                for bb in 0..pd[0] {
                    for g1 in 0..pd[1] {
                        for g2 in 0..pd[2] {
                            for t1 in 0..pd[3] {
                                for t2 in 0..pd[4] {
                                    for cc in 0..pd[5] {
                                        let idx = [bb, g1, g2, t1, t2, cc];
                                        let mut src = 0;
                                        for (i, &a) in perm.iter().enumerate() {
                                            src += idx[i] * strides[a];
                                        }
                                        let (sb, sc, sy, sx) =
                                            (src / (c * h * w), src / (h * w) % c, src / w % h, src % w);
                                        let (group, token) = (g1 * pd[2] + g2, t1 * pd[4] + t2);
                                        assert_eq!((sb, sc), (bb, cc));
                                        assert_eq!(
                                            (sy, sx),
                                            kind.pixel(h, w, group, token),
                                            "{kind:?} {h}×{w} group {group} token {token}"
                                        );
                                        assert!(group < groups);
                                        assert!(!seen[src], "{kind:?}: pixel read twice");
                                        seen[src] = true;
                                        flat += 1;
                                    }
                                }
                            }
                        }
                    }
                }
                assert_eq!(flat, seen.len());
                assert!(seen.iter().all(|&s| s), "{kind:?}: every pixel once");
            }
        }
        // Grid token (i, j) of group (a, b) is pixel (i·p + a, j·p + b), p = H/7.
        assert_eq!(Partition::Grid.pixel(56, 56, 8 + 3, 7 * 2 + 5), (2 * 8 + 1, 5 * 8 + 3));
        assert_eq!(Partition::Window.pixel(56, 56, 8 + 3, 7 * 2 + 5), (7 + 2, 3 * 7 + 5));
    }

    #[test]
    fn config_checks_the_input_size() {
        assert_eq!(Config::from_json(&serde_json::json!({})).unwrap(), Config::default());
        assert_eq!(stage_sizes(224), [56, 28, 14, 7]);
        assert_eq!(stage_sizes(448), [112, 56, 28, 14]);
        assert!(Config::from_json(&serde_json::json!({ "input_size": 448 })).is_ok());
        for bad in [256, 225, 100] {
            let err = Config::from_json(&serde_json::json!({ "input_size": bad })).expect_err("must fail");
            assert!(
                matches!(&err, ModelError::Config { model: "maxvit", what, .. } if what == "input_size"),
                "{err}"
            );
        }
    }

    #[test]
    fn keys_are_torchvisions_layout() {
        let keys = expected_weights(&Config::default()).unwrap();
        assert_eq!(keys.len(), 548);
        let has = |k: &str, s: &[usize]| keys.iter().any(|(n, d)| n == k && d == s);
        assert!(has("stem.0.0.weight", &[64, 3, 3, 3]));
        assert!(has("stem.1.0.bias", &[64]));
        assert!(has("blocks.0.layers.0.layers.MBconv.proj.1.weight", &[64, 64, 1, 1]));
        assert!(has(
            "blocks.0.layers.0.layers.MBconv.layers.pre_norm.running_var",
            &[64]
        ));
        assert!(has(
            "blocks.0.layers.0.layers.MBconv.layers.squeeze_excitation.fc1.weight",
            &[16, 256, 1, 1]
        ));
        assert!(has(
            "blocks.3.layers.1.layers.grid_attention.attn_layer.1.relative_position_bias_table",
            &[169, 16]
        ));
        assert!(has(
            "blocks.2.layers.4.layers.window_attention.attn_layer.1.relative_position_index",
            &[49, 49]
        ));
        assert!(has("classifier.5.weight", &[1000, 512]));
        let headless = Config {
            classifier: false,
            ..Config::default()
        };
        assert_eq!(expected_weights(&headless).unwrap().len(), 548 - 5);
    }
}
