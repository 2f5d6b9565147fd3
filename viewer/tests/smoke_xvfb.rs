//! The binary under Xvfb: `--screenshot --frames` opens the window on a wgpu surface (lavapipe
//! in CI), runs BlazePose once on the bundled photo, renders the frames, writes the screenshot
//! and exits 0 only without wgpu validation errors. Inputs: the photo, a generated 16-bit depth
//! PNG and a generated PLY cloud. Needs `xvfb-run` (`.ci/run` installs it). Also the CLI's
//! one-line errors and exit codes, which need no display. The `pose` subcommand end to end:
//! the reduced LIF-Net's files (config, seeded weights, a synthetic SMPL file, frame, box,
//! points, extrinsics) through `posefuse pose`'s flags to the window and its report.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_posefuse-viewer");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("posefuse-viewer-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A sphere shell of `n` points, 1 m radius, 1.5 m above the grid (ASCII PLY).
fn write_ply(path: &Path, n: usize) {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    );
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
        let r = (1.0 - z * z).sqrt();
        let a = golden * i as f32;
        s += &format!("{} {} {}\n", r * a.cos(), r * a.sin(), z + 1.5);
    }
    std::fs::write(path, s).unwrap();
}

fn write_depth(path: &Path) {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(160, 120, |x, y| {
        image::Luma([if (x / 20 + y / 20) % 5 == 0 {
            0
        } else {
            800 + 20 * x as u16
        }])
    });
    img.save(path).unwrap();
}

/// The standard output of a run under `xvfb-run` that exited 0 without wgpu errors.
fn succeeded(out: std::io::Result<std::process::Output>) -> String {
    let out = out.unwrap_or_else(|e| panic!("xvfb-run: {e} (install it: apt-get install -y xvfb)"));
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(!stderr.contains("wgpu error"), "{stderr}");
    stdout
}

#[test]
fn screenshot_mode_under_xvfb() {
    let dir = scratch("smoke");
    let (ply, depth, shot) = (dir.join("cloud.ply"), dir.join("depth.png"), dir.join("shot.png"));
    write_ply(&ply, 20_000);
    write_depth(&depth);
    let photo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/astronaut.png");
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x1024x24"])
        .arg(BIN)
        .arg("--image")
        .arg(&photo)
        .arg("--depth")
        .arg(&depth)
        .arg("--points")
        .arg(&ply)
        .args(["--keypoints", "--frames", "10", "--size", "1024x720", "--screenshot"])
        .arg(&shot)
        .output();
    let stdout = succeeded(out);
    assert!(stdout.contains("person found: true"), "{stdout}");
    // The cloud's 20000 points and the depth's 160 × 120, back-projected by the engine.
    assert!(stdout.contains("39200 points"), "{stdout}");
    let img = image::open(&shot).expect("the screenshot").to_rgba8();
    assert!(img.width() >= 512 && img.height() >= 360, "{:?}", img.dimensions());
    let distinct: std::collections::HashSet<[u8; 4]> = img.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 1000, "{} colours: an empty window?", distinct.len());
    std::fs::remove_dir_all(&dir).ok();
}

