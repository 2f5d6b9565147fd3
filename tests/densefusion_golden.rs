//! DenseFusion (models::densefusion) against tools/ref/gen_densefusion.py, DenseFusion's
//! `PoseNet` + `PoseRefineNet` rewritten from lib/network.py, lib/pspnet.py and
//! lib/extractors.py (keys and shapes asserted equal to the originals' state_dict when the
//! fixture was made) with the refinement loop of tools/eval_linemod.py, on seeded weights:
//! a reduced case (B = 2, crop 40 × 48, N = 50, O = 3, 2 refinements; rows with different
//! objects) and the released LINEMOD config (B = 1, crop 80 × 80, N = 500, O = 13, 4
//! refinements). Per-point outputs and the gathered embedding within relative L2 1e-4; the
//! selected pose, the refiner's first raw output and the refined pose likewise. Bad inputs are
//! typed errors.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, MemoryBudget, Weights};
use posefuse::models::densefusion::{self, Pose};
use posefuse::models::{self, ModelError};

fn config(meta: &HashMap<String, String>, case: &str, refine: bool) -> serde_json::Value {
    let iterations: usize = meta[&format!("{case}.iterations")].parse().unwrap();
    serde_json::json!({
        "num_obj": meta[&format!("{case}.num_obj")].parse::<usize>().unwrap(),
        "refine_iterations": if refine { iterations } else { 0 },
    })
}

fn shapes(fx: &Weights, case: &str) -> HashMap<String, Vec<usize>> {
    ["image_crop", "points", "choose", "object"]
        .iter()
        .map(|n| (n.to_string(), fx.shape(&format!("{case}.{n}")).unwrap().to_vec()))
        .collect()
}

