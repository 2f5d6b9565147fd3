//! The `ransac-voting` runner: keypoints from a segmentation and a vector field (PVNet's
//! voting, clean-pvnet's `ransac_voting_layer_v3` made deterministic) through
//! [`Graph::ransac_voting`]. No weights.

use posefuse_engine::{Graph, MemoryBudget, RansacOptions, Weights};
use serde::Deserialize;

use crate::{check_size, ModelError};

const NAME: &str = "ransac-voting";

/// The runner's config (every key optional).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// K; 0: taken from the vertex input (2K channels).
    pub num_keypoints: usize,
    /// Hypotheses per keypoint.
    pub num_hypotheses: usize,
    /// Inlier cosine (strict).
    pub inlier_threshold: f32,
    /// At most this many foreground pixels vote (0: all).
    pub max_pixels: usize,
    /// The hash's seed.
    pub seed: u32,
    /// Also estimate each keypoint's covariance.
    pub uncertainty: bool,
    /// Rounds of the voting distribution.
    pub uncertainty_rounds: usize,
    /// Hypotheses per round.
    pub round_hypotheses: usize,
}

impl Default for Config {
    /// clean-pvnet's: 128 hypotheses, threshold 0.99, every pixel; 16 rounds of 256.
    fn default() -> Self {
        Config {
            num_keypoints: 0,
            num_hypotheses: 128,
            inlier_threshold: 0.99,
            max_pixels: 0,
            seed: 0,
            uncertainty: false,
            uncertainty_rounds: 16,
            round_hypotheses: 256,
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(
            NAME,
            "JSON",
            "num_keypoints, num_hypotheses, inlier_threshold, max_pixels, seed, uncertainty, uncertainty_rounds, round_hypotheses",
            v,
        )?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Hypotheses 1 to [`posefuse_engine::graph::MAX_HYPOTHESES`] (and so the rounds), a
    /// threshold in [−1, 1).
    pub fn validate(&self) -> Result<(), ModelError> {
        let max = posefuse_engine::graph::MAX_HYPOTHESES;
        check_size(NAME, "num_hypotheses", self.num_hypotheses, 1, max)?;
        check_size(NAME, "uncertainty_rounds", self.uncertainty_rounds, 1, max)?;
        check_size(NAME, "round_hypotheses", self.round_hypotheses, 1, max)?;
        crate::checked_product(
            NAME,
            "uncertainty_rounds · round_hypotheses",
            &[self.uncertainty_rounds, self.round_hypotheses],
            max,
            "every round's hypotheses are voted at once",
        )?;
        check_size(NAME, "max_pixels", self.max_pixels, 0, u32::MAX as usize)?;
        if !(-1.0..1.0).contains(&self.inlier_threshold) {
            return Err(ModelError::config(
                NAME,
                "inlier_threshold",
                "in [−1, 1)",
                self.inlier_threshold.to_string(),
            ));
        }
        Ok(())
    }
}

/// The graph: inputs `mask (B, H, W)` (foreground > 0.5) or `seg (B, 2, H, W)` (foreground
/// where channel 1 > channel 0, argmax 1), and `vertex (B, 2K, H, W)`; outputs `keypoints (B,
/// K, 2)`, `inlier_counts (B, K)` i32, `valid (B, K)` i32 (1 or 0), `status (B, K)` i32 (2
/// refined, 1 the winning hypothesis, 0 invalid) and, with uncertainty, `covariance (B, K, 2,
/// 2)`.
pub fn build_graph(cfg: &Config, inputs: &crate::InputShapes, budget: MemoryBudget) -> Result<Graph, ModelError> {
    cfg.validate()?;
    let vs = crate::input_shape(NAME, inputs, "vertex", "(B, 2K, H, W)")?.to_vec();
    let mut g = Graph::for_budget(budget);
    let vertex = g.input("vertex", &vs)?;
    if vs.len() != 4 || (cfg.num_keypoints > 0 && vs[1] != 2 * cfg.num_keypoints) {
        return Err(ModelError::input(
            NAME,
            "vertex",
            format!("(B, 2K, H, W) with K = num_keypoints ({})", cfg.num_keypoints),
            format!("{vs:?}"),
        ));
    }
    let (mask, mask_threshold) = match (inputs.get("mask"), inputs.get("seg")) {
        (Some(m), None) => (g.input("mask", m)?, 0.5),
        (None, Some(s)) => {
            if s.len() != 4 || s[1] != 2 {
                return Err(ModelError::input(NAME, "seg", "(B, 2, H, W) logits", format!("{s:?}")));
            }
            let seg = g.input("seg", s)?;
            (seg_foreground(&mut g, seg)?, 0.0)
        }
        _ => {
            return Err(ModelError::input(
                NAME,
                "mask",
                "one of mask (B, H, W) or seg (B, 2, H, W)",
                "neither or both",
            ))
        }
    };
    add_voting(&mut g, mask, mask_threshold, vertex, cfg)?;
    Ok(g)
}

/// The foreground of a 2-class `seg (B, 2, H, W)` as `(B, H, W)` values that are > 0 exactly
/// where the argmax is 1 (channel 1 above channel 0; ties go to the background): the mask of
/// the voting, with threshold 0.
pub(crate) fn seg_foreground(g: &mut Graph, seg: posefuse_engine::Value) -> Result<posefuse_engine::Value, ModelError> {
    let s = g.shape(seg).to_vec();
    let bg = g.narrow(seg, 1, 0, 1)?;
    let fg = g.narrow(seg, 1, 1, 1)?;
    let d = g.sub(fg, bg)?;
    Ok(g.reshape(d, &[s[0] as isize, s[2] as isize, s[3] as isize])?)
}

/// Votes the keypoints of `vertex` (B, 2K, H, W) over `mask` (B, H, W) (foreground above
/// `mask_threshold`) and marks the runner's outputs: `keypoints`, `inlier_counts`, `valid`,
/// `status` and, with uncertainty, `covariance` (for other runners that end in voting: pvnet).
pub fn add_voting(
    g: &mut Graph,
    mask: posefuse_engine::Value,
    mask_threshold: f32,
    vertex: posefuse_engine::Value,
    cfg: &Config,
) -> Result<(), ModelError> {
    let vs = g.shape(vertex).to_vec();
    let options = RansacOptions {
        hypotheses: cfg.num_hypotheses,
        threshold: cfg.inlier_threshold,
        seed: cfg.seed,
        mask_threshold,
        max_pixels: cfg.max_pixels,
        uncertainty: cfg
            .uncertainty
            .then_some((cfg.uncertainty_rounds, cfg.round_hypotheses)),
    };
    let r = g.ransac_voting_stages(mask, vertex, options)?;
    let kp = g.narrow(r.keypoints, 2, 0, 2)?;
    g.output("keypoints", kp)?;
    let (b, k) = (vs[0] as isize, (vs[1] / 2) as isize);
    for (i, name) in ["inlier_counts", "valid", "status"].iter().enumerate() {
        let f = g.narrow(r.flags, 2, i, 1)?;
        let f = g.reshape(f, &[b, k])?;
        g.output(name, f)?;
    }
    if let Some(c) = r.covariance {
        g.output("covariance", c)?;
    }
    Ok(())
}

/// The `ransac-voting` runner.
pub struct RansacVoting;

impl crate::Model for RansacVoting {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str = "RANSAC voting of keypoints from a mask and a vector field (PVNet), no weights";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, _: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, inputs, budget)
    }
    fn weights(_: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        Ok(Vec::new())
    }
}
