//! The `posefuse` binary end to end: `run vit` on files against the timm fixture, and
//! one-line errors with a non-zero exit for bad input.

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use posefuse::engine::{weights::seeded_tensor, Weights};
use posefuse::models;

use common::{assert_one_line_error, assert_one_line_usage_error, exit, p, run_cmd, save_mixed, test_dir};

fn save(path: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)]) {
    save_mixed(path, tensors, &[]);
}

/// Runs the binary: (exit code, stdout, stderr).
fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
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
    let (shape, image) = common::vit_image(&fx);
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
    let (code, stdout, stderr) = posefuse(&[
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
    assert_eq!(code, Some(0), "run failed: {stderr}");
    assert!(
        stdout.contains("bench: 2 runs, median") && stdout.contains("profile:") && stdout.contains("memory:"),
        "{stdout}"
    );
    let got = Weights::open(&out).unwrap().f32("tokens").unwrap().1;
    common::assert_close("cli tokens", &got, &fx.f32("tokens").unwrap().1, common::REL_L2_TOL);

    // Wrong image shape: one line, non-zero exit.
    save(&inp, &[("image".into(), vec![1, 3, 80, 40], vec![0.0; 3 * 80 * 40])]);
    let (code, _, stderr) = posefuse(&[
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
    assert_one_line_error(
        "wrong image shape",
        exit::DATA,
        code,
        &stderr,
        &["\"image\"", "[1, 3, 80, 40]"],
    );
    // Truncated weights: an error of the command; an unknown model or flag: a usage error.
    std::fs::write(&w, b"\x10\x00\x00\x00\x00\x00\x00\x00{\"a\":").unwrap();
    let run = |model: &str| {
        posefuse(&[
            "run",
            model,
            "--config",
            &s(&cfg),
            "--weights",
            &s(&w),
            "--input",
            &s(&inp),
            "--output",
            &s(&out),
        ])
    };
    let (code, _, stderr) = run("vit");
    assert_one_line_error("truncated weights", exit::DATA, code, &stderr, &[&s(&w)]);
    let (code, _, stderr) = run("nosuchmodel");
    assert_one_line_usage_error("unknown model", "run", code, &stderr, &["'nosuchmodel'", "vit"]);
    let (code, _, stderr) = posefuse(&["run", "vit", "--bogus"]);
    assert_one_line_usage_error("--bogus", "run", code, &stderr, &["--bogus"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn info_prints_adapter_and_limits() {
    let (code, stdout, stderr) = posefuse(&["info"]);
    assert_eq!(code, Some(0), "{stderr}");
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

/// Writes the 6890-vertex synthetic SMPL-format model file (as tools/convert_smpl.py would).
fn save_synthetic_smpl(path: &Path, seed: u64) {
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

#[test]
fn lidar_preprocessing_feeds_run_pointnet2() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-pn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A 300-point ASCII PLY, padded to 512 by the command.
    let mut ply = String::from(
        "ply\nformat ascii 1.0\nelement vertex 300\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    );
    let raw = seeded_tensor("cloud", &[300, 3], 5);
    for p in raw.chunks(3) {
        ply += &format!("{} {} {}\n", p[0], p[1] * 2.0, p[2]);
    }
    let cloud = dir.join("person.ply");
    std::fs::write(&cloud, ply).unwrap();
    let points = dir.join("points.safetensors");
    let (code, stdout, stderr) = posefuse(&[
        "lidar",
        cloud.to_str().unwrap(),
        "--output",
        points.to_str().unwrap(),
        "--root",
        "0,0.1,0",
        "--seed",
        "3",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains("300 points read, 0 non-finite dropped, 212 padded"),
        "{stdout}"
    );

    let config = serde_json::json!({"sa": [
        {"npoint": 64, "radius": 0.4, "nsample": 16, "mlp": [16, 32]},
        {"group_all": true, "mlp": [32, 64]}]});
    let cfg_path = dir.join("pointnet2.json");
    std::fs::write(&cfg_path, config.to_string()).unwrap();
    let inputs = HashMap::from([("points".to_string(), vec![1, 512, 3])]);
    let specs = models::expected_weights("pointnet2", &config, &inputs, None).unwrap();
    let weights = Weights::seeded(&specs, 4).unwrap();
    let tensors: Vec<_> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), weights.f32(k).unwrap().1))
        .collect();
    let w_path = dir.join("pointnet2.safetensors");
    save(&w_path, &tensors);
    let out = dir.join("features.safetensors");
    let (code, _, stderr) = posefuse(&[
        "run",
        "pointnet2",
        "--config",
        cfg_path.to_str().unwrap(),
        "--weights",
        w_path.to_str().unwrap(),
        "--input",
        points.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    // The same points through the library give the same feature.
    let (_, p) = Weights::open(&points).unwrap().f32("points").unwrap();
    let graph = models::build("pointnet2", &config, &weights, &inputs).unwrap();
    let mut c = posefuse::engine::CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("points", &p).unwrap();
    c.run().unwrap();
    let want = c.read_output("global_feature").unwrap();
    let (shape, got) = Weights::open(&out).unwrap().f32("global_feature").unwrap();
    assert_eq!(shape, vec![1, 64]);
    assert_eq!(got, want);

    // NaN in the input: one line, non-zero exit.
    let bad = dir.join("nan.safetensors");
    let mut q = p.clone();
    q[7] = f32::NAN;
    save(&bad, &[("points".into(), vec![1, 512, 3], q)]);
    let (code, _, stderr) = posefuse(&[
        "run",
        "pointnet2",
        "--config",
        cfg_path.to_str().unwrap(),
        "--weights",
        w_path.to_str().unwrap(),
        "--input",
        bad.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error("NaN input", exit::DATA, code, &stderr, &["NaN at element 7"]);
}

#[test]
fn run_smpl_writes_vertices_and_a_mesh() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-smpl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = common::fixture("smpl.safetensors");
    let case = "full_axis_angle_b1";
    let meta: serde_json::Value = serde_json::from_str(&fx.metadata()[case]).unwrap();
    let model_path = dir.join("smpl_synthetic.safetensors");
    save_synthetic_smpl(&model_path, meta["seed"].as_u64().unwrap());
    let inputs: Vec<_> = ["betas", "global_orient", "body_pose", "transl"]
        .iter()
        .map(|n| {
            let (s, d) = fx.f32(&format!("{case}.{n}")).unwrap();
            (n.to_string(), s, d)
        })
        .collect();
    let in_path = dir.join("pose.safetensors");
    save(&in_path, &inputs);
    let cfg = dir.join("smpl.json");
    std::fs::write(&cfg, meta["config"].to_string()).unwrap();
    let out = dir.join("body.safetensors");
    let obj = dir.join("body.obj");
    let (code, stdout, stderr) = posefuse(&[
        "run",
        "smpl",
        "--config",
        cfg.to_str().unwrap(),
        "--weights",
        model_path.to_str().unwrap(),
        "--input",
        in_path.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--mesh",
        obj.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("output keypoints_coco17: [1, 17, 3]"), "{stdout}");
    let (_, got) = Weights::open(&out).unwrap().f32("vertices").unwrap();
    let (_, want) = fx.f32(&format!("{case}.vertices")).unwrap();
    common::assert_close("cli vertices", &got, &want, 1e-5);
    let text = std::fs::read_to_string(&obj).unwrap();
    assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), 6890);
    assert_eq!(text.lines().filter(|l| l.starts_with("f ")).count(), 2 * 6890);
}

#[test]
fn eval_prints_mpjpe_and_pa_mpjpe_in_millimetres() {
    let dir = std::env::temp_dir().join(format!("posefuse-cli-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gt: Vec<f32> = seeded_tensor("gt", &[2, 17, 3], 1);
    // Everything 10 mm off along x: MPJPE 10 mm, and a translation aligns away entirely.
    let pred: Vec<f32> = gt
        .iter()
        .enumerate()
        .map(|(i, x)| if i % 3 == 0 { x + 0.01 } else { *x })
        .collect();
    let (p, g) = (dir.join("pred.safetensors"), dir.join("gt.safetensors"));
    save(&p, &[("joints".into(), vec![2, 17, 3], pred)]);
    save(&g, &[("joints".into(), vec![2, 17, 3], gt)]);
    let (code, stdout, stderr) = posefuse(&["eval", "--pred", p.to_str().unwrap(), "--gt", g.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains("2 poses x 17 joints: MPJPE 10.00 mm, PA-MPJPE 0.00 mm"),
        "{stdout}"
    );
    let (code, _, stderr) = posefuse(&[
        "eval",
        "--pred",
        p.to_str().unwrap(),
        "--gt",
        g.to_str().unwrap(),
        "--key",
        "nope",
    ]);
    assert_one_line_error("eval --key nope", exit::DATA, code, &stderr, &["nope"]);
}

#[test]
fn run_hmr2_with_smpl_writes_keypoints_and_meshes() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-hmr2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = common::fixture("hmr2_smpl_b2.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let (shape, image) = fx.f32("image").unwrap();
    let inputs = HashMap::from([("image".to_string(), shape.clone())]);
    let hmr2 = common::seeded_head_weights(meta, &models::expected_weights("hmr2", &config, &inputs, None).unwrap());
    let w_path = dir.join("hmr2.safetensors");
    save(&w_path, &hmr2);
    let smpl_path = dir.join("smpl.safetensors");
    save_synthetic_smpl(&smpl_path, meta["smpl_seed"].parse().unwrap());
    let in_path = dir.join("crop.safetensors");
    save(&in_path, &[("image".into(), shape, image)]);
    let cfg = dir.join("hmr2.json");
    std::fs::write(&cfg, config.to_string()).unwrap();
    let out = dir.join("pred.safetensors");
    let mesh = dir.join("body.ply");
    let (code, stdout, stderr) = posefuse(&[
        "run",
        "hmr2",
        "--config",
        cfg.to_str().unwrap(),
        "--weights",
        w_path.to_str().unwrap(),
        "--smpl",
        smpl_path.to_str().unwrap(),
        "--input",
        in_path.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--mesh",
        mesh.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("output keypoints2d: [2, 45, 2]"), "{stdout}");
    let (_, got) = Weights::open(&out).unwrap().f32("keypoints2d").unwrap();
    let (_, want) = fx.f32("keypoints2d").unwrap();
    common::assert_close("cli keypoints2d", &got, &want, common::REL_L2_TOL);
    for b in 0..2 {
        assert!(dir.join(format!("body_{b}.ply")).exists(), "mesh {b}");
    }
}

/// Writes an ASCII PLY point cloud.
fn save_ply(path: &Path, points: &[f32]) {
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len() / 3
    );
    for p in points.chunks(3) {
        text.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    std::fs::write(path, text).unwrap();
}

fn json_floats(v: &serde_json::Value) -> Vec<f32> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(json_floats).collect(),
        serde_json::Value::Number(n) => vec![n.as_f64().unwrap() as f32],
        other => panic!("not a number: {other}"),
    }
}

/// `posefuse pose` from files (PNG frame, box, PLY cloud, extrinsics JSON, weights, SMPL)
/// against tools/ref/gen_hmr2.py's pose case: ViTDetDataset's crop, the LiDAR transform and
/// centring, the reduced fusion model, SMPL and cam_crop_to_full. Tolerance: relative L2 1e-4.
#[test]
fn pose_from_files_matches_the_reference_pipeline() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-pose-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = common::fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let [h, w]: [usize; 2] = serde_json::from_str(&meta["frame"]).unwrap();
    let frame = dir.join("frame.png");
    image::RgbImage::from_raw(w as u32, h as u32, common::synthetic_frame(h, w))
        .unwrap()
        .save(&frame)
        .unwrap();
    let (_, raw) = fx.f32("raw_points").unwrap();
    let cloud = dir.join("person.ply");
    save_ply(&cloud, &raw);
    let extrinsics = dir.join("T.json");
    std::fs::write(&extrinsics, &meta["extrinsic"]).unwrap();
    let shapes = HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 512, 3]),
    ]);
    let lifnet = common::seeded_head_weights(
        meta,
        &models::expected_weights("lifnet", &config, &shapes, None).unwrap(),
    );
    let weights = dir.join("lifnet.safetensors");
    save(&weights, &lifnet);
    let smpl = dir.join("smpl.safetensors");
    save_synthetic_smpl(&smpl, meta["smpl_seed"].parse().unwrap());
    let cfg = dir.join("lifnet.json");
    std::fs::write(&cfg, config.to_string()).unwrap();
    let bbox: Vec<f64> = serde_json::from_str(&meta["bbox"]).unwrap();
    let bbox = bbox.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
    let mesh = dir.join("person.obj");
    let base = [
        "pose",
        "--image",
        frame.to_str().unwrap(),
        "--bbox",
        &bbox,
        "--points",
        cloud.to_str().unwrap(),
        "--extrinsics",
        extrinsics.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--weights",
        weights.to_str().unwrap(),
    ];
    let (json_path, overlay) = (dir.join("person.json"), dir.join("person.png"));
    let mut args = base.to_vec();
    args.extend([
        "--smpl",
        p(&smpl),
        "--mesh",
        p(&mesh),
        "--output",
        p(&json_path),
        "--overlay",
        p(&overlay),
    ]);
    let (code, stdout, stderr) = posefuse(&args);
    assert_eq!(code, Some(0), "{stderr}");
    // The JSON went to its file: stdout is empty, the notes are on stderr.
    assert!(stdout.is_empty(), "{stdout}");
    assert!(
        stderr.contains("adapter: ") && stderr.contains("mesh: ") && stderr.contains("person.json"),
        "{stderr}"
    );
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(json["schema"], "posefuse.pose/1");
    assert_eq!(json["joints_frame"], "camera");
    // The overlay: the frame, the box and the joints drawn in pure colours.
    let drawn = image::open(&overlay).unwrap().to_rgb8();
    assert_eq!((drawn.width() as usize, drawn.height() as usize), (w, h));
    let original = image::open(&frame).unwrap().to_rgb8();
    let changed: Vec<[u8; 3]> = drawn
        .pixels()
        .zip(original.pixels())
        .filter(|(d, o)| d != o)
        .map(|(d, _)| d.0)
        .collect();
    assert!(changed.iter().all(|c| *c == [0, 255, 0] || *c == [255, 0, 0]));
    assert!(
        changed.contains(&[0, 255, 0]) && changed.contains(&[255, 0, 0]),
        "box and joints drawn"
    );
    let root: Vec<f32> = serde_json::from_str(&meta["root"]).unwrap();
    common::assert_close("lidar root", &json_floats(&json["lidar"]["root"]), &root, 1e-6);
    for (key, name) in [
        ("betas", "betas"),
        ("pred_cam", "pred_cam"),
        ("global_orient", "global_orient"),
        ("body_pose", "body_pose"),
        ("camera_translation", "camera_translation"),
        ("joints", "joints_camera"),
        ("joints2d", "joints2d"),
    ] {
        let (_, want) = fx.f32(name).unwrap();
        let got = json_floats(&json[key]);
        let (max_abs, rel) = common::errors(&got, &want);
        println!("pose {key}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&format!("pose {key}"), &got, &want, common::REL_L2_TOL);
    }
    // The mesh: vertices in the frame's camera, the model file's faces.
    let obj = std::fs::read_to_string(&mesh).unwrap();
    let vertices: Vec<f32> = obj
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .flat_map(|l| l.split(' ').map(|v| v.parse::<f32>().unwrap()))
        .collect();
    let (_, want) = fx.f32("vertices_camera").unwrap();
    common::assert_close("pose mesh vertices", &vertices, &want, common::REL_L2_TOL);
    let (faces, _) = models::smpl::synthetic_model(6890, meta["smpl_seed"].parse().unwrap(), 10, 0)
        .unwrap()
        .i32("faces")
        .unwrap();
    assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), faces[0]);

    // Bad input: one line, non-zero exit.
    let empty = dir.join("empty.ply");
    save_ply(&empty, &[]);
    let mut args = base.to_vec();
    args[6] = empty.to_str().unwrap();
    let (code, _, stderr) = posefuse(&args);
    assert_one_line_error("empty cloud", exit::DATA, code, &stderr, &["point cloud is empty"]);
    let mut args = base.to_vec();
    args[4] = "10,10,5,40";
    let (code, _, stderr) = posefuse(&args);
    assert_one_line_usage_error("bbox x1 < x0", "pose", code, &stderr, &["--bbox", "x1 > x0"]);
    let mut args = base.to_vec();
    args.extend(["--out", mesh.to_str().unwrap()]);
    let (code, _, stderr) = posefuse(&args);
    assert_one_line_usage_error("--out without --smpl", "pose", code, &stderr, &["--out", "--smpl"]);
    let mut args = base.to_vec();
    args.extend(["--mesh", mesh.to_str().unwrap()]);
    let (code, _, stderr) = posefuse(&args);
    assert_one_line_usage_error("--mesh without --smpl", "pose", code, &stderr, &["--mesh", "--smpl"]);
    // HMR2 alone (--modality image) from the same weights needs no points.
    // `--output -`: stdout holds the JSON and nothing else.
    let image_only = [
        "pose",
        "--image",
        p(&frame),
        "--bbox",
        &bbox,
        "--config",
        p(&cfg),
        "--modality",
        "image",
        "--weights",
        p(&weights),
    ];
    let mut args = image_only.to_vec();
    args.extend(["--output", "-"]);
    let (code, stdout, stderr) = posefuse(&args);
    assert_eq!(code, Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(json["schema"], "posefuse.pose/1");
    assert_eq!(json["modality"], "image");
    assert!(json["lidar"].is_null() && json["joints"].is_null());
    assert_eq!(json_floats(&json["betas"]).len(), 10);
    assert!(stderr.contains("adapter: ") && !stdout.contains("adapter"), "{stderr}");
    // The old spellings, hidden aliases for one release: `--out M` is `--mesh M --output
    // M.json`, `--json P` is `--output P`.
    let old = dir.join("old.obj");
    let mut args = image_only.to_vec();
    args.extend(["--smpl", p(&smpl), "--out", p(&old)]);
    let (code, stdout, stderr) = posefuse(&args);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty(), "{stdout}");
    assert!(std::fs::read_to_string(&old).unwrap().starts_with("v "));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("old.json")).unwrap()).unwrap();
    assert_eq!(json["mesh"], p(&old));
    let (code, _, stderr) = posefuse(&[&args[..args.len() - 4], &["--json", p(&dir.join("p.json"))]].concat());
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(dir.join("p.json")).unwrap()).unwrap()
            ["modality"],
        "image"
    );
    let (code, help, _) = posefuse(&["pose", "--help"]);
    assert_eq!(code, Some(0));
    assert!(
        !help.contains("--out ") && !help.contains("--json"),
        "aliases are hidden: {help}"
    );
}

