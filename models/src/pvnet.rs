//! PVNet (clean-pvnet's `lib/networks/pvnet/resnet18.py`, `Resnet18(ver_dim = 2K, seg_dim)`):
//! a ResNet-18 of output stride 8 and a skip-connected decoder giving, per pixel, the object
//! segmentation logits and K unit-vector fields pointing at the keypoints.
//!
//! Backbone (`resnet18_8s`, clean-pvnet's `resnet18(fully_conv=True, output_stride=8)`): the
//! torchvision stem and stages, but layer3 and layer4 keep stride 1 and every one of their
//! 3×3 convolutions has dilation 2 and 4 (padding = dilation; first blocks included, unlike
//! torchvision's `replace_stride_with_dilation`), their 1×1 downsamples stride 1; `fc` is
//! `Conv 3×3 512 → 256 (no bias), BN, ReLU` on layer4's output. Decoder: `conv8s` on
//! `cat[xfc, x8s]` (384 → 128), ×2 bilinear (`nn.UpsamplingBilinear2d`: align_corners),
//! `conv4s` on `cat[·, x4s]` (192 → 64), ×2, `conv2s` on `cat[·, x2s]` (128 → 32), ×2,
//! `convraw` on `cat[·, image]` (35 → 32, then a 1×1 convolution with bias to seg_dim + 2K);
//! the decoder's 3×3 convolutions are bias-free + BN + LeakyReLU(0.1). The skips are the stem's
//! ReLU (stride 2), layer1 (stride 4) and layer2 (stride 8).
//!
//! Keys are clean-pvnet's `state_dict` names (`resnet18_8s.conv1.weight`, `resnet18_8s.bn1.*`,
//! `resnet18_8s.layer{i}.{j}.{conv,bn}{1,2}.*`, `resnet18_8s.layer{2,3,4}.0.downsample.{0,1}.*`,
//! `resnet18_8s.fc.{0,1}.*`, `conv{8s,4s,2s,raw}.{0,1}.*`, `convraw.3.{weight,bias}`); every
//! batch norm is folded at load (running statistics), `num_batches_tracked` is ignored.
//!
//! H and W must be multiples of 8 (the decoder's ×2 upsamplings must land on the skips'
//! sizes). clean-pvnet's special case for a 540 × 720 input (a resize of the stride-4 map to
//! 135 × 180) is not reproduced: such inputs are rejected here.

use posefuse_engine::nn::{Conv, WeightScope};
use posefuse_engine::{ConvOptions, Graph, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, checked_product, input_shape, ModelError, MAX_CONFIG_COUNT};

const NAME: &str = "pvnet";
/// LeakyReLU slope of the decoder.
const SLOPE: f32 = 0.1;

/// PVNet configuration (every key optional; defaults: [`Config::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Keypoints K (`vertex` has 2K channels, `ver_dim` in clean-pvnet).
    pub num_keypoints: usize,
    /// Segmentation channels (`seg_dim`).
    pub seg_dim: usize,
    /// Batch-norm ε.
    pub bn_eps: f32,
    /// Also vote the keypoints in the same graph (the mask is the argmax of a 2-class `seg`).
    pub decode: bool,
    /// The voting's settings with `decode` (the `ransac-voting` runner's keys).
    pub voting: crate::ransac_voting::Config,
}

