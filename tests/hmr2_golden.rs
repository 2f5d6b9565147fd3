//! HMR2.0 (ViTPose backbone + SMPL transformer-decoder head) against the PyTorch reference of
//! tools/ref/gen_hmr2.py, written to 4D-Humans' definitions with its checkpoint keys, on
//! seeded weights. Tolerance: relative L2 error below 1e-4 on every output.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, WeightError, Weights};
use posefuse::models::{self, ModelError};

fn run_case(file: &str) {
    let fx = common::fixture(file);
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let (image_shape, image) = fx.f32("image").unwrap();
    let inputs = HashMap::from([("image".to_string(), image_shape)]);

    let expected = models::expected_weights("hmr2", &config, &inputs, None).unwrap();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    let mut ours = expected.clone();
    ours.sort();
    theirs.sort();
    assert_eq!(
        ours, theirs,
        "{file}: loader keys differ from the HMR2 reference's state_dict"
    );
    let tensors = common::seeded_head_weights(meta, &expected);
    let weights = Weights::from_f32(tensors).unwrap();
    let graph = models::build("hmr2", &config, &weights, &inputs).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    c.run().unwrap();
    for name in [
        "tokens",
        "pred_pose_6d",
        "global_orient",
        "body_pose",
        "betas",
        "pred_cam",
        "pred_cam_t",
    ] {
        let (want_shape, want) = fx.f32(name).unwrap();
        let got_shape = c.outputs().find(|(n, _, _)| *n == name).unwrap().1.to_vec();
        assert_eq!(got_shape, want_shape, "{file}: {name} shape");
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{file} {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&format!("{file} {name}"), &got, &want, common::REL_L2_TOL);
    }
}

#[test]
fn hmr2_reduced_batch_3_matches_reference() {
    run_case("hmr2_reduced_b3.safetensors");
}

#[test]
fn hmr2_reduced_batch_1_matches_reference() {
    run_case("hmr2_reduced_b1.safetensors");
}

#[test]
fn hmr2_config_and_input_errors_are_clear() {
    let bad = serde_json::json!({"vit": "giant"});
    assert!(matches!(
        models::build("hmr2", &bad, &Weights::from_f32(vec![]).unwrap(), &HashMap::new()),
        Err(ModelError::Config { model: "hmr2", what, found, .. }) if what == "vit" && found == "giant"
    ));
    let cfg = serde_json::json!({"vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": 64, "depth": 1, "num_heads": 2, "mlp_ratio": 4.0},
                                 "head": {"dim": 32, "depth": 1, "heads": 2, "dim_head": 16, "mlp_dim": 32}});
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 256, 256])]);
    let specs = models::expected_weights("hmr2", &cfg, &shapes, None).unwrap();
    let w = Weights::seeded(&specs, 1).unwrap();
    let err = models::build("hmr2", &cfg, &w, &shapes).expect_err("a 256x256 crop must be cut to 256x192 first");
    assert!(
        matches!(&err, ModelError::Input { model: "hmr2", name, expected, found }
            if name == "image" && expected == "(B, 3, 256, 192)" && found == "[1, 3, 256, 256]"),
        "{err}"
    );
    // A checkpoint without the head: the missing keys are reported.
    let backbone_only: Vec<_> = specs
        .iter()
        .filter(|(k, _)| k.starts_with("backbone."))
        .cloned()
        .collect();
    let w = Weights::seeded(&backbone_only, 1).unwrap();
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let err = models::build("hmr2", &cfg, &w, &shapes).expect_err("the head is missing");
    assert!(
        matches!(&err, ModelError::Weights(WeightError::Mismatch { missing, .. })
            if missing.iter().any(|k| k == "smpl_head.decpose.weight")),
        "{err}"
    );
}

#[test]
fn hmr2_with_an_smpl_model_skins_and_projects_like_smplx() {
    let file = "hmr2_smpl_b2.safetensors";
    let fx = common::fixture(file);
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let smpl_seed: u64 = meta["smpl_seed"].parse().unwrap();
    let (image_shape, image) = fx.f32("image").unwrap();
    let inputs = HashMap::from([("image".to_string(), image_shape)]);
    // The HMR2 weights and the SMPL model file, merged as `--weights a --weights b` would.
    let mut floats =
        common::seeded_head_weights(meta, &models::expected_weights("hmr2", &config, &inputs, None).unwrap());
    let smpl = models::smpl::synthetic_model(6890, smpl_seed, 10, 0).unwrap();
    let mut ints = Vec::new();
    for k in smpl.keys() {
        match k {
            "parents" | "faces" => {
                let (s, d) = smpl.i32(k).unwrap();
                ints.push((k.to_string(), s, d));
            }
            _ => {
                let (s, d) = smpl.f32(k).unwrap();
                floats.push((k.to_string(), s, d));
            }
        }
    }
    let weights = Weights::from_f32_i32(floats, ints).unwrap();
    let graph = models::build("hmr2", &config, &weights, &inputs).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    c.run().unwrap();
    for name in [
        "pred_cam_t",
        "betas",
        "vertices",
        "joints",
        "keypoints_coco17",
        "keypoints2d",
    ] {
        let (want_shape, want) = fx.f32(name).unwrap();
        let got_shape = c.outputs().find(|(n, _, _)| *n == name).unwrap().1.to_vec();
        assert_eq!(got_shape, want_shape, "{name} shape");
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{file} {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&format!("{file} {name}"), &got, &want, common::REL_L2_TOL);
    }
}
