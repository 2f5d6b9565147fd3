//! `posefuse::metrics::object` against tools/ref/gen_object_metrics.py (NumPy, scipy's
//! cKDTree for ADD-S, DenseFusion's VOCap AUC re-implemented there) on 24 pose pairs of a
//! 1500-point model, most with small errors, some past 5° or 0.1 m. Tolerance: 1e-6 relative
//! (the expected values are stored in f64 and read back as f32); accuracies as the same counts
//! of poses. No GPU.

mod common;

use posefuse::glam::{DMat3, DVec3};
use posefuse::metrics::object::{self, ObjectPose};

/// Points from a flat (N, 3) tensor.
fn points(v: &[f32]) -> Vec<DVec3> {
    v.chunks(3)
        .map(|c| DVec3::new(c[0].into(), c[1].into(), c[2].into()))
        .collect()
}

/// A pose from a row-major 3 × 3 rotation (as NumPy stores it) and a translation.
fn pose(r: &[f32], t: &[f32]) -> ObjectPose {
    let m: Vec<f64> = r.iter().map(|&v| v.into()).collect();
    ObjectPose {
        rotation: DMat3::from_cols_array(&[m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]),
        translation: DVec3::new(t[0].into(), t[1].into(), t[2].into()),
    }
}

fn close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= 1e-6 * want.abs().max(1e-3),
        "{what}: {got} vs {want}"
    );
}

#[test]
fn object_pose_metrics_match_numpy() {
    let fx = common::fixture("object_metrics.safetensors");
    let f = |k: &str| fx.f32(k).unwrap().1;
    let model = points(&f("model"));
    let (pr, pt, gr, gt) = (f("pred_R"), f("pred_t"), f("gt_R"), f("gt_t"));
    let k = f("K");
    let k = [k[0] as f64, k[1] as f64, k[2] as f64, k[3] as f64];
    let n = pt.len() / 3;
    let (mut add, mut adds, mut proj, mut rot, mut tra, mut hits) = (vec![], vec![], vec![], vec![], vec![], 0);
    for i in 0..n {
        let p = pose(&pr[9 * i..9 * i + 9], &pt[3 * i..3 * i + 3]);
        let g = pose(&gr[9 * i..9 * i + 9], &gt[3 * i..3 * i + 3]);
        add.push(object::add(&model, &p, &g).unwrap());
        adds.push(object::add_s(&model, &p, &g).unwrap());
        proj.push(object::projection_error(&model, &p, &g, k).unwrap());
        rot.push(object::rotation_error_deg(&p.rotation, &g.rotation));
        tra.push(object::translation_error(&p, &g));
        hits += object::within_5cm_5deg(&p, &g) as usize;
    }
    for (name, got) in [
        ("add", &add),
        ("add_s", &adds),
        ("proj", &proj),
        ("rot_deg", &rot),
        ("trans", &tra),
    ] {
        let want = f(&format!("expected.{name}"));
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            close(&format!("{name} {i}"), *g, *w as f64);
        }
    }
    let one = |k: &str| f(&format!("expected.{k}"))[0] as f64;
    close("auc_add", object::auc(&add, 0.1), one("auc_add"));
    close("auc_add_s", object::auc(&adds, 0.1), one("auc_add_s"));
    let diameter = object::diameter(&model);
    close("diameter", diameter, one("diameter"));
    // Accuracies: the same counts of poses.
    let count = |a: f64| (a * n as f64).round() as usize;
    assert_eq!(count(object::accuracy(&adds, 0.02)), count(one("acc_add_s_2cm")));
    assert_eq!(
        count(object::accuracy(&add, 0.1 * diameter)),
        count(one("acc_add_10pct"))
    );
    assert_eq!(count(object::accuracy(&proj, 5.0)), count(one("acc_proj_5px")));
    assert_eq!(hits, count(one("acc_5cm5deg")));
    let (mp, mg) = (f("mask_pred"), f("mask_gt"));
    let b = |v: &[f32]| v.iter().map(|&x| x > 0.5).collect::<Vec<_>>();
    close("mask_iou", object::mask_iou(&b(&mp), &b(&mg)).unwrap(), one("mask_iou"));
    // Bad input: typed errors.
    let g = pose(&gr[..9], &gt[..3]);
    assert!(object::add(&[], &g, &g).is_err());
    assert!(object::add(&[DVec3::NAN], &g, &g).is_err());
    assert!(object::projection_error(&model, &g, &g, [0.0, 1.0, 0.0, 0.0]).is_err());
    assert!(object::mask_iou(&[true], &[true, false]).is_err());
}

