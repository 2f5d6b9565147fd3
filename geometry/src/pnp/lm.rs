//! Rodrigues (angle-axis) conversions, the pinhole projection and its analytic 2 × 6
//! Jacobian on se(3), and the Levenberg–Marquardt refinement (optionally weighted).

use glam::{DMat3, DVec2, DVec3};

use super::{linalg, Intrinsics, Pose};

/// Angle-axis vector (direction = axis, length = angle in radians) to rotation matrix, as
/// OpenCV's `cv::Rodrigues`.
pub fn rotation_from_angle_axis(r: DVec3) -> DMat3 {
    let theta = r.length();
    if theta < 1e-12 {
        // First order: I + [r]x (exact to O(θ²)).
        return DMat3::IDENTITY + skew(r);
    }
    DMat3::from_axis_angle(r / theta, theta)
}

/// Rotation matrix to angle-axis vector with angle in `[0, π]`, as OpenCV's `cv::Rodrigues`.
/// The input is assumed orthonormal (it is not re-orthonormalised).
pub fn angle_axis_from_rotation(m: DMat3) -> DVec3 {
    // glam is column-major: m.col(j)[i] = M_ij.
    let e = |i: usize, j: usize| m.col(j)[i];
    let w = DVec3::new(e(2, 1) - e(1, 2), e(0, 2) - e(2, 0), e(1, 0) - e(0, 1));
    let s = 0.5 * w.length();
    let c = ((e(0, 0) + e(1, 1) + e(2, 2) - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = s.atan2(c);
    if s > 1e-7 {
        return w * (theta / (2.0 * s));
    }
    if c > 0.0 {
        // θ ≈ 0: r ≈ w / 2.
        return w * 0.5;
    }
    // θ ≈ π: the axis from the largest diagonal of (M + I) / 2 = a aᵀ.
    let d = DVec3::new(e(0, 0), e(1, 1), e(2, 2));
    let mut a = DVec3::new(
        ((d.x + 1.0) * 0.5).max(0.0).sqrt(),
        ((d.y + 1.0) * 0.5).max(0.0).sqrt(),
        ((d.z + 1.0) * 0.5).max(0.0).sqrt(),
    );
    // Fix signs relative to the largest component from the off-diagonals.
    if a.x >= a.y && a.x >= a.z {
        a.y = a.y.copysign(e(0, 1) + e(1, 0));
        a.z = a.z.copysign(e(0, 2) + e(2, 0));
    } else if a.y >= a.z {
        a.x = a.x.copysign(e(0, 1) + e(1, 0));
        a.z = a.z.copysign(e(1, 2) + e(2, 1));
    } else {
        a.x = a.x.copysign(e(0, 2) + e(2, 0));
        a.y = a.y.copysign(e(1, 2) + e(2, 1));
    }
    a.normalize_or_zero() * theta
}

/// The cross-product matrix `[v]×` (so `[v]× u = v × u`).
pub(crate) fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// Pinhole projection of a camera-frame point: `(fx X/Z + cx, fy Y/Z + cy)`.
pub fn project(k: &Intrinsics, pc: DVec3) -> DVec2 {
    DVec2::new(k.fx * pc.x / pc.z + k.cx, k.fy * pc.y / pc.z + k.cy)
}

/// The analytic 2 × 6 Jacobian of `π(R X + t)` at the camera-frame point `pc = R X + t`
/// with respect to the left se(3) increment `(δω, δt)`: the pose is updated as
/// `R ← exp([δω]×) R`, `t ← exp([δω]×) t + δt`, so `Pc ← Pc + δω × Pc + δt` to first order
/// and `J = ∂π/∂Pc · [−[Pc]×  I]` with `∂π/∂Pc = [[fx/Z, 0, −fx X/Z²], [0, fy/Z, −fy Y/Z²]]`.
/// Rows are (u, v); columns `δω_x, δω_y, δω_z, δt_x, δt_y, δt_z`.
pub fn projection_jacobian(k: &Intrinsics, pc: DVec3) -> [[f64; 6]; 2] {
    let (x, y, z) = (pc.x, pc.y, pc.z);
    let iz = 1.0 / z;
    let iz2 = iz * iz;
    // d π / d Pc
    let a = [k.fx * iz, 0.0, -k.fx * x * iz2];
    let b = [0.0, k.fy * iz, -k.fy * y * iz2];
    // d Pc / d δω = -[Pc]x
    let s = [[0.0, z, -y], [-z, 0.0, x], [y, -x, 0.0]];
    let mut j = [[0.0; 6]; 2];
    for c in 0..3 {
        j[0][c] = a[0] * s[0][c] + a[1] * s[1][c] + a[2] * s[2][c];
        j[1][c] = b[0] * s[0][c] + b[1] * s[1][c] + b[2] * s[2][c];
    }
    j[0][3..6].copy_from_slice(&a);
    j[1][3..6].copy_from_slice(&b);
    j
}

/// Applies the left increment `(δω, δt)` to a pose (the update of [`projection_jacobian`]).
pub(crate) fn apply_increment(pose: &Pose, d: &[f64; 6]) -> Pose {
    let dr = rotation_from_angle_axis(DVec3::new(d[0], d[1], d[2]));
    let dt = DVec3::new(d[3], d[4], d[5]);
    let r = dr * pose.rotation;
    let t = dr * pose.translation + dt;
    // Re-orthonormalise through angle-axis to keep R in SO(3) over many steps.
    Pose {
        rotation: rotation_from_angle_axis(angle_axis_from_rotation(r)),
        translation: t,
    }
}

/// Stopping rules and limits of the Levenberg–Marquardt refinement ([`super::refine`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmOptions {
    /// Most iterations (accepted or rejected steps).
    pub max_iterations: usize,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub ftol: f64,
    /// Stop when the step norm falls below `xtol · (‖r‖ + ‖t‖ + xtol)`.
    pub xtol: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            ftol: 1e-15,
            xtol: 1e-14,
        }
    }
}

