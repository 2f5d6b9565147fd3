//! LIF-Net (ViTPose image encoder, PointNet++ LiDAR encoder, Eq. 1 cross-attention fusion,
//! HMR2 head) against the PyTorch reference of tools/ref/gen_hmr2.py in all three modalities
//! and both LiDAR token choices, batch 1 and 3, on seeded weights. Tolerance: relative L2
//! error below 1e-4 on every output.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models::{self, ModelError};

fn weights_for(fx: &Weights, shapes: &HashMap<String, Vec<usize>>) -> (serde_json::Value, Weights) {
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let expected = models::expected_weights("lifnet", &config, shapes, None).unwrap();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    let mut ours = expected.clone();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from the reference's state_dict");
    let tensors = common::seeded_head_weights(meta, &expected);
    (config, Weights::from_f32(tensors).unwrap())
}

fn run_case(case: &str) {
    let file = format!("lifnet_{case}.safetensors");
    let fx = common::fixture(&file);
    // Each fixture holds only the inputs its modality reads.
    let image = fx.f32("image").ok();
    let points = fx.f32("points").ok();
    let mut shapes = HashMap::new();
    for (name, t) in [("image", &image), ("points", &points)] {
        if let Some((s, _)) = t {
            shapes.insert(name.to_string(), s.clone());
        }
    }
    let (config, weights) = weights_for(&fx, &shapes);
    let graph = models::build("lifnet", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    let modality = config["fusion"]["modality"].as_str().unwrap().to_string();
    let names: Vec<String> = c.inputs().map(|(n, _, _)| n.to_string()).collect();
    // Each modality declares exactly the inputs it reads.
    let want: &[&str] = match modality.as_str() {
        "image" => &["image"],
        "lidar" => &["points"],
        _ => &["image", "points"],
    };
    assert_eq!(names, want, "{case}: inputs");
    if let Some((_, d)) = &image {
        c.set_input("image", d).unwrap();
    }
    if let Some((_, d)) = &points {
        c.set_input("points", d).unwrap();
    }
    c.run().unwrap();
    for name in [
        "pred_pose_6d",
        "global_orient",
        "body_pose",
        "betas",
        "pred_cam",
        "pred_cam_t",
    ] {
        let (_, want) = fx.f32(name).unwrap();
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{case} {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&format!("{case} {name}"), &got, &want, common::REL_L2_TOL);
    }
}

#[test]
fn fusion_with_the_global_lidar_token_batch_3_matches_reference() {
    run_case("fusion_global_b3");
}

#[test]
fn fusion_with_sa2_lidar_tokens_matches_reference() {
    run_case("fusion_sa2_b1");
}

#[test]
fn image_only_modality_matches_reference() {
    run_case("image_b1");
}

#[test]
fn lidar_only_modality_batch_3_matches_reference() {
    run_case("lidar_b3");
}

#[test]
fn missing_groups_and_empty_clouds_are_clear_errors() {
    let fx = common::fixture("lifnet_fusion_global_b3.safetensors");
    let shapes = HashMap::from([
        ("image".to_string(), vec![3, 3, 256, 192]),
        ("points".to_string(), vec![3, 256, 3]),
    ]);
    let (config, weights) = weights_for(&fx, &shapes);
    // Only the HMR2 part: fusion needs the LiDAR groups, and says which are absent.
    let hmr2_only: Vec<_> = weights
        .keys()
        .filter(|k| k.starts_with("backbone.") || k.starts_with("smpl_head."))
        .map(|k| {
            let (s, d) = weights.f32(k).unwrap();
            (k.to_string(), s, d)
        })
        .collect();
    let hmr2_only = Weights::from_f32(hmr2_only).unwrap();
    let err = models::build("lifnet", &config, &hmr2_only, &shapes).expect_err("groups are missing");
    assert!(
        matches!(&err, ModelError::MissingGroups { missing, present, .. }
            if missing == &["lidar_encoder.", "fusion.lidar_proj.", "fusion.attn."]
                && present == &["backbone.", "smpl_head."]),
        "{err}"
    );
    // ... but the image-only modality runs HMR2 from exactly those weights.
    let mut image_cfg = config.clone();
    image_cfg["fusion"]["modality"] = "image".into();
    assert!(models::build("lifnet", &image_cfg, &hmr2_only, &shapes).is_ok());
    // A crop of the wrong size is rejected with the size the backbone takes.
    let mut wrong = shapes.clone();
    wrong.insert("image".into(), vec![3, 3, 224, 224]);
    let err = models::build("lifnet", &config, &weights, &wrong).expect_err("wrong image size");
    assert!(
        matches!(&err, ModelError::Input { model: "lifnet", name, expected, found }
            if name == "image" && expected == "(B, 3, 256, 192)" && found == "[3, 3, 224, 224]"),
        "{err}"
    );
    // An empty cloud cannot be fused.
    let mut empty = shapes.clone();
    empty.insert("points".into(), vec![3, 0, 3]);
    let err = models::build("lifnet", &config, &weights, &empty).expect_err("empty cloud");
    assert!(
        matches!(&err, ModelError::Input { model: "lifnet", name, expected, found }
            if name == "points" && expected == "(3, N ≥ 1, 3): an empty cloud cannot be fused" && found == "[3, 0, 3]"),
        "{err}"
    );
}
