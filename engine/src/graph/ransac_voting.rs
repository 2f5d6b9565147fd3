//! RANSAC voting for keypoints from per-pixel vectors (clean-pvnet's
//! `ransac_voting_layer_v3`, deterministic): foreground compaction, hypotheses from pairs of
//! pixels drawn by a counter-based hash, inlier votes, and least-squares refinement of the
//! winner. [`Graph::ransac_voting`] chains the four stages.

use super::{dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Which stage an [`Op::RansacVoting`] node runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RansacStage {
    Compact,
    Hypotheses,
    Vote,
    Refine,
    Covariance,
    Flags,
}

/// Sizes and settings of the voting stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RansacSpec {
    pub stage: RansacStage,
    pub batch: usize,
    pub height: usize,
    pub width: usize,
    pub keypoints: usize,
    pub hypotheses: usize,
    pub seed: u32,
    pub threshold: f32,
    pub mask_threshold: f32,
    pub max_pixels: usize,
    /// The hypothesis counter of hypothesis 0 (the uncertainty rounds continue after the
    /// voting's).
    pub h_offset: usize,
}

/// RANSAC voting's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacOptions {
    /// Hypotheses per keypoint (clean-pvnet: 128).
    pub hypotheses: usize,
    /// Inlier cosine, strict (0.99).
    pub threshold: f32,
    /// The hash's seed.
    pub seed: u32,
    /// A pixel is foreground where the mask exceeds this (0.5 for a 0/1 mask; 0 for the
    /// difference of two segmentation logits, foreground = argmax 1).
    pub mask_threshold: f32,
    /// At most this many foreground pixels vote (0: all). Above it, voting slot i is foreground
    /// pixel `pcg_hash(seed ^ pcg_hash(0x9e3779b9 ^ i)) % n`, drawn with repetition.
    pub max_pixels: usize,
    /// The voting distribution (clean-pvnet's `estimate_voting_distribution_with_mean`):
    /// (rounds, hypotheses per round); its hypotheses are fresh, counters NH, NH + 1, ...
    /// after the voting's NH.
    pub uncertainty: Option<(usize, usize)>,
}

impl Default for RansacOptions {
    fn default() -> Self {
        RansacOptions {
            hypotheses: 128,
            threshold: 0.99,
            seed: 0,
            mask_threshold: 0.5,
            max_pixels: 0,
            uncertainty: None,
        }
    }
}

/// The stages of [`Graph::ransac_voting`].
#[derive(Clone, Copy, Debug)]
pub struct RansacValues {
    /// `(B, 1 + H·W)` i32: the foreground count, then the foreground pixels' indices y·W + x
    /// in row-major order.
    pub foreground: Value,
    /// `(B, K, NH, 3)`: each hypothesis's x, y and 1 (valid) or 0 (a near-parallel pair, or
    /// too little foreground).
    pub hypotheses: Value,
    /// `(B, K, NH)` i32: each hypothesis's inliers (0 for invalid ones).
    pub votes: Value,
    /// `(B, K, 4)`: the result, as [`Graph::ransac_voting`] documents it.
    pub keypoints: Value,
    /// With [`RansacOptions::uncertainty`]: `(B, K, 2, 2)`, each keypoint's covariance
    /// (zeros for invalid keypoints).
    pub covariance: Option<Value>,
    /// `(B, K, 3)` i32: inliers, valid (1 when the status is not 0), status.
    pub flags: Value,
}

/// The most hypotheses per keypoint (the winner search loops over them per lane).
pub const MAX_HYPOTHESES: usize = 1 << 20;

/// Fewer foreground pixels than this make an image's keypoints invalid.
pub const MIN_FOREGROUND_PIXELS: usize = 5;

/// The hash the hypotheses are drawn with (also in `shaders/ransac_voting.wgsl`):
/// `pcg_hash(0) = 129708002`. Pixel j ∈ {0, 1} of hypothesis h for keypoint k is foreground
/// pixel `pcg_hash(seed ^ pcg_hash(k ^ pcg_hash(2h + j))) % n`.
pub fn pcg_hash(v: u32) -> u32 {
    let s = v.wrapping_mul(747796405).wrapping_add(2891336453);
    let w = ((s >> ((s >> 28) + 4)) ^ s).wrapping_mul(277803737);
    (w >> 22) ^ w
}

impl Graph {
    /// Keypoints voted by a vector field: for each image and keypoint, hypotheses are the
    /// intersections of the lines through pairs of foreground pixels along their vectors
    /// (pairs drawn by [`pcg_hash`]; near-parallel pairs, |det| < 1e-6, are skipped); a pixel
    /// votes for a hypothesis when the cosine between its vector and the direction to it
    /// exceeds `threshold`; the winner (most votes, the lowest index on ties) is refined by
    /// least squares over its inliers with clean-pvnet's unnormalised normals.
    ///
    /// Output rows are `(x, y, inliers, status)`: status 2 refined, 1 the winning hypothesis
    /// itself (a singular least-squares system), 0 invalid (fewer than [`MIN_FOREGROUND_PIXELS`]
    /// foreground pixels or no valid hypothesis; then x = y = inliers = 0).
    ///
    /// # Shapes
    /// `mask (B, H, W)` (foreground where > 0.5), `vertex (B, 2K, H, W)` (channels 2k, 2k + 1:
    /// the x and y of keypoint k's vector at each pixel) → `(B, K, 4)`.
    pub fn ransac_voting(&mut self, mask: Value, vertex: Value, options: RansacOptions) -> Result<Value, GraphError> {
        Ok(self.ransac_voting_stages(mask, vertex, options)?.keypoints)
    }

