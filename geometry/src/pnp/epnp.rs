//! EPnP (Lepetit, Moreno-Noguer, Fua 2009): four control points from the principal axes of
//! the 3-D points, the camera-frame control points as a combination of the four smallest
//! eigenvectors of MᵀM, the combination weights (β) from the control points' pairwise
//! distances by the three linearisations of the paper (as OpenCV's `epnp`), each refined by
//! Gauss–Newton; the pose (Horn's absolute orientation) with the least reprojection error
//! wins.

use glam::{DVec2, DVec3};

use super::{linalg, lm, Intrinsics, PnpError, Pose};

/// Pairs of control points whose distances constrain β.
const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
/// Column of β_a β_b (a ≤ b) in L (OpenCV's order: b11 b12 b22 b13 b23 b33 b14 b24 b34 b44).
const COL: [[usize; 4]; 4] = [[0, 1, 3, 6], [1, 2, 4, 7], [3, 4, 5, 8], [6, 7, 8, 9]];

/// EPnP on `n ≥ 4` correspondences (inputs already validated by the caller). Works for
/// general and near-planar point sets; an exactly planar or collinear set whose principal
/// extent vanishes is [`PnpError::Degenerate`].
pub(crate) fn epnp(p3: &[DVec3], p2: &[DVec2], k: &Intrinsics) -> Result<Pose, PnpError> {
    let n = p3.len();
    let c0 = p3.iter().copied().sum::<DVec3>() / n as f64;
    let mut cov = [0.0f64; 9];
    for p in p3 {
        let d = (*p - c0).to_array();
        for i in 0..3 {
            for j in 0..3 {
                cov[i * 3 + j] += d[i] * d[j];
            }
        }
    }
    let (vals, vecs) = linalg::sym_eigen(&cov, 3);
    let smax = (vals[2].max(0.0) / n as f64).sqrt();
    if smax.is_nan() || smax <= 0.0 {
        return Err(PnpError::Degenerate {
            what: "all 3-D points coincide",
        });
    }
    // Control points c0 + s_j v_j, largest axis first.
    let mut axes = [DVec3::ZERO; 3];
    let mut scales = [0.0; 3];
    for a in 0..3 {
        let col = 2 - a;
        axes[a] = DVec3::new(vecs[col], vecs[3 + col], vecs[6 + col]);
        scales[a] = (vals[col].max(0.0) / n as f64).sqrt();
    }
    if scales[2] < 1e-10 * smax {
        return Err(PnpError::Degenerate {
            what: "3-D points are exactly planar or collinear (EPnP)",
        });
    }
    let cws = [
        c0,
        c0 + axes[0] * scales[0],
        c0 + axes[1] * scales[1],
        c0 + axes[2] * scales[2],
    ];
    let alphas: Vec<[f64; 4]> = p3
        .iter()
        .map(|p| {
            let d = *p - c0;
            let a1 = d.dot(axes[0]) / scales[0];
            let a2 = d.dot(axes[1]) / scales[1];
            let a3 = d.dot(axes[2]) / scales[2];
            [1.0 - a1 - a2 - a3, a1, a2, a3]
        })
        .collect();
    // MᵀM accumulated row by row.
    let mut mtm = [0.0f64; 144];
    for (al, u) in alphas.iter().zip(p2) {
        let mut r1 = [0.0; 12];
        let mut r2 = [0.0; 12];
        for j in 0..4 {
            r1[3 * j] = al[j] * k.fx;
            r1[3 * j + 2] = al[j] * (k.cx - u.x);
            r2[3 * j + 1] = al[j] * k.fy;
            r2[3 * j + 2] = al[j] * (k.cy - u.y);
        }
        for a in 0..12 {
            for b in 0..12 {
                mtm[a * 12 + b] += r1[a] * r1[b] + r2[a] * r2[b];
            }
        }
    }
    let (_, ev) = linalg::sym_eigen(&mtm, 12);
    // Kernel vectors: v[0] has the smallest eigenvalue.
    let kv: Vec<[DVec3; 4]> = (0..4)
        .map(|c| {
            let g = |r: usize| ev[r * 12 + c];
            [0, 1, 2, 3].map(|j| DVec3::new(g(3 * j), g(3 * j + 1), g(3 * j + 2)))
        })
        .collect();
    // L (6 × 10) and ρ.
    let mut l = [[0.0f64; 10]; 6];
    let mut rho = [0.0f64; 6];
    for (r, &(a, b)) in PAIRS.iter().enumerate() {
        rho[r] = (cws[a] - cws[b]).length_squared();
        let dv: Vec<DVec3> = (0..4).map(|i| kv[i][a] - kv[i][b]).collect();
        for i in 0..4 {
            for j in i..4 {
                let f = if i == j { 1.0 } else { 2.0 };
                l[r][COL[i][j]] = f * dv[i].dot(dv[j]);
            }
        }
    }
    let sub = |cols: &[usize]| -> Option<Vec<f64>> {
        let a: Vec<f64> = l.iter().flat_map(|row| cols.iter().map(|&c| row[c])).collect();
        linalg::lstsq(&a, &rho, 6, cols.len())
    };
    let mut candidates: Vec<[f64; 4]> = Vec::new();
    if let Some(b) = sub(&[0, 1, 3, 6]) {
        let s = b[0].abs().sqrt();
        if s > 0.0 {
            let sg = if b[0] < 0.0 { -1.0 } else { 1.0 };
            candidates.push([s, sg * b[1] / s, sg * b[2] / s, sg * b[3] / s]);
        }
    }
    if let Some(b) = sub(&[0, 1, 2]) {
        let (mut b0, b1) = if b[0] < 0.0 {
            ((-b[0]).sqrt(), if b[2] < 0.0 { (-b[2]).sqrt() } else { 0.0 })
        } else {
            (b[0].sqrt(), if b[2] > 0.0 { b[2].sqrt() } else { 0.0 })
        };
        if b[1] < 0.0 {
            b0 = -b0;
        }
        candidates.push([b0, b1, 0.0, 0.0]);
    }
    if let Some(b) = sub(&[0, 1, 2, 3, 4]) {
        let (mut b0, b1) = if b[0] < 0.0 {
            ((-b[0]).sqrt(), if b[2] < 0.0 { (-b[2]).sqrt() } else { 0.0 })
        } else {
            (b[0].sqrt(), if b[2] > 0.0 { b[2].sqrt() } else { 0.0 })
        };
        if b[1] < 0.0 {
            b0 = -b0;
        }
        let b2 = if b0 != 0.0 { b[3] / b0 } else { 0.0 };
        candidates.push([b0, b1, b2, 0.0]);
    }
    let mut best: Option<(f64, Pose)> = None;
    for betas in candidates {
        let betas = gauss_newton(&l, &rho, betas);
        let mut ccs = [DVec3::ZERO; 4];
        for (j, c) in ccs.iter_mut().enumerate() {
            *c = (0..4).map(|i| kv[i][j] * betas[i]).sum();
        }
        let mut pcs: Vec<DVec3> = alphas.iter().map(|a| (0..4).map(|j| ccs[j] * a[j]).sum()).collect();
        if pcs[0].z < 0.0 {
            pcs.iter_mut().for_each(|p| *p = -*p);
        }
        let Some((r, t)) = linalg::absolute_orientation(p3, &pcs) else {
            continue;
        };
        let pose = Pose {
            rotation: r,
            translation: t,
        };
        let err: f64 = p3
            .iter()
            .zip(p2)
            .map(|(x, u)| (lm::project(k, r * *x + t) - *u).length_squared())
            .sum();
        if err.is_finite() && best.as_ref().is_none_or(|(e, _)| err < *e) {
            best = Some((err, pose));
        }
    }
    best.map(|(_, p)| p).ok_or(PnpError::Degenerate {
        what: "EPnP found no finite pose",
    })
}

