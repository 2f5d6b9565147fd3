//! Host pose arithmetic of DenseFusion's evaluation (`tools/eval_linemod.py` with
//! `lib/transformations.py`): quaternion ↔ matrix and the refinement loop around a compiled
//! refiner graph. In f64, as NumPy does it there; the moved cloud in f32, as torch does.

use crate::ModelError;

const NAME: &str = "densefusion";

/// A rigid pose: `rotation` a unit quaternion (w, x, y, z), `translation` in the cloud's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// (w, x, y, z).
    pub rotation: [f64; 4],
    /// (x, y, z).
    pub translation: [f64; 3],
}

/// `transformations.quaternion_matrix`: the rotation of `q` (w, x, y, z) scaled to unit
/// length; the identity for `|q|² < 4ε` (f64 ε), as there.
pub fn quaternion_matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n: f64 = q.iter().map(|v| v * v).sum();
    if n < f64::EPSILON * 4.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let s = (2.0 / n).sqrt();
    let q = q.map(|v| v * s);
    let o = |i: usize, j: usize| q[i] * q[j];
    [
        [1.0 - o(2, 2) - o(3, 3), o(1, 2) - o(3, 0), o(1, 3) + o(2, 0)],
        [o(1, 2) + o(3, 0), 1.0 - o(1, 1) - o(3, 3), o(2, 3) - o(1, 0)],
        [o(1, 3) - o(2, 0), o(2, 3) + o(1, 0), 1.0 - o(1, 1) - o(2, 2)],
    ]
}

/// `transformations.quaternion_from_matrix(M, isprecise=True)` of a rotation matrix:
/// (w, x, y, z), the branch on the trace as there (w may come out negative).
pub fn quaternion_from_matrix(r: [[f64; 3]; 3]) -> [f64; 4] {
    // The 4×4 homogeneous matrix's M[3][3] = 1 enters the trace and the scale.
    let m = |i: usize, j: usize| r[i][j];
    let t = m(0, 0) + m(1, 1) + m(2, 2) + 1.0;
    let (q, t) = if t > 1.0 {
        ([t, m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)], t)
    } else {
        let (mut i, mut j, mut k) = (0, 1, 2);
        if m(1, 1) > m(0, 0) {
            (i, j, k) = (1, 2, 0);
        }
        if m(2, 2) > m(i, i) {
            (i, j, k) = (2, 0, 1);
        }
        let t = m(i, i) - (m(j, j) + m(k, k)) + 1.0;
        let mut v = [0.0; 3];
        v[i] = t;
        v[j] = m(i, j) + m(j, i);
        v[k] = m(k, i) + m(i, k);
        ([m(k, j) - m(j, k), v[0], v[1], v[2]], t)
    };
    let s = 0.5 / t.sqrt();
    q.map(|v| v * s)
}

