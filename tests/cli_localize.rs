//! `posefuse localize` on seeded VIFPE weights (the poses mean nothing; the command, its files
//! and its errors are what is tested; tests/vifpe_golden.rs checks the network): a sequence of
//! three pairs listed by a pairs file, one of them unreadable and skipped with --skip-bad, to a
//! TUM trajectory with the errors against a ground truth and a plot; one pair to JSON on stdout;
//! bad input in one line each.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::{exit, p, run_cmd};
use posefuse::engine::weights::seeded_tensor;
use posefuse::models;

fn posefuse() -> Command {
    Command::new(env!("CARGO_BIN_EXE_posefuse"))
}

fn vifpe_weights(dir: &Path) -> PathBuf {
    let specs = models::expected_weights("vifpe", &serde_json::json!({}), &HashMap::new(), None).unwrap();
    let (ints, floats): (Vec<_>, Vec<_>) = specs.iter().partition(|(k, _)| k.ends_with("relative_position_index"));
    let index = models::maxvit::relative_position_index(7);
    let path = dir.join("vifpe.safetensors");
    common::save_mixed(
        &path,
        &floats
            .into_iter()
            .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, 9)))
            .collect::<Vec<_>>(),
        &ints
            .into_iter()
            .map(|(k, s)| (k.clone(), s.clone(), index.clone()))
            .collect::<Vec<_>>(),
    );
    path
}

fn frames(dir: &Path) -> (PathBuf, PathBuf) {
    let (rgb, ir) = (dir.join("rgb"), dir.join("ir"));
    std::fs::create_dir_all(&rgb).unwrap();
    std::fs::create_dir_all(&ir).unwrap();
    for i in 0..3u32 {
        image::RgbImage::from_fn(80, 60, |x, y| image::Rgb([(x * 3 + i * 40) as u8, (y * 4) as u8, 90]))
            .save(rgb.join(format!("{i}.png")))
            .unwrap();
        image::GrayImage::from_fn(64, 48, |x, y| image::Luma([((x + y) * 2 + i * 30) as u8]))
            .save(ir.join(format!("{i}.png")))
            .unwrap();
    }
    std::fs::write(rgb.join("broken.png"), b"not a png").unwrap();
    (rgb, ir)
}

