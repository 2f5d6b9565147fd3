//! Camera poses as position + log-quaternion (VIFPE, seed 001 section 3.3, after MapNet) and
//! the localisation errors the seed reports (translation in metres, rotation in degrees from
//! the quaternion angle).
//!
//! Conventions (MapNet's `qlog` / `qexp`, which VIFPE's pose loss follows):
//! - a rotation's quaternion is taken on the hemisphere `w ≥ 0` (q and −q are one rotation);
//! - `log q = atan2(‖v‖, w) · v / ‖v‖` for `q = (w, v)` (MapNet writes `arccos(w) · v / ‖v‖`,
//!   the same for unit q with w ≥ 0; atan2 keeps full precision near the identity), 0 when
//!   `v = 0`: a 3-vector whose norm is half the rotation angle;
//! - `exp w = (cos ‖w‖, sin ‖w‖ · w / ‖w‖)`, the identity for `w = 0`;
//! - the rotation error between two quaternions is `2 · acos(|⟨q₁, q₂⟩|)` in degrees
//!   (PoseNet's and the seed's), computed as `2 · atan2(‖(q₁⁻¹ q₂).v‖, |(q₁⁻¹ q₂).w|)` for
//!   precision at small angles.
//!
//! glam's `DQuat` stores `(x, y, z, w)`; everything here takes and returns glam types.

use glam::{DMat3, DMat4, DQuat, DVec3};

/// Why a quaternion or pose was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum QuaternionError {
    /// A component is NaN or infinite.
    #[error("{what}: a component is not finite")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A quaternion of (near) zero norm has no rotation.
    #[error("{what}: a zero quaternion has no rotation (norm {norm})")]
    Zero {
        /// Which input.
        what: &'static str,
        /// Its norm.
        norm: f64,
    },
    /// Two lists that pair up have different lengths.
    #[error("{what}: expected {expected} entries, found {found}")]
    CountMismatch {
        /// Which list.
        what: &'static str,
        /// The other list's length.
        expected: usize,
        /// This one's.
        found: usize,
    },
}

fn finite_quat(what: &'static str, q: DQuat) -> Result<DQuat, QuaternionError> {
    if !q.is_finite() {
        return Err(QuaternionError::NonFinite { what });
    }
    let norm = q.length();
    if norm < 1e-12 {
        return Err(QuaternionError::Zero { what, norm });
    }
    Ok(q / norm)
}

/// `q` normalised onto the hemisphere `w ≥ 0` (for `w = 0`, the first non-zero of x, y, z
/// positive, so the choice is unique).
///
/// # Errors
/// [`QuaternionError::NonFinite`], [`QuaternionError::Zero`].
pub fn canonical(q: DQuat) -> Result<DQuat, QuaternionError> {
    let q = finite_quat("quaternion", q)?;
    let lead = [q.w, q.x, q.y, q.z].into_iter().find(|v| *v != 0.0).unwrap_or(1.0);
    Ok(if lead < 0.0 { -q } else { q })
}

/// The logarithm of a rotation: `atan2(‖v‖, w) · v / ‖v‖` of `q` on the hemisphere `w ≥ 0`
/// (normalised first); 0 for the identity.
///
/// # Errors
/// [`QuaternionError::NonFinite`], [`QuaternionError::Zero`].
pub fn log_quaternion(q: DQuat) -> Result<DVec3, QuaternionError> {
    let q = finite_quat("quaternion", q)?;
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let n = v.length();
    if n == 0.0 {
        return Ok(DVec3::ZERO);
    }
    Ok(v * (n.atan2(q.w) / n))
}

/// The inverse of [`log_quaternion`]: `(cos ‖w‖, sin ‖w‖ · w / ‖w‖)`, the identity for w = 0.
///
/// # Errors
/// [`QuaternionError::NonFinite`] for a non-finite `w`.
pub fn exp_quaternion(w: DVec3) -> Result<DQuat, QuaternionError> {
    if !w.is_finite() {
        return Err(QuaternionError::NonFinite { what: "log-quaternion" });
    }
    let n = w.length();
    if n == 0.0 {
        return Ok(DQuat::IDENTITY);
    }
    let v = w * (n.sin() / n);
    Ok(DQuat::from_xyzw(v.x, v.y, v.z, n.cos()))
}

/// The angle in degrees of the rotation between `a` and `b` (`2 · acos(|⟨a, b⟩|)`, normalised
/// first): the seed's orientation error.
///
/// # Errors
/// [`QuaternionError::NonFinite`], [`QuaternionError::Zero`].
pub fn rotation_error_deg(a: DQuat, b: DQuat) -> Result<f64, QuaternionError> {
    let a = finite_quat("first quaternion", a)?;
    let b = finite_quat("second quaternion", b)?;
    let d = a.conjugate() * b;
    let v = DVec3::new(d.x, d.y, d.z).length();
    Ok((2.0 * v.atan2(d.w.abs())).to_degrees())
}

