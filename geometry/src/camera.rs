//! Cameras on the CPU in f64: pinhole projection with OpenCV's distortion model, rigid
//! transforms (LiDAR → camera extrinsics as a 4×4), and calibration from 3-D–3-D
//! correspondences (Kabsch: rotation + translation; Umeyama: with scale).
//!
//! # Conventions
//!
//! * Camera frame as OpenCV: x right, y down, z forward (the optical axis). A point projects
//!   only when `z > 0`; a point at `z <= 0` is **behind the camera** and
//!   [`PinholeCamera::project`] / [`PinholeCamera::project_points`] return
//!   [`CameraError::BehindCamera`] naming the first such point, its depth and how many there
//!   are. [`PinholeCamera::project_points_visible`] instead gives `None` for those points
//!   (what a LiDAR-to-image overlay wants). OpenCV's `projectPoints` divides by any non-zero z
//!   and so mirrors points behind the camera into the image; we refuse them.
//! * Distortion is OpenCV's 5-coefficient model `(k1, k2, p1, p2, k3)`: with `x = X/Z`,
//!   `y = Y/Z`, `r² = x² + y²`, `x'' = x(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)`,
//!   `y'' = y(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y`, `u = fx x'' + cx`,
//!   `v = fy y'' + cy`. No skew.
//! * A [`RigidTransform`] maps points of a source frame into a target frame,
//!   `p_target = R p_source + t`; the 4×4 form is `[[R, t], [0, 0, 0, 1]]`. Rotations as
//!   `cv2.Rodrigues` vectors come in through [`RigidTransform::from_rodrigues`].
//! * [`kabsch`] and [`umeyama`] find the transform taking `src` onto `dst` in least squares
//!   (Umeyama 1991, with the reflection fix `S = diag(1, 1, sign(det U · det V))`), using a
//!   one-sided Jacobi SVD of the 3×3 cross-covariance. At least 3 points, not all on a line.

use glam::{DMat3, DMat4, DVec2, DVec3, DVec4};

/// What was wrong with a camera function's input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// fx or fy zero, negative or non-finite.
    #[error("focal length {what}: expected finite and > 0, found {found}")]
    Focal { what: &'static str, found: f64 },
    /// A point, coefficient or matrix entry was NaN or infinite.
    #[error("{what}[{index}]: expected finite values, found {found}")]
    NonFinite {
        what: &'static str,
        index: usize,
        found: String,
    },
    /// A point at z <= 0 in the camera frame (the first one; `count` of them in all).
    #[error("point {index} is behind the camera (z = {z}; {count} point(s) with z <= 0)")]
    BehindCamera { index: usize, z: f64, count: usize },
    /// Fewer points than the method needs.
    #[error("{what}: expected at least {expected} points, found {found}")]
    TooFewPoints {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// Two lists that must pair up have different lengths.
    #[error("{what}: expected {expected} points (as many as the first list), found {found}")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// The correspondences do not determine a transform (coincident or collinear points).
    #[error("{what} is degenerate: expected {expected}, found {found}")]
    Degenerate {
        what: &'static str,
        expected: &'static str,
        found: String,
    },
    /// A matrix that should be rigid (or an intrinsic matrix with skew) is not.
    #[error("{what}: expected {expected}, found {found}")]
    Invalid {
        what: &'static str,
        expected: &'static str,
        found: String,
    },
}

fn check_vec3(what: &'static str, pts: &[DVec3]) -> Result<(), CameraError> {
    for (index, p) in pts.iter().enumerate() {
        if !p.is_finite() {
            return Err(CameraError::NonFinite {
                what,
                index,
                found: format!("{p:?}"),
            });
        }
    }
    Ok(())
}

/// OpenCV's `(k1, k2, p1, p2, k3)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl Distortion {
    /// From OpenCV's coefficient vector order `[k1, k2, p1, p2, k3]`.
    pub fn from_opencv(c: [f64; 5]) -> Self {
        Distortion {
            k1: c[0],
            k2: c[1],
            p1: c[2],
            p2: c[3],
            k3: c[4],
        }
    }

    pub fn to_opencv(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Distorts normalised image coordinates `(X/Z, Y/Z)`.
    pub fn apply(&self, p: DVec2) -> DVec2 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let a1 = 2.0 * x * y;
        DVec2::new(
            x * radial + self.p1 * a1 + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + self.p2 * a1,
        )
    }
}