/// Weighted residuals `W_k (π(R X_k + t) − x_k)` (identity weights when `w` is `None`),
/// written into `res` (2 per point). `None` when a point falls on or behind `Z = 0`.
pub(crate) fn residuals(
    pose: &Pose,
    p3: &[DVec3],
    p2: &[DVec2],
    k: &Intrinsics,
    w: Option<&[[[f64; 2]; 2]]>,
    res: &mut Vec<f64>,
) -> Option<f64> {
    res.clear();
    let mut cost = 0.0;
    for (i, (x, u)) in p3.iter().zip(p2).enumerate() {
        let pc = pose.rotation * *x + pose.translation;
        if pc.z.is_nan() || pc.z.abs() <= 1e-12 {
            return None;
        }
        let e = project(k, pc) - *u;
        let e = match w {
            Some(w) => DVec2::new(w[i][0][0] * e.x + w[i][0][1] * e.y, w[i][1][0] * e.x + w[i][1][1] * e.y),
            None => e,
        };
        cost += e.length_squared();
        res.push(e.x);
        res.push(e.y);
    }
    cost.is_finite().then_some(cost)
}

/// Levenberg–Marquardt on se(3) (unchecked; see [`super::refine`]) minimising `Σ ‖W_k (π(R X_k + t) − x_k)‖²` from `init`
/// (Marquardt's diagonal scaling, λ ×10 on rejection, ÷10 on acceptance). Returns the
/// refined pose and its cost. Never fails: a step that cannot be evaluated is rejected,
/// and if `init` itself cannot be evaluated it is returned with an infinite cost.
pub(crate) fn refine_lm(
    init: &Pose,
    p3: &[DVec3],
    p2: &[DVec2],
    k: &Intrinsics,
    weights: Option<&[[[f64; 2]; 2]]>,
    opts: &LmOptions,
) -> (Pose, f64) {
    let mut pose = *init;
    let mut res = Vec::with_capacity(2 * p3.len());
    let Some(mut cost) = residuals(&pose, p3, p2, k, weights, &mut res) else {
        return (pose, f64::INFINITY);
    };
    let mut lambda = 1e-3;
    let mut trial_res = Vec::with_capacity(res.len());
    let mut it = 0;
    while it < opts.max_iterations {
        // Normal equations J^T J, J^T r.
        let mut jtj = [0.0f64; 36];
        let mut jtr = [0.0f64; 6];
        for (i, x) in p3.iter().enumerate() {
            let pc = pose.rotation * *x + pose.translation;
            let mut j = projection_jacobian(k, pc);
            if let Some(w) = weights {
                let w = w[i];
                let j0 = j[0];
                let j1 = j[1];
                for c in 0..6 {
                    j[0][c] = w[0][0] * j0[c] + w[0][1] * j1[c];
                    j[1][c] = w[1][0] * j0[c] + w[1][1] * j1[c];
                }
            }
            for row in 0..2 {
                let r = res[2 * i + row];
                for a in 0..6 {
                    jtr[a] += j[row][a] * r;
                    for b in 0..6 {
                        jtj[a * 6 + b] += j[row][a] * j[row][b];
                    }
                }
            }
        }
        let gmax = jtr.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if gmax < 1e-300 {
            break;
        }
        let mut accepted = false;
        while it < opts.max_iterations {
            it += 1;
            let mut a = jtj;
            for d in 0..6 {
                a[d * 6 + d] += lambda * jtj[d * 6 + d].max(1e-12);
            }
            let neg: Vec<f64> = jtr.iter().map(|v| -v).collect();
            let Some(step) = linalg::solve(&a, &neg, 6) else {
                lambda *= 10.0;
                continue;
            };
            let step: [f64; 6] = [step[0], step[1], step[2], step[3], step[4], step[5]];
            let cand = apply_increment(&pose, &step);
            let new_cost = residuals(&cand, p3, p2, k, weights, &mut trial_res);
            let snorm = step.iter().map(|v| v * v).sum::<f64>().sqrt();
            let scale = angle_axis_from_rotation(pose.rotation).length() + pose.translation.length();
            match new_cost {
                Some(c) if c <= cost => {
                    let rel = (cost - c) / cost.max(1e-300);
                    pose = cand;
                    cost = c;
                    std::mem::swap(&mut res, &mut trial_res);
                    lambda = (lambda / 10.0).max(1e-12);
                    accepted = true;
                    if rel < opts.ftol || snorm < opts.xtol * (scale + opts.xtol) {
                        return (pose, cost);
                    }
                    break;
                }
                _ => {
                    lambda *= 10.0;
                    if lambda > 1e16 || snorm < opts.xtol * (scale + opts.xtol) {
                        return (pose, cost);
                    }
                }
            }
        }
        if !accepted {
            break;
        }
    }
    (pose, cost)
}

