//! 3-D pose metrics as the LIF-Net paper reports them: MPJPE and PA-MPJPE (after a
//! similarity Procrustes alignment), computed in f64 on the host; [`object`] has the 6-D
//! object pose metrics (ADD, ADD-S, AUC, 5 cm 5°, projection error, mask IoU).
//!
//! The alignment is the standard one (SPIN's `compute_similarity_transform`, Umeyama):
//! centre both sets, `K = X Yᵀ`, `K = U Σ Vᵀ`, `R = V Z Uᵀ` with `Z = diag(1, 1, sign det(V Uᵀ))`
//! (no reflections), `s = tr(R K) / ‖X‖²`, `t = μ_Y − s R μ_X`. Degenerate sets (all joints
//! equal, or collinear) still give the minimal error: the rotation about the line is free
//! and does not change it.

// 3 × 3 matrix code reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod object;

/// Errors from the metrics.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// Prediction and ground truth differ in shape, or are empty.
    #[error("metrics: {what}: expected {expected}, found {found}")]
    Shape {
        /// What differs.
        what: String,
        /// Expected.
        expected: String,
        /// Found.
        found: String,
    },
    /// A coordinate is NaN or infinite (the metrics would be NaN).
    #[error("metrics: {what}: expected finite coordinates, found {value} at joint {joint}, coordinate {axis}")]
    NonFinite {
        /// `predictions` or `ground truth`.
        what: &'static str,
        /// The joint's index.
        joint: usize,
        /// 0, 1, 2 for x, y, z.
        axis: usize,
        /// The value.
        value: f32,
    },
    /// A point or pose of the object metrics is NaN or infinite.
    #[error("metrics: {what}: expected finite values")]
    NotFinite {
        /// The point (`model point 12`) or pose.
        what: String,
    },
    /// A metric computed on the GPU could not be built.
    #[error(transparent)]
    Graph(#[from] posefuse_engine::GraphError),
    /// A metric computed on the GPU failed on the device.
    #[error(transparent)]
    Device(#[from] posefuse_engine::ExecError),
}

type Mat3 = [[f64; 3]; 3];

fn check(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<(), MetricsError> {
    if pred.len() != gt.len() || pred.is_empty() {
        return Err(MetricsError::Shape {
            what: "joints".into(),
            expected: format!("the same non-zero count as the ground truth ({})", gt.len()),
            found: pred.len().to_string(),
        });
    }
    for (what, set) in [("predictions", pred), ("ground truth", gt)] {
        if let Some(i) = set.iter().flatten().position(|v| !v.is_finite()) {
            return Err(MetricsError::NonFinite {
                what,
                joint: i / 3,
                axis: i % 3,
                value: set[i / 3][i % 3],
            });
        }
    }
    Ok(())
}

/// The Euclidean distance of each joint (input units), in joint order; their mean is
/// [`mpjpe`]. Non-finite coordinates are an error.
pub fn joint_errors(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<Vec<f64>, MetricsError> {
    check(pred, gt)?;
    Ok(pred
        .iter()
        .zip(gt)
        .map(|(p, g)| (0..3).map(|k| (p[k] as f64 - g[k] as f64).powi(2)).sum::<f64>().sqrt())
        .collect())
}

/// Each joint's distance after aligning `pred` to `gt` by the best similarity transform
/// (the whole pose is aligned at once); their mean is [`pa_mpjpe`].
pub fn pa_joint_errors(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<Vec<f64>, MetricsError> {
    let aligned = procrustes_align(pred, gt)?;
    joint_errors(&aligned, gt)
}

/// Mean per-joint position error: the mean Euclidean distance (input units). Non-finite
/// coordinates are an error, not a NaN result.
pub fn mpjpe(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<f64, MetricsError> {
    let e = joint_errors(pred, gt)?;
    Ok(e.iter().sum::<f64>() / e.len() as f64)
}

/// MPJPE after aligning `pred` to `gt` by the best similarity transform.
pub fn pa_mpjpe(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<f64, MetricsError> {
    let aligned = procrustes_align(pred, gt)?;
    mpjpe(&aligned, gt)
}

fn transpose(m: &Mat3) -> Mat3 {
    let mut t = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            t[i][j] = m[j][i];
        }
    }
    t
}

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn det(m: &Mat3) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations: (values,
/// vectors as columns), values in descending order.
fn symmetric_eigen(a: &Mat3) -> ([f64; 3], Mat3) {
    let mut a = *a;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off <= 1e-300 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() <= 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let sign = if theta >= 0.0 { 1.0 } else { -1.0 };
            let t = sign / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let values = order.map(|i| a[i][i]);
    let mut vectors = [[0.0; 3]; 3];
    for (col, &i) in order.iter().enumerate() {
        for row in 0..3 {
            vectors[row][col] = v[row][i];
        }
    }
    (values, vectors)
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Any unit vector orthogonal to `a` (unit).
fn orthogonal(a: [f64; 3]) -> [f64; 3] {
    let e = if a[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let c = cross(a, e);
    let n = norm(c);
    [c[0] / n, c[1] / n, c[2] / n]
}

/// `K = U Σ Vᵀ` (U, V orthogonal, columns), rank-deficient K included.
fn svd3(k: &Mat3) -> (Mat3, [f64; 3], Mat3) {
    let (values, v) = symmetric_eigen(&mul(&transpose(k), k));
    let mut sigma = values.map(|x| x.max(0.0).sqrt());
    let scale = sigma[0].max(1e-300);
    let mut u_cols: Vec<[f64; 3]> = Vec::new();
    for i in 0..3 {
        let vi = [v[0][i], v[1][i], v[2][i]];
        let mut ui = [0.0; 3];
        for (r, slot) in ui.iter_mut().enumerate() {
            *slot = (0..3).map(|c| k[r][c] * vi[c]).sum::<f64>() / sigma[i].max(1e-300);
        }
        // Re-orthogonalise against earlier columns (rounding).
        for prev in &u_cols {
            let d: f64 = (0..3).map(|r| ui[r] * prev[r]).sum();
            for r in 0..3 {
                ui[r] -= d * prev[r];
            }
        }
        let n = norm(ui);
        // A (numerically) zero singular value leaves u_i free: complete the basis instead.
        // Eigenvalues of KᵀK carry noise of about ε·σ₁², so σ below ~1e-7·σ₁ is zero.
        if sigma[i] > 1e-7 * scale && n > 0.5 {
            u_cols.push([ui[0] / n, ui[1] / n, ui[2] / n]);
        } else {
            sigma[i] = 0.0;
            let next = match u_cols.len() {
                0 => [1.0, 0.0, 0.0],
                1 => orthogonal(u_cols[0]),
                _ => cross(u_cols[0], u_cols[1]),
            };
            u_cols.push(next);
        }
    }
    let mut u = [[0.0; 3]; 3];
    for (c, col) in u_cols.iter().enumerate() {
        for r in 0..3 {
            u[r][c] = col[r];
        }
    }
    (u, sigma, v)
}

/// `pred` mapped by the similarity transform that best fits it to `gt` (least squares, no
/// reflection).
pub fn procrustes_align(pred: &[[f32; 3]], gt: &[[f32; 3]]) -> Result<Vec<[f32; 3]>, MetricsError> {
    check(pred, gt)?;
    let n = pred.len() as f64;
    let mean = |s: &[[f32; 3]]| -> [f64; 3] {
        let mut m = [0.0; 3];
        for p in s {
            for k in 0..3 {
                m[k] += p[k] as f64 / n;
            }
        }
        m
    };
    let (mx, my) = (mean(pred), mean(gt));
    let x: Vec<[f64; 3]> = pred.iter().map(|p| [0, 1, 2].map(|k| p[k] as f64 - mx[k])).collect();
    let y: Vec<[f64; 3]> = gt.iter().map(|p| [0, 1, 2].map(|k| p[k] as f64 - my[k])).collect();
    let var: f64 = x.iter().map(|p| p.iter().map(|v| v * v).sum::<f64>()).sum();
    if var <= 0.0 {
        // Every predicted joint at one point: the best fit is the ground-truth centroid.
        return Ok(vec![my.map(|v| v as f32); pred.len()]);
    }
    let mut k = [[0.0; 3]; 3];
    for (p, q) in x.iter().zip(&y) {
        for i in 0..3 {
            for j in 0..3 {
                k[i][j] += p[i] * q[j];
            }
        }
    }
    let (u, _, v) = svd3(&k);
    let mut z = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    z[2][2] = det(&mul(&u, &transpose(&v))).signum();
    if z[2][2] == 0.0 {
        z[2][2] = 1.0;
    }
    let r = mul(&mul(&v, &z), &transpose(&u));
    let trace: f64 = (0..3).map(|i| (0..3).map(|j| r[i][j] * k[j][i]).sum::<f64>()).sum();
    let s = trace / var;
    Ok(x.iter()
        .map(|p| [0, 1, 2].map(|i| (s * (0..3).map(|j| r[i][j] * p[j]).sum::<f64>() + my[i]) as f32))
        .collect())
}

/// Mean MPJPE and PA-MPJPE over a set of poses (`pred` and `gt` as (B, J) joint lists).
pub fn evaluate(pred: &[Vec<[f32; 3]>], gt: &[Vec<[f32; 3]>]) -> Result<(f64, f64), MetricsError> {
    if pred.len() != gt.len() || pred.is_empty() {
        return Err(MetricsError::Shape {
            what: "poses".into(),
            expected: format!("the same non-zero count as the ground truth ({})", gt.len()),
            found: pred.len().to_string(),
        });
    }
    let mut sums = (0.0, 0.0);
    for (p, g) in pred.iter().zip(gt) {
        sums.0 += mpjpe(p, g)?;
        sums.1 += pa_mpjpe(p, g)?;
    }
    let n = pred.len() as f64;
    Ok((sums.0 / n, sums.1 / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svd_reconstructs_rank_deficient_matrices() {
        for k in [
            [[1.0, 2.0, 0.5], [2.0, 4.0, 1.0], [0.5, 1.0, 0.25]],
            [[0.2, -0.3, 0.9], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            [[3.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]],
        ] {
            let (u, s, v) = svd3(&k);
            let mut us = u;
            for row in us.iter_mut() {
                for c in 0..3 {
                    row[c] *= s[c];
                }
            }
            let back = mul(&us, &transpose(&v));
            for i in 0..3 {
                for j in 0..3 {
                    assert!((back[i][j] - k[i][j]).abs() < 1e-9, "{k:?}: {back:?}");
                }
            }
            let utu = mul(&transpose(&u), &u);
            for i in 0..3 {
                for j in 0..3 {
                    let e = if i == j { 1.0 } else { 0.0 };
                    assert!((utu[i][j] - e).abs() < 1e-9, "U not orthogonal: {utu:?}");
                }
            }
        }
    }
}
