//! The binary under Xvfb: `--screenshot --frames` opens the window on a wgpu surface (lavapipe
//! in CI), runs BlazePose once on the bundled photo, renders the frames, writes the screenshot
//! and exits 0 only without wgpu validation errors. Inputs: the photo, a generated 16-bit depth
//! PNG and a generated PLY cloud. Needs `xvfb-run` (`.ci/run` installs it). Also the CLI's
//! one-line errors and exit codes, which need no display.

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
        .output()
        .unwrap_or_else(|e| panic!("xvfb-run: {e} (install it: apt-get install -y xvfb)"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(!stderr.contains("wgpu error"), "{stderr}");
    assert!(stdout.contains("person found: true"), "{stdout}");
    // The cloud's 20000 points and the depth's 160 × 120, back-projected by the engine.
    assert!(stdout.contains("39200 points"), "{stdout}");
    let img = image::open(&shot).expect("the screenshot").to_rgba8();
    assert!(img.width() >= 512 && img.height() >= 360, "{:?}", img.dimensions());
    let distinct: std::collections::HashSet<[u8; 4]> = img.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 1000, "{} colours: an empty window?", distinct.len());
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