/// Gauss–Newton on the six distance constraints `L b(β) = ρ` in all four β.
fn gauss_newton(l: &[[f64; 10]; 6], rho: &[f64; 6], mut beta: [f64; 4]) -> [f64; 4] {
    let cost = |b: &[f64; 4]| -> f64 {
        (0..6)
            .map(|r| {
                let mut s = 0.0;
                for i in 0..4 {
                    for j in i..4 {
                        s += l[r][COL[i][j]] * b[i] * b[j];
                    }
                }
                (s - rho[r]).powi(2)
            })
            .sum()
    };
    for _ in 0..10 {
        let mut a = [0.0f64; 24];
        let mut res = [0.0f64; 6];
        for r in 0..6 {
            let mut s = 0.0;
            for i in 0..4 {
                for j in i..4 {
                    let c = l[r][COL[i][j]];
                    s += c * beta[i] * beta[j];
                    a[r * 4 + i] += c * beta[j];
                    a[r * 4 + j] += c * beta[i];
                }
            }
            res[r] = rho[r] - s;
        }
        let Some(d) = linalg::lstsq(&a, &res, 6, 4) else { break };
        let next = [beta[0] + d[0], beta[1] + d[1], beta[2] + d[2], beta[3] + d[3]];
        let (c_next, c_now) = (cost(&next), cost(&beta));
        if c_next.is_nan() || c_next >= c_now {
            break;
        }
        beta = next;
    }
    beta
}
