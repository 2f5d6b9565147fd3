//! The `pnp` runner's config: a camera pose from 3-D–2-D correspondences, computed on the
//! host by `posefuse::geometry::pnp` (the CLI's `run pnp`). No weights, no graph: a
//! [`Runs::Pipeline`](crate::registry::Runs) entry.

use posefuse_engine::{MemoryBudget, Weights};
use serde::Deserialize;

use crate::ModelError;

const NAME: &str = "pnp";

/// Which solver.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PnpMethod {
    /// EPnP.
    Epnp,
    /// EPnP, then Levenberg–Marquardt (OpenCV's `SOLVEPNP_ITERATIVE`).
    Iterative,
    /// clean-pvnet's uncertainty-weighted PnP (needs `covariance`).
    Uncertainty,
    /// RANSAC-PnP.
    Ransac,
}

/// The runner's config (every key optional).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// The solver (`iterative`).
    pub method: PnpMethod,
    /// RANSAC's inlier threshold in pixels (8, OpenCV's).
    pub ransac_threshold: f64,
    /// RANSAC's most hypotheses (1000).
    pub ransac_iterations: usize,
    /// RANSAC's sampler seed (0).
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            method: PnpMethod::Iterative,
            ransac_threshold: 8.0,
            ransac_iterations: 1000,
            seed: 0,
        }
    }
}

impl Config {
    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(NAME, "JSON", "method, ransac_threshold, ransac_iterations, seed", v)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// A positive finite threshold, 1 to 1 000 000 iterations.
    pub fn validate(&self) -> Result<(), ModelError> {
        if !(self.ransac_threshold.is_finite() && self.ransac_threshold > 0.0) {
            return Err(ModelError::config(
                NAME,
                "ransac_threshold",
                "a positive number of pixels",
                self.ransac_threshold.to_string(),
            ));
        }
        crate::check_size(NAME, "ransac_iterations", self.ransac_iterations, 1, 1_000_000)?;
        Ok(())
    }
}

/// The `pnp` runner (host only).
pub struct Pnp;

impl crate::Model for Pnp {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str =
        "camera pose from 3-D-2-D correspondences (EPnP, LM, uncertainty PnP, RANSAC), on the host";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(_: &Config, _: &Weights, _: &crate::InputShapes, _: MemoryBudget) -> crate::Built {
        Err(ModelError::Pipeline { name: NAME })
    }
    fn weights(_: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        Ok(Vec::new())
    }
}
