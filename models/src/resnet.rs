//! torchvision's ResNet with basic blocks (`resnet18`: layers 2, 2, 2, 2; `resnet34`: 3, 4,
//! 6, 3): the model-level check of the 2-D convolution kernels. Keys are torchvision's
//! `state_dict` names (`conv1.weight`, `bn1.*`, `layer{i}.{j}.conv{1,2}.weight`,
//! `layer{i}.{j}.bn{1,2}.*`, `layer{i}.0.downsample.{0,1}.*`, `fc.*`); every batch norm is
//! folded into its convolution at load (eval statistics), `num_batches_tracked` is ignored.

use posefuse_engine::nn::{Conv, Linear, WeightScope};
use posefuse_engine::{ConvOptions, Graph, GraphError, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, checked_product, input_shape, ModelError, MAX_CONFIG_COUNT, MAX_CONFIG_DEPTH};

/// ResNet configuration (every key optional; defaults: resnet18, [`Config::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Classes of `fc`.
    pub num_classes: usize,
    /// Basic blocks per stage.
    pub layers: [usize; 4],
    /// Channels of the stem and first stage (doubled per stage).
    pub width: usize,
    /// Batch-norm ε.
    pub bn_eps: f32,
}

impl Default for Config {
    /// torchvision's `resnet18()`: 1000 classes, 2 blocks per stage, width 64, ε 1e-5.
    fn default() -> Self {
        Config {
            num_classes: 1000,
            layers: [2, 2, 2, 2],
            width: 64,
            bn_eps: 1e-5,
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize("resnet18", "JSON", "num_classes, layers, width, bn_eps", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json) and [`ResNet::new`] call it):
    /// `num_classes` and the last stage's width (8 · `width`) 1 to [`MAX_CONFIG_COUNT`], each
    /// stage 1 to [`MAX_CONFIG_DEPTH`] blocks.
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size("resnet18", "num_classes", self.num_classes, 1, MAX_CONFIG_COUNT)?;
        check_size("resnet18", "width", self.width, 1, MAX_CONFIG_COUNT)?;
        checked_product(
            "resnet18",
            "width of the last stage (8 · width)",
            &[8, self.width],
            MAX_CONFIG_COUNT,
            "widths double per stage",
        )?;
        for (i, &n) in self.layers.iter().enumerate() {
            check_size("resnet18", format!("layers[{i}]"), n, 1, MAX_CONFIG_DEPTH)?;
        }
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            return Err(ModelError::config(
                "resnet18",
                "bn_eps",
                "a positive number",
                self.bn_eps.to_string(),
            ));
        }
        Ok(())
    }
}

/// conv1 → ReLU → conv2, + identity or downsample, ReLU (also DenseFusion's no-BN blocks,
/// `crate::psp`, built from plain convolutions).
pub(crate) struct BasicBlock {
    pub(crate) conv1: Conv,
    pub(crate) conv2: Conv,
    pub(crate) downsample: Option<Conv>,
}

impl BasicBlock {
    /// Loads block `w` (`layer{i}.{j}`).
    fn new(mut w: WeightScope, cin: usize, c: usize, stride: usize, eps: f32) -> Result<Self, ModelError> {
        let k3 = |s: usize| ConvOptions::conv2d([s, s], [1, 1]);
        let conv1 = Conv::load_with_batch_norm(w.by_ref(), "conv1", "bn1", cin, c, &[3, 3], k3(stride), eps, false)?;
        let conv2 = Conv::load_with_batch_norm(w.by_ref(), "conv2", "bn2", c, c, &[3, 3], k3(1), eps, false)?;
        let downsample = if stride != 1 || cin != c {
            let options = ConvOptions::conv2d([stride, stride], [0, 0]);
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
        } else {
            None
        };
        Ok(BasicBlock {
            conv1,
            conv2,
            downsample,
        })
    }

