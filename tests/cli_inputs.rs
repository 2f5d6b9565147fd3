//! The `posefuse` binary's input checks (issue 10, sections 3 and 4): cloud sizes against the
//! file, point caps, keypoint JSON, extrinsics, duplicate JSON keys, non-finite joints, boxes
//! outside the frame, results beyond f32: each one line with its exit code.

mod cli_support;
mod common;

use std::process::Command;

use posefuse::engine::weights::seeded_tensor;

use cli_support::*;
use common::{assert_one_line_error, assert_one_line_usage_error, exit, p, run_cmd, test_dir};

/// Sizes a cloud file claims are checked against the bytes present before allocating: a PLY
/// header claiming 10^12 vertices (binary and ASCII) or 2^62 (the byte count overflows), an
/// `.npy` shape whose byte count wraps to the (empty) data's 0 bytes. Before: a 12 TB
/// allocation aborted the process, or the wrapped size passed and a huge `Vec` was allocated.
#[test]
fn claimed_cloud_sizes_are_checked_against_the_file() {
    let dir = test_dir("cli", "claims");
    let out = dir.join("points.safetensors");
    let header = |format: &str, count: &str| {
        format!("ply\nformat {format} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n")
    };
    let mut cases: Vec<(std::path::PathBuf, &str)> = Vec::new();
    for (name, format, count) in [
        ("binary_1e12.ply", "binary_little_endian", "1000000000000"),
        ("binary_2e62.ply", "binary_little_endian", "4611686018427387904"),
        ("ascii_1e12.ply", "ascii", "1000000000000"),
    ] {
        let path = dir.join(name);
        let mut bytes = header(format, count).into_bytes();
        if format == "ascii" {
            bytes.extend_from_slice(b"0 0 0\n1 1 1\n");
        } else {
            bytes.extend(std::iter::repeat_n(0u8, 24));
        }
        std::fs::write(&path, bytes).unwrap();
        cases.push((path, "vertex data"));
    }
    for (name, shape) in [
        ("wraps.npy", "(4611686018427387904, 4)"),
        ("huge.npy", "(1000000000000, 3)"),
    ] {
        let path = dir.join(name);
        let mut text = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + text.len() + 1) % 64 != 0 {
            text.push(' ');
        }
        text.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(text.len() as u16).to_le_bytes());
        bytes.extend_from_slice(text.as_bytes());
        std::fs::write(&path, bytes).unwrap();
        cases.push((path, "data"));
    }
    for (path, needle) in &cases {
        // A bounded address space, so that the old behaviour fails fast instead of swapping.
        let (code, _, stderr) = run_cmd(
            Command::new("sh")
                .arg("-c")
                .arg("ulimit -v 4000000; exec \"$0\" \"$@\"")
                .arg(env!("CARGO_BIN_EXE_posefuse"))
                .args(["lidar", p(path), "--output", p(&out)]),
        );
        assert_one_line_error(
            &path.display().to_string(),
            exit::DATA,
            code,
            &stderr,
            &[p(path), needle, "expected"],
        );
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// `lidar --num-points` (and its old spelling `--points`) and `pose --num-points` above the
/// cap are usage errors naming the limit, before anything is read (the weights do not even
/// exist). Before: `lidar --points 1000000000` tried to build 12 GB of points.
#[test]
fn point_counts_above_the_cap_are_refused_with_the_limit() {
    let dir = test_dir("cli", "points-cap");
    let cloud = small_cloud(&dir);
    let out = dir.join("points.safetensors");
    let limit = posefuse::lidar::MAX_POINTS.to_string();
    for args in [
        vec!["lidar", p(&cloud), "--output", p(&out), "--num-points", "1000000000"],
        vec!["lidar", p(&cloud), "--output", p(&out), "--points", "1000000000"],
        vec![
            "pose",
            "--modality",
            "lidar",
            "--points",
            p(&cloud),
            "--weights",
            "missing.safetensors",
            "--num-points",
            "1000000000",
        ],
    ] {
        let (code, _, stderr) = run_cmd(
            Command::new("sh")
                .arg("-c")
                .arg("ulimit -v 4000000; exec \"$0\" \"$@\"")
                .arg(env!("CARGO_BIN_EXE_posefuse"))
                .args(&args),
        );
        assert_one_line_usage_error(&format!("{args:?}"), args[0], code, &stderr, &["1000000000", &limit]);
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// pose-rgbd keypoints must be numbers (or null for a missing keypoint): strings, booleans,
/// numbers beyond f32 and ragged rows are errors naming the person and the entry. Before:
/// strings read as NaN, and ragged rows were regrouped into other keypoints.
#[test]
fn keypoint_json_must_be_numbers_in_rows_of_three() {
    let dir = test_dir("cli", "keypoints");
    let weights = unread_weights(&dir);
    let depth = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(8, 8, vec![1500u16; 64])
        .unwrap()
        .save(&depth)
        .unwrap();
    let cfg = dir.join("vpn.json");
    std::fs::write(&cfg, r#"{"num_keypoints": 2, "grid_size": 16}"#).unwrap();
    let kp = dir.join("kp.json");
    for (json, needles) in [
        (
            r#"{"people": [{"pose_keypoints_2d": [1, 2, 0.5, 3, "4", 0.5]}]}"#,
            vec!["person 0", "pose_keypoints_2d[4]", "\"4\""],
        ),
        (
            r#"{"people": [{"pose_keypoints_2d": [1, 2, 0.5, 3, 4, 0.5]}, {"pose_keypoints_2d": [1, 2, 0.5, 3, 4, true]}]}"#,
            vec!["person 1", "pose_keypoints_2d[5]", "true"],
        ),
        (
            r#"{"people": [{"pose_keypoints_2d": [1, 2, 0.5, 3, 1e39, 0.5]}]}"#,
            vec!["person 0", "pose_keypoints_2d[4]", "finite"],
        ),
        (
            r#"{"people": [{"keypoints": [[1, 2], [0.5, 3, 4, 0.5]]}]}"#,
            vec!["person 0", "keypoints row 0", "3 numbers"],
        ),
        (
            r#"{"people": [{"keypoints": [[1, 2, 0.5], [3, "x", 0.5]]}]}"#,
            vec!["person 0", "keypoints[1][1]", "\"x\""],
        ),
    ] {
        std::fs::write(&kp, json).unwrap();
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
            "pose-rgbd",
            "--depth",
            p(&depth),
            "--keypoints",
            p(&kp),
            "--intrinsics",
            "100,100,4,4",
            "--config",
            p(&cfg),
            "--weights",
            p(&weights),
        ]));
        let mut n = vec![p(&kp)];
        n.extend(needles);
        assert_one_line_error(json, exit::DATA, code, &stderr, &n);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Extrinsics must be 16 finite numbers (4 rows of 4, or flat) forming a rigid transform:
/// strings, numbers beyond f32, ragged rows, an all-zero, scaled or mirroring matrix and a
/// bad bottom row are errors. Before: a string was dropped (17 entries read as 16 numbers),
/// and an all-zero matrix collapsed the cloud onto one point with exit 0.
#[test]
fn extrinsics_must_be_numbers_and_rigid() {
    let dir = test_dir("cli", "extrinsics");
    let weights = unread_weights(&dir);
    let cloud = small_cloud(&dir);
    let t = dir.join("T.json");
    let identity = "[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]";
    for (json, needles) in [
        (
            "[\"a\", 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]".to_string(),
            vec!["17 values"],
        ),
        (
            "[[1, 0, 0, \"0.5\"], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]".into(),
            vec!["[0][3]", "\"0.5\""],
        ),
        (
            "[[1, 0, 0, 1e39], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]".into(),
            vec!["[0][3]", "finite"],
        ),
        (
            "[[1, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]".into(),
            vec!["row 0 with 3 values"],
        ),
        (format!("[{identity}, [0, 0, 0, 1]]"), vec!["5 rows"]),
        (
            "[[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]".into(),
            vec!["rigid"],
        ),
        (
            "[[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]".into(),
            vec!["rigid", "det R = 0"],
        ),
        (
            "[[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]".into(),
            vec!["rigid"],
        ),
        (
            "[[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]".into(),
            vec!["rigid"],
        ),
        (
            "[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]".into(),
            vec!["bottom row"],
        ),
    ] {
        std::fs::write(&t, &json).unwrap();
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
            "pose",
            "--modality",
            "lidar",
            "--points",
            p(&cloud),
            "--extrinsics",
            p(&t),
            "--weights",
            p(&weights),
        ]));
        let mut n = vec![p(&t)];
        n.extend(needles);
        assert_one_line_error(&json, exit::DATA, code, &stderr, &n);
    }
    // The same checks on `lidar --extrinsic`, and a rotation printed to 4 decimals passes.
    let out = dir.join("points.safetensors");
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "lidar",
        p(&cloud),
        "--output",
        p(&out),
        "--extrinsic",
        "0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,1",
    ]));
    assert_one_line_usage_error(
        "lidar --extrinsic zero",
        "lidar",
        code,
        &stderr,
        &["--extrinsic", "rigid"],
    );
    assert!(!out.exists());
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "lidar",
        p(&cloud),
        "--output",
        p(&out),
        "--extrinsic",
        "0.9553,0,0.2955,0.1,0,1,0,-0.2,-0.2955,0,0.9553,0.5,0,0,0,1",
    ]));
    assert_eq!(code, Some(0), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A duplicate key in a JSON config or JSON input is an error naming the key, not "the last
/// one wins". Before: `{"num_betas": 300, "num_betas": 10}` read as 10.
#[test]
fn json_with_duplicate_keys_is_refused() {
    let dir = test_dir("cli", "dup-keys");
    let weights = unread_weights(&dir);
    let cfg = dir.join("vit.json");
    std::fs::write(
        &cfg,
        r#"{"img_size": [32, 32], "patch_size": 16, "embed_dim": 8, "depth": 1, "num_heads": 2, "mlp_ratio": 2, "depth": 2}"#,
    )
    .unwrap();
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "keys",
        "vit",
        "--config",
        p(&cfg),
        "--input-shape",
        "image=1,3,32,32",
    ]));
    assert_one_line_error(
        "config",
        exit::DATA,
        code,
        &stderr,
        &[p(&cfg), "duplicate key \"depth\"", "line 1"],
    );
    let depth = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(8, 8, vec![1500u16; 64])
        .unwrap()
        .save(&depth)
        .unwrap();
    let kp = dir.join("kp.json");
    std::fs::write(&kp, "{\"people\": [],\n \"people\": [{\"pose_keypoints_2d\": []}]}").unwrap();
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "pose-rgbd",
        "--depth",
        p(&depth),
        "--keypoints",
        p(&kp),
        "--intrinsics",
        "100,100,4,4",
        "--weights",
        p(&weights),
    ]));
    assert_one_line_error(
        "keypoints",
        exit::DATA,
        code,
        &stderr,
        &[p(&kp), "duplicate key \"people\"", "line 2"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `eval` with a NaN or infinite joint is an error naming the file, pose, joint and
/// coordinate, not a printed NaN.
#[test]
fn eval_refuses_non_finite_joints() {
    let dir = test_dir("cli", "eval-nan");
    let gt: Vec<f32> = seeded_tensor("gt", &[2, 17, 3], 1);
    let (pred_path, gt_path) = (dir.join("pred.safetensors"), dir.join("gt.safetensors"));
    save(&gt_path, &[("joints".into(), vec![2, 17, 3], gt.clone())]);
    for (index, value, needle) in [
        (17 * 3 + 5 * 3 + 1, f32::NAN, "pose 1, joint 5, coordinate 1"),
        (2, f32::INFINITY, "pose 0, joint 0, coordinate 2"),
    ] {
        let mut pred = gt.clone();
        pred[index] = value;
        save(&pred_path, &[("joints".into(), vec![2, 17, 3], pred)]);
        let (code, stdout, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
            "eval",
            "--pred",
            p(&pred_path),
            "--gt",
            p(&gt_path),
        ]));
        assert_one_line_error("eval", exit::DATA, code, &stderr, &[p(&pred_path), "finite", needle]);
        assert!(!stdout.contains("NaN"), "{stdout}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A person box entirely outside the frame is an error naming the box and the frame size.
/// Before: it was cropped (to nothing) and run.
#[test]
fn a_box_outside_the_frame_is_an_error() {
    let dir = test_dir("cli", "bbox");
    let weights = unread_weights(&dir);
    let frame = dir.join("frame.png");
    image::RgbImage::new(64, 48).save(&frame).unwrap();
    for bbox in ["100,10,140,40", "-50,-60,-10,-20", "10,48,40,90"] {
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
            "pose",
            "--modality",
            "image",
            "--image",
            p(&frame),
            &format!("--bbox={bbox}"),
            "--weights",
            p(&weights),
        ]));
        assert_one_line_error(bbox, exit::DATA, code, &stderr, &[bbox, "64 × 48", "outside"]);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Finite inputs whose computation leaves f32's range are an error naming the output, not a
/// file of NaN written with exit 0. Before: `run smpl` with betas of 3e38 and a translation of
/// 3.4e38 wrote infinite vertices with exit 0.
#[test]
fn a_computation_that_overflows_f32_is_reported() {
    let dir = test_dir("cli", "overflow");
    let (cfg, model, _) = smpl_case(&dir);
    let fx = common::fixture("smpl.safetensors");
    let case = "full_axis_angle_b1";
    let inputs: Vec<_> = ["betas", "global_orient", "body_pose", "transl"]
        .iter()
        .map(|n| {
            let (s, mut d) = fx.f32(&format!("{case}.{n}")).unwrap();
            // Each finite; their sum (vertices + translation) is not.
            match *n {
                "betas" => d.iter_mut().for_each(|v| *v = 3e38),
                "transl" => d.iter_mut().for_each(|v| *v = 3.4e38),
                _ => {}
            }
            (n.to_string(), s, d)
        })
        .collect();
    let input = dir.join("huge.safetensors");
    save(&input, &inputs);
    let out = dir.join("out.safetensors");
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "run",
        "smpl",
        "--config",
        p(&cfg),
        "--weights",
        p(&model),
        "--input",
        p(&input),
        "--output",
        p(&out),
    ]));
    assert_one_line_error("overflow", exit::DATA, code, &stderr, &["output", "range of f32"]);
    assert!(!out.exists(), "no output file may be written");
    let _ = std::fs::remove_dir_all(&dir);
}
