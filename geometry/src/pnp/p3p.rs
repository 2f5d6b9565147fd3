//! P3P after Grunert (1841) in the form of Haralick et al. (1994): the distances along the
//! three viewing rays from a quartic, every real positive root a candidate pose.

use glam::{DVec2, DVec3};

use super::{linalg, lm, Intrinsics, Pose};

/// Real roots of `c[0] x⁴ + c[1] x³ + c[2] x² + c[3] x + c[4]` (leading coefficient may be
/// small: lower degrees are handled), by Durand–Kerner iteration on the monic polynomial, kept when the imaginary part is small,
/// then polished by Newton steps on the original polynomial.
fn real_quartic_roots(c: [f64; 5]) -> Vec<f64> {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return Vec::new();
    }
    let c: Vec<f64> = c.iter().map(|v| v / scale).collect();
    // Drop vanishing leading coefficients.
    let mut start = 0;
    while start < 4 && c[start].abs() < 1e-14 {
        start += 1;
    }
    let p = &c[start..];
    let deg = p.len() - 1;
    if deg == 0 {
        return Vec::new();
    }
    let monic: Vec<f64> = p.iter().map(|v| v / p[0]).collect();
    type C = (f64, f64);
    let mul = |a: C, b: C| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    let eval = |z: C| {
        monic.iter().fold((0.0, 0.0), |acc, &k| {
            let m = mul(acc, z);
            (m.0 + k, m.1)
        })
    };
    let bound = 1.0 + monic[1..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut z: Vec<C> = (0..deg)
        .map(|i| {
            let a = 0.4 + 2.0 * std::f64::consts::PI * i as f64 / deg as f64;
            (0.5 * bound * a.cos(), 0.5 * bound * a.sin())
        })
        .collect();
    for _ in 0..500 {
        let mut delta = 0.0f64;
        for i in 0..deg {
            let num = eval(z[i]);
            let mut den = (1.0, 0.0);
            for j in 0..deg {
                if i != j {
                    den = mul(den, (z[i].0 - z[j].0, z[i].1 - z[j].1));
                }
            }
            let d2 = den.0 * den.0 + den.1 * den.1;
            if d2 == 0.0 {
                z[i].0 += 1e-8;
                continue;
            }
            let q = (
                (num.0 * den.0 + num.1 * den.1) / d2,
                (num.1 * den.0 - num.0 * den.1) / d2,
            );
            z[i] = (z[i].0 - q.0, z[i].1 - q.1);
            delta = delta.max(q.0.abs() + q.1.abs());
        }
        if delta < 1e-15 * bound {
            break;
        }
    }
    let f = |x: f64| p.iter().fold(0.0, |acc, &k| acc * x + k);
    let df = |x: f64| {
        let n = p.len();
        p[..n - 1]
            .iter()
            .enumerate()
            .fold(0.0, |acc, (i, &k)| acc * x + k * (deg - i) as f64)
    };
    let mut roots = Vec::new();
    for (re, im) in z {
        if im.abs() > 1e-6 * (1.0 + re.abs()) {
            continue;
        }
        let mut x = re;
        for _ in 0..5 {
            let d = df(x);
            if d == 0.0 {
                break;
            }
            let nx = x - f(x) / d;
            if !nx.is_finite() {
                break;
            }
            x = nx;
        }
        roots.push(x);
    }
    roots
}

