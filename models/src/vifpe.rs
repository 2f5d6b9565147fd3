//! VIFPE (seed 001, sections 3.1–3.3, Figure 1): visible + infrared → 6-DoF camera pose. The
//! paper gives the structure, not code; this is our reading (tools/ref/gen_vifpe.py is its
//! PyTorch form):
//!
//! - `ir`, `rgb`: two torchvision `maxvit_t` encoders without their classifier
//!   ([`crate::maxvit`]), giving z1 (infrared) and z2 (visible), `(B, 512, S/32, S/32)`.
//! - `fusion` (Attention-Weighted Modal Fusion, Eqs. 7–9): `F = mix(cat[z1, z2])`, `W_i =
//!   σ(weight_i(cat[F, z_i]))`, `F_w = W_ir ⊙ z1 + W_rgb ⊙ z2`; `mix` and each `weight_i` are
//!   Conv 3 × 3 (1024 → 512, no bias: a batch norm follows) + BN + LeakyReLU(0.01).
//! - `regressor_ir`, `regressor_rgb`, `regressor_fused` on z1, z2 and F_w: global average
//!   pooling, then `position` = Linear(512, hidden) → ReLU → Linear(hidden, 3) and
//!   `orientation` the same to the log-quaternion (hidden 1024). The fused one is the pose.
//!
//! The log-quaternion becomes a quaternion and a 4 × 4 pose on the host
//! (`posefuse::geometry::quaternion::exp_quaternion`, `pose_matrix`).

