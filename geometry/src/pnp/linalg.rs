//! Small dense linear algebra for the PnP solvers (f64, row-major, no allocation beyond
//! `Vec`): the cyclic Jacobi eigensolver for symmetric matrices, a pivoting linear solve,
//! and Horn's quaternion absolute orientation.

use glam::{DMat3, DQuat, DVec3};

/// Eigen-decomposition of the symmetric `n × n` matrix `a` (row-major) by cyclic Jacobi
/// rotations. Returns `(eigenvalues, eigenvectors)` sorted by ascending eigenvalue; the
/// eigenvectors are the columns of the row-major `n × n` result (`v[i * n + j]` is row `i`
/// of eigenvector `j`).
pub(crate) fn sym_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = a.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..100 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..n {
            diag += a[i * n + i] * a[i * n + i];
            for j in (i + 1)..n {
                off += a[i * n + j] * a[i * n + j];
            }
        }
        if off <= 1e-30 * diag.max(1e-300) || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in (p + 1)..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let app = a[p * n + p];
                let aqq = a[q * n + q];
                let theta = (aqq - app) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let akp = a[k * n + p];
                    let akq = a[k * n + q];
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let apk = a[p * n + k];
                    let aqk = a[q * n + k];
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| a[i * n + i].total_cmp(&a[j * n + j]));
    let vals = order.iter().map(|&i| a[i * n + i]).collect();
    let mut vecs = vec![0.0; n * n];
    for (newj, &j) in order.iter().enumerate() {
        for i in 0..n {
            vecs[i * n + newj] = v[i * n + j];
        }
    }
    (vals, vecs)
}

/// Solves `a x = b` (`a` row-major `n × n`) by Gaussian elimination with partial pivoting.
/// `None` when a pivot is below `1e-300` or the result is not finite.
pub(crate) fn solve(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut m = a.to_vec();
    let mut x = b.to_vec();
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| m[i * n + col].abs().total_cmp(&m[j * n + col].abs()))?;
        if m[piv * n + col].abs() < 1e-300 {
            return None;
        }
        if piv != col {
            for k in 0..n {
                m.swap(piv * n + k, col * n + k);
            }
            x.swap(piv, col);
        }
        for r in (col + 1)..n {
            let f = m[r * n + col] / m[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    m[r * n + k] -= f * m[col * n + k];
                }
                x[r] -= f * x[col];
            }
        }
    }
    for col in (0..n).rev() {
        let mut s = x[col];
        for k in (col + 1)..n {
            s -= m[col * n + k] * x[k];
        }
        x[col] = s / m[col * n + col];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Linear least squares `min ‖a x − b‖` (`a` is `m × n` row-major) through the normal
/// equations. `None` when they are singular.
pub(crate) fn lstsq(a: &[f64], b: &[f64], m: usize, n: usize) -> Option<Vec<f64>> {
    let mut ata = vec![0.0; n * n];
    let mut atb = vec![0.0; n];
    for r in 0..m {
        for i in 0..n {
            atb[i] += a[r * n + i] * b[r];
            for j in 0..n {
                ata[i * n + j] += a[r * n + i] * a[r * n + j];
            }
        }
    }
    solve(&ata, &atb, n)
}

/// Horn's closed-form absolute orientation: the rotation `R` and translation `t` that
/// minimise `Σ ‖R src_i + t − dst_i‖²` (always a proper rotation). `None` when fewer
/// than three points are given or the result is not finite.
pub(crate) fn absolute_orientation(src: &[DVec3], dst: &[DVec3]) -> Option<(DMat3, DVec3)> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let cs = src.iter().copied().sum::<DVec3>() / n as f64;
    let cd = dst.iter().copied().sum::<DVec3>() / n as f64;
    let mut s = [[0.0f64; 3]; 3];
    for (p, q) in src.iter().zip(dst) {
        let a = *p - cs;
        let b = *q - cd;
        let (aa, bb) = (a.to_array(), b.to_array());
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += aa[i] * bb[j];
            }
        }
    }
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    #[rustfmt::skip]
    let nmat = [
        sxx + syy + szz, syz - szy,       szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz, sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,       -sxx + syy - szz, syz + szy,
        sxy - syx,       szx + sxz,       syz + szy,        -sxx - syy + szz,
    ];
    let (_, vecs) = sym_eigen(&nmat, 4);
    // Largest eigenvalue is last; quaternion (w, x, y, z).
    let q = DQuat::from_xyzw(vecs[4 + 3], vecs[2 * 4 + 3], vecs[3 * 4 + 3], vecs[3]).normalize();
    let r = DMat3::from_quat(q);
    let t = cd - r * cs;
    (r.is_finite() && t.is_finite()).then_some((r, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_reconstructs_symmetric_matrix() {
        let a = [4.0, 1.0, 2.0, 1.0, 3.0, 0.5, 2.0, 0.5, 1.0];
        let (vals, v) = sym_eigen(&a, 3);
        for i in 0..3 {
            for j in 0..3 {
                let r: f64 = (0..3).map(|k| v[i * 3 + k] * vals[k] * v[j * 3 + k]).sum();
                assert!((r - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        assert!(vals[0] <= vals[1] && vals[1] <= vals[2]);
    }

    #[test]
    fn horn_recovers_rigid_motion() {
        let r = DMat3::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 1.1);
        let t = DVec3::new(0.2, -1.0, 4.0);
        let src = [
            DVec3::X,
            DVec3::Y,
            DVec3::new(0.3, 0.2, 1.5),
            DVec3::new(-1.0, 0.4, 0.1),
        ];
        let dst: Vec<DVec3> = src.iter().map(|p| r * *p + t).collect();
        let (r2, t2) = absolute_orientation(&src, &dst).unwrap();
        assert!((r2 - r).abs_diff_eq(DMat3::ZERO, 1e-12));
        assert!((t2 - t).length() < 1e-12);
    }
}