#[cfg(test)]
mod tests {
    use super::*;

    const K: Intrinsics = Intrinsics {
        fx: 800.0,
        fy: 780.0,
        cx: 320.0,
        cy: 240.0,
    };

    #[test]
    fn rodrigues_round_trip() {
        for r in [
            DVec3::new(0.1, -0.2, 0.3),
            DVec3::new(1e-9, 2e-9, -1e-9),
            DVec3::ZERO,
            DVec3::new(0.0, 0.0, std::f64::consts::PI - 1e-9),
            DVec3::new(1.0, 2.0, -2.0).normalize() * 3.1,
            DVec3::new(-1.0, 1.0, 1.0).normalize() * std::f64::consts::PI,
        ] {
            let m = rotation_from_angle_axis(r);
            let back = angle_axis_from_rotation(m);
            let m2 = rotation_from_angle_axis(back);
            assert!(m.abs_diff_eq(m2, 1e-9), "{r:?} -> {back:?}");
            if r.length() < 3.0 {
                assert!((back - r).length() < 1e-9, "{r:?} -> {back:?}");
            }
        }
        // Matches the closed form about z.
        let m = rotation_from_angle_axis(DVec3::new(0.0, 0.0, 0.5));
        assert!((m.col(0).y - 0.5f64.sin()).abs() < 1e-15);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let pose = Pose {
            rotation: rotation_from_angle_axis(DVec3::new(0.2, -0.4, 0.1)),
            translation: DVec3::new(0.1, -0.2, 5.0),
        };
        let x = DVec3::new(0.3, -0.7, 0.4);
        let pc = pose.rotation * x + pose.translation;
        let j = projection_jacobian(&K, pc);
        let h = 1e-6;
        for c in 0..6 {
            let mut d = [0.0; 6];
            d[c] = h;
            let p = apply_increment(&pose, &d);
            d[c] = -h;
            let m = apply_increment(&pose, &d);
            let up = project(&K, p.rotation * x + p.translation);
            let um = project(&K, m.rotation * x + m.translation);
            let fd = (up - um) / (2.0 * h);
            assert!(
                (fd.x - j[0][c]).abs() < 1e-5 * (1.0 + j[0][c].abs()),
                "col {c}: {fd:?} vs {:?}",
                j
            );
            assert!(
                (fd.y - j[1][c]).abs() < 1e-5 * (1.0 + j[1][c].abs()),
                "col {c}: {fd:?} vs {:?}",
                j
            );
        }
    }
}
