//! `posefuse pose-object --model densefusion | dttdnet` and the facade under it
//! (`posefuse::object_dense`), on seeded weights of reduced configs (DenseFusion: O = 3,
//! 2 refinements, N = 50, as tests/densefusion_golden.rs's reduced case; DTTDNet: N = 16,
//! O = 2, one layer each, with the filter) and a synthetic 64 × 48 frame, depth and mask.
//! The networks' numbers are whatever seeded weights give: these tests check that the
//! command writes the facade's pose, that the facade runs `posefuse run`'s graph on the inputs
//! it prepares (per-point outputs and the refined pose), the crop and sampling, and the errors.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{exit, p, run_cmd};
use posefuse::engine::{Gpu, Weights};
use posefuse::models::{self, densefusion, dttdnet, pose_math};
use posefuse::object_dense::{DenseFrame, DenseNetwork, DensePose, DensePoseEstimator, ObjectRegion};
use posefuse::rgbd::DepthMap;

const W: usize = 64;
const H: usize = 48;
/// The mask: columns 20..40, rows 12..30.
const MASK: [usize; 4] = [20, 12, 40, 30];

fn posefuse() -> Command {
    Command::new(env!("CARGO_BIN_EXE_posefuse"))
}

fn df_config() -> serde_json::Value {
    serde_json::json!({"num_obj": 3, "refine_iterations": 2})
}

fn dt_config() -> serde_json::Value {
    serde_json::json!({"num_points": 16, "num_obj": 2, "base_latent": 16, "embedding_dim": 32,
        "layer_num_m": 1, "layer_num_p": 1})
}

/// Seeded weights and the config for `model`, as files in `dir`.
fn model_files(dir: &Path, model: &str) -> (PathBuf, PathBuf) {
    let cfg = if model == "densefusion" {
        df_config()
    } else {
        dt_config()
    };
    let specs = models::expected_weights(model, &cfg, &common::object_pose_shapes(40, 40, 16), None).unwrap();
    let floats: Vec<(String, Vec<usize>, Vec<f32>)> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), posefuse::engine::weights::seeded_tensor(k, s, 5)))
        .collect();
    let (w, c) = (
        dir.join(format!("{model}.safetensors")),
        dir.join(format!("{model}-config.json")),
    );
    common::save_mixed(&w, &floats, &[]);
    std::fs::write(&c, cfg.to_string()).unwrap();
    (w, c)
}

fn rgb() -> Vec<u8> {
    (0..W * H)
        .flat_map(|i| {
            let (x, y) = (i % W, i / W);
            [(x * 4) as u8, (y * 5) as u8, ((x + y) * 3) as u8]
        })
        .collect()
}

/// Millimetres: 600 + a slope; no depth in the mask's first row (those pixels are not sampled).
fn depth_mm() -> Vec<u16> {
    (0..W * H)
        .map(|i| {
            let (x, y) = (i % W, i / W);
            if y == MASK[1] {
                0
            } else {
                600 + (x + 2 * y) as u16
            }
        })
        .collect()
}

fn mask() -> Vec<bool> {
    (0..W * H)
        .map(|i| (MASK[0]..MASK[2]).contains(&(i % W)) && (MASK[1]..MASK[3]).contains(&(i / W)))
        .collect()
}

/// The frame, depth and mask PNGs.
fn frame_files(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (r, d, m) = (dir.join("rgb.png"), dir.join("depth.png"), dir.join("mask.png"));
    image::RgbImage::from_raw(W as u32, H as u32, rgb())
        .unwrap()
        .save(&r)
        .unwrap();
    image::ImageBuffer::<image::Luma<u16>, _>::from_raw(W as u32, H as u32, depth_mm())
        .unwrap()
        .save(&d)
        .unwrap();
    let bytes: Vec<u8> = mask().iter().map(|&b| if b { 255 } else { 0 }).collect();
    image::GrayImage::from_raw(W as u32, H as u32, bytes)
        .unwrap()
        .save(&m)
        .unwrap();
    (r, d, m)
}