#[test]
fn localize_writes_a_trajectory_with_errors_and_a_plot() {
    let dir = common::test_dir("cli-localize", "ok");
    let (rgb, ir) = frames(&dir);
    let weights = vifpe_weights(&dir);
    let pairs = dir.join("pairs.txt");
    std::fs::write(&pairs, "0.png 0.png\nbroken.png 1.png\n2.png 2.png\n").unwrap();
    let gt = dir.join("gt.txt");
    std::fs::write(&gt, "0 0 0 0 0 0 0 1\n1 0.1 0 0.2 0 0 0 1\n2 0.2 0 0.4 0 0 0 1\n").unwrap();
    let (traj, plot) = (dir.join("traj.txt"), dir.join("plot.png"));
    let args = [
        "localize",
        "--rgb-dir",
        p(&rgb),
        "--ir-dir",
        p(&ir),
        "--pairs",
        p(&pairs),
        "--weights",
        p(&weights),
        "--output",
        p(&traj),
        "--gt",
        p(&gt),
        "--plot",
        p(&plot),
        "--batch",
        "2",
    ];
    // Without --skip-bad the unreadable frame stops the run, naming it.
    let (code, _, stderr) = run_cmd(posefuse().args(args));
    common::assert_one_line_error("bad frame", exit::DATA, code, &stderr, &["broken.png"]);
    let (code, stdout, stderr) = run_cmd(posefuse().args(args).arg("--skip-bad"));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("skipped pair 1") && stderr.contains("broken.png"),
        "{stderr}"
    );
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(r["schema"], "posefuse.localize/1");
    assert_eq!((r["frames"].as_u64(), r["skipped"].as_u64()), (Some(2), Some(1)));
    assert!(
        r["errors"]["translation_m"]["mean"].as_f64().unwrap().is_finite(),
        "{r}"
    );
    assert!(r["errors"]["rotation_deg"]["median"].as_f64().unwrap() >= 0.0, "{r}");
    let poses = posefuse::trajectory::read(&traj, posefuse::trajectory::TrajectoryFormat::Tum).unwrap();
    assert_eq!(
        poses.iter().map(|p| p.time).collect::<Vec<_>>(),
        vec![0.0, 2.0],
        "frame indices kept"
    );
    assert_eq!(image::open(&plot).unwrap().width(), 512);

    // One pair: the pose JSON on stdout, the fused head and both modalities'.
    let (code, stdout, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb",
        p(&rgb.join("0.png")),
        "--ir",
        p(&ir.join("0.png")),
        "--weights",
        p(&weights),
    ]));
    assert_eq!(code, Some(0), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(r["pose"].as_array().unwrap().len(), 4);
    assert_eq!(r["quaternion_wxyz"].as_array().unwrap().len(), 4);
    assert!(
        r["ir"]["position"].is_array() && r["rgb"]["log_quaternion"].is_array(),
        "{r}"
    );
    assert_eq!(r["finite"], true);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn localize_refuses_bad_input_in_one_line() {
    let dir = common::test_dir("cli-localize", "bad");
    let (rgb, ir) = frames(&dir);
    let weights = dir.join("w.safetensors");
    std::fs::write(&weights, b"unused: every case fails before the weights are read").unwrap();
    let traj = dir.join("t.txt");
    // 4 visible files (one broken) against 3 infrared: no pairing by name.
    let (code, _, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb-dir",
        p(&rgb),
        "--ir-dir",
        p(&ir),
        "--weights",
        p(&weights),
        "--output",
        p(&traj),
    ]));
    common::assert_one_line_error("counts", exit::DATA, code, &stderr, &["4 visible and 3 infrared"]);
    let (code, _, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb-dir",
        p(&dir.join("nope")),
        "--ir-dir",
        p(&ir),
        "--weights",
        p(&weights),
        "--output",
        p(&traj),
    ]));
    common::assert_one_line_error("missing dir", exit::NO_INPUT, code, &stderr, &["no such directory"]);
    let (code, _, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb-dir",
        p(&rgb),
        "--ir-dir",
        p(&ir),
        "--weights",
        p(&weights),
    ]));
    common::assert_one_line_usage_error("no output", "localize", code, &stderr, &["--output"]);
    let pairs = dir.join("pairs.txt");
    std::fs::write(&pairs, "0.png\n").unwrap();
    let (code, _, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb-dir",
        p(&rgb),
        "--ir-dir",
        p(&ir),
        "--pairs",
        p(&pairs),
        "--weights",
        p(&weights),
        "--output",
        p(&traj),
    ]));
    common::assert_one_line_error(
        "pairs line",
        exit::DATA,
        code,
        &stderr,
        &["pairs.txt:1", "RGB_NAME IR_NAME"],
    );
    std::fs::write(&pairs, "0.png 0.png\n1.png 1.png\n").unwrap();
    let gt = dir.join("gt.txt");
    std::fs::write(&gt, "0 0 0 0 0 0 0 1\n").unwrap();
    let (code, _, stderr) = run_cmd(posefuse().args([
        "localize",
        "--rgb-dir",
        p(&rgb),
        "--ir-dir",
        p(&ir),
        "--pairs",
        p(&pairs),
        "--weights",
        p(&weights),
        "--output",
        p(&traj),
        "--gt",
        p(&gt),
    ]));
    common::assert_one_line_error(
        "gt count",
        exit::DATA,
        code,
        &stderr,
        &["1 ground-truth poses for 2 frame pairs"],
    );
    std::fs::remove_dir_all(&dir).ok();
}
