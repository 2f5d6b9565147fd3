//! The `smpl` model on the committed anny body (assets/anny/anny_simplified.safetensors,
//! tools/convert_anny.py: 1,229 vertices, 104 joints, 6 shape directions, no `posedirs`)
//! against a NumPy linear blend skinning with smplx's `lbs` conventions (fixture from
//! tools/ref/gen_anny.py: batch 3, one element with rotations of 2.5 to 3 rad). Tolerance:
//! relative L2 error below 1e-4 on vertices and joints.

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models;

const FIXTURE: &str = "anny_lbs.safetensors";
const TOL: f64 = 1e-4;

fn asset() -> Weights {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/anny/anny_simplified.safetensors");
    Weights::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Runs `smpl` on the asset with the fixture's inputs, `body_pose` replaced by `body_pose`.
fn run(model: &Weights, fx: &Weights, body_pose: &[f32]) -> HashMap<String, Vec<f32>> {
    let config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let names = ["betas", "global_orient", "body_pose", "transl"];
    let shapes: HashMap<String, Vec<usize>> = names
        .iter()
        .map(|n| (n.to_string(), fx.f32(n).unwrap().0.to_vec()))
        .collect();
    let graph = models::build("smpl", &config, model, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    for n in names {
        let data = if n == "body_pose" {
            body_pose.to_vec()
        } else {
            fx.f32(n).unwrap().1.to_vec()
        };
        c.set_input(n, &data).unwrap();
    }
    c.run().unwrap();
    let outputs: Vec<String> = c.outputs().map(|(n, _, _)| n.to_string()).collect();
    assert_eq!(outputs, ["vertices", "joints"], "outputs");
    outputs
        .into_iter()
        .map(|n| {
            let shape = c.outputs().find(|(o, _, _)| *o == n).unwrap().1.to_vec();
            assert_eq!(shape, fx.f32(&n).unwrap().0, "{n}: shape");
            let data = c.read_output(&n).unwrap();
            (n, data)
        })
        .collect()
}

#[test]
fn anny_asset_is_the_one_the_reference_used() {
    let model = asset();
    let fx = common::fixture(FIXTURE);
    let sums: serde_json::Value = serde_json::from_str(&fx.metadata()["model_abs_sums"]).unwrap();
    for (k, want) in sums.as_object().unwrap() {
        let (_, data) = model.f32(k).unwrap();
        let got: f64 = data.iter().map(|x| (*x as f64).abs()).sum();
        let want = want.as_f64().unwrap();
        assert!((got - want).abs() <= 1e-9 * want.max(1.0), "{k}: |sum| {got} vs {want}");
    }
    assert!(model.shape("posedirs").is_none(), "the anny asset has no posedirs");
    assert_eq!(model.shape("v_template"), Some(&[1229, 3][..]));
    assert_eq!(model.shape("J_regressor"), Some(&[104, 1229][..]));
    // Skinning weights are a partition of unity.
    let (_, w) = model.f32("weights").unwrap();
    for row in w.chunks(104) {
        let s: f32 = row.iter().sum();
        assert!((s - 1.0).abs() < 1e-5, "a weights row sums to {s}");
    }
}

#[test]
fn anny_skinning_without_posedirs_matches_numpy_lbs() {
    let model = asset();
    let fx = common::fixture(FIXTURE);
    let (_, pose) = fx.f32("body_pose").unwrap();
    let got = run(&model, &fx, &pose);
    for name in ["vertices", "joints"] {
        let (_, want) = fx.f32(name).unwrap();
        let (max_abs, rel) = common::errors(&got[name], &want);
        println!("{name}: max abs {max_abs:.3e} m, rel L2 {rel:.3e}");
        common::assert_close(name, &got[name], &want, TOL);
    }
    // The reference is not the rest pose: the posed bodies are far from the template.
    let (_, template) = model.f32("v_template").unwrap();
    let (_, want) = fx.f32("vertices").unwrap();
    let rest: Vec<f32> = template.iter().cycle().take(want.len()).copied().collect();
    let (_, moved) = common::errors(&rest, &want);
    assert!(moved > 0.3, "the reference barely moves the body (rel {moved:.3e})");
}

#[test]
fn a_perturbed_pose_is_caught() {
    // 0.05 rad more at one joint of each element must break the tolerance: the comparison
    // sees the pose, so it would see a wrong engine or a wrong model.
    let model = asset();
    let fx = common::fixture(FIXTURE);
    let (_, pose) = fx.f32("body_pose").unwrap();
    let per = pose.len() / 3;
    let mut bent = pose.to_vec();
    for b in 0..3 {
        bent[b * per + 3] += 0.05; // upperleg01.L's x (joint 2; body_pose starts at joint 1)
    }
    let got = run(&model, &fx, &bent);
    let (_, want) = fx.f32("vertices").unwrap();
    let (_, rel) = common::errors(&got["vertices"], &want);
    println!("perturbed pose: vertices rel L2 {rel:.3e}");
    assert!(
        rel > 10.0 * TOL,
        "a 0.05 rad change moved the vertices by rel {rel:.3e} only"
    );
}