    pub(crate) fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let y = self.conv1.forward(g, x, UnaryOp::Relu)?;
        let y = self.conv2.forward(g, y, UnaryOp::None)?;
        let identity = match &self.downsample {
            Some(d) => d.forward(g, x, UnaryOp::None)?,
            None => x,
        };
        let y = g.add(y, identity)?;
        g.relu(y)
    }
}

/// The loaded network.
pub struct ResNet {
    stem: Conv,
    stages: Vec<Vec<BasicBlock>>,
    fc: Linear,
}

/// The network's outputs.
pub struct ResNetOutput {
    /// layer4's output `(B, 8·width, H/32, W/32)`.
    pub features: Value,
    /// `fc(avgpool(features))`, `(B, num_classes)`.
    pub logits: Value,
}

impl ResNet {
    /// Loads every key of the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let width = cfg.width;
        let stem_options = ConvOptions::conv2d([2, 2], [3, 3]);
        let stem = Conv::load_with_batch_norm(
            w.by_ref(),
            "conv1",
            "bn1",
            3,
            width,
            &[7, 7],
            stem_options,
            cfg.bn_eps,
            false,
        )?;
        let mut stages = Vec::new();
        let mut cin = width;
        for (i, &blocks) in cfg.layers.iter().enumerate() {
            let c = width << i;
            let mut layer = w.pp(format_args!("layer{}", i + 1));
            let mut stage = Vec::new();
            for j in 0..blocks {
                let stride = if i > 0 && j == 0 { 2 } else { 1 };
                stage.push(BasicBlock::new(layer.pp(j), cin, c, stride, cfg.bn_eps)?);
                cin = c;
            }
            stages.push(stage);
        }
        let fc = Linear::load(w.pp("fc"), cin, cfg.num_classes, true)?;
        Ok(ResNet { stem, stages, fc })
    }

    /// `image (B, 3, H, W)` → features and logits.
    pub fn forward(&self, g: &mut Graph, image: Value) -> Result<ResNetOutput, ModelError> {
        let mut x = g.scoped("stem", |g| {
            let x = self.stem.forward(g, image, UnaryOp::Relu)?;
            g.max_pool(x, &[3, 3], &[2, 2], &[1, 1])
        })?;
        for (i, stage) in self.stages.iter().enumerate() {
            x = g.scoped(format_args!("layer{}", i + 1), |g| {
                stage.iter().try_fold(x, |v, block| block.forward(g, v))
            })?;
        }
        let pooled = g.global_avg_pool(x)?;
        let logits = self.fc.forward(g, pooled)?;
        Ok(ResNetOutput { features: x, logits })
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, "resnet18");
    ResNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: input `image (B, 3, H, W)` (H, W ≥ 32); outputs `features` (layer4)
/// and `logits`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    let shape = input_shape("resnet18", inputs, "image", "(B, 3, H, W)")?.to_vec();
    if shape.len() != 4 || shape[0] == 0 || shape[1] != 3 || shape[2] < 32 || shape[3] < 32 {
        return Err(ModelError::input(
            "resnet18",
            "image",
            "(B ≥ 1, 3, H ≥ 32, W ≥ 32)",
            format!("{shape:?}"),
        ));
    }
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", &shape)?;
    let mut r = WeightReader::new(weights, "resnet18");
    let net = ResNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, image)?;
    g.output("features", out.features)?;
    g.output("logits", out.logits)?;
    Ok(g)
}

/// The `resnet18` runner.
pub struct Resnet18;

impl crate::Model for Resnet18 {
    const NAME: &'static str = "resnet18";
    const SUMMARY: &'static str = "torchvision ResNet-18/34: image → features and logits";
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
    fn bn_eps_is_checked_with_the_config() {
        for eps in [0.0, -1e-5] {
            let err = Config::from_json(&serde_json::json!({ "bn_eps": eps })).expect_err("must fail");
            assert!(
                matches!(&err, ModelError::Config { model: "resnet18", what, found, .. }
                    if what == "bn_eps" && *found == eps.to_string()),
                "{err}"
            );
        }
        assert!(Config::from_json(&serde_json::json!({ "bn_eps": 1e-3 })).is_ok());
    }
}
