//! `posefuse object-keypoints`: a mesh to a `posefuse.object/1` file (the golden numbers of
//! tests/object_model_golden.rs), standard output without `--output`, and one-line errors
//! with the documented exit codes.

mod common;

use std::path::Path;
use std::process::Command;

use common::{assert_one_line_error, assert_one_line_usage_error, exit, p, run_cmd, test_dir};
use posefuse::object_model::ObjectModel;

fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
}

fn ellipsoid() -> std::path::PathBuf {
    common::fixture_path("object_model_ellipsoid.ply")
}

#[test]
fn object_keypoints_writes_a_model_file_that_round_trips() {
    let _ = common::gpu();
    let dir = test_dir("cli-object", "writes");
    let out = dir.join("obj.json");
    let (code, stdout, stderr) = posefuse(&[
        "object-keypoints",
        "--mesh",
        p(&ellipsoid()),
        "--scale",
        "0.001",
        "--name",
        "ellipsoid",
        "--output",
        p(&out),
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty(), "{stdout}");
    assert!(
        stderr.contains("2306 vertices -> 9 keypoints") && stderr.contains("json:"),
        "{stderr}"
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["schema"], "posefuse.object/1");
    assert_eq!(v["name"], "ellipsoid");
    assert_eq!(v["units"], "m");
    let m = ObjectModel::from_json_file(&out).unwrap();
    assert_eq!(m.name.as_deref(), Some("ellipsoid"));
    let fx = common::fixture("object_model.safetensors");
    let want = fx.f32("ellipsoid.keypoints3d").unwrap().1;
    let got: Vec<f32> = m.keypoints3d.iter().flat_map(|k| k.to_array()).collect();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!((g - w).abs() <= 1e-6, "{g} vs {w}");
    }
    assert!((m.diameter - fx.f32("ellipsoid.diameter").unwrap().1[0]).abs() <= 1e-6);

    // Standard output: the same file; a given diameter and keypoint count are kept.
    let (code, stdout, stderr) = posefuse(&[
        "object-keypoints",
        "--mesh",
        p(&ellipsoid()),
        "--scale",
        "0.001",
        "--name",
        "ellipsoid",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(stdout, std::fs::read_to_string(&out).unwrap());
    let (code, stdout, stderr) = posefuse(&[
        "object-keypoints",
        "--mesh",
        p(&ellipsoid()),
        "--num-keypoints",
        "4",
        "--diameter",
        "0.1",
        "--output",
        "-",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    let m = ObjectModel::from_json_str(&stdout).unwrap();
    assert_eq!((m.keypoints3d.len(), m.diameter, m.name), (5, 0.1, None));
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn object_keypoints_errors_are_one_line_with_their_exit_codes() {
    let dir = test_dir("cli-object", "errors");
    let what = "a file that is not a PLY";
    let bad = write(&dir, "bad.ply", "hello\n");
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&bad)]);
    assert_one_line_error(what, exit::DATA, code, &stderr, &["bad.ply"]);

    let truncated = write(
        &dir,
        "truncated.ply",
        "ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0",
    );
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&truncated)]);
    assert_one_line_error(
        "a truncated PLY",
        exit::DATA,
        code,
        &stderr,
        &["truncated.ply", "vertex data"],
    );

    let missing = dir.join("missing.ply");
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&missing)]);
    assert_one_line_error(
        "a missing mesh",
        exit::NO_INPUT,
        code,
        &stderr,
        &["--mesh", "no such file"],
    );

    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&ellipsoid()), "--num-keypoints", "0"]);
    assert_one_line_usage_error(
        "--num-keypoints 0",
        "object-keypoints",
        code,
        &stderr,
        &["--num-keypoints", "found 0"],
    );
    for flag in ["--scale", "--diameter"] {
        let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&ellipsoid()), flag, "0"]);
        assert_one_line_usage_error(flag, "object-keypoints", code, &stderr, &[flag]);
    }
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", "model.stl"]);
    assert_one_line_usage_error("a .stl mesh", "object-keypoints", code, &stderr, &["model.stl"]);

    let mut eight = String::from(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    );
    for i in 0..8 {
        eight.push_str(&format!("{} {} {}\n", i & 1, (i >> 1) & 1, i >> 2));
    }
    let eight = write(&dir, "eight.ply", &eight);
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&eight)]);
    assert_one_line_error(
        "8 vertices for 8 keypoints",
        exit::DATA,
        code,
        &stderr,
        &["9 to", "found 8 vertices"],
    );

    let obj = write(&dir, "bad.obj", "v 1 2\n");
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&obj)]);
    assert_one_line_error(
        "an OBJ vertex of 2 numbers",
        exit::DATA,
        code,
        &stderr,
        &["bad.obj", "line 1"],
    );

    // The output may not be the input.
    let (code, _, stderr) = posefuse(&["object-keypoints", "--mesh", p(&eight), "--output", p(&eight)]);
    assert_one_line_error("--output = --mesh", exit::CANT_CREATE, code, &stderr, &["eight.ply"]);
}

#[test]
fn obj_vertices_give_the_same_model_as_the_ply() {
    let _ = common::gpu();
    let dir = test_dir("cli-object", "obj");
    let points = posefuse::object_model::read_mesh_points(ellipsoid()).unwrap();
    let mut text = String::from("# the ellipsoid's vertices\n");
    for q in &points {
        text.push_str(&format!("v {} {} {}\n", q.x, q.y, q.z));
    }
    text.push_str("f 1 2 3\n");
    let obj = write(&dir, "ellipsoid.obj", &text);
    let run = |mesh: &Path| {
        let (code, stdout, stderr) = posefuse(&["object-keypoints", "--mesh", p(mesh), "--scale", "0.001"]);
        assert_eq!(code, Some(0), "{stderr}");
        stdout
    };
    assert_eq!(run(&obj), run(&ellipsoid()));
}