/// Every pose that projects the three 3-D points exactly onto the three pixels (up to four).
/// Points behind the camera are discarded. Empty when the configuration is degenerate
/// (coincident or collinear points, parallel rays). Inputs are assumed finite and
/// checked (see [`super::p3p`] for the checked entry point).
pub(crate) fn p3p_all(p3: &[DVec3; 3], p2: &[DVec2; 3], k: &Intrinsics) -> Vec<Pose> {
    let ray = |u: DVec2| DVec3::new((u.x - k.cx) / k.fx, (u.y - k.cy) / k.fy, 1.0).normalize();
    let j = [ray(p2[0]), ray(p2[1]), ray(p2[2])];
    let a2 = (p3[1] - p3[2]).length_squared();
    let b2 = (p3[0] - p3[2]).length_squared();
    let c2 = (p3[0] - p3[1]).length_squared();
    if a2 < 1e-24 || b2 < 1e-24 || c2 < 1e-24 {
        return Vec::new();
    }
    let ca = j[1].dot(j[2]);
    let cb = j[0].dot(j[2]);
    let cg = j[0].dot(j[1]);
    let amc = (a2 - c2) / b2;
    let apc = (a2 + c2) / b2;
    let bmc = (b2 - c2) / b2;
    let bma = (b2 - a2) / b2;
    let a4 = (amc - 1.0).powi(2) - 4.0 * c2 / b2 * ca * ca;
    let a3 = 4.0 * (amc * (1.0 - amc) * cb - (1.0 - apc) * ca * cg + 2.0 * c2 / b2 * ca * ca * cb);
    let a2c = 2.0
        * (amc * amc - 1.0 + 2.0 * amc * amc * cb * cb + 2.0 * bmc * ca * ca - 4.0 * apc * ca * cb * cg
            + 2.0 * bma * cg * cg);
    let a1 = 4.0 * (-amc * (1.0 + amc) * cb + 2.0 * a2 / b2 * cg * cg * cb - (1.0 - apc) * ca * cg);
    let a0 = (1.0 + amc).powi(2) - 4.0 * a2 / b2 * cg * cg;
    let mut poses = Vec::new();
    for v in real_quartic_roots([a4, a3, a2c, a1, a0]) {
        if v <= 0.0 {
            continue;
        }
        let den = 2.0 * (cg - v * ca);
        if den.abs() < 1e-14 {
            continue;
        }
        let u = ((-1.0 + amc) * v * v - 2.0 * amc * cb * v + 1.0 + amc) / den;
        if u <= 0.0 {
            continue;
        }
        let d = 1.0 + u * u - 2.0 * u * cg;
        if d <= 0.0 {
            continue;
        }
        let s1 = (c2 / d).sqrt();
        let pc = [j[0] * s1, j[1] * (u * s1), j[2] * (v * s1)];
        if let Some((r, t)) = linalg::absolute_orientation(p3, &pc) {
            let pose = Pose {
                rotation: r,
                translation: t,
            };
            // Keep only exact-enough solutions (reject spurious roots).
            let ok = (0..3).all(|i| {
                let q = pose.rotation * p3[i] + pose.translation;
                q.z > 0.0 && (lm::project(k, q) - p2[i]).length() < 1e-3 * (1.0 + k.fx.abs().max(k.fy.abs()) * 1e-3)
            });
            if ok && !poses.iter().any(|p: &Pose| p.abs_diff_eq(&pose, 1e-9)) {
                poses.push(pose);
            }
        }
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartic_roots() {
        // (x-1)(x-2)(x+3)(x-0.5) = x^4 - 0.5x^3 - 7x^2 + 9.5x - 3
        let mut r = real_quartic_roots([1.0, -0.5, -7.0, 9.5, -3.0]);
        r.sort_by(f64::total_cmp);
        let want = [-3.0, 0.5, 1.0, 2.0];
        assert_eq!(r.len(), 4);
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-10, "{r:?}");
        }
    }

    #[test]
    fn p3p_contains_true_pose() {
        let k = Intrinsics {
            fx: 600.0,
            fy: 610.0,
            cx: 320.0,
            cy: 240.0,
        };
        let truth = Pose {
            rotation: lm::rotation_from_angle_axis(DVec3::new(0.3, -0.2, 0.5)),
            translation: DVec3::new(0.1, 0.2, 6.0),
        };
        let p3 = [
            DVec3::new(0.5, 0.1, -0.3),
            DVec3::new(-0.4, 0.6, 0.2),
            DVec3::new(0.2, -0.7, 0.5),
        ];
        let p2 = p3.map(|x| lm::project(&k, truth.rotation * x + truth.translation));
        let sols = p3p_all(&p3, &p2, &k);
        assert!(!sols.is_empty());
        assert!(sols.iter().any(|s| s.abs_diff_eq(&truth, 1e-8)), "{sols:?}");
    }
}