/// `--sequence` on a folder (rgb/, depth/, points/ subfolders) under Xvfb: the first frame
/// decoded on the loader thread, BlazePose run on it, the screenshot taken once it is shown.
#[test]
fn sequence_under_xvfb() {
    let dir = scratch("sequence");
    for sub in ["rgb", "depth", "points"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let photo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/astronaut.png");
    let img = image::open(&photo).unwrap().to_rgb8();
    for i in 0..2 {
        let frame = image::imageops::resize(&img, 256 + 64 * i, 256, image::imageops::FilterType::Triangle);
        frame.save(dir.join(format!("rgb/{i:03}.png"))).unwrap();
        write_depth(&dir.join(format!("depth/{i:03}.png")));
        write_ply(&dir.join(format!("points/{i:03}.ply")), 1000);
    }
    let shot = dir.join("shot.png");
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x1024x24"])
        .arg(BIN)
        .arg("--sequence")
        .arg(&dir)
        .args([
            "--keypoints",
            "--fps",
            "5",
            "--frames",
            "5",
            "--size",
            "1024x720",
            "--screenshot",
        ])
        .arg(&shot)
        .output();
    let stdout = succeeded(out);
    assert!(stdout.contains("person found: true"), "{stdout}");
    // The first frame's cloud (1000) and its depth back-projected (160 × 120).
    assert!(stdout.contains("20200 points"), "{stdout}");
    let (code, err) = run(&["--sequence", dir.join("nothing").to_str().unwrap()]);
    assert_eq!(code, Some(66), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    std::fs::write(dir.join("points/002.ply"), b"").unwrap();
    let (code, err) = run(&["--sequence", dir.to_str().unwrap()]);
    assert_eq!(code, Some(65), "{err}");
    assert!(err.contains("points holds 3 files, expected 2"), "{err}");
    let (code, err) = run(&["--image", photo.to_str().unwrap(), "--fps", "5"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--fps needs --sequence"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn one_line_errors_and_exit_codes() {
    let (code, err) = run(&["--bogus"]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains("--help"), "{err}");
    let (code, err) = run(&[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("nothing to show"), "{err}");
    let (code, err) = run(&["--image", "/nonexistent/frame.png"]);
    assert_eq!(code, Some(66), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let dir = scratch("errors");
    let bad = dir.join("bad.png");
    std::fs::write(&bad, b"not a png").unwrap();
    let (code, err) = run(&["--image", bad.to_str().unwrap()]);
    assert_eq!(code, Some(65), "{err}");
    let rgb = dir.join("rgb.png");
    image::RgbImage::new(8, 8).save(&rgb).unwrap();
    let (code, err) = run(&["--depth", rgb.to_str().unwrap()]);
    assert_eq!(code, Some(65), "{err}");
    assert!(err.contains("16-bit"), "{err}");
    let (code, err) = run(&["--points", "/nonexistent/cloud.ply"]);
    assert_eq!(code, Some(66), "{err}");
    let (code, err) = run(&["--depth", rgb.to_str().unwrap(), "--intrinsics", "1,2,3"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("FX,FY,CX,CY"), "{err}");
    let (code, err) = run(&["--image", rgb.to_str().unwrap(), "--frames", "0"]);
    assert_eq!(code, Some(2), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// An ASCII PLY of `points`.
fn write_points(path: &Path, points: &[[f32; 3]]) {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    );
    for p in points {
        s += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn pose_subcommand_under_xvfb() {
    let dir = scratch("pose");
    let (config, (net, _), (smpl_f, smpl_i)) = common::lifnet_tensors();
    let (spec, frame) = common::lifnet();
    let (cfg, weights, smpl, png, ply, shot) = (
        dir.join("lifnet.json"),
        dir.join("lifnet.safetensors"),
        dir.join("smpl.safetensors"),
        dir.join("frame.png"),
        dir.join("person.ply"),
        dir.join("shot.png"),
    );
    std::fs::write(&cfg, config.to_string()).unwrap();
    common::engine::save_mixed(&weights, &net, &[]);
    common::engine::save_mixed(&smpl, &smpl_f, &smpl_i);
    image::RgbImage::from_raw(frame.width as u32, frame.height as u32, frame.rgb)
        .unwrap()
        .save(&png)
        .unwrap();
    write_points(&ply, spec.points.as_ref().unwrap());
    let b = spec.bbox.unwrap();
    let extrinsics: Vec<String> = spec
        .lidar
        .preprocess
        .extrinsic
        .iter()
        .flatten()
        .map(|v| v.to_string())
        .collect();
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x1024x24"])
        .arg(BIN)
        .arg("pose")
        .arg("--image")
        .arg(&png)
        .args(["--bbox", &format!("{},{},{},{}", b[0], b[1], b[2], b[3])])
        .arg("--points")
        .arg(&ply)
        .args(["--extrinsics", &extrinsics.join(",")])
        .arg("--config")
        .arg(&cfg)
        .arg("--weights")
        .arg(&weights)
        .arg("--smpl")
        .arg(&smpl)
        .args([
            "--modality",
            "fusion",
            "--frames",
            "3",
            "--size",
            "800x600",
            "--screenshot",
        ])
        .arg(&shot)
        .output();
    let stdout = succeeded(out);
    assert!(stdout.contains("lifnet fusion: 45 joints, 6890 vertices"), "{stdout}");
    assert!(image::open(&shot).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

/// `pose-object` end to end: PVNet with seeded weights (written to a safetensors file), an object
/// file, a 48 × 40 frame, the CLI's defaults (K from the object file, the voting's uncertainty).
#[test]
fn pose_object_subcommand_under_xvfb() {
    let dir = scratch("pose-object");
    let (png, object, weights, shot) = (
        dir.join("frame.png"),
        dir.join("box.json"),
        dir.join("pvnet.safetensors"),
        dir.join("shot.png"),
    );
    let frame = common::synthetic_frame(48, 40);
    image::RgbImage::from_raw(48, 40, frame.rgb)
        .unwrap()
        .save(&png)
        .unwrap();
    common::box_object().write_json_file(&object).unwrap();
    let shapes = std::collections::HashMap::from([("image".to_string(), vec![1, 3, 40, 48])]);
    let config = serde_json::json!({"num_keypoints": 9});
    let specs = posefuse::models::expected_weights("pvnet", &config, &shapes, None).unwrap();
    let floats: Vec<_> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), posefuse::engine::weights::seeded_tensor(k, s, 29)))
        .collect();
    common::engine::save_mixed(&weights, &floats, &[]);
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x1024x24"])
        .arg(BIN)
        .arg("pose-object")
        .arg("--rgb")
        .arg(&png)
        .arg("--object")
        .arg(&object)
        .args(["--intrinsics", "60,60,24,20", "--weights"])
        .arg(&weights)
        .args(["--frames", "2", "--size", "640x480", "--screenshot"])
        .arg(&shot)
        .output();
    let stdout = succeeded(out);
    // The seeded network's votes solve a pose on this frame (pvnet_overlay.png shows it).
    assert!(stdout.contains("object found: true"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn model_subcommands_errors_and_exit_codes() {
    let dir = scratch("subcommands");
    let png = dir.join("frame.png");
    image::RgbImage::new(16, 16).save(&png).unwrap();
    let png = png.to_str().unwrap();
    let cases: &[(&[&str], i32, &str)] = &[
        (&["pose", "--image", png], 2, "--weights"),
        (
            &["pose", "--image", png, "--bbox", "1,2,3", "--weights", "w.safetensors"],
            2,
            "4 numbers",
        ),
        (
            &[
                "pose",
                "--image",
                "/nonexistent.png",
                "--bbox",
                "1,2,9,9",
                "--modality",
                "image",
                "--weights",
                "w",
            ],
            66,
            "nonexistent",
        ),
        (
            &[
                "pose",
                "--image",
                png,
                "--bbox",
                "1,2,9,9",
                "--weights",
                "/nonexistent.safetensors",
                "--modality",
                "image",
            ],
            66,
            "--weights",
        ),
        (
            &["pose", "--image", png, "--bbox", "1,2,9,9", "--weights", "w"],
            2,
            "--points: required for modality fusion",
        ),
        (
            &["pose", "--points", "p.ply", "--modality", "image", "--weights", "w"],
            2,
            "--image: required for modality image",
        ),
        (
            &[
                "pose-rgbd",
                "--depth",
                "d.png",
                "--intrinsics",
                "1,1,0,0",
                "--weights",
                "w",
            ],
            2,
            "--keypoints",
        ),
        (
            &[
                "pose-object",
                "--rgb",
                png,
                "--object",
                "o.json",
                "--intrinsics",
                "1,1,0,0",
                "--weights",
                "w",
                "--model",
                "rgbd",
            ],
            2,
            "needs --depth",
        ),
        (
            &[
                "pose-object",
                "--rgb",
                png,
                "--object",
                "/nonexistent.json",
                "--intrinsics",
                "1,1,0,0",
                "--weights",
                "w",
            ],
            66,
            "--object",
        ),
        (&["keypoints", "--image", "/nonexistent.png"], 66, "nonexistent"),
        (
            &["--image", png, "keypoints", "--image", png],
            2,
            "before the subcommand",
        ),
    ];
    for (args, want, needle) in cases {
        let (code, err) = run(args);
        assert_eq!(code, Some(*want), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: ") && err.contains(needle), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