fn matmul3(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// DenseFusion's refinement loop (`tools/eval_linemod.py`), for B rows at once.
///
/// Each of `iterations`: every row's cloud (the original `points`, not the last moved one, as
/// there) is moved into the current pose's frame, `(p − t) · R`; `run` (the compiled refiner
/// graph, see [`crate::densefusion::build_refiner_graph`]) maps the moved clouds `(B·N·3)` to
/// raw corrections (quaternions `B·4`, translations `B·3`); each correction is normalised and
/// composed on the right, `[R | t] · [R₂ | t₂]`, and the product turned back into a quaternion.
///
/// A zero correction quaternion (PyTorch would divide by zero and give NaN) reads as the
/// identity rotation, as `quaternion_matrix` does.
///
/// # Errors
/// `run`'s errors, and [`ModelError::Input`] (through `E: From<ModelError>`) when `points` is
/// not B clouds of N ≥ 1 points or `run` returns other than B quaternions and translations.
pub fn refine_poses<E: From<ModelError>>(
    points: &[f32],
    poses: &mut [Pose],
    iterations: usize,
    mut run: impl FnMut(&[f32]) -> Result<(Vec<f32>, Vec<f32>), E>,
) -> Result<(), E> {
    let b = poses.len();
    let n = if b == 0 { 0 } else { points.len() / (3 * b) };
    if b == 0 || n == 0 || points.len() != 3 * b * n {
        let found = format!("{} values for {b} poses", points.len());
        return Err(ModelError::input(NAME, "points", "(B ≥ 1, N ≥ 1, 3) for B poses", found).into());
    }
    let mut moved = vec![0f32; points.len()];
    for _ in 0..iterations {
        for (row, pose) in poses.iter().enumerate() {
            let r = quaternion_matrix(pose.rotation).map(|row| row.map(|v| v as f32));
            let t = pose.translation.map(|v| v as f32);
            for i in row * n..(row + 1) * n {
                let d = [0, 1, 2].map(|c| points[3 * i + c] - t[c]);
                for j in 0..3 {
                    moved[3 * i + j] = d[0] * r[0][j] + d[1] * r[1][j] + d[2] * r[2][j];
                }
            }
        }
        let (q, t2) = run(&moved)?;
        if q.len() != 4 * b || t2.len() != 3 * b {
            let found = format!("{} and {} values", q.len(), t2.len());
            let expected = format!("{} quaternion and {} translation values", 4 * b, 3 * b);
            return Err(ModelError::input(NAME, "refiner output", expected, found).into());
        }
        for (row, pose) in poses.iter_mut().enumerate() {
            let q2: [f32; 4] = std::array::from_fn(|c| q[4 * row + c]);
            // Normalised in f32 first, as torch does, then to f64 for the matrix.
            let norm = q2.iter().map(|v| v * v).sum::<f32>().sqrt();
            let r2 = quaternion_matrix(
                q2.map(|v| (v / norm) as f64)
                    .map(|v| if v.is_finite() { v } else { 0.0 }),
            );
            let r = quaternion_matrix(pose.rotation);
            let t2: [f64; 3] = std::array::from_fn(|c| t2[3 * row + c] as f64);
            let rr = matmul3(r, r2);
            let tt: [f64; 3] =
                std::array::from_fn(|i| (0..3).map(|k| r[i][k] * t2[k]).sum::<f64>() + pose.translation[i]);
            *pose = Pose {
                rotation: quaternion_from_matrix(rr),
                translation: tt,
            };
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_round_trips_through_every_branch() {
        // Trace branch, and the three diagonal branches (rotations by ~180° about x, y, z).
        for q in [
            [0.9, 0.1, -0.2, 0.3],
            [0.05, 0.99, 0.1, -0.05],
            [0.05, 0.1, 0.99, 0.05],
            [0.02, -0.1, 0.05, 0.99],
        ] {
            let n = (q.iter().map(|v: &f64| v * v).sum::<f64>()).sqrt();
            let q = q.map(|v| v / n);
            let back = quaternion_from_matrix(quaternion_matrix(q));
            let sign = if back[0] * q[0] < 0.0 { -1.0 } else { 1.0 };
            for c in 0..4 {
                assert!((back[c] * sign - q[c]).abs() < 1e-12, "{q:?} → {back:?}");
            }
        }
        assert_eq!(quaternion_matrix([0.0; 4])[1], [0.0, 1.0, 0.0]);
    }

    #[test]
    fn refinement_checks_its_shapes_and_reads_a_zero_correction_as_identity() {
        let start = Pose {
            rotation: [0.9f64, 0.1, -0.2, 0.3].map(|v| v / 0.95f64.sqrt()),
            translation: [0.1, -0.2, 0.7],
        };
        let mut poses = [start];
        let points = [0.0f32; 6];
        let zero = |_: &[f32]| Ok::<_, ModelError>((vec![0.0; 4], vec![0.0; 3]));
        refine_poses(&points, &mut poses, 2, zero).unwrap();
        for c in 0..4 {
            assert!((poses[0].rotation[c] - start.rotation[c]).abs() < 1e-12);
        }
        assert_eq!(poses[0].translation, start.translation);
        let err = refine_poses(&points[..5], &mut poses, 1, zero).unwrap_err();
        assert!(
            matches!(&err, ModelError::Input { name, .. } if name == "points"),
            "{err}"
        );
        let short = |_: &[f32]| Ok::<_, ModelError>((vec![1.0; 3], vec![0.0; 3]));
        let err = refine_poses(&points, &mut poses, 1, short).unwrap_err();
        assert!(
            matches!(&err, ModelError::Input { name, .. } if name == "refiner output"),
            "{err}"
        );
    }
}