/// A pinhole camera with OpenCV's distortion (all zero: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

impl PinholeCamera {
    /// Checks fx, fy finite and > 0 and cx, cy finite; no distortion.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Self, CameraError> {
        for (what, f) in [("fx", fx), ("fy", fy)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(CameraError::Focal { what, found: f });
            }
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "principal point",
                index: 0,
                found: format!("({cx}, {cy})"),
            });
        }
        Ok(PinholeCamera {
            fx,
            fy,
            cx,
            cy,
            distortion: Distortion::default(),
        })
    }

    /// The same camera with OpenCV's distortion coefficients (checked finite).
    pub fn with_distortion(mut self, d: Distortion) -> Result<Self, CameraError> {
        let c = d.to_opencv();
        if let Some(index) = c.iter().position(|v| !v.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "distortion (k1, k2, p1, p2, k3)",
                index,
                found: c[index].to_string(),
            });
        }
        self.distortion = d;
        Ok(self)
    }

    /// From OpenCV's camera matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` (glam: column-major).
    pub fn from_matrix(k: DMat3) -> Result<Self, CameraError> {
        let r = k.transpose(); // rows
        if !k.is_finite() {
            return Err(CameraError::NonFinite {
                what: "camera matrix",
                index: 0,
                found: format!("{k:?}"),
            });
        }
        if r.x_axis.y != 0.0 || r.y_axis.x != 0.0 || r.z_axis != DVec3::Z {
            return Err(CameraError::Invalid {
                what: "camera matrix",
                expected: "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)",
                found: format!("rows {:?}", r.to_cols_array_2d()),
            });
        }
        Self::new(r.x_axis.x, r.y_axis.y, r.x_axis.z, r.y_axis.z)
    }

    /// OpenCV's camera matrix K.
    pub fn matrix(&self) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.fx, 0.0, 0.0),
            DVec3::new(0.0, self.fy, 0.0),
            DVec3::new(self.cx, self.cy, 1.0),
        )
    }

    /// Projects one point given in the camera frame (see the module's rule for z <= 0).
    pub fn project(&self, p: DVec3) -> Result<DVec2, CameraError> {
        check_vec3("project point", std::slice::from_ref(&p))?;
        self.project_one(p, 0)?.ok_or(CameraError::BehindCamera {
            index: 0,
            z: p.z,
            count: 1,
        })
    }

    fn project_one(&self, p: DVec3, index: usize) -> Result<Option<DVec2>, CameraError> {
        if p.z <= 0.0 {
            return Ok(None);
        }
        let d = self.distortion.apply(DVec2::new(p.x / p.z, p.y / p.z));
        let uv = DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy);
        if !uv.is_finite() {
            return Err(CameraError::NonFinite {
                what: "projected point",
                index,
                found: format!("{uv:?} from {p:?}"),
            });
        }
        Ok(Some(uv))
    }

    /// `cv2.projectPoints`: `points` in a source frame (e.g. LiDAR), `pose` source → camera.
    /// Any point behind the camera is an error naming the first and the count.
    pub fn project_points(&self, points: &[DVec3], pose: &RigidTransform) -> Result<Vec<DVec2>, CameraError> {
        let vis = self.project_points_visible(points, pose)?;
        if let Some(index) = vis.iter().position(Option::is_none) {
            let z = pose.apply(points[index]).z;
            let count = vis.iter().filter(|v| v.is_none()).count();
            return Err(CameraError::BehindCamera { index, z, count });
        }
        Ok(vis.into_iter().flatten().collect())
    }

    /// As [`Self::project_points`] with `None` for the points behind the camera.
    pub fn project_points_visible(
        &self,
        points: &[DVec3],
        pose: &RigidTransform,
    ) -> Result<Vec<Option<DVec2>>, CameraError> {
        check_vec3("project_points points", points)?;
        points
            .iter()
            .enumerate()
            .map(|(i, &p)| self.project_one(pose.apply(p), i))
            .collect()
    }
}

