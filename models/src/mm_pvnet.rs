//! mm-PVNet (CoLLaboratE D4.10, section 3.2, Figures 16–17): PVNet with a second, depth
//! encoder and a fusion decoder. The paper gives the structure, not the code; this is our
//! reading, with PVNet's own modules ([`crate::pvnet`]) wherever the paper reuses them.
//!
//! Inference (Figure 17), one graph:
//! 1. `rgb`: a whole PVNet (backbone + decoder) on the image. Its seg's argmax is the mask that
//!    colourises the depth; its encoder's intermediates (`x2s`, `x4s`, `x8s`, `xfc`) are kept
//!    and reused by the fusion decoder (computed once).
//! 2. The depth colourisation ([`Graph::colorize_depth`]: the reference depth of the 10 mask
//!    pixels nearest the mask's centroid, relative depth clipped to [−D/2, D], OpenCV's jet),
//!    normalised with the ImageNet mean/std like an RGB image (the depth encoder is
//!    ImageNet-initialised in the paper; our choice).
//! 3. `depth.resnet18_8s`: PVNet's backbone (ResNet-18, output stride 8, + `fc`) on it.
//! 4. `fusion`: PVNet's decoder on the concatenations, in this order:
//!    `conv8s` on `[rgb xfc, rgb x8s, depth xfc, depth x8s]` (768 → 128), ×2,
//!    `conv4s` on `[·, rgb x4s, depth x4s]` (256 → 64), ×2,
//!    `conv2s` on `[·, rgb x2s, depth x2s]` (192 → 32), ×2,
//!    `convraw` on `[·, image, colourised depth]` (38 → 32), then the 1×1 head to
//!    `seg_dim + 2K` (`fusion.convraw.3`).
//! 5. RANSAC voting (with the voting distribution by default) on the fused seg's argmax and
//!    vertex field. The PnP that follows runs on the host (`posefuse::object`).
//!
//! Keys: `rgb.` + clean-pvnet's PVNet keys, `depth.resnet18_8s.*` (a torchvision ResNet-18's
//! names, its `fc` as PVNet's), `fusion.conv{8s,4s,2s,raw}.{0,1}.*`, `fusion.convraw.3.*`;
//! batch norms folded at load.
//!
//! A `mask (B, H, W)` input (foreground > 0.5) may replace the RGB network's mask for the
//! colourisation: the paper's training setting (ground-truth masks), and evaluation with them.

use posefuse_engine::nn::WeightScope;
use posefuse_engine::{ColorizeOptions, Graph, MemoryBudget, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::pvnet::{self, Backbone, Decoder, DecoderInputs, PvNet};
use crate::{check_size, ModelError};

const NAME: &str = "mm-pvnet";

/// The most reference pixels the colourisation may average.
pub const MAX_NEIGHBOURS: usize = 64;

/// mm-PVNet configuration (every key optional except `diameter`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Keypoints K.
    pub num_keypoints: usize,
    /// Segmentation channels of both networks (2: the argmax is the mask).
    pub seg_dim: usize,
    /// Batch-norm ε.
    pub bn_eps: f32,
    /// The object's diameter D in metres (the colourisation's range); required.
    pub diameter: f32,
    /// Mask pixels whose mean depth is the reference depth (the paper's 10).
    pub neighbours: usize,
    /// The voting's settings (the `ransac-voting` runner's keys); `uncertainty` defaults to
    /// true here (also when a `voting` object leaves it out), for the uncertainty-driven PnP.
    pub voting: crate::ransac_voting::Config,
}

