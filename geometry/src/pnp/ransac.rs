//! RANSAC-PnP: seeded minimal samples (P3P + a 4th point), adaptive hypothesis count,
//! refit on the inliers (see [`RansacOptions`]).

use glam::{DVec2, DVec3};

use super::{
    check_points, epnp, lm, p3p4_unchecked, reprojection_errors, Intrinsics, LmOptions, PnpError, Pose, RansacOptions,
};

/// SplitMix64, the sampler of [`ransac`].
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (multiply-shift; bias below 2⁻³² for the n here).
    fn below(&mut self, n: usize) -> usize {
        (((self.next() >> 32) * n as u64) >> 32) as usize
    }
}

/// RANSAC-PnP (see [`RansacOptions`] for the sampling and scoring). Returns the refit pose
/// and the sorted inlier indices.
///
/// # Errors
/// Input errors as [`epnp`](super::epnp()); [`PnpError::Options`] for a threshold that is not finite and
/// positive or a confidence outside (0, 1); [`PnpError::Degenerate`] when no hypothesis
/// has 4 inliers.
pub fn ransac(
    points3d: &[DVec3],
    points2d: &[DVec2],
    k: &Intrinsics,
    opts: &RansacOptions,
) -> Result<(Pose, Vec<usize>), PnpError> {
    check_points("ransac", 4, points3d, points2d, k)?;
    if !(opts.threshold_px.is_finite() && opts.threshold_px > 0.0) {
        return Err(PnpError::Options {
            what: "threshold_px",
            found: opts.threshold_px,
        });
    }
    if !(opts.confidence > 0.0 && opts.confidence < 1.0) {
        return Err(PnpError::Options {
            what: "confidence",
            found: opts.confidence,
        });
    }
    let n = points3d.len();
    let th = opts.threshold_px;
    let score = |pose: &Pose| -> (Vec<usize>, f64) {
        let e = reprojection_errors(pose, points3d, points2d, k);
        let inl: Vec<usize> = (0..n).filter(|&i| e[i] < th).collect();
        let s = inl.iter().map(|&i| e[i]).sum();
        (inl, s)
    };
    let mut rng = SplitMix64(opts.seed);
    let mut idx: Vec<usize> = (0..n).collect();
    let mut best: Option<(Vec<usize>, f64, Pose)> = None;
    let mut needed = opts.max_iterations;
    let mut it = 0;
    while it < needed.min(opts.max_iterations) {
        it += 1;
        for i in 0..4 {
            let j = i + rng.below(n - i);
            idx.swap(i, j);
        }
        let s3: Vec<DVec3> = idx[..4].iter().map(|&i| points3d[i]).collect();
        let s2: Vec<DVec2> = idx[..4].iter().map(|&i| points2d[i]).collect();
        let Ok(pose) = p3p4_unchecked(&s3, &s2, k) else {
            continue;
        };
        let (inl, s) = score(&pose);
        let better = match &best {
            None => true,
            Some((bi, bs, _)) => inl.len() > bi.len() || (inl.len() == bi.len() && s < *bs),
        };
        if better {
            let w = inl.len() as f64 / n as f64;
            let denom = (1.0 - w.powi(4)).ln();
            needed = if w >= 1.0 {
                0
            } else if denom < 0.0 {
                ((1.0 - opts.confidence).ln() / denom).ceil().max(0.0) as usize
            } else {
                opts.max_iterations
            };
            best = Some((inl, s, pose));
        }
    }
    let Some((mut inl, _, mut pose)) = best.filter(|b| b.0.len() >= 4) else {
        return Err(PnpError::Degenerate {
            what: "RANSAC found no hypothesis with 4 inliers",
        });
    };
    for _ in 0..5 {
        let s3: Vec<DVec3> = inl.iter().map(|&i| points3d[i]).collect();
        let s2: Vec<DVec2> = inl.iter().map(|&i| points2d[i]).collect();
        // Refit from the current pose and from EPnP on the inliers; keep the lower cost.
        let (mut refit, mut cost) = lm::refine_lm(&pose, &s3, &s2, k, None, &LmOptions::default());
        if let Ok(e) = epnp::epnp(&s3, &s2, k) {
            let (p2, c2) = lm::refine_lm(&e, &s3, &s2, k, None, &LmOptions::default());
            if c2 < cost {
                refit = p2;
                cost = c2;
            }
        }
        if !cost.is_finite() {
            break;
        }
        pose = refit;
        let (new_inl, _) = score(&pose);
        if new_inl == inl || new_inl.len() < 4 {
            break;
        }
        inl = new_inl;
    }
    Ok((pose, inl))
}