/// `run voxelposenet` on tensors against tools/ref/gen_rgbd.py, and `pose-rgbd` from a 16-bit
/// depth PNG and OpenPose JSON against the library on the same millimetre depth.
#[test]
fn voxelposenet_runner_and_pose_rgbd() {
    let _ = common::gpu();
    let dir = std::env::temp_dir().join(format!("posefuse-cli-rgbd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = common::fixture("rgbd.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let (k, s) = (18, config["grid_size"].as_u64().unwrap() as usize);
    let shapes = HashMap::from([("volume".to_string(), vec![1, 1 + k, s, s, s])]);
    let specs = models::expected_weights("voxelposenet-net", &config, &shapes, None).unwrap();
    let seed: u64 = meta["seed"].parse().unwrap();
    let weights: Vec<_> = specs
        .iter()
        .map(|(n, sh)| (n.clone(), sh.clone(), seeded_tensor(n, sh, seed)))
        .collect();
    let w_path = dir.join("vpn.safetensors");
    save(&w_path, &weights);
    let cfg = dir.join("vpn.json");
    std::fs::write(&cfg, config.to_string()).unwrap();
    let inputs: Vec<_> = ["depth", "keypoints2d", "intrinsics"]
        .iter()
        .map(|n| {
            let (sh, d) = fx.f32(n).unwrap();
            (n.to_string(), sh, d)
        })
        .collect();
    let in_path = dir.join("frame.safetensors");
    save(&in_path, &inputs);
    let out = dir.join("out.safetensors");
    let args = [
        "run",
        "voxelposenet",
        "--config",
        cfg.to_str().unwrap(),
        "--weights",
        w_path.to_str().unwrap(),
        "--input",
        in_path.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ];
    let (code, stdout, stderr) = posefuse(&args);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("3 of 4 people found"), "{stdout}");
    let result = Weights::open(&out).unwrap();
    for name in ["keypoints3d", "found"] {
        let (_, got) = result.f32(name).unwrap();
        let (_, want) = fx.f32(name).unwrap();
        common::assert_close(name, &got, &want, common::REL_L2_TOL);
    }

    // pose-rgbd: the depth in millimetres as a 16-bit PNG, keypoints as OpenPose JSON.
    let (ds, depth) = fx.f32("depth").unwrap();
    let mm: Vec<u16> = depth.iter().map(|d| (d * 1000.0).round() as u16).collect();
    let png = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(ds[1] as u32, ds[0] as u32, mm.clone())
        .unwrap()
        .save(&png)
        .unwrap();
    let (_, kp) = fx.f32("keypoints2d").unwrap();
    let people: Vec<serde_json::Value> = kp
        .chunks(k * 3)
        .map(|p| {
            let flat: Vec<serde_json::Value> = p
                .iter()
                .map(|&v| {
                    if v.is_finite() {
                        serde_json::json!(v)
                    } else {
                        serde_json::Value::Null
                    }
                })
                .collect();
            serde_json::json!({ "pose_keypoints_2d": flat })
        })
        .collect();
    let kp_path = dir.join("keypoints.json");
    std::fs::write(&kp_path, serde_json::json!({ "people": people }).to_string()).unwrap();
    let (_, intr) = fx.f32("intrinsics").unwrap();
    let intr_arg = intr.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
    let json_out = dir.join("people.json");
    let rgbd_args = [
        "pose-rgbd",
        "--depth",
        png.to_str().unwrap(),
        "--keypoints",
        kp_path.to_str().unwrap(),
        "--intrinsics",
        &intr_arg,
        "--weights",
        w_path.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        json_out.to_str().unwrap(),
    ];
    let (code, stdout, stderr) = posefuse(&rgbd_args);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty(), "{stdout}");
    assert!(stderr.contains("of 4 people found"), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json_out).unwrap()).unwrap();
    assert_eq!(json["schema"], "posefuse.pose-rgbd/1");
    // The library on the same millimetre depth.
    let mut est = posefuse::rgbd::VoxelPoseEstimator::new(
        &common::gpu(),
        &models::voxelposenet::Config::from_json(&config).unwrap(),
        Weights::open(&w_path).unwrap(),
    )
    .unwrap();
    let depth_mm = posefuse::rgbd::DepthMap::from_millimetres(ds[1], ds[0], &mm).unwrap();
    let people_in: Vec<Vec<[f32; 3]>> = kp
        .chunks(k * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    let lib = est
        .estimate(&depth_mm, &people_in, [intr[0], intr[1], intr[2], intr[3]])
        .unwrap();
    for (p, person) in lib.iter().enumerate() {
        assert_eq!(json["people"][p]["found"], person.found, "person {p}");
        let got: Vec<f32> = json_floats(&json["people"][p]["keypoints3d"]);
        let want: Vec<f32> = person.keypoints3d.iter().flatten().copied().collect();
        assert_eq!(got, want, "person {p}");
    }
    // `--output -` (the default): the same JSON on stdout, and nothing else there.
    let (code, stdout, stderr) = posefuse(&rgbd_args[..rgbd_args.len() - 2]);
    assert_eq!(code, Some(0), "{stderr}");
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(printed, json);
    // A colour PNG is not a depth map; a wrong keypoint count names the expected K.
    let colour = dir.join("colour.png");
    image::RgbImage::new(4, 4).save(&colour).unwrap();
    let mut bad = rgbd_args.to_vec();
    bad[2] = colour.to_str().unwrap();
    let (code, _, stderr) = posefuse(&bad);
    assert_one_line_error("colour PNG", exit::DATA, code, &stderr, &["16-bit"]);
    std::fs::write(&kp_path, r#"{"people": [{"pose_keypoints_2d": [1, 2, 0.5]}]}"#).unwrap();
    let (code, _, stderr) = posefuse(&rgbd_args);
    assert_one_line_error("1 keypoint", exit::DATA, code, &stderr, &["expected 18 keypoints"]);
}

// ---- Write guarantees (issue 10, section 2) and input checks (sections 3 and 4). ----

/// The names in `dir`, sorted (a temporary file left behind shows up here).
fn names_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `run smpl` inputs from the smplx fixture: (config, model file, input tensors).
fn smpl_case(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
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
fn run_smpl_args(cfg: &Path, model: &Path, input: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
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

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// A small ASCII PLY cloud.
fn small_cloud(dir: &Path) -> std::path::PathBuf {
    let cloud = dir.join("cloud.ply");
    save_ply(&cloud, &seeded_tensor("cloud", &[40, 3], 9));
    cloud
}

/// A weights file that checks of the other inputs must never get to: 1 GiB of zeros (sparse),
/// not even a safetensors header. A check made only after loading the weights fails on it
/// (exit 65, "not a valid safetensors file") instead of naming the input.
fn unread_weights(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("never-read.safetensors");
    std::fs::File::create(&path).unwrap().set_len(1 << 30).unwrap();
    path
}

/// An output that is a file the command reads (also through a hard or symbolic link) is a
/// one-line error naming both paths, and the input stays byte for byte what it was. Before:
/// `run smpl --output` onto its own model file died of SIGBUS with the file truncated, and
/// `lidar` overwrote its cloud.
#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_is_unchanged() {
    let dir = test_dir("cli", "same-file");
    let (cfg, model, input) = smpl_case(&dir);
    let cloud = small_cloud(&dir);
    let hard = dir.join("hard.ply");
    std::fs::hard_link(&cloud, &hard).unwrap();
    let smpl_copy = dir.join("smpl_copy.safetensors");
    std::fs::copy(&model, &smpl_copy).unwrap();
    let soft = dir.join("soft.safetensors");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&model, &soft).unwrap();
    let keypoints = dir.join("kp.json");
    std::fs::write(&keypoints, r#"{"people": []}"#).unwrap();
    let depth = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(4, 4, vec![1000u16; 16])
        .unwrap()
        .save(&depth)
        .unwrap();
    let frame = dir.join("frame.png");
    image::RgbImage::new(32, 24).save(&frame).unwrap();
    let run_smpl = |output: &Path, extra: &[&str]| run_smpl_args(&cfg, &model, &input, output, extra);
    let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut cases: Vec<(&Path, Vec<String>)> = vec![
        (&model, run_smpl(&model, &[])),
        (&input, run_smpl(&input, &[])),
        (&cfg, run_smpl(&cfg, &[])),
        (&smpl_copy, run_smpl(&smpl_copy, &["--smpl", p(&smpl_copy)])),
        (&cloud, strings(&["lidar", p(&cloud), "--output", p(&cloud)])),
        (&cloud, strings(&["lidar", p(&cloud), "--output", p(&hard)])),
        (
            &keypoints,
            strings(&[
                "pose-rgbd",
                "--depth",
                p(&depth),
                "--keypoints",
                p(&keypoints),
                "--intrinsics",
                "100,100,2,2",
                "--weights",
                p(&model),
                "--out",
                p(&keypoints),
            ]),
        ),
        (
            &frame,
            strings(&[
                "pose",
                "--modality",
                "image",
                "--image",
                p(&frame),
                "--bbox",
                "1,1,20,20",
                "--weights",
                p(&model),
                "--json",
                p(&frame),
            ]),
        ),
    ];
    #[cfg(unix)]
    cases.push((&model, run_smpl(&soft, &[])));
    for (victim, args) in &cases {
        let before = std::fs::read(victim).unwrap();
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args));
        assert_one_line_error(
            &format!("{args:?}"),
            exit::CANT_CREATE,
            code,
            &stderr,
            &["same file", p(victim)],
        );
        assert!(
            std::fs::read(victim).unwrap() == before,
            "{args:?}: {} changed",
            victim.display()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Is process `pid` part way through writing a file in `dir`: an fd open for writing there
/// whose offset is past 0 and short of `total` bytes?
#[cfg(target_os = "linux")]
fn writing_in(pid: u32, dir: &Path, total: u64) -> bool {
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

/// SIGKILL while the output is being written (caught through /proc: a file open for writing
/// in the directory, part written) leaves the previous file byte for byte and nothing else
/// in the directory. Before: the output was truncated when opened, so the kill left a partial
/// file under the final name.
#[cfg(target_os = "linux")]
#[test]
fn a_run_killed_while_writing_leaves_the_previous_file_intact() {
    let dir = test_dir("cli", "kill");
    let dir = std::fs::canonicalize(&dir).unwrap();
    let cloud = small_cloud(&dir);
    let out = dir.join("points.safetensors");
    let (code, _, stderr) = posefuse(&["lidar", p(&cloud), "--output", p(&out), "--points", "64"]);
    assert_eq!(code, Some(0), "{stderr}");
    let previous = std::fs::read(&out).unwrap();
    let names = names_in(&dir);
    // 4 M points: a 48 MB file, written in tens of milliseconds.
    let n: u64 = 4_000_000;
    let mut caught = 0;
    for _attempt in 0..8 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_posefuse"))
            .args(["lidar", p(&cloud), "--output", p(&out), "--points", &n.to_string()])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        let killed = loop {
            if child.try_wait().unwrap().is_some() {
                break false;
            }
            if writing_in(child.id(), &dir, 12 * n) {
                child.kill().unwrap();
                break true;
            }
            assert!(start.elapsed().as_secs() < 120, "the writer never finished");
        };
        child.wait().unwrap();
        if killed {
            caught += 1;
            assert!(
                std::fs::read(&out).unwrap() == previous,
                "killed while writing: the previous file changed"
            );
            assert_eq!(names_in(&dir), names, "killed while writing: files left behind");
            if caught == 3 {
                break;
            }
        } else {
            // Finished before it was caught: a complete new file, then the old one again.
            assert_eq!(
                Weights::open(&out).unwrap().shape("points").unwrap(),
                [1, n as usize, 3]
            );
            std::fs::write(&out, &previous).unwrap();
        }
    }
    assert!(caught > 0, "no run was caught while writing");
    std::fs::remove_dir_all(&dir).ok();
}

/// Runs the binary under `sh -c 'ulimit -f BLOCKS; exec ...'` (512-byte blocks).
fn under_ulimit_f(blocks: usize, args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(
        Command::new("sh")
            .arg("-c")
            .arg(format!("ulimit -f {blocks}; exec \"$0\" \"$@\""))
            .arg(env!("CARGO_BIN_EXE_posefuse"))
            .args(args)
            .env("MESA_SHADER_CACHE_DISABLE", "true"),
    )
}

/// A write past `ulimit -f` (SIGXFSZ) is a one-line "File too large" error; the previous
/// file is intact and no temporary file remains. Before: SIGXFSZ killed the process with the
/// output truncated at the limit.
#[test]
fn a_write_past_ulimit_f_keeps_the_previous_file() {
    let dir = test_dir("cli", "ulimit");
    let cloud = small_cloud(&dir);
    let out = dir.join("points.safetensors");
    let (code, _, stderr) = posefuse(&["lidar", p(&cloud), "--output", p(&out), "--points", "64"]);
    assert_eq!(code, Some(0), "{stderr}");
    let previous = std::fs::read(&out).unwrap();
    let names = names_in(&dir);
    // 100 000 points: 1.2 MB against a 32 KiB limit.
    let (code, _, stderr) = under_ulimit_f(64, &["lidar", p(&cloud), "--output", p(&out), "--num-points", "100000"]);
    assert_one_line_error(
        "ulimit -f",
        exit::CANT_CREATE,
        code,
        &stderr,
        &[p(&out), "File too large"],
    );
    assert!(std::fs::read(&out).unwrap() == previous, "the previous file changed");
    assert_eq!(names_in(&dir), names, "files left behind");
    std::fs::remove_dir_all(&dir).ok();
}

/// A command writing several files replaces none when one fails: a bad `--mesh` extension or
/// directory is refused before any work, and a mesh that fails while being written (past
/// `ulimit -f`, after the outputs were staged) leaves the existing `--output` untouched.
/// Before: the outputs were written first, then the mesh failed.
#[test]
fn a_failing_mesh_leaves_the_existing_output_untouched() {
    let _ = common::gpu();
    let dir = test_dir("cli", "mesh-fail");
    let (cfg, model, input) = smpl_case(&dir);
    let out = dir.join("body.safetensors");
    std::fs::write(&out, b"the previous output").unwrap();
    let args = |mesh: &Path| run_smpl_args(&cfg, &model, &input, &out, &["--mesh", p(mesh)]);
    let names = names_in(&dir);
    for (mesh, want, needle) in [
        // A bad extension is a bad flag value; a missing directory cannot take the output.
        (dir.join("body.stl"), exit::USAGE, "expected .obj or .ply"),
        (
            dir.join("missing").join("body.obj"),
            exit::CANT_CREATE,
            "does not exist",
        ),
    ] {
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args(&mesh)));
        assert_one_line_error(&mesh.display().to_string(), want, code, &stderr, &[p(&mesh), needle]);
        assert_eq!(std::fs::read(&out).unwrap(), b"the previous output");
        assert_eq!(names_in(&dir), names);
    }
    // The safetensors output (about 84 KB) fits under 200 KiB, the OBJ (about 470 KB) does not.
    let mesh = dir.join("body.obj");
    let a = args(&mesh);
    let (code, _, stderr) = under_ulimit_f(400, &a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_one_line_error(
        "ulimit -f mesh",
        exit::CANT_CREATE,
        code,
        &stderr,
        &[p(&mesh), "File too large"],
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"the previous output");
    assert_eq!(names_in(&dir), names, "files left behind");
    // Without the limit both are written.
    let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&a));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(Weights::open(&out).unwrap().shape("vertices").is_some());
    assert!(std::fs::read_to_string(&mesh).unwrap().starts_with("v "));
    std::fs::remove_dir_all(&dir).ok();
}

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