    /// [`Graph::ransac_voting`] with every stage's value, for inspection and tests.
    ///
    /// # Shapes
    /// As [`Graph::ransac_voting`]; see [`RansacValues`] for the stages.
    pub fn ransac_voting_stages(
        &mut self,
        mask: Value,
        vertex: Value,
        options: RansacOptions,
    ) -> Result<RansacValues, GraphError> {
        let op = "ransac_voting";
        self.require_f32(op, "mask", mask)?;
        self.require_f32(op, "vertex", vertex)?;
        let m = self.shape(mask).to_vec();
        let v = self.shape(vertex).to_vec();
        if m.len() != 3 || v.len() != 4 || v[0] != m[0] || v[2] != m[1] || v[3] != m[2] || !v[1].is_multiple_of(2) {
            return Err(self.shape_err(
                op,
                "mask and vertex",
                "(B, H, W) and (B, 2K, H, W)",
                format!("{} and {}", dims_string(&m), dims_string(&v)),
            ));
        }
        let extra = options.uncertainty.map_or(Some(0), |(r, h)| r.checked_mul(h));
        let total = extra.and_then(|e| e.checked_add(options.hypotheses));
        let fits = |n: usize| (1..=MAX_HYPOTHESES).contains(&n);
        if !fits(options.hypotheses)
            || options.uncertainty.is_some() && !extra.is_some_and(fits)
            || total.is_none_or(|t| t > u32::MAX as usize)
            || !(-1.0..1.0).contains(&options.threshold)
            || !options.mask_threshold.is_finite()
            || options.max_pixels > u32::MAX as usize
        {
            return Err(self.shape_err(
                op,
                "options",
                format!("1 to {MAX_HYPOTHESES} hypotheses (and uncertainty rounds × hypotheses), a threshold in [−1, 1), a finite mask threshold"),
                format!("{options:?}"),
            ));
        }
        let spec = |stage| RansacSpec {
            stage,
            batch: m[0],
            height: m[1],
            width: m[2],
            keypoints: v[1] / 2,
            hypotheses: options.hypotheses,
            seed: options.seed,
            threshold: options.threshold,
            mask_threshold: options.mask_threshold,
            max_pixels: options.max_pixels,
            h_offset: 0,
        };
        let (b, k, nh) = (m[0], v[1] / 2, options.hypotheses);
        let hw = m[1] * m[2];
        let fg = self.push_node(
            "ransac_compact",
            Op::RansacVoting {
                spec: spec(RansacStage::Compact),
            },
            vec![mask],
            vec![b, hw + 1],
            DType::I32,
        )?;
        let hyps = self.push_node(
            "ransac_hypotheses",
            Op::RansacVoting {
                spec: spec(RansacStage::Hypotheses),
            },
            vec![fg, vertex],
            vec![b, k, nh, 3],
            DType::F32,
        )?;
        let votes = self.push_node(
            "ransac_vote",
            Op::RansacVoting {
                spec: spec(RansacStage::Vote),
            },
            vec![fg, vertex, hyps],
            vec![b, k, nh],
            DType::I32,
        )?;
        let keypoints = self.push_node(
            "ransac_refine",
            Op::RansacVoting {
                spec: spec(RansacStage::Refine),
            },
            vec![fg, vertex, hyps, votes],
            vec![b, k, 4],
            DType::F32,
        )?;
        let covariance = match options.uncertainty {
            None => None,
            Some((rounds, per_round)) => {
                let nu = rounds * per_round;
                let round = |stage| RansacSpec {
                    hypotheses: nu,
                    h_offset: nh,
                    ..spec(stage)
                };
                let hyps2 = self.push_node(
                    "ransac_uncertainty_hypotheses",
                    Op::RansacVoting {
                        spec: round(RansacStage::Hypotheses),
                    },
                    vec![fg, vertex],
                    vec![b, k, nu, 3],
                    DType::F32,
                )?;
                let votes2 = self.push_node(
                    "ransac_uncertainty_vote",
                    Op::RansacVoting {
                        spec: round(RansacStage::Vote),
                    },
                    vec![fg, vertex, hyps2],
                    vec![b, k, nu],
                    DType::I32,
                )?;
                let cov = self.push_node(
                    "ransac_covariance",
                    Op::RansacVoting {
                        spec: round(RansacStage::Covariance),
                    },
                    vec![fg, keypoints, hyps2, votes2],
                    vec![b, k, 4],
                    DType::F32,
                )?;
                Some(self.reshape(cov, &[b as isize, k as isize, 2, 2])?)
            }
        };
        // Its b input is binding 2 (as the covariance's means); the mask slot is unused.
        let flags = self.push_node(
            "ransac_flags",
            Op::RansacVoting {
                spec: spec(RansacStage::Flags),
            },
            vec![fg, keypoints],
            vec![b, k, 3],
            DType::I32,
        )?;
        Ok(RansacValues {
            foreground: fg,
            hypotheses: hyps,
            votes,
            keypoints,
            covariance,
            flags,
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_hash_is_the_documented_one() {
        assert_eq!(super::pcg_hash(0), 129708002);
    }
}