fn network(model: &str) -> DenseNetwork {
    if model == "densefusion" {
        DenseNetwork::DenseFusion {
            config: densefusion::Config::from_json(&df_config()).unwrap(),
            num_points: 50,
        }
    } else {
        DenseNetwork::DttdNet(dttdnet::Config::from_json(&dt_config()).unwrap())
    }
}

fn estimator(model: &str, weights: &Path) -> DensePoseEstimator {
    let gpu: Gpu = common::gpu();
    DensePoseEstimator::new(&gpu, network(model), Weights::open(weights).unwrap(), 0).unwrap()
}

const K: [f32; 4] = [60.0, 60.0, 32.0, 24.0];

fn frame<'a>(rgb: &'a [u8], depth: &'a DepthMap, region: ObjectRegion<'a>, object: usize) -> DenseFrame<'a> {
    DenseFrame {
        width: W,
        height: H,
        rgb,
        depth,
        intrinsics: K,
        region,
        object,
    }
}

fn estimate(est: &mut DensePoseEstimator, region: ObjectRegion, object: usize) -> DensePose {
    let (rgb, depth) = (rgb(), DepthMap::from_millimetres(W, H, &depth_mm()).unwrap());
    est.estimate(&frame(&rgb, &depth, region, object)).unwrap()
}

fn close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
        "{what}: {got} vs {want}"
    );
}

#[test]
fn pose_object_dense_writes_the_facades_pose() {
    let dir = common::test_dir("cli-pose-object-dense", "ok");
    let (rgb, depth, mask_png) = frame_files(&dir);
    let mask = mask();
    for (model, region_flag, object) in [("densefusion", "--mask", 2), ("dttdnet", "--box", 1)] {
        let (weights, config) = model_files(&dir, model);
        let (out, overlay) = (dir.join(format!("{model}.json")), dir.join(format!("{model}.png")));
        let region_value = if region_flag == "--mask" {
            p(&mask_png).to_string()
        } else {
            MASK.map(|v| v.to_string()).join(",")
        };
        let mut cmd = posefuse();
        cmd.args([
            "pose-object",
            "--model",
            model,
            "--rgb",
            p(&rgb),
            "--depth",
            p(&depth),
            region_flag,
            &region_value,
            "--intrinsics",
            "60,60,32,24",
            "--object-index",
            &object.to_string(),
            "--weights",
            p(&weights),
            "--config",
            p(&config),
            "--output",
            p(&out),
            "--overlay",
            p(&overlay),
        ]);
        if model == "densefusion" {
            cmd.args(["--points", "50"]);
        }
        let (code, stdout, stderr) = run_cmd(&mut cmd);
        assert_eq!(code, Some(0), "{model}: {stderr}");
        assert!(stdout.is_empty(), "{stdout}");
        assert!(stderr.contains("on the GPU"), "{stderr}");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert_eq!(v["schema"], "posefuse.pose-object/1");
        assert_eq!(v["model"], model);
        assert_eq!(v["found"], true);
        assert_eq!(v["object_index"], object);

        // The same inputs through the facade, in process.
        let mut est = estimator(model, &weights);
        let region = if region_flag == "--mask" {
            ObjectRegion::Mask(&mask)
        } else {
            ObjectRegion::Box(MASK)
        };
        let pose = estimate(&mut est, region, object);
        for r in 0..3 {
            for c in 0..3 {
                close(
                    "rotation",
                    v["rotation"][r][c].as_f64().unwrap(),
                    pose.rotation.row(r)[c],
                );
            }
            close(
                "translation",
                v["translation"][r].as_f64().unwrap(),
                pose.translation[r],
            );
            close("point", v["point"][r].as_f64().unwrap(), pose.point[r] as f64);
        }
        close("confidence", v["confidence"].as_f64().unwrap(), pose.confidence as f64);
        assert_eq!(v["point_index"], pose.index);
        assert_eq!(v["refine_iterations"], if model == "densefusion" { 2 } else { 0 });
        // The mask's box, 20 × 18 pixels, rounded up to 40 × 40 around its centre (30, 21)
        // and shifted into the frame: columns 10..50, rows 1..41.
        assert_eq!(v["crop"], serde_json::json!([10, 1, 50, 41]));
        // The mask's pixels less its first row, which has no depth.
        assert_eq!(pose.mask_pixels, 20 * 17);
        assert_eq!(v["mask_pixels"], 20 * 17);
        let img = image::open(&overlay).unwrap();
        assert_eq!((img.width(), img.height()), (W as u32, H as u32));
        assert_ne!(img.to_rgb8().into_raw(), rgb_bytes(&rgb), "{model}: the overlay draws");
    }
}