/// ADD-S with the nearest neighbours on the GPU (`Graph::nearest_distance`, f32): the same
/// values as scipy within 1e-5 relative, on the fixture's poses and on a 40 000-point model
/// (two dispatches of 32 768 targets) against the host's k-d tree.
#[test]
fn add_s_on_the_gpu_matches() {
    let gpu = common::gpu();
    let fx = common::fixture("object_metrics.safetensors");
    let f = |k: &str| fx.f32(k).unwrap().1;
    let model = points(&f("model"));
    let want = f("expected.add_s");
    let (pr, pt, gr, gt) = (f("pred_R"), f("pred_t"), f("gt_R"), f("gt_t"));
    for i in 0..4 {
        let p = pose(&pr[9 * i..9 * i + 9], &pt[3 * i..3 * i + 3]);
        let g = pose(&gr[9 * i..9 * i + 9], &gt[3 * i..3 * i + 3]);
        let got = object::add_s_gpu(&gpu, &model, &p, &g).unwrap();
        assert!(
            (got - want[i] as f64).abs() <= 1e-5 * want[i] as f64,
            "{i}: {got} vs {}",
            want[i]
        );
    }
    let big: Vec<DVec3> = (0..40_000)
        .map(|i| {
            DVec3::new(
                ((i * 37) % 1009) as f64,
                ((i * 53) % 997) as f64,
                ((i * 11) % 991) as f64,
            ) * 1e-4
        })
        .collect();
    let p = pose(&pr[..9], &pt[..3]);
    let g = pose(&gr[..9], &gt[..3]);
    let host = object::add_s(&big, &p, &g).unwrap();
    let dev = object::add_s_gpu(&gpu, &big, &p, &g).unwrap();
    assert!((host - dev).abs() <= 1e-5 * host, "{host} vs {dev}");
}