// ---- Issue 12: one grammar, machine-readable output, exit codes, checks up front. ----

/// Runs the binary with extra environment variables.
fn posefuse_env(env: &[(&str, &str)], args: &[&str]) -> (Option<i32>, String, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_posefuse"));
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    run_cmd(&mut cmd)
}

/// 66 for a missing (or directory) input, 69 when no adapter matches (`WGPU_ADAPTER_NAME`,
/// which the engine honours) with nothing written, 74 when standard output cannot be
/// written. (70, an internal error, has no trigger in a correct binary: its mapping and the
/// panic path are unit tests in src/cli.)
#[test]
fn exit_codes_for_missing_inputs_no_adapter_and_io_errors() {
    let dir = test_dir("cli", "exit-codes");
    let (cfg, model, input) = smpl_case(&dir);
    let out = dir.join("out.safetensors");
    let missing = dir.join("missing.ply");
    let (code, _, stderr) = posefuse(&["lidar", p(&missing), "--output", p(&out)]);
    assert_one_line_error(
        "missing cloud",
        exit::NO_INPUT,
        code,
        &stderr,
        &[p(&missing), "no such file"],
    );
    let nope = dir.join("nope.safetensors");
    let (code, _, stderr) = posefuse(&strs(&run_smpl_args(&cfg, &nope, &input, &out, &[])));
    assert_one_line_error(
        "missing weights",
        exit::NO_INPUT,
        code,
        &stderr,
        &["--weights", p(&nope)],
    );
    let (code, _, stderr) = posefuse(&["eval", "--pred", p(&dir), "--gt", p(&input)]);
    assert_one_line_error(
        "directory",
        exit::NO_INPUT,
        code,
        &stderr,
        &["--pred", "is a directory"],
    );

    let no_adapter = [("WGPU_ADAPTER_NAME", "no-such-adapter-posefuse")];
    for args in [vec!["info"], vec!["info", "--json"]] {
        let (code, stdout, stderr) = posefuse_env(&no_adapter, &args);
        assert_one_line_error(
            "no adapter",
            exit::UNAVAILABLE,
            code,
            &stderr,
            &["no GPU adapter", "no-such-adapter"],
        );
        assert!(stdout.is_empty(), "{stdout}");
    }
    let (code, _, stderr) = posefuse_env(&no_adapter, &strs(&run_smpl_args(&cfg, &model, &input, &out, &[])));
    assert_one_line_error("run, no adapter", exit::UNAVAILABLE, code, &stderr, &["no GPU adapter"]);
    assert!(!out.exists());

    #[cfg(target_os = "linux")]
    for args in [
        vec!["completions", "bash"],
        vec!["keys", "smpl", "--config", p(&cfg), "--weights", p(&model)],
    ] {
        let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let (code, _, stderr) = run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&args).stdout(full));
        assert_one_line_error("stdout /dev/full", exit::IO, code, &stderr, &["standard output"]);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Flags are parsed and checked, inputs found and outputs planned before any file is read:
/// with a weights file that is not even safetensors (or none at all), each of these fails
/// at once with the flag's own error, not after loading or compiling.
#[test]
fn flags_and_outputs_are_checked_before_anything_is_loaded() {
    let dir = test_dir("cli", "up-front");
    let weights = unread_weights(&dir);
    let (cfg, _, input) = smpl_case(&dir);
    let frame = dir.join("frame.png");
    image::RgbImage::new(64, 48).save(&frame).unwrap();
    let cloud = small_cloud(&dir);
    let absent = dir.join("absent.safetensors");
    let out = dir.join("out.safetensors");
    let gone = dir.join("gone").join("x.json");
    let image_pose = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "pose",
            "--modality",
            "image",
            "--image",
            p(&frame),
            "--weights",
            p(&weights),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let usage: Vec<(Vec<String>, &str, Vec<&str>)> = vec![
        (
            image_pose(&["--bbox", "1,2,3"]),
            "pose",
            vec!["--bbox", "expected 4", "found 3"],
        ),
        (image_pose(&["--bbox", "1,2,x,4"]), "pose", vec!["--bbox", "'x'"]),
        (image_pose(&["--bbox", "40,10,5,30"]), "pose", vec!["--bbox", "x1 > x0"]),
        // Without --config the modality is the default config's (fusion), known up front.
        (
            vec!["pose".into(), "--weights".into(), p(&absent).into()],
            "pose",
            vec!["--image", "required for modality fusion"],
        ),
        (
            image_pose(&["--bbox", "1,1,20,20", "--mesh", "m.stl"]),
            "pose",
            vec!["--mesh", "m.stl"],
        ),
        (
            image_pose(&["--bbox", "1,1,20,20", "--overlay", "o.jpg"]),
            "pose",
            vec!["--overlay", ".png"],
        ),
        (
            [
                "pose",
                "--modality",
                "lidar",
                "--points",
                p(&cloud),
                "--weights",
                p(&absent),
                "--extrinsics",
                "1,0,0",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            "pose",
            vec!["--extrinsics", "16", "found 3 numbers"],
        ),
        (
            [
                "pose-rgbd",
                "--depth",
                "d.png",
                "--keypoints",
                "k.json",
                "--intrinsics",
                "0,100,4,4",
                "--weights",
                p(&absent),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            "pose-rgbd",
            vec!["--intrinsics", "normal positive"],
        ),
        (
            ["eval", "--pred", "a", "--gt", "b", "--mm-per-unit", "0"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            "eval",
            vec!["--mm-per-unit", "> 0"],
        ),
        (
            ["lidar", p(&cloud), "--output", p(&out), "--root", "-1,2"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            "lidar",
            vec!["--root", "expected 3", "found 2"],
        ),
        (
            [
                "run",
                "voxelposenet",
                "--config",
                "c",
                "--weights",
                "w",
                "--input",
                "i",
                "--output",
                "o",
                "--runs",
                "2",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            "run",
            vec!["--runs", "pipeline"],
        ),
        (
            run_smpl_args(&cfg, &absent, &input, &out, &["--runs", "0"]),
            "run",
            vec!["--runs", "'0'"],
        ),
        (
            run_smpl_args(&cfg, &absent, &input, Path::new("-"), &[]),
            "run",
            vec!["--output", "standard output"],
        ),
    ];
    for (args, sub, needles) in &usage {
        let t = std::time::Instant::now();
        let (code, _, stderr) = posefuse(&strs(args));
        assert_one_line_usage_error(&format!("{args:?}"), sub, code, &stderr, needles);
        assert!(t.elapsed().as_secs() < 10, "{args:?}: {:?}", t.elapsed());
    }
    // Outputs: planned before the weights are read (they would fail with 65).
    for (args, needles) in [
        (
            run_smpl_args(&cfg, &weights, &input, &dir.join("gone").join("out.safetensors"), &[]),
            vec!["does not exist"],
        ),
        (
            run_smpl_args(&cfg, &weights, &input, &out, &["--trace", p(&gone)]),
            vec![p(&gone), "does not exist"],
        ),
        (
            image_pose(&["--bbox", "1,1,20,20", "--output", p(&gone)]),
            vec![p(&gone), "does not exist"],
        ),
        (
            run_smpl_args(&cfg, &weights, &input, &out, &["--trace", p(&input)]),
            vec![p(&input), "same file"],
        ),
    ] {
        let (code, _, stderr) = posefuse(&strs(&args));
        assert_one_line_error(&format!("{args:?}"), exit::CANT_CREATE, code, &stderr, &needles);
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// Every `--json` prints exactly one JSON document on stdout with a `schema`; `run --runs`
/// reports the timings and `lidar` takes `--extrinsics` as a file as well as inline.
#[test]
fn json_records_carry_a_schema_and_nothing_else_is_on_stdout() {
    let _ = common::gpu();
    let dir = test_dir("cli", "json");
    let (cfg, model, input) = smpl_case(&dir);
    let out = dir.join("body.safetensors");
    let record = |args: &[&str], schema: &str| -> serde_json::Value {
        let (code, stdout, stderr) = posefuse(args);
        assert_eq!(code, Some(0), "{args:?}: {stderr}");
        let v: serde_json::Value =
            serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{args:?}: {e}: stdout {stdout:?}"));
        assert_eq!(v["schema"], schema, "{args:?}");
        v
    };
    let info = record(&["info", "--json"], "posefuse.info/1");
    assert!(info["adapter"]["name"].is_string() && info["limits"]["max_storage_buffer_binding_size"].is_u64());
    assert!(info["features"].is_array());
    let info = record(&["info", "--format", "json"], "posefuse.info/1");
    assert!(info["adapter"]["backend"].is_string());
    let keys = record(
        &["keys", "smpl", "--config", p(&cfg), "--weights", p(&model), "--json"],
        "posefuse.keys/1",
    );
    assert!(keys["weights"]
        .as_array()
        .unwrap()
        .iter()
        .any(|k| k["key"] == "v_template"));
    let run = record(
        &strs(&run_smpl_args(&cfg, &model, &input, &out, &["--runs", "2", "--json"])),
        "posefuse.run/1",
    );
    assert_eq!(run["model"], "smpl");
    assert_eq!(run["bench"]["runs"], 2);
    assert_eq!(run["bench"]["times_ms"].as_array().unwrap().len(), 2);
    assert!(run["bench"]["median_ms"].as_f64().unwrap() > 0.0 && run["cold_start_ms"].as_f64().unwrap() > 0.0);
    assert!(run["memory"]["nodes"].as_u64().unwrap() > 0);
    assert!(run["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .any(|o| o["name"] == "vertices" && o["dtype"] == "f32"));
    assert!(Weights::open(&out).unwrap().shape("vertices").is_some());
    // The old spelling --bench still counts the runs.
    let run = record(
        &strs(&run_smpl_args(&cfg, &model, &input, &out, &["--bench", "1", "--json"])),
        "posefuse.run/1",
    );
    assert_eq!(run["bench"]["runs"], 1);

    let cloud = small_cloud(&dir);
    let points = dir.join("points.safetensors");
    let t = dir.join("T.json");
    std::fs::write(&t, "[[1, 0, 0, 0], [0, 1, 0, 0.5], [0, 0, 1, 0], [0, 0, 0, 1]]").unwrap();
    let inline = "1,0,0,0,0,1,0,0.5,0,0,1,0,0,0,0,1";
    let mut clouds = Vec::new();
    for e in [p(&t), inline] {
        let l = record(
            &[
                "lidar",
                p(&cloud),
                "--output",
                p(&points),
                "--extrinsics",
                e,
                "--num-points",
                "64",
                "--json",
            ],
            "posefuse.lidar/1",
        );
        assert_eq!(
            (l["read"].as_u64(), l["points"].as_u64(), l["padded"].as_u64()),
            (Some(40), Some(64), Some(24))
        );
        clouds.push(Weights::open(&points).unwrap().f32("points").unwrap().1);
    }
    assert_eq!(clouds[0], clouds[1], "a JSON file and the same 16 numbers inline");

    let bench = record(&["bench", "--runs", "1", "--json"], "posefuse.bench/1");
    assert_eq!(bench["tokens"]["shape"], serde_json::json!([1, 193, 384]));
    assert_eq!(bench["warm"]["runs"], 1);
    std::fs::remove_dir_all(&dir).ok();
}

/// `run --profile --trace` writes a Chrome trace (trace-event JSON): one complete event per
/// profiled node at the GPU time it began (in dispatch order, none overlapping the next), and
/// stage events covering them; the `--json` record and
/// the text report agree with it.
#[test]
fn run_trace_writes_a_chrome_trace_with_one_event_per_node() {
    let _ = common::gpu();
    let dir = test_dir("cli", "trace");
    let (cfg, model, input) = smpl_case(&dir);
    let (out, trace) = (dir.join("body.safetensors"), dir.join("trace.json"));
    let (code, stdout, stderr) = posefuse(&strs(&run_smpl_args(
        &cfg,
        &model,
        &input,
        &out,
        &["--profile", "--trace", p(&trace), "--json"],
    )));
    assert_eq!(code, Some(0), "{stderr}");
    let record: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let nodes = record["profile"]["nodes"].as_u64().unwrap() as usize;
    assert!(nodes > 3, "{record}");
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&trace).unwrap()).unwrap();
    assert_eq!(t["otherData"]["schema"], "posefuse.trace/1");
    let events = t["traceEvents"].as_array().unwrap();
    for e in events {
        assert_eq!(e["ph"], "X", "{e}");
        assert!(
            e["name"].is_string() && e["cat"].is_string() && e["pid"].is_u64() && e["tid"].is_u64(),
            "{e}"
        );
        assert!(
            e["ts"].as_f64().unwrap() >= 0.0 && e["dur"].as_f64().unwrap() >= 0.0,
            "{e}"
        );
    }
    let node_events: Vec<&serde_json::Value> = events.iter().filter(|e| e["cat"] == "node").collect();
    assert_eq!(node_events.len(), nodes);
    assert_eq!(node_events[0]["ts"], 0.0);
    for w in node_events.windows(2) {
        let end = w[0]["ts"].as_f64().unwrap() + w[0]["dur"].as_f64().unwrap();
        // The passes run in order on one queue; 0.01 µs of clock rounding allowed.
        assert!(
            w[1]["ts"].as_f64().unwrap() >= end - 0.01,
            "in order: {} {}",
            w[0],
            w[1]
        );
    }
    let span = t["otherData"]["gpu_span_us"].as_f64().unwrap();
    assert!(
        span >= t["otherData"]["gpu_total_us"].as_f64().unwrap() - 0.01,
        "{}",
        t["otherData"]
    );
    let stages: Vec<&str> = record["profile"]["by_stage"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["stage"].as_str().unwrap())
        .collect();
    let stage_events: Vec<&serde_json::Value> = events.iter().filter(|e| e["cat"] == "stage").collect();
    assert!(!stage_events.is_empty());
    assert!(stage_events
        .iter()
        .all(|e| stages.contains(&e["name"].as_str().unwrap())));
    let covered: u64 = stage_events.iter().map(|e| e["args"]["nodes"].as_u64().unwrap()).sum();
    assert_eq!(covered as usize, nodes);
    // The text report of the same run.
    let (code, stdout, stderr) = posefuse(&strs(&run_smpl_args(
        &cfg,
        &model,
        &input,
        &out,
        &["--trace", p(&trace)],
    )));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("profile: {nodes} nodes")) && stdout.contains("by stage:"),
        "{stdout}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `eval` prints a table per metric (and per joint), or JSON, or CSV; `--output` writes the
/// JSON record.
#[test]
fn eval_reports_a_table_json_and_csv_per_metric_and_per_joint() {
    let dir = test_dir("cli", "eval-formats");
    let gt: Vec<f32> = seeded_tensor("gt", &[2, 17, 3], 1);
    // Joint j is (j + 1) mm off along x in both poses: MPJPE of joint j is j + 1 mm, the mean 9 mm.
    let pred: Vec<f32> = gt
        .iter()
        .enumerate()
        .map(|(i, x)| {
            if i % 3 == 0 {
                x + 0.001 * ((i / 3) % 17 + 1) as f32
            } else {
                *x
            }
        })
        .collect();
    let (pred_path, gt_path) = (dir.join("pred.safetensors"), dir.join("gt.safetensors"));
    save(&pred_path, &[("joints".into(), vec![2, 17, 3], pred)]);
    save(&gt_path, &[("joints".into(), vec![2, 17, 3], gt)]);
    let eval = |extra: &[&str]| {
        let mut a = vec!["eval", "--pred", p(&pred_path), "--gt", p(&gt_path)];
        a.extend(extra);
        let (code, stdout, stderr) = posefuse(&a);
        assert_eq!(code, Some(0), "{a:?}: {stderr}");
        stdout
    };
    let close = |v: &serde_json::Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-3;

    let table = eval(&["--per-joint"]);
    assert!(table.contains("2 poses x 17 joints: MPJPE 9.00 mm"), "{table}");
    assert!(table.contains("metric (mm)") && table.contains("PA-MPJPE"), "{table}");
    let rows: Vec<&str> = table
        .lines()
        .skip_while(|l| !l.starts_with("joint"))
        .skip(1)
        .take_while(|l| l.chars().next().is_some_and(|c| c.is_ascii_digit()))
        .collect();
    assert_eq!(rows.len(), 17, "{table}");
    assert!(rows[16].split_whitespace().nth(1) == Some("17.00"), "{table}");

    let json: serde_json::Value = serde_json::from_str(&eval(&["--json", "--per-joint"])).unwrap();
    assert_eq!(json["schema"], "posefuse.eval/1");
    assert_eq!((json["poses"].as_u64(), json["joints"].as_u64()), (Some(2), Some(17)));
    assert!(
        close(&json["mpjpe"]["mean"], 9.0) && close(&json["mpjpe"]["max"], 9.0),
        "{json}"
    );
    assert!(json["pa_mpjpe"]["mean"].as_f64().unwrap() <= json["mpjpe"]["mean"].as_f64().unwrap());
    let per_joint = json["per_joint"].as_array().unwrap();
    assert_eq!(per_joint.len(), 17);
    for (j, row) in per_joint.iter().enumerate() {
        assert_eq!(row["joint"], j);
        assert!(close(&row["mpjpe"]["mean"], j as f64 + 1.0), "{row}");
    }
    let plain: serde_json::Value = serde_json::from_str(&eval(&["--format", "json"])).unwrap();
    assert!(plain["per_joint"].is_null() && close(&plain["mpjpe"]["mean"], 9.0));

    let csv = eval(&["--csv", "--per-joint"]);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "joint,metric,mean_mm,median_mm,min_mm,max_mm");
    assert_eq!(lines.len(), 1 + 2 + 2 * 17, "{csv}");
    let row = |joint: &str, metric: &str| -> Vec<f64> {
        let l = lines
            .iter()
            .find(|l| l.starts_with(&format!("{joint},{metric},")))
            .unwrap_or_else(|| panic!("{joint} {metric}: {csv}"));
        l.split(',').skip(2).map(|v| v.parse().unwrap()).collect()
    };
    assert!((row("all", "mpjpe")[0] - 9.0).abs() < 1e-3);
    assert!((row("4", "mpjpe")[0] - 5.0).abs() < 1e-3);
    assert_eq!(row("all", "pa_mpjpe").len(), 4);
    assert_eq!(eval(&["--format", "csv"]).lines().count(), 3);

    let file = dir.join("metrics.json");
    let table = eval(&["--output", p(&file)]);
    assert!(table.contains("MPJPE"), "{table}");
    let written: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(written, plain);
    let stdout: serde_json::Value = serde_json::from_str(&eval(&["--output", "-"])).unwrap();
    assert_eq!(stdout, plain);
    let (code, _, stderr) = posefuse(&["eval", "--pred", p(&pred_path), "--gt", p(&gt_path), "--json", "--csv"]);
    assert_one_line_usage_error("--json --csv", "eval", code, &stderr, &["--csv"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// `posefuse completions bash|zsh|fish` prints a script naming the commands; every
/// subcommand's help has an example and lists its closed choices; old spellings are hidden.
#[test]
fn completions_and_help() {
    for shell in ["bash", "zsh", "fish"] {
        let (code, stdout, stderr) = posefuse(&["completions", shell]);
        assert_eq!(code, Some(0), "{stderr}");
        assert!(stdout.len() > 1000, "{shell}: {stdout}");
        for word in ["posefuse", "pose-rgbd", "num-points", "voxelposenet", "fusion"] {
            assert!(stdout.contains(word), "{shell}: no {word}");
        }
    }
    let (code, _, stderr) = posefuse(&["completions", "tcsh"]);
    assert_one_line_usage_error("tcsh", "completions", code, &stderr, &["tcsh", "bash"]);
    for sub in [
        "run",
        "pose",
        "pose-rgbd",
        "eval",
        "lidar",
        "info",
        "keypoints",
        "demo",
        "bench",
        "keys",
        "completions",
    ] {
        let (code, help, _) = posefuse(&[sub, "--help"]);
        assert_eq!(code, Some(0));
        assert!(help.contains(&format!("Example: posefuse {sub} ")), "{sub}: {help}");
    }
    let (_, help, _) = posefuse(&["run", "--help"]);
    assert!(
        help.contains("voxelposenet") && help.contains("--runs") && !help.contains("--bench"),
        "{help}"
    );
    let (_, help, _) = posefuse(&["bench", "--help"]);
    assert!(help.contains("small") && help.contains("huge"), "{help}");
    let (_, help, _) = posefuse(&["demo", "--help"]);
    assert!(help.contains("lite") && help.contains("heavy"), "{help}");
    let (_, help, _) = posefuse(&["lidar", "--help"]);
    assert!(!help.contains("--points") && help.contains("--num-points"), "{help}");
    assert!(
        help.lines()
            .filter(|l| l.contains("--extrinsic"))
            .all(|l| l.contains("--extrinsics")),
        "{help}"
    );
    let (_, help, _) = posefuse(&["--help"]);
    assert!(help.contains("Exit codes:") && help.contains("69"), "{help}");
}

/// `posefuse view` runs the viewer program with the arguments as given and exits with its
/// code; a viewer that cannot be started is one line and 69. `$POSEFUSE_VIEWER` stands in for
/// the viewer here (a shell), so the test needs no window.
#[test]
fn view_runs_the_viewer_with_its_arguments_and_exit_code() {
    let view = |viewer: &str, args: &[&str]| {
        run_cmd(
            Command::new(env!("CARGO_BIN_EXE_posefuse"))
                .arg("view")
                .args(args)
                .env("POSEFUSE_VIEWER", viewer),
        )
    };
    let (code, stdout, _) = view("/bin/sh", &["-c", "echo \"$0|$1\"; exit 7", "--image", "a b.png"]);
    assert_eq!(code, Some(7));
    assert_eq!(stdout, "--image|a b.png\n");
    let (code, _, stderr) = view("/nonexistent/posefuse-viewer", &["--image", "x.png"]);
    assert_one_line_error(
        "view without a viewer",
        exit::UNAVAILABLE,
        code,
        &stderr,
        &["/nonexistent/posefuse-viewer: cannot be started"],
    );
}