fn rgb_bytes(path: &Path) -> Vec<u8> {
    image::open(path).unwrap().to_rgb8().into_raw()
}

#[test]
fn facade_runs_posefuse_runs_graph() {
    let dir = common::test_dir("cli-pose-object-dense", "run");
    for model in ["densefusion", "dttdnet"] {
        let (weights, config) = model_files(&dir, model);
        let mut est = estimator(model, &weights);
        let mask = mask();
        let (rgb, depth) = (rgb(), DepthMap::from_millimetres(W, H, &depth_mm()).unwrap());
        let frame = frame(&rgb, &depth, ObjectRegion::Mask(&mask), 1);
        let inputs = est.prepare(&frame).unwrap();
        let n = est.network().num_points();
        assert_eq!(inputs.choose.len(), n);
        assert!(
            inputs.choose.windows(2).all(|w| w[0] < w[1]),
            "{model}: sorted, no repeats"
        );
        let pose = est.estimate(&frame).unwrap();
        let per_point = est.per_point().unwrap().clone();

        let (h, w) = inputs.crop.size();
        let input = dir.join(format!("{model}-in.safetensors"));
        common::save_mixed(
            &input,
            &[
                ("image_crop".into(), vec![1, 3, h, w], inputs.image_crop.clone()),
                ("points".into(), vec![1, n, 3], inputs.points.clone()),
            ],
            &[
                ("choose".into(), vec![1, n], inputs.choose.clone()),
                ("object".into(), vec![1], vec![1]),
            ],
        );
        let out = dir.join(format!("{model}-out.safetensors"));
        let (code, _, stderr) = run_cmd(posefuse().args([
            "run",
            model,
            "--config",
            p(&config),
            "--weights",
            p(&weights),
            "--input",
            p(&input),
            "--output",
            p(&out),
        ]));
        assert_eq!(code, Some(0), "{model}: {stderr}");
        let o = Weights::open(&out).unwrap();
        let get = |name: &str| o.f32(name).unwrap().1;
        common::assert_close("quaternions", &per_point.quaternions, &get("quaternions"), 1e-6);
        common::assert_close("translations", &per_point.translations, &get("translations"), 1e-6);
        common::assert_close("confidences", &per_point.confidences, &get("confidences"), 1e-6);
        assert_eq!(o.i32("index").unwrap().1, vec![pose.index as i32]);
        let (q, t) = if model == "densefusion" {
            (get("refined_rotation"), get("refined_translation"))
        } else {
            (get("rotation"), get("translation"))
        };
        let m = pose_math::quaternion_matrix(std::array::from_fn(|k| q[k] as f64));
        // `run` writes f32: its values within f32 rounding of the facade's f64.
        for (r, row) in m.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert!((v - pose.rotation.row(r)[c]).abs() < 1e-6, "{model} R[{r}][{c}]");
            }
            let want = pose.translation[r];
            assert!(
                (t[r] as f64 - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{model} t[{r}]"
            );
        }
    }
}

