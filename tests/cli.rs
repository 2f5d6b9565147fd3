//! The `posefuse` binary end to end: `run vit` on files against the timm fixture, and
//! one-line errors with a non-zero exit for bad input.

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use posefuse::engine::{weights::seeded_tensor, Weights};
use posefuse::models;

fn save(path: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)]) {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), bytemuck::cast_slice(d).to_vec()))
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = bytes
        .iter()
        .map(|(n, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap(),
            )
        })
        .collect();
    safetensors::serialize_to_file(views, None, path).unwrap();
}

fn posefuse(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_posefuse"))
        .args(args)
        .output()
        .unwrap();
    // The Vulkan loader may print XDG_RUNTIME_DIR warnings of its own; they are not ours.
    let stderr: String = String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter(|l| !l.contains("XDG_RUNTIME_DIR"))
        .map(|l| format!("{l}\n"))
        .collect();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr,
    )
}

#[test]
fn run_vit_from_files_matches_timm_and_bad_input_fails_in_one_line() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = common::fixture("vit_nocls_80x48.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let seed: u64 = meta["seed"].parse().unwrap();
    let (shape, image) = fx.f32("image").unwrap();
    let inputs = HashMap::from([("image".to_string(), shape.clone())]);
    let specs = models::expected_weights("vit", &config, &inputs, None).unwrap();
    let weights: Vec<_> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, seed)))
        .collect();
    let (cfg, w, inp, out) = (
        dir.join("vit.json"),
        dir.join("w.safetensors"),
        dir.join("in.safetensors"),
        dir.join("out.safetensors"),
    );
    std::fs::write(&cfg, config.to_string()).unwrap();
    save(&w, &weights);
    save(&inp, &[("image".into(), shape.clone(), image)]);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (ok, stdout, stderr) = posefuse(&[
        "run",
        "vit",
        "--config",
        &s(&cfg),
        "--weights",
        &s(&w),
        "--input",
        &s(&inp),
        "--output",
        &s(&out),
        "--bench",
        "2",
        "--profile",
    ]);
    assert!(ok, "run failed: {stderr}");
    assert!(
        stdout.contains("bench: 2 runs, median") && stdout.contains("profile:") && stdout.contains("memory:"),
        "{stdout}"
    );
    let got = Weights::open(&out).unwrap().f32("tokens").unwrap().1;
    common::assert_close("cli tokens", &got, &fx.f32("tokens").unwrap().1, common::REL_L2_TOL);

    // Wrong image shape: one line, non-zero exit.
    save(&inp, &[("image".into(), vec![1, 3, 80, 40], vec![0.0; 3 * 80 * 40])]);
    let (ok, _, stderr) = posefuse(&[
        "run",
        "vit",
        "--config",
        &s(&cfg),
        "--weights",
        &s(&w),
        "--input",
        &s(&inp),
        "--output",
        &s(&out),
    ]);
    assert!(!ok);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with("error: ") && stderr.contains("image"), "{stderr}");
    // Truncated weights, unknown model, unknown flag.
    std::fs::write(&w, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":").unwrap();
    for args in [
        vec![
            "run",
            "vit",
            "--config",
            &s(&cfg),
            "--weights",
            &s(&w),
            "--input",
            &s(&inp),
            "--output",
            &s(&out),
        ],
        vec![
            "run",
            "nosuchmodel",
            "--config",
            &s(&cfg),
            "--weights",
            &s(&w),
            "--input",
            &s(&inp),
            "--output",
            &s(&out),
        ],
        vec!["run", "vit", "--bogus"],
    ] {
        let (ok, _, stderr) = posefuse(&args.iter().map(|a| a.as_ref()).collect::<Vec<&str>>());
        assert!(!ok, "{args:?} succeeded");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn info_prints_adapter_and_limits() {
    let (ok, stdout, stderr) = posefuse(&["info"]);
    assert!(ok, "{stderr}");
    for field in [
        "adapter:",
        "driver:",
        "backend:",
        "max_storage_buffer_binding_size",
        "max_compute_workgroups_per_dimension",
        "subgroup size",
    ] {
        assert!(stdout.contains(field), "missing {field}: {stdout}");
    }
}
