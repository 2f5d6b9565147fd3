//! What the `posefuse` binary's end-to-end tests share: running the binary (with extra
//! environment, under `ulimit -f`), and the small files they write (safetensors, PLY, a
//! synthetic SMPL file, the SMPL runner's case).
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use posefuse::engine::weights::seeded_tensor;
use posefuse::models;

use crate::common::{self, p, run_cmd, save_mixed};

pub fn save(path: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)]) {
    save_mixed(path, tensors, &[]);
}

/// Runs the binary: (exit code, stdout, stderr).
pub fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
}

/// Writes the 6890-vertex synthetic SMPL-format model file (as tools/convert_smpl.py would).
pub fn save_synthetic_smpl(path: &Path, seed: u64) {
    let model = models::smpl::synthetic_model(6890, seed, 10, 0).unwrap();
    let floats: Vec<_> = ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"]
        .iter()
        .map(|k| {
            let (s, d) = model.f32(k).unwrap();
            (k.to_string(), s, d)
        })
        .collect();
    let ints: Vec<_> = ["parents", "faces"]
        .iter()
        .map(|k| {
            let (s, d) = model.i32(k).unwrap();
            (k.to_string(), s, d)
        })
        .collect();
    save_mixed(path, &floats, &ints);
}

/// Writes an ASCII PLY point cloud.
pub fn save_ply(path: &Path, points: &[f32]) {
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len() / 3
    );
    for p in points.chunks(3) {
        text.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    std::fs::write(path, text).unwrap();
}

pub fn json_floats(v: &serde_json::Value) -> Vec<f32> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(json_floats).collect(),
        serde_json::Value::Number(n) => vec![n.as_f64().unwrap() as f32],
        other => panic!("not a number: {other}"),
    }
}

/// The names in `dir`, sorted (a temporary file left behind shows up here).
pub fn names_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `run smpl` inputs from the smplx fixture: (config, model file, input tensors).
pub fn smpl_case(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let fx = common::fixture("smpl.safetensors");
    let case = "full_axis_angle_b1";
    let meta: serde_json::Value = serde_json::from_str(&fx.metadata()[case]).unwrap();
    let model = dir.join("smpl_model.safetensors");
    save_synthetic_smpl(&model, meta["seed"].as_u64().unwrap());
    let inputs: Vec<_> = ["betas", "global_orient", "body_pose", "transl"]
        .iter()
        .map(|n| {
            let (s, d) = fx.f32(&format!("{case}.{n}")).unwrap();
            (n.to_string(), s, d)
        })
        .collect();
    let input = dir.join("pose.safetensors");
    save(&input, &inputs);
    let cfg = dir.join("smpl.json");
    std::fs::write(&cfg, meta["config"].to_string()).unwrap();
    (cfg, model, input)
}

/// The `run smpl` arguments of `smpl_case` writing to `out`, plus `extra`.
pub fn run_smpl_args(cfg: &Path, model: &Path, input: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = [
        "run",
        "smpl",
        "--config",
        p(cfg),
        "--weights",
        p(model),
        "--input",
        p(input),
        "--output",
        p(out),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

pub fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// A small ASCII PLY cloud.
pub fn small_cloud(dir: &Path) -> std::path::PathBuf {
    let cloud = dir.join("cloud.ply");
    save_ply(&cloud, &seeded_tensor("cloud", &[40, 3], 9));
    cloud
}

/// A weights file that checks of the other inputs must never get to: 1 GiB of zeros (sparse),
/// not even a safetensors header. A check made only after loading the weights fails on it
/// (exit 65, "not a valid safetensors file") instead of naming the input.
pub fn unread_weights(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("never-read.safetensors");
    std::fs::File::create(&path).unwrap().set_len(1 << 30).unwrap();
    path
}

/// Is process `pid` part way through writing a file in `dir`: an fd open for writing there
/// whose offset is past 0 and short of `total` bytes?
#[cfg(target_os = "linux")]
pub fn writing_in(pid: u32, dir: &Path, total: u64) -> bool {
    let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return false;
    };
    for fd in fds.flatten() {
        let Ok(target) = std::fs::read_link(fd.path()) else {
            continue;
        };
        if !target.starts_with(dir) {
            continue;
        }
        let Ok(info) = std::fs::read_to_string(format!("/proc/{pid}/fdinfo/{}", fd.file_name().to_string_lossy()))
        else {
            continue;
        };
        let field = |name: &str| {
            info.lines()
                .find_map(|l| l.strip_prefix(name))
                .map(|v| v.trim().to_string())
        };
        let pos: u64 = field("pos:").and_then(|v| v.parse().ok()).unwrap_or(0);
        let flags = field("flags:")
            .and_then(|v| u64::from_str_radix(&v, 8).ok())
            .unwrap_or(0);
        if flags & 3 != 0 && pos > 0 && pos < total {
            return true;
        }
    }
    false
}

/// Runs the binary under `sh -c 'ulimit -f BLOCKS; exec ...'` (512-byte blocks).
pub fn under_ulimit_f(blocks: usize, args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(
        Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -f {blocks}; exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_posefuse"))
            .args(args)
            .env("MESA_SHADER_CACHE_DISABLE", "true"),
    )
}

/// Runs the binary with extra environment variables.
pub fn posefuse_env(env: &[(&str, &str)], args: &[&str]) -> (Option<i32>, String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_posefuse"));
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    run_cmd(&mut cmd)
}