use posefuse_engine::nn::{Conv, Linear, WeightScope};
use posefuse_engine::{ConvOptions, Graph, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::maxvit::{self, MaxVit};
use crate::{check_size, input_shape, ModelError, MAX_CONFIG_COUNT};

const NAME: &str = "vifpe";
const BN_EPS: f32 = 1e-5;
const SLOPE: f32 = 0.01;
/// MaxViT's last stage width.
const C: usize = 512;

/// VIFPE configuration (every key optional).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// The square input size both encoders are built for (224).
    pub input_size: usize,
    /// The regressors' hidden width (1024).
    pub hidden: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            input_size: 224,
            hidden: 1024,
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(NAME, "JSON", "input_size, hidden", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// MaxViT's input-size rule; `hidden` 1 to [`MAX_CONFIG_COUNT`].
    pub fn validate(&self) -> Result<(), ModelError> {
        check_size(NAME, "hidden", self.hidden, 1, MAX_CONFIG_COUNT)?;
        self.encoder().validate().map_err(|e| e.in_model(NAME))
    }

    fn encoder(&self) -> maxvit::Config {
        maxvit::Config {
            input_size: self.input_size,
            classifier: false,
            ..Default::default()
        }
    }
}

/// Conv 3 × 3 (2C → C) + BN + LeakyReLU(0.01) at `w` (`.0` conv, `.1` BN).
fn fusion_conv(w: WeightScope) -> Result<Conv, ModelError> {
    Ok(Conv::load_with_batch_norm(
        w,
        "0",
        "1",
        2 * C,
        C,
        &[3, 3],
        ConvOptions::conv2d([1, 1], [1, 1]),
        BN_EPS,
        false,
    )?)
}

struct Mlp {
    hidden: Linear,
    out: Linear,
}

impl Mlp {
    fn new(mut w: WeightScope, hidden: usize) -> Result<Self, ModelError> {
        Ok(Mlp {
            hidden: Linear::load(w.pp(0), C, hidden, true)?,
            out: Linear::load(w.pp(2), hidden, 3, true)?,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, ModelError> {
        let h = self.hidden.forward_act(g, x, UnaryOp::Relu)?;
        Ok(self.out.forward(g, h)?)
    }
}

struct Regressor {
    position: Mlp,
    orientation: Mlp,
}

/// One regressor's outputs, `(B, 3)` each.
pub struct PoseHead {
    /// Position.
    pub position: Value,
    /// Log-quaternion.
    pub log_quaternion: Value,
}

impl Regressor {
    fn new(mut w: WeightScope, hidden: usize) -> Result<Self, ModelError> {
        Ok(Regressor {
            position: Mlp::new(w.pp("position"), hidden)?,
            orientation: Mlp::new(w.pp("orientation"), hidden)?,
        })
    }

    fn forward(&self, g: &mut Graph, z: Value) -> Result<PoseHead, ModelError> {
        let pooled = g.global_avg_pool(z)?;
        Ok(PoseHead {
            position: g.scoped("position", |g| self.position.forward(g, pooled))?,
            log_quaternion: g.scoped("orientation", |g| self.orientation.forward(g, pooled))?,
        })
    }
}

/// The loaded network.
pub struct Vifpe {
    ir: MaxVit,
    rgb: MaxVit,
    mix: Conv,
    weight_ir: Conv,
    weight_rgb: Conv,
    regressors: [Regressor; 3],
}

/// The network's outputs.
pub struct VifpeOutput {
    /// The fused, infrared and visible regressors' poses.
    pub heads: [PoseHead; 3],
    /// `W_ir`, `W_rgb` `(B, 512, S/32, S/32)`.
    pub weights: [Value; 2],
}

/// The regressors' names, in [`VifpeOutput::heads`] order.
pub const HEADS: [&str; 3] = ["fused", "ir", "rgb"];

impl Vifpe {
    /// Loads `ir.*`, `rgb.*`, `fusion.*` and the three regressors.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let enc = cfg.encoder();
        let ir = MaxVit::new(w.pp("ir"), &enc)?;
        let rgb = MaxVit::new(w.pp("rgb"), &enc)?;
        let mut f = w.pp("fusion");
        let mix = fusion_conv(f.pp("mix"))?;
        let weight_ir = fusion_conv(f.pp("weight_ir"))?;
        let weight_rgb = fusion_conv(f.pp("weight_rgb"))?;
        drop(f);
        let regressors = [
            Regressor::new(w.pp("regressor_fused"), cfg.hidden)?,
            Regressor::new(w.pp("regressor_ir"), cfg.hidden)?,
            Regressor::new(w.pp("regressor_rgb"), cfg.hidden)?,
        ];
        Ok(Vifpe {
            ir,
            rgb,
            mix,
            weight_ir,
            weight_rgb,
            regressors,
        })
    }

    /// `ir`, `rgb (B, 3, S, S)` normalised → the three poses and the weight maps.
    pub fn forward(&self, g: &mut Graph, ir: Value, rgb: Value) -> Result<VifpeOutput, ModelError> {
        let z1 = g.scoped("ir", |g| Ok::<_, ModelError>(self.ir.forward(g, ir)?.features))?;
        let z2 = g.scoped("rgb", |g| Ok::<_, ModelError>(self.rgb.forward(g, rgb)?.features))?;
        let (fused, w1, w2) = g.scoped("fusion", |g| -> Result<_, ModelError> {
            let both = g.concat(&[z1, z2], 1)?;
            let f = g.scoped("mix", |g| self.mix.forward(g, both, UnaryOp::LeakyRelu(SLOPE)))?;
            let mut weight = |name: &str, conv: &Conv, z: Value| -> Result<Value, ModelError> {
                g.scoped(name, |g| {
                    let x = g.concat(&[f, z], 1)?;
                    let y = conv.forward(g, x, UnaryOp::LeakyRelu(SLOPE))?;
                    Ok(g.sigmoid(y)?)
                })
            };
            let w1 = weight("weight_ir", &self.weight_ir, z1)?;
            let w2 = weight("weight_rgb", &self.weight_rgb, z2)?;
            let a = g.mul(w1, z1)?;
            let b = g.mul(w2, z2)?;
            Ok((g.add(a, b)?, w1, w2))
        })?;
        let mut heads = Vec::with_capacity(3);
        for (name, (r, z)) in HEADS.iter().zip(self.regressors.iter().zip([fused, z1, z2])) {
            heads.push(g.scoped(format_args!("regressor_{name}"), |g| r.forward(g, z))?);
        }
        let heads: [PoseHead; 3] = heads.try_into().map_err(|_| ModelError::Pipeline { name: NAME })?;
        Ok(VifpeOutput {
            heads,
            weights: [w1, w2],
        })
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, NAME);
    Vifpe::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The graph: inputs `ir`, `rgb (B, 3, S, S)` (normalised; the same B); outputs `position`,
/// `log_quaternion` (the fused pose), `ir_position`, `ir_log_quaternion`, `rgb_position`,
/// `rgb_log_quaternion` (B, 3) and `weight_ir`, `weight_rgb` (B, 512, S/32, S/32).
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let s = cfg.input_size;
    let expected = format!("(B ≥ 1, 3, {s}, {s}), the same B for ir and rgb (config input_size)");
    let ir_shape = input_shape(NAME, inputs, "ir", &expected)?.to_vec();
    let rgb_shape = input_shape(NAME, inputs, "rgb", &expected)?.to_vec();
    for (name, shape) in [("ir", &ir_shape), ("rgb", &rgb_shape)] {
        if shape.len() != 4 || shape[0] == 0 || shape[1..] != [3, s, s] || shape[0] != ir_shape[0] {
            return Err(ModelError::input(NAME, name, expected, format!("{shape:?}")));
        }
    }
    let mut g = Graph::for_budget(budget);
    let ir = g.input("ir", &ir_shape)?;
    let rgb = g.input("rgb", &rgb_shape)?;
    let mut r = WeightReader::new(weights, NAME);
    let net = Vifpe::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, ir, rgb)?;
    for (name, head) in HEADS.iter().zip(&out.heads) {
        let prefix = if *name == "fused" {
            String::new()
        } else {
            format!("{name}_")
        };
        g.output(&format!("{prefix}position"), head.position)?;
        g.output(&format!("{prefix}log_quaternion"), head.log_quaternion)?;
    }
    g.output("weight_ir", out.weights[0])?;
    g.output("weight_rgb", out.weights[1])?;
    Ok(g)
}

/// The `vifpe` runner.
pub struct VifpeModel;

impl crate::Model for VifpeModel {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str =
        "VIFPE: infrared + visible MaxViT-T encoders, attention-weighted fusion → camera position and log-quaternion";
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
    fn config_and_keys() {
        assert_eq!(Config::from_json(&serde_json::json!({})).unwrap(), Config::default());
        for (json, what) in [
            (serde_json::json!({"hidden": 0}), "hidden"),
            (serde_json::json!({"input_size": 256}), "input_size"),
            (serde_json::json!({"heads": 2}), "JSON"),
        ] {
            let err = Config::from_json(&json).expect_err("must fail");
            assert!(
                matches!(&err, ModelError::Config { model: "vifpe", what: w, .. } if w == what),
                "{json}: {err}"
            );
        }
        let keys = expected_weights(&Config::default()).unwrap();
        let find = |k: &str| keys.iter().find(|(n, _)| n == k).map(|(_, s)| s.clone());
        assert_eq!(find("ir.stem.0.0.weight"), Some(vec![64, 3, 3, 3]));
        assert_eq!(
            find("rgb.blocks.3.layers.1.layers.grid_attention.mlp_layer.3.bias"),
            Some(vec![512])
        );
        assert_eq!(find("fusion.mix.0.weight"), Some(vec![512, 1024, 3, 3]));
        assert_eq!(find("fusion.weight_rgb.1.running_var"), Some(vec![512]));
        assert_eq!(find("regressor_fused.orientation.2.weight"), Some(vec![3, 1024]));
        assert!(find("ir.classifier.5.weight").is_none());
    }
}