#[test]
fn facade_pads_and_refuses() {
    let dir = common::test_dir("cli-pose-object-dense", "pad");
    let (weights, _) = model_files(&dir, "densefusion");
    let mut est = estimator("densefusion", &weights);
    // A 5 × 4 box with depth in its last three rows: 15 pixels for 50 points, wrap-padded.
    let pose = estimate(&mut est, ObjectRegion::Box([30, 12, 35, 16]), 0);
    assert_eq!(pose.mask_pixels, 15);
    let (rgb, depth) = (rgb(), DepthMap::from_millimetres(W, H, &depth_mm()).unwrap());
    let frame = |region, object| frame(&rgb, &depth, region, object);
    let inputs = est.prepare(&frame(ObjectRegion::Box([30, 12, 35, 16]), 0)).unwrap();
    assert_eq!(inputs.choose[..15], inputs.choose[15..30], "wrap padding");
    let empty = vec![false; W * H];
    for (what, region, object, needle) in [
        ("no depth", ObjectRegion::Box([20, 12, 40, 13]), 0, "mask"),
        ("empty mask", ObjectRegion::Mask(&empty), 0, "empty mask"),
        ("box outside", ObjectRegion::Box([60, 10, 70, 20]), 0, "box"),
        ("object index", ObjectRegion::Box(MASK), 3, "object index"),
    ] {
        let e = est
            .estimate(&frame(region, object))
            .err()
            .unwrap_or_else(|| panic!("{what}"));
        assert!(e.to_string().contains(needle), "{what}: {e}");
    }
}

#[test]
fn pose_object_dense_refuses_bad_inputs_in_one_line() {
    let dir = common::test_dir("cli-pose-object-dense", "bad");
    let (rgb, depth, mask_png) = frame_files(&dir);
    let (weights, config) = model_files(&dir, "densefusion");
    let empty = dir.join("empty.png");
    image::GrayImage::new(W as u32, H as u32).save(&empty).unwrap();
    let base: Vec<String> = [
        "pose-object",
        "--model",
        "densefusion",
        "--rgb",
        p(&rgb),
        "--depth",
        p(&depth),
        "--intrinsics",
        "60,60,32,24",
        "--weights",
        p(&weights),
        "--config",
        p(&config),
        "--points",
        "50",
    ]
    .map(String::from)
    .to_vec();
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter()
            .cloned()
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    };
    let usage: Vec<(&str, Vec<String>, Vec<&str>)> = vec![
        (
            "no mask, no box",
            with(&["--object-index", "0"]),
            vec!["--mask", "--box"],
        ),
        (
            "object index",
            with(&["--mask", p(&mask_png), "--object-index", "3"]),
            vec!["--object-index", "3 objects"],
        ),
        (
            "no object index",
            with(&["--mask", p(&mask_png)]),
            vec!["--object-index"],
        ),
    ];
    for (what, a, needles) in usage {
        let (code, _, stderr) = run_cmd(posefuse().args(&a));
        common::assert_one_line_usage_error(what, "pose-object", code, &stderr, &needles);
    }
    // DTTDNet's N is its config's: a different --points is refused.
    let (dt_weights, dt_config) = model_files(&dir, "dttdnet");
    let (code, _, stderr) = run_cmd(posefuse().args([
        "pose-object",
        "--model",
        "dttdnet",
        "--rgb",
        p(&rgb),
        "--depth",
        p(&depth),
        "--mask",
        p(&mask_png),
        "--intrinsics",
        "60,60,32,24",
        "--object-index",
        "0",
        "--weights",
        p(&dt_weights),
        "--config",
        p(&dt_config),
        "--points",
        "50",
    ]));
    common::assert_one_line_usage_error(
        "dttdnet --points",
        "pose-object",
        code,
        &stderr,
        &["--points", "num_points = 16"],
    );
    let data: Vec<(&str, Vec<String>, Vec<&str>)> = vec![
        (
            "empty mask",
            with(&["--mask", p(&empty), "--object-index", "0"]),
            vec!["empty mask"],
        ),
        (
            "box outside",
            with(&["--box", "50,10,70,20", "--object-index", "0"]),
            vec!["box", "64 × 48"],
        ),
        (
            "no depth in the box",
            with(&["--box", "20,12,40,13", "--object-index", "0"]),
            vec!["mask", "0 pixels"],
        ),
    ];
    for (what, a, needles) in data {
        let (code, _, stderr) = run_cmd(posefuse().args(&a));
        common::assert_one_line_error(what, exit::DATA, code, &stderr, &needles);
    }
}