/// `p_target = rotation · p_source + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl Default for RigidTransform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// Orthonormality and last-row tolerance of [`RigidTransform::from_mat4`].
pub const RIGID_TOL: f64 = 1e-6;

impl RigidTransform {
    pub const IDENTITY: Self = RigidTransform {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// From a rotation (checked orthonormal with det +1 within [`RIGID_TOL`]) and a translation.
    pub fn new(rotation: DMat3, translation: DVec3) -> Result<Self, CameraError> {
        if !(rotation.is_finite() && translation.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "rigid transform",
                index: 0,
                found: format!("{rotation:?}, {translation:?}"),
            });
        }
        let e = (rotation.transpose() * rotation - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0f64, |m, v| m.max(v.abs()));
        let det = rotation.determinant();
        if e > RIGID_TOL || (det - 1.0).abs() > RIGID_TOL {
            return Err(CameraError::Invalid {
                what: "rotation",
                expected: "orthonormal with determinant +1",
                found: format!("|RᵀR − I|max = {e:e}, det = {det}"),
            });
        }
        Ok(RigidTransform { rotation, translation })
    }

    /// From a `cv2.Rodrigues` rotation vector (axis × angle in radians) and a translation.
    pub fn from_rodrigues(rvec: DVec3, tvec: DVec3) -> Result<Self, CameraError> {
        if !(rvec.is_finite() && tvec.is_finite()) {
            return Err(CameraError::NonFinite {
                what: "rodrigues (rvec, tvec)",
                index: 0,
                found: format!("{rvec:?}, {tvec:?}"),
            });
        }
        let angle = rvec.length();
        let rotation = if angle > 0.0 {
            DMat3::from_axis_angle(rvec / angle, angle)
        } else {
            DMat3::IDENTITY
        };
        Ok(RigidTransform {
            rotation,
            translation: tvec,
        })
    }

    /// From the 4×4 `[[R, t], [0, 0, 0, 1]]` (glam: column-major; see [`Self::from_rows`]).
    pub fn from_mat4(m: DMat4) -> Result<Self, CameraError> {
        if !m.is_finite() {
            return Err(CameraError::NonFinite {
                what: "4x4 transform",
                index: 0,
                found: format!("{m:?}"),
            });
        }
        let last = m.row(3);
        if (last - DVec4::W).abs().max_element() > RIGID_TOL {
            return Err(CameraError::Invalid {
                what: "4x4 transform last row",
                expected: "[0, 0, 0, 1]",
                found: format!("{last:?}"),
            });
        }
        let r = DMat3::from_cols(m.x_axis.truncate(), m.y_axis.truncate(), m.z_axis.truncate());
        Self::new(r, m.w_axis.truncate())
    }

    /// From a row-major 4×4 as written in calibration files and NumPy.
    pub fn from_rows(rows: [[f64; 4]; 4]) -> Result<Self, CameraError> {
        Self::from_mat4(DMat4::from_cols_array_2d(&rows).transpose())
    }

    pub fn to_mat4(&self) -> DMat4 {
        DMat4::from_cols(
            self.rotation.x_axis.extend(0.0),
            self.rotation.y_axis.extend(0.0),
            self.rotation.z_axis.extend(0.0),
            self.translation.extend(1.0),
        )
    }

    /// Row-major 4×4.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        self.to_mat4().transpose().to_cols_array_2d()
    }

    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    pub fn apply_all(&self, pts: &[DVec3]) -> Vec<DVec3> {
        pts.iter().map(|&p| self.apply(p)).collect()
    }

    /// `(R, t)⁻¹ = (Rᵀ, −Rᵀ t)`.
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        RigidTransform {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// `self ∘ first`: applies `first`, then `self`.
    pub fn compose(&self, first: &RigidTransform) -> Self {
        RigidTransform {
            rotation: self.rotation * first.rotation,
            translation: self.rotation * first.translation + self.translation,
        }
    }
}

/// `dst ≈ scale · rotation · src + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: DMat3,
    pub translation: DVec3,
}

impl Similarity {
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }

    /// The rigid part (scale dropped).
    pub fn rigid(&self) -> RigidTransform {
        RigidTransform {
            rotation: self.rotation,
            translation: self.translation,
        }
    }
}