fn check(what: &str, got: &[f32], want: &[f32]) {
    let (max_abs, rel) = common::errors(got, want);
    println!("{what}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
    common::assert_close(what, got, want, common::REL_L2_TOL);
}

/// `got`'s quaternions (rows of 4) with the sign of `want`'s (q and −q are one rotation).
fn up_to_sign(got: &[f32], want: &[f32]) -> Vec<f32> {
    got.chunks(4)
        .zip(want.chunks(4))
        .flat_map(|(g, w)| {
            let dot: f32 = g.iter().zip(w).map(|(a, b)| a * b).sum();
            g.iter().map(move |v| v * dot.signum()).collect::<Vec<_>>()
        })
        .collect()
}

fn run_case(case: &str) {
    let fx = common::fixture("densefusion.safetensors");
    let meta = fx.metadata();
    let cfg = config(meta, case, true);
    let shapes = shapes(&fx, case);
    let specs = models::expected_weights("densefusion", &cfg, &shapes, None).unwrap();
    let theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta[&format!("{case}.keys")]).unwrap();
    assert_eq!(
        specs, theirs,
        "loader keys (in checkpoint order) differ from DenseFusion's"
    );
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let input = |n: &str| fx.f32(&format!("{case}.{n}")).unwrap().1;
    let input_i32 = |n: &str| fx.i32(&format!("{case}.{n}")).unwrap().1;
    let (image, points, choose, object) = (
        input("image_crop"),
        input("points"),
        input_i32("choose"),
        input_i32("object"),
    );
    let [b, _, h, w] = shapes["image_crop"][..] else {
        unreachable!()
    };
    let n = shapes["points"][1];
    let num_obj: usize = meta[&format!("{case}.num_obj")].parse().unwrap();
    densefusion::check_indices(&choose, &object, h * w, num_obj).unwrap();

    // The estimator graph (the weights hold the refiner's keys too: accepted, not read).
    let graph = models::build("densefusion", &cfg, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image_crop", &image).unwrap();
    c.set_input("points", &points).unwrap();
    c.set_input_i32("choose", &choose).unwrap();
    c.set_input_i32("object", &object).unwrap();
    let names = [
        "quaternions",
        "translations",
        "confidences",
        "embedding",
        "rotation",
        "translation",
        "confidence",
    ];
    let mut read: Vec<&str> = names.to_vec();
    read.push("index");
    let out = c.run_and_read(&read).unwrap();
    for name in names {
        check(&format!("{case} {name}"), &out.f32(name).unwrap(), &input(name));
    }
    // The argmax itself (the fixture's top confidences are apart by more than the f32 noise).
    assert_eq!(
        out.i32("index").unwrap(),
        input_i32("index"),
        "{case}: most confident point"
    );

    // The refinement: a compiled refiner graph around the host loop.
    let refiner = densefusion::build_refiner_graph(
        &densefusion::Config::from_json(&cfg).unwrap(),
        &weights,
        b,
        n,
        MemoryBudget::PORTABLE,
    )
    .unwrap();
    let mut r = CompiledGraph::compile(&common::gpu(), &refiner).unwrap();
    r.set_input("embedding", &out.f32("embedding").unwrap()).unwrap();
    r.set_input_i32("object", &object).unwrap();
    let (rot, trans) = (out.f32("rotation").unwrap(), out.f32("translation").unwrap());
    let mut poses: Vec<Pose> = (0..b)
        .map(|i| Pose {
            rotation: std::array::from_fn(|c| rot[4 * i + c] as f64),
            translation: std::array::from_fn(|c| trans[3 * i + c] as f64),
        })
        .collect();
    let iterations: usize = meta[&format!("{case}.iterations")].parse().unwrap();
    let mut first = None;
    densefusion::refine_poses(&points, &mut poses, iterations, |moved| {
        r.set_input("points", moved).map_err(Box::new)?;
        let o = r.run_and_read(&["quaternion", "translation"]).map_err(Box::new)?;
        let q = o.f32("quaternion").expect("quaternion");
        let t = o.f32("translation").expect("translation");
        first.get_or_insert_with(|| (q.clone(), t.clone()));
        Ok::<_, Box<dyn std::error::Error>>((q, t))
    })
    .unwrap();
    let (q1, t1) = first.unwrap();
    check(&format!("{case} refiner_rotation"), &q1, &input("refiner_rotation"));
    check(
        &format!("{case} refiner_translation"),
        &t1,
        &input("refiner_translation"),
    );
    let want_q = input("refined_rotation");
    let got_q: Vec<f32> = poses.iter().flat_map(|p| p.rotation.map(|v| v as f32)).collect();
    let got_q = up_to_sign(&got_q, &want_q);
    check(&format!("{case} refined_rotation"), &got_q, &want_q);
    let got_t: Vec<f32> = poses.iter().flat_map(|p| p.translation.map(|v| v as f32)).collect();
    check(
        &format!("{case} refined_translation"),
        &got_t,
        &input("refined_translation"),
    );
}

#[test]
fn densefusion_matches_the_reference_reduced() {
    run_case("small");
}

#[test]
fn densefusion_matches_the_reference_at_the_linemod_config() {
    run_case("linemod");
}

#[test]
fn densefusion_refuses_bad_inputs() {
    let cfg = serde_json::json!({"num_obj": 3});
    let good = common::object_pose_shapes;
    let specs = models::expected_weights("densefusion", &cfg, &good(40, 40, 10), None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    assert!(models::build("densefusion", &cfg, &weights, &good(40, 48, 10)).is_ok());
    common::assert_input_errors(
        "densefusion",
        &cfg,
        &weights,
        &[
            (good(44, 48, 10), "image_crop", "multiples of 8"),
            (good(40, 50, 10), "image_crop", "multiples of 8"),
            (good(40, 48, 0), "points", "N ≥ 1"),
        ],
    );
    let mut mismatched = good(40, 48, 10);
    mismatched.insert("choose".into(), vec![1, 9]);
    assert!(matches!(
        models::build("densefusion", &cfg, &weights, &mismatched),
        Err(ModelError::Input { name, .. }) if name == "choose"
    ));
    // Indices out of range are refused on the host, with where and what.
    let err = densefusion::check_indices(&[0, 5, 1920], &[0], 40 * 48, 3).unwrap_err();
    assert!(
        matches!(&err, ModelError::Input { name, found, .. } if name == "choose" && found == "1920 at element 2"),
        "{err}"
    );
    let err = densefusion::check_indices(&[0], &[-1], 40 * 48, 3).unwrap_err();
    assert!(
        matches!(&err, ModelError::Input { name, .. } if name == "object"),
        "{err}"
    );
    // The refiner's keys are required once refinement is configured.
    let refine = serde_json::json!({"num_obj": 3, "refine_iterations": 2});
    let cfg = densefusion::Config::from_json(&refine).unwrap();
    let err = densefusion::build_refiner_graph(&cfg, &weights, 1, 10, MemoryBudget::PORTABLE)
        .err()
        .unwrap();
    assert!(matches!(err, ModelError::Weights(_)), "{err}");
}

/// `posefuse run densefusion` with `refine_iterations`: the estimator graph, then the
/// refinement on the host, `refined_rotation` / `refined_translation` as the reference's; a
/// `choose` outside the crop is a one-line data error before anything runs.
#[test]
fn cli_run_refines_and_checks_indices() {
    let fx = common::fixture("densefusion.safetensors");
    let meta = fx.metadata();
    let case = "small";
    let cfg = config(meta, case, true);
    let shapes = shapes(&fx, case);
    let seed: u64 = meta["seed"].parse().unwrap();
    let specs = models::expected_weights("densefusion", &cfg, &shapes, None).unwrap();
    let dir = common::test_dir("densefusion", "cli");
    let floats: Vec<_> = specs
        .iter()
        .map(|(k, s)| {
            (
                k.clone(),
                s.clone(),
                posefuse::engine::weights::seeded_tensor(k, s, seed),
            )
        })
        .collect();
    let (weights, config, output) = (dir.join("w.safetensors"), dir.join("c.json"), dir.join("o.safetensors"));
    common::save_mixed(&weights, &floats, &[]);
    std::fs::write(&config, cfg.to_string()).unwrap();
    let tensor = |n: &str| {
        (
            n.to_string(),
            shapes[n].clone(),
            fx.f32(&format!("{case}.{n}")).unwrap().1,
        )
    };
    let mut choose = fx.i32(&format!("{case}.choose")).unwrap().1;
    let object = fx.i32(&format!("{case}.object")).unwrap().1;
    let run = |input: &std::path::Path, choose: &[i32]| {
        let ints = [
            ("choose".to_string(), shapes["choose"].clone(), choose.to_vec()),
            ("object".to_string(), shapes["object"].clone(), object.clone()),
        ];
        common::save_mixed(input, &[tensor("image_crop"), tensor("points")], &ints);
        common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
            "run",
            "densefusion",
            "--config",
            common::p(&config),
            "--weights",
            common::p(&weights),
            "--input",
            common::p(input),
            "--output",
            common::p(&output),
        ]))
    };
    let (code, _, stderr) = run(&dir.join("in.safetensors"), &choose);
    assert_eq!(code, Some(0), "{stderr}");
    let out = Weights::open(&output).unwrap();
    let want_q = fx.f32(&format!("{case}.refined_rotation")).unwrap().1;
    let got_q: Vec<f32> = out.f32("refined_rotation").unwrap().1;
    let signed = up_to_sign(&got_q, &want_q);
    check("cli refined_rotation", &signed, &want_q);
    check(
        "cli refined_translation",
        &out.f32("refined_translation").unwrap().1,
        &fx.f32(&format!("{case}.refined_translation")).unwrap().1,
    );
    let pixels = (shapes["image_crop"][2] * shapes["image_crop"][3]) as i32;
    choose[7] = pixels;
    let (code, _, stderr) = run(&dir.join("bad.safetensors"), &choose);
    let found = format!("{pixels} at element 7");
    common::assert_one_line_error(
        "choose out of range",
        common::exit::DATA,
        code,
        &stderr,
        &["choose", &found],
    );
    std::fs::remove_dir_all(&dir).ok();
}
