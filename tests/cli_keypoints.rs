//! The commands BlazePose drives: `keypoints` (JSON, overlay, mask), `demo` (the bundled
//! photo, its two files and the timings), `pose` without `--bbox` (BlazePose's body box, the
//! same estimate as giving that box) and `pose-rgbd --rgb` (BlazePose's COCO-18 keypoints,
//! the same result as giving them as a keypoint file), and their errors.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{p, run_cmd, test_dir};
use posefuse::engine::weights::seeded_tensor;
use posefuse::models;

fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
}

fn astronaut() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/astronaut.png")
}

/// `keypoints` on the photo, its JSON.
fn keypoints_json(dir: &Path) -> serde_json::Value {
    let out = dir.join("kp.json");
    let (code, stdout, stderr) = posefuse(&["keypoints", "--image", p(&astronaut()), "--output", p(&out)]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty(), "{stdout}");
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

#[test]
fn keypoints_writes_landmarks_an_overlay_and_the_mask() {
    let _ = common::gpu();
    let dir = test_dir("cli-kp", "keypoints");
    let (json, overlay, mask) = (dir.join("kp.json"), dir.join("kp.png"), dir.join("mask.png"));
    let (code, stdout, stderr) = posefuse(&[
        "keypoints",
        "--image",
        p(&astronaut()),
        "--output",
        p(&json),
        "--overlay",
        p(&overlay),
        "--mask",
        p(&mask),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty() && stderr.contains("pose found"), "{stdout} {stderr}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["schema"], "posefuse.keypoints/1");
    assert_eq!(v["frame_size"], serde_json::json!([512, 512]));
    assert_eq!(v["detections"].as_array().unwrap().len(), 1);
    let lms = v["pose"]["landmarks"].as_array().unwrap();
    assert_eq!(lms.len(), 39);
    assert_eq!(lms[0]["name"], "nose");
    assert_eq!(lms[32]["name"], "right_foot_index");
    // The nose is on the astronaut's face (around (227, 135) in this photo), both eyes above it.
    let (x, y) = (lms[0]["x"].as_f64().unwrap(), lms[0]["y"].as_f64().unwrap());
    assert!(
        (200.0..260.0).contains(&x) && (110.0..160.0).contains(&y),
        "nose at {x}, {y}"
    );
    for eye in [2, 5] {
        assert!(lms[eye]["y"].as_f64().unwrap() < y, "eye {eye} below the nose");
    }
    assert_eq!(v["pose"]["world_landmarks"].as_array().unwrap().len(), 39);
    let drawn = image::open(&overlay).unwrap().to_rgb8();
    assert_eq!(drawn.dimensions(), (512, 512));
    assert_ne!(drawn, image::open(astronaut()).unwrap().to_rgb8(), "nothing drawn");
    let m = image::open(&mask).unwrap().to_luma8();
    assert_eq!(m.dimensions(), (512, 512));
    // The person is in the mask (the face), the top-right corner (the sky) is not.
    assert!(m.get_pixel(230, 150)[0] > 200 && m.get_pixel(500, 10)[0] < 50);
    // Stdout alone, and the same numbers.
    let (code, stdout, _) = posefuse(&["keypoints", "--image", p(&astronaut())]);
    assert_eq!(code, Some(0));
    let again: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(again["pose"]["landmarks"], v["pose"]["landmarks"]);
    // A model folder without the model: a missing input, before any device is made.
    let (code, _, stderr) = posefuse(&["keypoints", "--image", p(&astronaut()), "--models-dir", p(&dir)]);
    common::assert_one_line_error("no models", 66, code, &stderr, &["pose_detection.json"]);
    // Full is not committed unless converted.
    let (code, _, stderr) = posefuse(&["keypoints", "--image", p(&astronaut()), "--model", "nonsense"]);
    common::assert_one_line_usage_error("--model", "keypoints", code, &stderr, &["nonsense"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn demo_writes_both_files_and_reports_timings() {
    let _ = common::gpu();
    let dir = test_dir("cli-kp", "demo");
    let (code, stdout, stderr) = run_cmd(
        Command::new(env!("CARGO_BIN_EXE_posefuse"))
            .args(["demo", "--runs", "1", "--json"])
            .current_dir(&dir),
    );
    assert_eq!(code, Some(0), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(r["schema"], "posefuse.demo/1");
    assert_eq!(
        (r["pose_found"].as_bool(), r["detections"].as_u64()),
        (Some(true), Some(1))
    );
    assert_eq!(r["warm"]["runs"], 1);
    let kp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("demo_keypoints.json")).unwrap()).unwrap();
    assert_eq!(kp["pose"]["landmarks"].as_array().unwrap().len(), 39);
    assert_eq!(image::open(dir.join("demo_overlay.png")).unwrap().width(), 512);
    std::fs::remove_dir_all(&dir).ok();
}

/// The reduced LIF-Net of tests/fixtures/lifnet_pose.safetensors (image modality) as files.
fn lifnet_files(dir: &Path) -> (PathBuf, PathBuf) {
    let fx = common::fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let mut config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    config["fusion"]["modality"] = "image".into();
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let floats = common::seeded_head_weights(
        meta,
        &models::expected_weights("lifnet", &config, &shapes, None).unwrap(),
    );
    let weights = dir.join("lifnet.safetensors");
    common::save_mixed(&weights, &floats, &[]);
    let cfg = dir.join("lifnet.json");
    std::fs::write(&cfg, config.to_string()).unwrap();
    (cfg, weights)
}

#[test]
fn pose_without_a_box_uses_blazeposes_body_box() {
    let _ = common::gpu();
    let dir = test_dir("cli-kp", "pose");
    let (cfg, weights) = lifnet_files(&dir);
    // The box of the 33 body landmarks, clipped to the frame.
    let kp = keypoints_json(&dir);
    let lms = kp["pose"]["landmarks"].as_array().unwrap();
    let xs: Vec<f64> = lms[..33].iter().map(|l| l["x"].as_f64().unwrap()).collect();
    let ys: Vec<f64> = lms[..33].iter().map(|l| l["y"].as_f64().unwrap()).collect();
    let lo = |v: &[f64]| v.iter().copied().fold(f64::MAX, f64::min).clamp(0.0, 512.0);
    let hi = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max).clamp(0.0, 512.0);
    let bbox = [lo(&xs), lo(&ys), hi(&xs), hi(&ys)];
    let photo = astronaut();
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "pose",
            "--image",
            p(&photo),
            "--config",
            p(&cfg),
            "--weights",
            p(&weights),
        ];
        args.extend(extra);
        let (code, stdout, stderr) = posefuse(&args);
        assert_eq!(code, Some(0), "{stderr}");
        serde_json::from_str(&stdout).unwrap()
    };
    let found = run(&[]);
    let boxed = bbox.map(|v| format!("{v}")).join(",");
    let given = run(&["--bbox", &boxed]);
    let got: Vec<f64> = serde_json::from_value(found["bbox"].clone()).unwrap();
    for (g, w) in got.iter().zip(bbox) {
        assert!((g - w).abs() < 1e-3, "{got:?} vs {bbox:?}");
    }
    assert_eq!(found["betas"], given["betas"]);
    assert_eq!(found["global_orient"], given["global_orient"]);
    // Nobody in a grey frame: a one-line data error naming the frame.
    let grey = dir.join("grey.png");
    image::RgbImage::from_pixel(200, 150, image::Rgb([128, 128, 128]))
        .save(&grey)
        .unwrap();
    let (code, _, stderr) = posefuse(&[
        "pose",
        "--image",
        p(&grey),
        "--config",
        p(&cfg),
        "--weights",
        p(&weights),
    ]);
    common::assert_one_line_error(
        "no person",
        65,
        code,
        &stderr,
        &["grey.png", "found no person", "--bbox"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn pose_rgbd_takes_blazeposes_coco18_keypoints() {
    let _ = common::gpu();
    let dir = test_dir("cli-kp", "rgbd");
    let fx = common::fixture("rgbd.safetensors");
    let config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let (k, s) = (18, config["grid_size"].as_u64().unwrap() as usize);
    let shapes = HashMap::from([("volume".to_string(), vec![1, 1 + k, s, s, s])]);
    let specs = models::expected_weights("voxelposenet-net", &config, &shapes, None).unwrap();
    let floats: Vec<_> = specs
        .iter()
        .map(|(n, sh)| (n.clone(), sh.clone(), seeded_tensor(n, sh, 3)))
        .collect();
    let weights = dir.join("vpn.safetensors");
    common::save_mixed(&weights, &floats, &[]);
    let cfg = dir.join("vpn.json");
    std::fs::write(&cfg, config.to_string()).unwrap();
    // A wall 2 m away behind the astronaut, 1.5 m where the photo is not sky.
    let depth = dir.join("depth.png");
    let photo = image::open(astronaut()).unwrap().to_rgb8();
    let mm: Vec<u16> = photo
        .pixels()
        .map(|q| if q[2] > 200 && q[0] > 200 { 2000 } else { 1500 })
        .collect();
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(512, 512, mm)
        .unwrap()
        .save(&depth)
        .unwrap();
    // BlazePose → COCO-18 as the README documents it (OpenPose order; neck = the shoulders'
    // midpoint, its confidence the lower of theirs).
    let kp = keypoints_json(&dir);
    let lms = kp["pose"]["landmarks"].as_array().unwrap();
    let at = |i: usize| -> [f64; 3] {
        let l = &lms[i];
        [
            l["x"].as_f64().unwrap(),
            l["y"].as_f64().unwrap(),
            l["visibility"].as_f64().unwrap(),
        ]
    };
    let order = [0usize, 99, 12, 14, 16, 11, 13, 15, 24, 26, 28, 23, 25, 27, 5, 2, 8, 7];
    let coco: Vec<[f64; 3]> = order
        .iter()
        .map(|&i| {
            if i == 99 {
                let (l, r) = (at(11), at(12));
                [
                    ((l[0] as f32 + r[0] as f32) / 2.0) as f64,
                    ((l[1] as f32 + r[1] as f32) / 2.0) as f64,
                    l[2].min(r[2]),
                ]
            } else {
                at(i)
            }
        })
        .collect();
    let kp_file = dir.join("coco18.json");
    std::fs::write(
        &kp_file,
        serde_json::json!({"people": [{"keypoints": coco}]}).to_string(),
    )
    .unwrap();
    let run = |input: [&str; 2]| -> serde_json::Value {
        let args = [
            "pose-rgbd",
            "--depth",
            p(&depth),
            input[0],
            input[1],
            "--intrinsics",
            "500,500,256,256",
            "--config",
            p(&cfg),
            "--weights",
            p(&weights),
        ];
        let (code, stdout, stderr) = posefuse(&args);
        assert_eq!(code, Some(0), "{stderr}");
        serde_json::from_str(&stdout).unwrap()
    };
    let from_rgb = run(["--rgb", p(&astronaut())]);
    let from_file = run(["--keypoints", p(&kp_file)]);
    assert_eq!(from_rgb["people"].as_array().unwrap().len(), 1);
    assert_eq!(from_rgb["people"][0]["found"], true);
    assert_eq!(from_rgb["people"], from_file["people"]);
    // The colour frame must be registered to the depth.
    let small = dir.join("small.png");
    image::RgbImage::new(64, 48).save(&small).unwrap();
    let (code, _, stderr) = posefuse(&[
        "pose-rgbd",
        "--depth",
        p(&depth),
        "--rgb",
        p(&small),
        "--intrinsics",
        "500,500,256,256",
        "--config",
        p(&cfg),
        "--weights",
        p(&weights),
    ]);
    common::assert_one_line_error("size", 65, code, &stderr, &["64 × 48", "512 × 512"]);
    // --keypoints and --rgb exclude each other; one is needed.
    let (code, _, stderr) = posefuse(&[
        "pose-rgbd",
        "--depth",
        p(&depth),
        "--intrinsics",
        "1,1,0,0",
        "--weights",
        p(&weights),
    ]);
    common::assert_one_line_usage_error("neither", "pose-rgbd", code, &stderr, &["--keypoints"]);
    std::fs::remove_dir_all(&dir).ok();
}