/// `a = U · diag(s) · Vᵀ` with U, V orthogonal and `s` descending ≥ 0 (one-sided Jacobi).
pub fn svd3(a: DMat3) -> (DMat3, DVec3, DMat3) {
    let mut b = [a.x_axis, a.y_axis, a.z_axis];
    let mut v = [DVec3::X, DVec3::Y, DVec3::Z];
    for _sweep in 0..60 {
        let mut rotated = false;
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            let alpha = b[p].length_squared();
            let beta = b[q].length_squared();
            let gamma = b[p].dot(b[q]);
            if gamma == 0.0 || gamma.abs() <= 1e-16 * (alpha * beta).sqrt() {
                continue;
            }
            rotated = true;
            let zeta = (beta - alpha) / (2.0 * gamma);
            let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
            let c = 1.0 / (1.0 + t * t).sqrt();
            let s = c * t;
            let (bp, bq) = (b[p], b[q]);
            b[p] = c * bp - s * bq;
            b[q] = s * bp + c * bq;
            let (vp, vq) = (v[p], v[q]);
            v[p] = c * vp - s * vq;
            v[q] = s * vp + c * vq;
        }
        if !rotated {
            break;
        }
    }
    let mut idx = [0usize, 1, 2];
    let norms = [b[0].length(), b[1].length(), b[2].length()];
    idx.sort_by(|&i, &j| norms[j].total_cmp(&norms[i]));
    let s = DVec3::new(norms[idx[0]], norms[idx[1]], norms[idx[2]]);
    let unit = |k: usize| if norms[k] > 0.0 { b[k] / norms[k] } else { DVec3::ZERO };
    let mut u = [unit(idx[0]), unit(idx[1]), unit(idx[2])];
    let tiny = 1e-14 * s.x.max(f64::MIN_POSITIVE);
    if s.x == 0.0 {
        u = [DVec3::X, DVec3::Y, DVec3::Z];
    } else {
        if s.y <= tiny {
            u[1] = u[0].any_orthonormal_vector();
        }
        if s.z <= tiny {
            u[2] = u[0].cross(u[1]);
        }
    }
    let vm = DMat3::from_cols(v[idx[0]], v[idx[1]], v[idx[2]]);
    (DMat3::from_cols(u[0], u[1], u[2]), s, vm)
}

fn check_pairs(what: &'static str, src: &[DVec3], dst: &[DVec3]) -> Result<(), CameraError> {
    if src.len() != dst.len() {
        return Err(CameraError::LengthMismatch {
            what,
            expected: src.len(),
            found: dst.len(),
        });
    }
    if src.len() < 3 {
        return Err(CameraError::TooFewPoints {
            what,
            expected: 3,
            found: src.len(),
        });
    }
    check_vec3("src points", src)?;
    check_vec3("dst points", dst)
}

/// Umeyama's core: (scale, R, t, σ²_src) — `with_scale = false` is Kabsch.
fn align(
    what: &'static str,
    src: &[DVec3],
    dst: &[DVec3],
    with_scale: bool,
) -> Result<(f64, DMat3, DVec3), CameraError> {
    check_pairs(what, src, dst)?;
    let n = src.len() as f64;
    let mx = src.iter().fold(DVec3::ZERO, |a, &p| a + p) / n;
    let my = dst.iter().fold(DVec3::ZERO, |a, &p| a + p) / n;
    let mut cov = DMat3::ZERO; // (1/n) Σ (y − μy)(x − μx)ᵀ
    let mut var_x = 0.0;
    for (&x, &y) in src.iter().zip(dst) {
        let (dx, dy) = (x - mx, y - my);
        cov += DMat3::from_cols(dy * dx.x, dy * dx.y, dy * dx.z);
        var_x += dx.length_squared();
    }
    cov *= 1.0 / n;
    var_x /= n;
    if !cov.is_finite() || !var_x.is_finite() {
        return Err(CameraError::NonFinite {
            what: "cross-covariance (coordinates too large)",
            index: 0,
            found: format!("{cov:?}"),
        });
    }
    let (u, s, v) = svd3(cov);
    if s.x <= 0.0 || s.y <= 1e-12 * s.x {
        return Err(CameraError::Degenerate {
            what,
            expected: "a cross-covariance of rank >= 2 (3 points not on one line, in both sets)",
            found: format!("singular values {:e}, {:e}, {:e}", s.x, s.y, s.z),
        });
    }
    let d = if u.determinant() * v.determinant() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let sdiag = DMat3::from_diagonal(DVec3::new(1.0, 1.0, d));
    let r = u * sdiag * v.transpose();
    let scale = if with_scale {
        if var_x <= 0.0 {
            return Err(CameraError::Degenerate {
                what,
                expected: "src points with spread",
                found: "all coincident".into(),
            });
        }
        (s.x + s.y + d * s.z) / var_x
    } else {
        1.0
    };
    let t = my - scale * (r * mx);
    Ok((scale, r, t))
}