impl Default for Config {
    /// K = 9, seg_dim 2, ε 1e-5, 10 reference pixels, voting with uncertainty; `diameter` 0
    /// (must be set).
    fn default() -> Self {
        Config {
            num_keypoints: 9,
            seg_dim: 2,
            bn_eps: 1e-5,
            diameter: 0.0,
            neighbours: 10,
            voting: crate::ransac_voting::Config {
                uncertainty: true,
                ..Default::default()
            },
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let mut cfg: Self = crate::deserialize(
            NAME,
            "JSON",
            "num_keypoints, seg_dim, bn_eps, diameter, neighbours, voting",
            v,
        )?;
        // A partial `voting` object keeps this runner's default of voting with uncertainty.
        if v.get("voting").is_some() && v.pointer("/voting/uncertainty").is_none() {
            cfg.voting.uncertainty = true;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// PVNet's checks (with `seg_dim` 2), a positive finite `diameter`, `neighbours` 1 to
    /// [`MAX_NEIGHBOURS`].
    pub fn validate(&self) -> Result<(), ModelError> {
        let rgb = self.pvnet();
        rgb.validate().map_err(|e| e.in_model(NAME))?;
        if self.seg_dim != 2 {
            return Err(ModelError::config(
                NAME,
                "seg_dim",
                "2 (the mask is the argmax of two classes)",
                self.seg_dim.to_string(),
            ));
        }
        if !(self.diameter.is_finite() && self.diameter > 0.0) {
            return Err(ModelError::config(
                NAME,
                "diameter",
                "the object's diameter in metres, a positive number",
                self.diameter.to_string(),
            ));
        }
        check_size(NAME, "neighbours", self.neighbours, 1, MAX_NEIGHBOURS)?;
        Ok(())
    }

    /// The RGB network's PVNet config.
    fn pvnet(&self) -> pvnet::Config {
        pvnet::Config {
            num_keypoints: self.num_keypoints,
            seg_dim: self.seg_dim,
            bn_eps: self.bn_eps,
            decode: false,
            voting: self.voting.clone(),
        }
    }
}

/// The loaded network.
pub struct MmPvNet {
    rgb: PvNet,
    depth: Backbone,
    fusion: Decoder,
    cfg: Config,
}

/// The graph's values.
pub struct MmPvNetOutput {
    /// The fused segmentation logits `(B, 2, H, W)`.
    pub seg: Value,
    /// The fused vector fields `(B, 2K, H, W)`.
    pub vertex: Value,
    /// The RGB PVNet's segmentation logits `(B, 2, H, W)` (the colourisation's mask).
    pub rgb_seg: Value,
    /// The colourised depth `(B, 3, H, W)`, RGB in [0, 1] (before normalisation).
    pub depth_color: Value,
    /// `(B, 2)`: the reference depth in metres and 1 where the mask had pixels with depth
    /// (0: no object found).
    pub reference: Value,
}

impl MmPvNet {
    /// Loads `rgb.*`, `depth.resnet18_8s.*` and `fusion.*` from the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let rgb = PvNet::new(w.pp("rgb"), &cfg.pvnet())?;
        let depth = Backbone::new(w.pp("depth").pp("resnet18_8s"), cfg.bn_eps)?;
        let head = cfg.seg_dim + 2 * cfg.num_keypoints;
        let fusion = Decoder::new(&mut w.pp("fusion"), [768, 256, 192, 38], head, cfg.bn_eps)?;
        Ok(MmPvNet {
            rgb,
            depth,
            fusion,
            cfg: cfg.clone(),
        })
    }

    /// `image (B, 3, H, W)` normalised, `depth (B, H, W)` metres (0: no depth), optionally
    /// `mask (B, H, W)` (> 0.5 foreground) in place of the RGB network's.
    pub fn forward(
        &self,
        g: &mut Graph,
        image: Value,
        depth: Value,
        mask: Option<Value>,
    ) -> Result<MmPvNetOutput, ModelError> {
        let (rgb, f) = g.scoped("rgb", |g| self.rgb.forward_features(g, image))?;
        let (mask, mask_threshold) = match mask {
            Some(m) => (m, 0.5),
            None => (crate::ransac_voting::seg_foreground(g, rgb.seg)?, 0.0),
        };
        let options = ColorizeOptions {
            diameter: self.cfg.diameter,
            mask_threshold,
            neighbours: self.cfg.neighbours,
        };
        let colour = g.scoped("colorize", |g| g.colorize_depth(mask, depth, options))?;
        let normalised = g.scoped("colorize", |g| -> Result<Value, ModelError> {
            let mean = g.weight("imagenet_mean", &[1, 3, 1, 1], crate::IMAGENET_MEAN.to_vec())?;
            let std = g.weight("imagenet_std", &[1, 3, 1, 1], crate::IMAGENET_STD.to_vec())?;
            let centred = g.sub(colour.image, mean)?;
            Ok(g.div(centred, std)?)
        })?;
        let d = g.scoped("depth", |g| {
            g.scoped("resnet18_8s", |g| self.depth.forward(g, normalised))
        })?;
        let inputs = DecoderInputs {
            bottleneck: &[f.xfc, f.x8s, d.xfc, d.x8s],
            skip4: &[f.x4s, d.x4s],
            skip2: &[f.x2s, d.x2s],
            raw: &[image, normalised],
        };
        let x = g.scoped("fusion", |g| self.fusion.forward(g, inputs))?;
        let seg = g.narrow(x, 1, 0, self.cfg.seg_dim)?;
        let vertex = g.narrow(x, 1, self.cfg.seg_dim, 2 * self.cfg.num_keypoints)?;
        Ok(MmPvNetOutput {
            seg,
            vertex,
            rgb_seg: rgb.seg,
            depth_color: colour.image,
            reference: colour.reference,
        })
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, NAME);
    MmPvNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The network and voting as one graph. Inputs: `image (B, 3, H, W)` (normalised; H, W
/// positive multiples of 8), `depth (B, H, W)` metres, optionally `mask (B, H, W)`. Outputs:
/// `seg`, `vertex`, `rgb_seg`, `depth_color (B, 3, H, W)`, `reference_depth (B)`, `found (B)`
/// (1 or 0), and the voting's `keypoints (B, K, 2)`, `inlier_counts`, `valid`, `status` and,
/// with uncertainty, `covariance (B, K, 2, 2)`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    cfg.validate()?;
    let shape = pvnet::image_shape(NAME, inputs)?;
    let (b, h, w) = (shape[0], shape[2], shape[3]);
    let plane = format!("({b}, {h}, {w}): the image's batch and size");
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", &shape)?;
    let ds = crate::input_shape(NAME, inputs, "depth", &plane)?;
    if ds != [b, h, w] {
        return Err(ModelError::input(NAME, "depth", plane, format!("{ds:?}")));
    }
    let depth = g.input("depth", ds)?;
    let mask = match inputs.get("mask") {
        Some(ms) if ms.as_slice() != [b, h, w] => {
            return Err(ModelError::input(NAME, "mask", plane, format!("{ms:?}")));
        }
        Some(ms) => Some(g.input("mask", ms)?),
        None => None,
    };
    let mut r = WeightReader::new(weights, NAME);
    let net = MmPvNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward(&mut g, image, depth, mask)?;
    g.output("seg", out.seg)?;
    g.output("vertex", out.vertex)?;
    g.output("rgb_seg", out.rgb_seg)?;
    g.output("depth_color", out.depth_color)?;
    let bi = b as isize;
    let reference = g.narrow(out.reference, 1, 0, 1)?;
    let reference = g.reshape(reference, &[bi])?;
    g.output("reference_depth", reference)?;
    let found = g.narrow(out.reference, 1, 1, 1)?;
    let found = g.reshape(found, &[bi])?;
    g.output("found", found)?;
    let fg = crate::ransac_voting::seg_foreground(&mut g, out.seg)?;
    crate::ransac_voting::add_voting(&mut g, fg, 0.0, out.vertex, &cfg.voting)?;
    Ok(g)
}

/// The `mm-pvnet` runner: [`build_graph`], then the uncertainty PnP on the host (a pipeline
/// driven by `posefuse::object`).
pub struct MmPvnet;

impl crate::Model for MmPvnet {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str =
        "mm-PVNet: RGB + colourised depth → fused keypoint votes → uncertainty PnP → 6-D object pose";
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

    fn with_diameter(mut v: serde_json::Value) -> serde_json::Value {
        v["diameter"] = 0.1.into();
        v
    }

    #[test]
    fn config_defaults_and_checks() {
        let cfg = Config::from_json(&with_diameter(serde_json::json!({}))).unwrap();
        assert_eq!(cfg.diameter, 0.1);
        assert!(cfg.voting.uncertainty);
        for (json, what) in [
            (serde_json::json!({}), "diameter"),
            (serde_json::json!({ "diameter": -1.0 }), "diameter"),
            (with_diameter(serde_json::json!({ "seg_dim": 3 })), "seg_dim"),
            (with_diameter(serde_json::json!({ "neighbours": 0 })), "neighbours"),
            (
                with_diameter(serde_json::json!({ "num_keypoints": 0 })),
                "num_keypoints",
            ),
            (with_diameter(serde_json::json!({ "fusion": 1 })), "JSON"),
        ] {
            let err = Config::from_json(&json).expect_err("must fail");
            assert!(
                matches!(&err, ModelError::Config { model: "mm-pvnet", what: w, .. } if w == what),
                "{json}: {err}"
            );
        }
    }

    #[test]
    fn keys_are_rgb_pvnet_depth_backbone_and_fusion() {
        let cfg = Config::from_json(&with_diameter(serde_json::json!({}))).unwrap();
        let keys = expected_weights(&cfg).unwrap();
        let find = |k: &str| keys.iter().find(|(n, _)| n == k).map(|(_, s)| s.clone());
        assert_eq!(find("rgb.resnet18_8s.conv1.weight"), Some(vec![64, 3, 7, 7]));
        assert_eq!(find("rgb.convraw.3.weight"), Some(vec![20, 32, 1, 1]));
        assert_eq!(find("depth.resnet18_8s.fc.0.weight"), Some(vec![256, 512, 3, 3]));
        assert_eq!(find("fusion.conv8s.0.weight"), Some(vec![128, 768, 3, 3]));
        assert_eq!(find("fusion.conv4s.0.weight"), Some(vec![64, 256, 3, 3]));
        assert_eq!(find("fusion.conv2s.0.weight"), Some(vec![32, 192, 3, 3]));
        assert_eq!(find("fusion.convraw.0.weight"), Some(vec![32, 38, 3, 3]));
        assert_eq!(find("fusion.convraw.3.bias"), Some(vec![20]));
        assert!(find("depth.conv8s.0.weight").is_none());
        let pvnet = crate::pvnet::expected_weights(&crate::pvnet::Config::default()).unwrap();
        assert_eq!(keys.iter().filter(|(k, _)| k.starts_with("rgb.")).count(), pvnet.len());
    }
}
