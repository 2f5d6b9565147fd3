//! posefuse-geometry's quaternion module against tools/ref/gen_quaternion.py (SciPy's Rotation
//! and MapNet's numpy `qlog` / `qexp`, float64): 64 seeded rotations, half given on the w < 0
//! hemisphere, the identity, a 180° turn, 1e-6 and 1e-9 rad rotations and an unnormalised
//! quaternion. The log within 1e-12 of SciPy's rotation vector / 2 and of MapNet's `qlog` (away
//! from the identity, where its `arccos` cancels and atan2 does not), exp ∘ log and the rotation
//! matrix within 1e-12, the angle between consecutive rotations within 1e-9°. No GPU.

use glam::{DMat3, DQuat, DVec3};
use posefuse::geometry::quaternion::{exp_quaternion, log_quaternion, pose_errors, rotation_error_deg};
use safetensors::SafeTensors;

fn tensor(st: &SafeTensors, key: &str) -> Vec<f64> {
    let t = st.tensor(key).unwrap_or_else(|e| panic!("{key}: {e}"));
    t.data()
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

#[test]
fn quaternion_maps_match_scipy_and_mapnet() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/quaternion.safetensors");
    let bytes =
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (run tools/ref/gen_quaternion.py)", path.display()));
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let quats: Vec<DQuat> = tensor(&st, "quat_xyzw")
        .chunks(4)
        .map(|q| DQuat::from_xyzw(q[0], q[1], q[2], q[3]))
        .collect();
    let logs = tensor(&st, "log");
    let half_rotvec = tensor(&st, "half_rotvec");
    let exps = tensor(&st, "exp_wxyz");
    let mats = tensor(&st, "matrix");
    let angles = tensor(&st, "pair_angle_deg");
    assert_eq!(quats.len(), 69);
    let mut worst_log = 0f64;
    for (i, &q) in quats.iter().enumerate() {
        let w = log_quaternion(q).unwrap();
        let exact = DVec3::new(half_rotvec[3 * i], half_rotvec[3 * i + 1], half_rotvec[3 * i + 2]);
        let mapnet = DVec3::new(logs[3 * i], logs[3 * i + 1], logs[3 * i + 2]);
        let err = (w - exact).length();
        assert!(err <= 1e-12, "log {i}: {w} vs SciPy's {exact}");
        // MapNet's arccos form agrees except near the identity, where it cancels (at 1e-6 rad
        // it is 4e-5 relative off).
        if exact.length() > 1e-4 {
            assert!((w - mapnet).length() <= 1e-12, "log {i}: {w} vs MapNet's {mapnet}");
        }
        worst_log = worst_log.max(err);
        let e = exp_quaternion(w).unwrap();
        let want_e = DQuat::from_xyzw(exps[4 * i + 1], exps[4 * i + 2], exps[4 * i + 3], exps[4 * i]);
        assert!(e.abs_diff_eq(want_e, 1e-12), "exp {i}: {e} vs {want_e}");
        assert!(e.w >= 0.0, "exp {i} on the w ≥ 0 hemisphere");
        let m = DMat3::from_quat(e);
        let want_m = DMat3::from_cols_array(&[
            mats[9 * i],
            mats[9 * i + 3],
            mats[9 * i + 6],
            mats[9 * i + 1],
            mats[9 * i + 4],
            mats[9 * i + 7],
            mats[9 * i + 2],
            mats[9 * i + 5],
            mats[9 * i + 8],
        ]);
        assert!(m.abs_diff_eq(want_m, 1e-12), "matrix {i}");
    }
    let mut worst_angle = 0f64;
    for i in 0..quats.len() - 1 {
        let a = rotation_error_deg(quats[i], quats[i + 1]).unwrap();
        let d = (a - angles[i]).abs();
        assert!(d <= 1e-9, "angle {i}: {a} vs {}", angles[i]);
        worst_angle = worst_angle.max(d);
    }
    println!("log max error {worst_log:.2e}, angle max error {worst_angle:.2e}°");
    // The summary the localisation reports: frames i against i + 1.
    let pred: Vec<(DVec3, DQuat)> = quats[..10].iter().map(|&q| (DVec3::ZERO, q)).collect();
    let gt: Vec<(DVec3, DQuat)> = quats[1..11].iter().map(|&q| (DVec3::X, q)).collect();
    let e = pose_errors(&pred, &gt).unwrap();
    let (mean, _) = e.rotation_summary();
    let want = angles[..10].iter().sum::<f64>() / 10.0;
    assert!((mean - want).abs() < 1e-9);
    assert_eq!(e.translation_summary(), (1.0, 1.0));
}