/// Kabsch: the rotation and translation minimising `Σ |R src_i + t − dst_i|²`.
pub fn kabsch(src: &[DVec3], dst: &[DVec3]) -> Result<RigidTransform, CameraError> {
    let (_, rotation, translation) = align("kabsch", src, dst, false)?;
    Ok(RigidTransform { rotation, translation })
}

/// Umeyama (1991): scale, rotation and translation minimising `Σ |c R src_i + t − dst_i|²`.
pub fn umeyama(src: &[DVec3], dst: &[DVec3]) -> Result<Similarity, CameraError> {
    let (scale, rotation, translation) = align("umeyama", src, dst, true)?;
    Ok(Similarity {
        scale,
        rotation,
        translation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close3(a: DMat3, b: DMat3, tol: f64) -> bool {
        (a - b).to_cols_array().iter().all(|v| v.abs() <= tol)
    }

    #[test]
    fn svd3_reconstructs_including_rank_deficient() {
        let mats = [
            DMat3::from_cols_array(&[1., 2., 3., 4., 5., 6., 7., 8., 10.]),
            DMat3::from_cols_array(&[1., 2., 3., 2., 4., 6., 0., 1., 0.]), // rank 2
            DMat3::from_cols_array(&[1., 2., 3., 2., 4., 6., 3., 6., 9.]), // rank 1
            DMat3::IDENTITY,
            DMat3::ZERO,
        ];
        for a in mats {
            let (u, s, v) = svd3(a);
            assert!(close3(u * DMat3::from_diagonal(s) * v.transpose(), a, 1e-12), "{a:?}");
            assert!(close3(u.transpose() * u, DMat3::IDENTITY, 1e-12));
            assert!(close3(v.transpose() * v, DMat3::IDENTITY, 1e-12));
            assert!(s.x >= s.y && s.y >= s.z && s.z >= 0.0);
        }
    }

    #[test]
    fn projection_without_and_with_distortion() {
        let cam = PinholeCamera::new(500.0, 400.0, 320.0, 240.0).unwrap();
        let uv = cam.project(DVec3::new(0.2, -0.1, 2.0)).unwrap();
        assert!((uv - DVec2::new(370.0, 220.0)).length() < 1e-12);
        let d = Distortion {
            k1: 0.1,
            ..Default::default()
        };
        let cam = cam.with_distortion(d).unwrap();
        let uv = cam.project(DVec3::new(0.2, 0.0, 1.0)).unwrap();
        assert!((uv.x - (320.0 + 500.0 * 0.2 * (1.0 + 0.1 * 0.04))).abs() < 1e-12);
    }

    #[test]
    fn camera_errors() {
        assert!(matches!(
            PinholeCamera::new(0.0, 1.0, 0.0, 0.0),
            Err(CameraError::Focal { what: "fx", .. })
        ));
        assert!(matches!(
            PinholeCamera::new(1.0, -1.0, 0.0, 0.0),
            Err(CameraError::Focal { what: "fy", .. })
        ));
        assert!(matches!(
            PinholeCamera::new(f64::NAN, 1.0, 0.0, 0.0),
            Err(CameraError::Focal { .. })
        ));
        let cam = PinholeCamera::new(1.0, 1.0, 0.0, 0.0).unwrap();
        assert!(matches!(
            cam.project(DVec3::new(0., 0., -1.)),
            Err(CameraError::BehindCamera { .. })
        ));
        assert!(matches!(
            cam.project(DVec3::new(f64::NAN, 0., 1.)),
            Err(CameraError::NonFinite { .. })
        ));
        let pts = [DVec3::new(0., 0., 1.), DVec3::new(0., 0., 0.), DVec3::new(0., 0., -2.)];
        let e = cam.project_points(&pts, &RigidTransform::IDENTITY).unwrap_err();
        assert_eq!(
            e,
            CameraError::BehindCamera {
                index: 1,
                z: 0.0,
                count: 2
            }
        );
        let vis = cam.project_points_visible(&pts, &RigidTransform::IDENTITY).unwrap();
        assert_eq!(vis, vec![Some(DVec2::ZERO), None, None]);
        let k = DMat3::from_cols_array_2d(&[[1., 0., 0.], [0.5, 1., 0.], [0., 0., 1.]]);
        assert!(matches!(
            PinholeCamera::from_matrix(k),
            Err(CameraError::Invalid { .. })
        ));
    }

    #[test]
    fn rigid_roundtrip_and_validation() {
        let t = RigidTransform::from_rodrigues(DVec3::new(0.3, -0.2, 0.5), DVec3::new(1., 2., 3.)).unwrap();
        let p = DVec3::new(-0.5, 4.0, 2.0);
        assert!((t.inverse().apply(t.apply(p)) - p).length() < 1e-12);
        let back = RigidTransform::from_rows(t.to_rows()).unwrap();
        assert!(close3(back.rotation, t.rotation, 0.0) && back.translation == t.translation);
        let c = t.compose(&t.inverse());
        assert!(close3(c.rotation, DMat3::IDENTITY, 1e-12) && c.translation.length() < 1e-12);
        let mut rows = t.to_rows();
        rows[3][0] = 0.5;
        assert!(RigidTransform::from_rows(rows).is_err());
        let mirror = DMat3::from_diagonal(DVec3::new(1., 1., -1.));
        assert!(RigidTransform::new(mirror, DVec3::ZERO).is_err());
    }

    #[test]
    fn kabsch_umeyama_exact_and_errors() {
        let truth = RigidTransform::from_rodrigues(DVec3::new(-1.0, 0.4, 2.0), DVec3::new(0.5, -1., 3.)).unwrap();
        let src = [
            DVec3::new(0., 0., 0.),
            DVec3::new(1., 0., 0.),
            DVec3::new(0., 2., 0.),
            DVec3::new(0.3, 0.1, 1.),
        ];
        let dst: Vec<DVec3> = src
            .iter()
            .map(|&p| 2.5 * truth.rotation * p + truth.translation)
            .collect();
        let s = umeyama(&src, &dst).unwrap();
        assert!((s.scale - 2.5).abs() < 1e-12);
        assert!(close3(s.rotation, truth.rotation, 1e-12));
        assert!((s.translation - truth.translation).length() < 1e-12);
        let dst: Vec<DVec3> = truth.apply_all(&src);
        let k = kabsch(&src[..3], &dst[..3]).unwrap(); // coplanar: rank 2 is enough
        assert!(close3(k.rotation, truth.rotation, 1e-12));
        assert!(matches!(
            kabsch(&src[..2], &dst[..2]),
            Err(CameraError::TooFewPoints { .. })
        ));
        assert!(matches!(
            kabsch(&src, &dst[..3]),
            Err(CameraError::LengthMismatch { .. })
        ));
        let line = [DVec3::ZERO, DVec3::X, 2.0 * DVec3::X];
        assert!(matches!(kabsch(&line, &line), Err(CameraError::Degenerate { .. })));
        let same = [DVec3::ONE; 4];
        assert!(matches!(umeyama(&same, &same), Err(CameraError::Degenerate { .. })));
        let mut bad = src;
        bad[2].y = f64::INFINITY;
        assert!(matches!(umeyama(&bad, &dst), Err(CameraError::NonFinite { .. })));
        let huge: Vec<DVec3> = src.iter().map(|&p| p * 1e300).collect();
        assert!(matches!(umeyama(&huge, &huge), Err(CameraError::NonFinite { .. })));
    }
}