impl Default for Config {
    /// clean-pvnet's LINEMOD setting: 9 keypoints (8 FPS + centre), 2 segmentation classes,
    /// ε 1e-5.
    fn default() -> Self {
        Config {
            num_keypoints: 9,
            seg_dim: 2,
            bn_eps: 1e-5,
            decode: false,
            voting: crate::ransac_voting::Config::default(),
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(NAME, "JSON", "num_keypoints, seg_dim, bn_eps, decode, voting", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value: `num_keypoints` and `seg_dim` 1 to [`MAX_CONFIG_COUNT`], the head's
    /// channels `seg_dim + 2K` at most [`MAX_CONFIG_COUNT`], `bn_eps` positive and finite.
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size(NAME, "num_keypoints", self.num_keypoints, 1, MAX_CONFIG_COUNT)?;
        check_size(NAME, "seg_dim", self.seg_dim, 1, MAX_CONFIG_COUNT)?;
        let vertex = checked_product(
            NAME,
            "vertex channels (2 · num_keypoints)",
            &[2, self.num_keypoints],
            MAX_CONFIG_COUNT,
            "one channel pair per keypoint",
        )?;
        check_size(
            NAME,
            "head channels (seg_dim + 2 · num_keypoints)",
            self.seg_dim + vertex,
            1,
            MAX_CONFIG_COUNT,
        )?;
        if self.decode && self.seg_dim != 2 {
            return Err(ModelError::config(
                NAME,
                "decode",
                "seg_dim 2 (the mask is the argmax of two classes)",
                format!("seg_dim {}", self.seg_dim),
            ));
        }
        self.voting.validate()?;
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            return Err(ModelError::config(
                NAME,
                "bn_eps",
                "a positive number",
                self.bn_eps.to_string(),
            ));
        }
        Ok(())
    }

    fn head_channels(&self) -> usize {
        self.seg_dim + 2 * self.num_keypoints
    }
}

/// A 3×3 convolution of stride `stride` and dilation `dilation` (padding = dilation).
fn k3(stride: usize, dilation: usize) -> ConvOptions {
    ConvOptions::conv2d([stride, stride], [dilation, dilation]).dilation2d([dilation, dilation])
}

struct BasicBlock {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

impl BasicBlock {
    /// Loads block `w` (`layer{i}.{j}`); `downsample` is the 1×1 shortcut's stride, if any.
    fn new(
        mut w: WeightScope,
        cin: usize,
        c: usize,
        stride: usize,
        dilation: usize,
        downsample: Option<usize>,
        eps: f32,
    ) -> Result<Self, ModelError> {
        let conv1 = Conv::load_with_batch_norm(
            w.by_ref(),
            "conv1",
            "bn1",
            cin,
            c,
            &[3, 3],
            k3(stride, dilation),
            eps,
            false,
        )?;
        let conv2 = Conv::load_with_batch_norm(w.by_ref(), "conv2", "bn2", c, c, &[3, 3], k3(1, dilation), eps, false)?;
        let downsample = match downsample {
            Some(s) => {
                let options = ConvOptions::conv2d([s, s], [0, 0]);
                Some(Conv::load_with_batch_norm(
                    w.pp("downsample"),
                    "0",
                    "1",
                    cin,
                    c,
                    &[1, 1],
                    options,
                    eps,
                    false,
                )?)
            }
            None => None,
        };
        Ok(BasicBlock {
            conv1,
            conv2,
            downsample,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, ModelError> {
        let y = self.conv1.forward(g, x, UnaryOp::Relu)?;
        let y = self.conv2.forward(g, y, UnaryOp::None)?;
        let identity = match &self.downsample {
            Some(d) => g.scoped("downsample", |g| d.forward(g, x, UnaryOp::None))?,
            None => x,
        };
        let y = g.add(y, identity)?;
        Ok(g.relu(y)?)
    }
}

/// The backbone's stages as clean-pvnet's `_make_layer` builds them for output stride 8:
/// (channels, first block's stride, dilation, first block's downsample stride).
const STAGES: [(usize, usize, usize, Option<usize>); 4] = [
    (64, 1, 1, None),
    (128, 2, 1, Some(2)),
    (256, 1, 2, Some(1)),
    (512, 1, 4, Some(1)),
];

/// `resnet18_8s`.
pub(crate) struct Backbone {
    conv1: Conv,
    stages: Vec<[BasicBlock; 2]>,
    fc: Conv,
}

/// The backbone's outputs used by the decoder.
pub(crate) struct Features {
    /// The stem's ReLU (stride 2, 64 channels).
    pub x2s: Value,
    /// layer1 (stride 4, 64).
    pub x4s: Value,
    /// layer2 (stride 8, 128).
    pub x8s: Value,
    /// `fc` on layer4 (stride 8, 256).
    pub xfc: Value,
}

impl Backbone {
    pub(crate) fn new(mut w: WeightScope, eps: f32) -> Result<Self, ModelError> {
        let conv1 = Conv::load_with_batch_norm(
            w.by_ref(),
            "conv1",
            "bn1",
            3,
            64,
            &[7, 7],
            ConvOptions::conv2d([2, 2], [3, 3]),
            eps,
            false,
        )?;
        let mut stages = Vec::new();
        let mut cin = 64;
        for (i, &(c, stride, dilation, down)) in STAGES.iter().enumerate() {
            let mut layer = w.pp(format_args!("layer{}", i + 1));
            let first = BasicBlock::new(layer.pp(0), cin, c, stride, dilation, down, eps)?;
            let second = BasicBlock::new(layer.pp(1), c, c, 1, dilation, None, eps)?;
            stages.push([first, second]);
            cin = c;
        }
        let fc = Conv::load_with_batch_norm(w.pp("fc"), "0", "1", cin, 256, &[3, 3], k3(1, 1), eps, false)?;
        Ok(Backbone { conv1, stages, fc })
    }

    pub(crate) fn forward(&self, g: &mut Graph, image: Value) -> Result<Features, ModelError> {
        let x2s = self.conv1.forward(g, image, UnaryOp::Relu)?;
        let mut x = g.max_pool(x2s, &[3, 3], &[2, 2], &[1, 1])?;
        let mut skips = Vec::new();
        for (i, stage) in self.stages.iter().enumerate() {
            x = g.scoped(format_args!("layer{}", i + 1), |g| {
                // Each block in its own scope (`layer4.1.conv2`), as its keys are named.
                (stage.iter().enumerate()).try_fold(x, |v, (j, block)| g.scoped(j, |g| block.forward(g, v)))
            })?;
            skips.push(x);
        }
        let xfc = g.scoped("fc", |g| self.fc.forward(g, x, UnaryOp::Relu))?;
        Ok(Features {
            x2s,
            x4s: skips[0],
            x8s: skips[1],
            xfc,
        })
    }
}

/// PVNet's decoder: four 3×3 stages (bias-free + BN + LeakyReLU(0.1)), each on the
/// concatenation of the previous stage (upsampled ×2, align_corners) and its skips, then the
/// 1×1 head (with bias, `convraw.3`). mm-PVNet's fusion decoder is the same module with wider
/// inputs (both encoders' skips).
pub(crate) struct Decoder {
    conv8s: Conv,
    conv4s: Conv,
    conv2s: Conv,
    convraw: Conv,
    head: Conv,
}

/// What the decoder's four stages concatenate, in order (the previous stage first, then these).
pub(crate) struct DecoderInputs<'a> {
    /// The stride-8 bottleneck(s), e.g. `[xfc, x8s]`.
    pub bottleneck: &'a [Value],
    /// Stride-4 skips.
    pub skip4: &'a [Value],
    /// Stride-2 skips.
    pub skip2: &'a [Value],
    /// Full-resolution inputs (the normalised image(s)).
    pub raw: &'a [Value],
}

impl Decoder {
    /// Loads `conv8s`, `conv4s`, `conv2s`, `convraw` (and `convraw.3`) from `w`; `cin` are the
    /// four stages' input channels.
    pub(crate) fn new(
        w: &mut WeightScope,
        cin: [usize; 4],
        head_channels: usize,
        eps: f32,
    ) -> Result<Self, ModelError> {
        let mut stage = |name: &str, cin: usize, c: usize| -> Result<Conv, ModelError> {
            Ok(Conv::load_with_batch_norm(
                w.pp(name),
                "0",
                "1",
                cin,
                c,
                &[3, 3],
                k3(1, 1),
                eps,
                false,
            )?)
        };
        let conv8s = stage("conv8s", cin[0], 128)?;
        let conv4s = stage("conv4s", cin[1], 64)?;
        let conv2s = stage("conv2s", cin[2], 32)?;
        let convraw = stage("convraw", cin[3], 32)?;
        let head = Conv::load(
            w.pp("convraw").pp(3),
            32,
            head_channels,
            &[1, 1],
            ConvOptions::conv2d([1, 1], [0, 0]),
            true,
        )?;
        Ok(Decoder {
            conv8s,
            conv4s,
            conv2s,
            convraw,
            head,
        })
    }

    /// The head's output `(B, head_channels, H, W)`.
    pub(crate) fn forward(&self, g: &mut Graph, x: DecoderInputs) -> Result<Value, ModelError> {
        let stage = |g: &mut Graph, name: &str, conv: &Conv, prev: Option<Value>, more: &[Value], up: bool| {
            g.scoped(name, |g| -> Result<Value, ModelError> {
                let xs: Vec<Value> = prev.into_iter().chain(more.iter().copied()).collect();
                let x = g.concat(&xs, 1)?;
                let y = conv.forward(g, x, UnaryOp::LeakyRelu(SLOPE))?;
                if !up {
                    return Ok(y);
                }
                let s = g.shape(y).to_vec();
                Ok(g.upsample_bilinear(y, [2 * s[2], 2 * s[3]], true)?)
            })
        };
        let fm = stage(g, "conv8s", &self.conv8s, None, x.bottleneck, true)?;
        let fm = stage(g, "conv4s", &self.conv4s, Some(fm), x.skip4, true)?;
        let fm = stage(g, "conv2s", &self.conv2s, Some(fm), x.skip2, true)?;
        let y = stage(g, "convraw", &self.convraw, Some(fm), x.raw, false)?;
        g.scoped("convraw", |g| Ok(self.head.forward(g, y, UnaryOp::None)?))
    }
}

/// The loaded network.
pub struct PvNet {
    backbone: Backbone,
    decoder: Decoder,
    seg_dim: usize,
    vertex_dim: usize,
}

/// The network's outputs.
pub struct PvNetOutput {
    /// Segmentation logits `(B, seg_dim, H, W)`.
    pub seg: Value,
    /// Keypoint vector fields `(B, 2K, H, W)` (channels `2k, 2k + 1`: x, y of keypoint k).
    pub vertex: Value,
}

impl PvNet {
    /// Loads every key of the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let backbone = Backbone::new(w.pp("resnet18_8s"), cfg.bn_eps)?;
        let decoder = Decoder::new(
            &mut w,
            [256 + 128, 128 + 64, 64 + 64, 32 + 3],
            cfg.head_channels(),
            cfg.bn_eps,
        )?;
        Ok(PvNet {
            backbone,
            decoder,
            seg_dim: cfg.seg_dim,
            vertex_dim: 2 * cfg.num_keypoints,
        })
    }

    /// `image (B, 3, H, W)` (H, W multiples of 8, already normalised) → `seg`, `vertex`.
    pub fn forward(&self, g: &mut Graph, image: Value) -> Result<PvNetOutput, ModelError> {
        Ok(self.forward_features(g, image)?.0)
    }

    /// [`forward`](Self::forward), also giving the encoder's features (mm-PVNet reuses them).
    pub(crate) fn forward_features(&self, g: &mut Graph, image: Value) -> Result<(PvNetOutput, Features), ModelError> {
        let f = g.scoped("resnet18_8s", |g| self.backbone.forward(g, image))?;
        let inputs = DecoderInputs {
            bottleneck: &[f.xfc, f.x8s],
            skip4: &[f.x4s],
            skip2: &[f.x2s],
            raw: &[image],
        };
        let x = self.decoder.forward(g, inputs)?;
        let seg = g.narrow(x, 1, 0, self.seg_dim)?;
        let vertex = g.narrow(x, 1, self.seg_dim, self.vertex_dim)?;
        Ok((PvNetOutput { seg, vertex }, f))
    }
}

/// The `image` input's shape, checked: `(B ≥ 1, 3, H, W)` with H and W positive multiples of 8.
pub(crate) fn image_shape(model: &'static str, inputs: &crate::InputShapes) -> Result<Vec<usize>, ModelError> {
    let expected = "(B ≥ 1, 3, H, W), H and W positive multiples of 8";
    let shape = input_shape(model, inputs, "image", expected)?.to_vec();
    if shape.len() != 4 || shape[0] == 0 || shape[1] != 3 || shape[2..].iter().any(|&s| s == 0 || s % 8 != 0) {
        return Err(ModelError::input(model, "image", expected, format!("{shape:?}")));
    }
    Ok(shape)
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, NAME);
    PvNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: input `image (B, 3, H, W)` (H, W positive multiples of 8); outputs
/// `seg (B, seg_dim, H, W)` and `vertex (B, 2K, H, W)`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let shape = image_shape(NAME, inputs)?;
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", &shape)?;
    let mut r = WeightReader::new(weights, NAME);
    let net = PvNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, image)?;
    g.output("seg", out.seg)?;
    g.output("vertex", out.vertex)?;
    if cfg.decode {
        let mask = crate::ransac_voting::seg_foreground(&mut g, out.seg)?;
        crate::ransac_voting::add_voting(&mut g, mask, 0.0, out.vertex, &cfg.voting)?;
    }
    Ok(g)
}

/// The `pvnet` runner.
pub struct Pvnet;

impl crate::Model for Pvnet {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str =
        "PVNet (clean-pvnet ResNet-18, stride 8): image → seg logits and keypoint vector fields";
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
    fn config_defaults_and_checks() {
        let cfg = Config::from_json(&serde_json::json!({})).unwrap();
        assert_eq!(cfg, Config::default());
        for (json, what) in [
            (serde_json::json!({ "num_keypoints": 0 }), "num_keypoints"),
            (serde_json::json!({ "seg_dim": 0 }), "seg_dim"),
            (serde_json::json!({ "bn_eps": 0.0 }), "bn_eps"),
            (serde_json::json!({ "bn_eps": -1e-5 }), "bn_eps"),
            (serde_json::json!({ "fcdim": 128 }), "JSON"),
        ] {
            let err = Config::from_json(&json).expect_err("must fail");
            assert!(
                matches!(&err, ModelError::Config { model: "pvnet", what: w, .. } if w == what),
                "{err}"
            );
        }
    }

    #[test]
    fn keys_follow_clean_pvnet() {
        let keys = expected_weights(&Config::default()).unwrap();
        let find = |k: &str| keys.iter().find(|(n, _)| n == k).map(|(_, s)| s.clone());
        assert_eq!(find("resnet18_8s.conv1.weight"), Some(vec![64, 3, 7, 7]));
        assert_eq!(
            find("resnet18_8s.layer3.0.downsample.0.weight"),
            Some(vec![256, 128, 1, 1])
        );
        assert_eq!(find("resnet18_8s.fc.0.weight"), Some(vec![256, 512, 3, 3]));
        assert_eq!(find("resnet18_8s.fc.1.running_var"), Some(vec![256]));
        assert_eq!(find("conv8s.0.weight"), Some(vec![128, 384, 3, 3]));
        assert_eq!(find("convraw.0.weight"), Some(vec![32, 35, 3, 3]));
        assert_eq!(find("convraw.3.weight"), Some(vec![20, 32, 1, 1]));
        assert_eq!(find("convraw.3.bias"), Some(vec![20]));
        assert!(find("resnet18_8s.layer1.0.downsample.0.weight").is_none());
        assert!(keys.iter().all(|(k, _)| !k.ends_with("num_batches_tracked")));
    }
}
