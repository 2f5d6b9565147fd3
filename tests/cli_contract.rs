//! The `posefuse` command line's contract (issue 12): exit codes for missing inputs, no adapter
//! and I/O errors; flags and outputs checked before anything is loaded; JSON records with a
//! schema and nothing else on stdout; Chrome traces; `eval`'s tables, JSON and CSV.

mod cli_support;
mod common;

use std::path::Path;
use std::process::Command;

use posefuse::engine::{weights::seeded_tensor, Weights};

use cli_support::*;
use common::{assert_one_line_error, assert_one_line_usage_error, exit, p, run_cmd, test_dir};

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
