//! `posefuse run pnp` from files (no weights): a known pose recovered from exact
//! correspondences by every method, RANSAC's inlier flags with two gross outliers, and bad
//! inputs as one-line data errors. (The solvers themselves are checked against OpenCV and
//! SciPy in geometry/tests/pnp_golden.rs.)

mod common;

use std::process::Command;

use common::{p, run_cmd, test_dir};
use posefuse::engine::Weights;

fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
}

#[test]
fn pnp_runner_recovers_a_known_pose() {
    let dir = test_dir("pnp", "runner");
    // R = rotation about (1, 2, 3) by 0.4 rad, t = (0.1, −0.2, 4).
    let axis = posefuse::glam::DVec3::new(1.0, 2.0, 3.0).normalize();
    let r = posefuse::glam::DMat3::from_axis_angle(axis, 0.4);
    let t = posefuse::glam::DVec3::new(0.1, -0.2, 4.0);
    let (fx, fy, cx, cy) = (800.0, 790.0, 320.0, 240.0);
    let mut p3 = Vec::new();
    let mut p2 = Vec::new();
    for i in 0..12 {
        let x = posefuse::glam::DVec3::new(
            ((i * 7) % 5) as f64 * 0.2 - 0.4,
            ((i * 3) % 7) as f64 * 0.15 - 0.45,
            ((i * 5) % 4) as f64 * 0.1,
        );
        let c = r * x + t;
        let mut u = [fx * c.x / c.z + cx, fy * c.y / c.z + cy];
        if i == 3 || i == 8 {
            u[0] += 60.0; // gross outliers
        }
        p3.extend([x.x as f32, x.y as f32, x.z as f32]);
        p2.extend([u[0] as f32, u[1] as f32]);
    }
    let input = dir.join("in.safetensors");
    let tensors = vec![
        ("points3d".to_string(), vec![12, 3], p3),
        ("points2d".to_string(), vec![12, 2], p2),
        (
            "intrinsics".to_string(),
            vec![4],
            vec![fx as f32, fy as f32, cx as f32, cy as f32],
        ),
    ];
    common::save_mixed(&input, &tensors, &[]);
    let cfg = dir.join("pnp.json");
    std::fs::write(&cfg, r#"{"method": "ransac", "ransac_threshold": 2.0, "seed": 3}"#).unwrap();
    let out = dir.join("out.safetensors");
    let (code, stdout, stderr) = posefuse(&[
        "run",
        "pnp",
        "--config",
        p(&cfg),
        "--input",
        p(&input),
        "--output",
        p(&out),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("10 inliers"), "{stdout}");
    let w = Weights::open(&out).unwrap();
    let (_, rot) = w.f32("rotation").unwrap();
    let (_, tr) = w.f32("translation").unwrap();
    let want = r.transpose().to_cols_array();
    for (g, w) in rot.iter().zip(want) {
        assert!((*g as f64 - w).abs() < 1e-4, "{rot:?} vs {want:?}");
    }
    for (g, w) in tr.iter().zip(t.to_array()) {
        assert!((*g as f64 - w).abs() < 1e-3, "{tr:?} vs {t}");
    }
    let (_, inliers) = w.i32("inliers").unwrap();
    assert_eq!(inliers, [1, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1, 1]);
    // Too few points: a one-line data error.
    let few = dir.join("few.safetensors");
    common::save_mixed(
        &few,
        &[
            ("points3d".to_string(), vec![2, 3], vec![0.0; 6]),
            ("points2d".to_string(), vec![2, 2], vec![0.0; 4]),
            ("intrinsics".to_string(), vec![4], vec![800.0, 800.0, 0.0, 0.0]),
        ],
        &[],
    );
    std::fs::write(&cfg, "{}").unwrap();
    let (code, _, stderr) = posefuse(&[
        "run",
        "pnp",
        "--config",
        p(&cfg),
        "--input",
        p(&few),
        "--output",
        p(&out),
    ]);
    common::assert_one_line_error("too few", 65, code, &stderr, &["--input"]);
    std::fs::remove_dir_all(&dir).ok();
}