/// The 4 × 4 camera-to-world matrix of position `p` and orientation `q` (normalised).
///
/// # Errors
/// [`QuaternionError::NonFinite`], [`QuaternionError::Zero`].
pub fn pose_matrix(p: DVec3, q: DQuat) -> Result<DMat4, QuaternionError> {
    if !p.is_finite() {
        return Err(QuaternionError::NonFinite { what: "position" });
    }
    let q = finite_quat("quaternion", q)?;
    let r = DMat3::from_quat(q);
    Ok(DMat4::from_cols(
        r.x_axis.extend(0.0),
        r.y_axis.extend(0.0),
        r.z_axis.extend(0.0),
        p.extend(1.0),
    ))
}

/// Per-frame localisation errors and their summary (the seed's Tables: mean and median).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseErrors {
    /// ‖p̂ − p‖ per frame, in the positions' unit (metres).
    pub translation: Vec<f64>,
    /// [`rotation_error_deg`] per frame.
    pub rotation_deg: Vec<f64>,
}

impl PoseErrors {
    /// (mean, median) of the translation errors.
    pub fn translation_summary(&self) -> (f64, f64) {
        summary(&self.translation)
    }

    /// (mean, median) of the rotation errors in degrees.
    pub fn rotation_summary(&self) -> (f64, f64) {
        summary(&self.rotation_deg)
    }
}

/// Mean and median (the mean of the middle two for an even count); NaN for none.
fn summary(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let median = if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    };
    (s.iter().sum::<f64>() / n as f64, median)
}

/// The errors of predicted poses against ground truth, frame by frame.
///
/// # Errors
/// [`QuaternionError::CountMismatch`] for lists of different lengths; a non-finite position
/// or an invalid quaternion.
pub fn pose_errors(pred: &[(DVec3, DQuat)], gt: &[(DVec3, DQuat)]) -> Result<PoseErrors, QuaternionError> {
    if pred.len() != gt.len() {
        return Err(QuaternionError::CountMismatch {
            what: "predicted poses",
            expected: gt.len(),
            found: pred.len(),
        });
    }
    let mut out = PoseErrors {
        translation: Vec::with_capacity(pred.len()),
        rotation_deg: Vec::with_capacity(pred.len()),
    };
    for ((p, q), (pg, qg)) in pred.iter().zip(gt) {
        if !p.is_finite() || !pg.is_finite() {
            return Err(QuaternionError::NonFinite { what: "position" });
        }
        out.translation.push(p.distance(*pg));
        out.rotation_deg.push(rotation_error_deg(*q, *qg)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_and_exp_invert_each_other_and_pick_the_hemisphere() {
        let q = DQuat::from_axis_angle(DVec3::new(1.0, -2.0, 0.5).normalize(), 2.5);
        let w = log_quaternion(q).unwrap();
        assert!((w.length() - 1.25).abs() < 1e-12, "half the angle");
        assert!(exp_quaternion(w).unwrap().abs_diff_eq(q, 1e-12));
        assert_eq!(log_quaternion(-q).unwrap(), w, "q and −q: one rotation");
        assert_eq!(log_quaternion(DQuat::IDENTITY).unwrap(), DVec3::ZERO);
        assert_eq!(exp_quaternion(DVec3::ZERO).unwrap(), DQuat::IDENTITY);
        let tiny = DQuat::from_axis_angle(DVec3::X, 1e-9);
        assert!((log_quaternion(tiny).unwrap().x - 5e-10).abs() < 1e-22);
    }

    #[test]
    fn errors_and_bad_input() {
        let a = DQuat::from_axis_angle(DVec3::Z, 0.3);
        let b = DQuat::from_axis_angle(DVec3::Z, 0.5);
        assert!((rotation_error_deg(a, b).unwrap() - 0.2f64.to_degrees()).abs() < 1e-10);
        assert!(rotation_error_deg(a, -a).unwrap().abs() < 1e-10);
        assert!(matches!(
            log_quaternion(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0)),
            Err(QuaternionError::Zero { .. })
        ));
        assert!(matches!(
            exp_quaternion(DVec3::new(f64::NAN, 0.0, 0.0)),
            Err(QuaternionError::NonFinite { .. })
        ));
        let e = pose_errors(&[(DVec3::ZERO, a)], &[(DVec3::X, b), (DVec3::Y, b)]);
        assert!(matches!(
            e,
            Err(QuaternionError::CountMismatch {
                expected: 2,
                found: 1,
                ..
            })
        ));
        let e = pose_errors(&[(DVec3::ZERO, a), (DVec3::ONE, a)], &[(DVec3::X, a), (DVec3::ONE, b)]).unwrap();
        assert_eq!(e.translation, vec![1.0, 0.0]);
        assert_eq!(e.translation_summary(), (0.5, 0.5));
        let m = pose_matrix(DVec3::new(1.0, 2.0, 3.0), a).unwrap();
        assert_eq!(m.w_axis, glam::DVec4::new(1.0, 2.0, 3.0, 1.0));
    }
}