/// `posefuse eval --metric add,add-s,proj2d,cm-deg` (and `ate`, `mask-iou`) from files: the
/// same numbers as the reference (the fixture's poses, the model as an ASCII .ply), as JSON;
/// missing flags are usage errors.
#[test]
fn eval_prints_the_object_metrics() {
    let fx = common::fixture("object_metrics.safetensors");
    let dir = common::test_dir("object-metrics", "eval");
    let (ms, model) = fx.f32("model").unwrap();
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        ms[0]
    );
    for c in model.chunks(3) {
        ply += &format!("{} {} {}\n", c[0], c[1], c[2]);
    }
    let points = dir.join("model.ply");
    std::fs::write(&points, ply).unwrap();
    let save = |name: &str, r: &str, t: &str| {
        let (rs, rv) = fx.f32(r).unwrap();
        let (ts, tv) = fx.f32(t).unwrap();
        let path = dir.join(name);
        common::save_mixed(
            &path,
            &[("rotation".into(), rs, rv), ("translation".into(), ts, tv)],
            &[],
        );
        path
    };
    let (pred, gt) = (
        save("pred.safetensors", "pred_R", "pred_t"),
        save("gt.safetensors", "gt_R", "gt_t"),
    );
    let k = fx.f32("K").unwrap().1;
    let intr = format!("{},{},{},{}", k[0], k[1], k[2], k[3]);
    let run = |extra: &[&str]| {
        let mut args = vec!["eval", "--pred", common::p(&pred), "--gt", common::p(&gt)];
        args.extend(extra);
        common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&args))
    };
    let (code, stdout, stderr) = run(&[
        "--metric",
        "add,add-s,proj2d,cm-deg",
        "--points",
        common::p(&points),
        "--intrinsics",
        &intr,
        "--json",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let want = |k: &str| fx.f32(&format!("expected.{k}")).unwrap().1[0] as f64;
    let near = |g: &serde_json::Value, w: f64| (g.as_f64().unwrap() - w).abs() <= 1e-5 * w.abs().max(1e-3);
    assert!(near(&r["add"]["auc_0.1m"], want("auc_add")), "{r}");
    assert!(near(&r["add_s"]["auc_0.1m"], want("auc_add_s")), "{r}");
    assert!(near(&r["cm_deg"]["within_5cm_5deg"], want("acc_5cm5deg")), "{r}");
    assert!(near(&r["proj2d"]["below_5px"], want("acc_proj_5px")), "{r}");
    // The same poses as `pose-object` JSON records: JSON Lines for the predictions, a
    // `{"poses": [...]}` file for the ground truth; the same numbers.
    let records = |r: &str, t: &str| -> Vec<serde_json::Value> {
        let (rv, tv) = (fx.f32(r).unwrap().1, fx.f32(t).unwrap().1);
        (0..tv.len() / 3)
            .map(|i| {
                let m = &rv[9 * i..9 * i + 9];
                serde_json::json!({"found": true, "rotation": [&m[0..3], &m[3..6], &m[6..9]], "translation": &tv[3 * i..3 * i + 3]})
            })
            .collect()
    };
    let pred_jsonl = dir.join("pred.jsonl");
    let lines: Vec<String> = records("pred_R", "pred_t").iter().map(|v| v.to_string()).collect();
    std::fs::write(&pred_jsonl, lines.join("\n")).unwrap();
    let gt_json = dir.join("gt.json");
    std::fs::write(
        &gt_json,
        serde_json::json!({"poses": records("gt_R", "gt_t")}).to_string(),
    )
    .unwrap();
    let args = [
        "eval",
        "--pred",
        common::p(&pred_jsonl),
        "--gt",
        common::p(&gt_json),
        "--metric",
        "add,add-s,proj2d,cm-deg",
        "--points",
        common::p(&points),
        "--intrinsics",
        &intr,
        "--json",
    ];
    let (code, stdout, stderr) = common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args));
    assert_eq!(code, Some(0), "{stderr}");
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    // JSON carries the f32 values as decimals: the same to ~1e-7.
    fn same(a: &serde_json::Value, b: &serde_json::Value) -> bool {
        match (a, b) {
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
            }
            _ => match (a.as_f64(), b.as_f64()) {
                (Some(x), Some(y)) => (x - y).abs() <= 1e-6 * x.abs().max(y.abs()).max(1e-9),
                _ => a == b,
            },
        }
    }
    for key in ["add", "add_s", "cm_deg", "proj2d"] {
        assert!(
            same(&j[key], &r[key]),
            "{key} from JSON poses: {} vs {}",
            j[key],
            r[key]
        );
    }
    // ATE and mask IoU read their own tensors.
    let save1 = |name: &str, key: &str, src: &str, shape: Option<Vec<usize>>| {
        let (s, v) = fx.f32(src).unwrap();
        let path = dir.join(name);
        common::save_mixed(&path, &[(key.into(), shape.unwrap_or(s), v)], &[]);
        path
    };
    let (tp, tg) = (
        save1("tp.safetensors", "positions", "traj_pred", None),
        save1("tg.safetensors", "positions", "traj_gt", None),
    );
    for (extra, key) in [(vec![], "ate_sim3"), (vec!["--rigid"], "ate_se3")] {
        let mut args = vec![
            "eval",
            "--metric",
            "ate",
            "--pred",
            common::p(&tp),
            "--gt",
            common::p(&tg),
            "--json",
        ];
        args.extend(extra);
        let (code, stdout, stderr) =
            common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args(&args));
        assert_eq!(code, Some(0), "{stderr}");
        let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
        assert!(near(&r["ate"]["m"], want(key)), "{key}: {r}");
    }
    let (mp, mg) = (
        save1("mp.safetensors", "mask", "mask_pred", Some(vec![1, 30, 40])),
        save1("mg.safetensors", "mask", "mask_gt", Some(vec![1, 30, 40])),
    );
    let args = [
        "eval",
        "--metric",
        "mask-iou",
        "--pred",
        common::p(&mp),
        "--gt",
        common::p(&mg),
        "--json",
    ];
    let (code, stdout, stderr) = common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args));
    assert_eq!(code, Some(0), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(near(&r["mask"]["iou"]["mean"], want("mask_iou")), "{r}");
    let (code, stdout, _) = run(&["--metric", "cm-deg"]);
    assert_eq!(code, Some(0));
    assert!(stdout.contains("5cm5deg"), "{stdout}");
    let (code, _, stderr) = run(&["--metric", "add"]);
    common::assert_one_line_usage_error("no points", "eval", code, &stderr, &["--points"]);
    let (code, _, stderr) = run(&["--metric", "proj2d", "--points", common::p(&points)]);
    common::assert_one_line_usage_error("no intrinsics", "eval", code, &stderr, &["--intrinsics"]);
    std::fs::remove_dir_all(&dir).ok();
}

/// ATE after Umeyama (with scale) and Kabsch alignment against NumPy's SVD alignment.
#[test]
fn ate_matches_numpy() {
    let fx = common::fixture("object_metrics.safetensors");
    let f = |k: &str| fx.f32(k).unwrap().1;
    let (pred, gt) = (points(&f("traj_pred")), points(&f("traj_gt")));
    close(
        "ATE sim(3)",
        object::ate(&pred, &gt, true).unwrap(),
        f("expected.ate_sim3")[0] as f64,
    );
    close(
        "ATE se(3)",
        object::ate(&pred, &gt, false).unwrap(),
        f("expected.ate_se3")[0] as f64,
    );
    assert!(object::ate(&pred[..2], &gt[..2], true).is_err(), "two positions");
}

/// Mask AP (one instance per image, COCO's ten IoU thresholds) against NumPy.
#[test]
fn mask_ap_matches_numpy() {
    let fx = common::fixture("object_metrics.safetensors");
    let ious: Vec<f64> = fx.f32("ious").unwrap().1.iter().map(|&v| v as f64).collect();
    close(
        "mask AP",
        object::mask_ap(&ious),
        fx.f32("expected.mask_ap").unwrap().1[0] as f64,
    );
    assert_eq!(object::mask_ap(&[]), 0.0);
    assert_eq!(object::mask_ap(&[1.0, 1.0]), 1.0);
}
