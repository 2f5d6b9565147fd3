//! ViT encoder against timm `VisionTransformer.forward_features` (fixtures from
//! tools/ref/gen_vit.py; weights regenerated from the shared seed). Tolerance: relative L2
//! error below 1e-4. Also checks that the loader's key set is exactly timm's.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models;

fn run_case(file: &str) -> (f64, f64) {
    let gpu = common::gpu();
    let fx = common::fixture(file);
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let seed: u64 = meta["seed"].parse().unwrap();
    let (image_shape, image) = common::vit_image(&fx);
    let (_, want) = fx.f32("tokens").unwrap();
    let inputs = HashMap::from([("image".to_string(), image_shape.clone())]);

    let expected = models::expected_weights("vit", &config, &inputs, None).unwrap();
    let timm_keys: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    let mut ours = expected.clone();
    let mut theirs = timm_keys.clone();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "{file}: loader keys differ from timm's state_dict");

    let weights = Weights::seeded(&expected, seed).unwrap();
    let graph = models::build("vit", &config, &weights, &inputs).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &graph).unwrap();
    c.set_input("image", &image).unwrap();
    c.run().unwrap();
    let got = c.read_output("tokens").unwrap();
    let (max_abs, rel) = common::errors(&got, &want);
    println!("{file}: max abs {max_abs:.3e}, rel L2 {rel:.3e}; {}", c.report());
    common::assert_close(file, &got, &want, common::REL_L2_TOL);
    (max_abs, rel)
}

#[test]
fn vit_reduced_256x192_matches_timm() {
    run_case("vit_reduced_256x192.safetensors");
}

#[test]
fn vit_without_class_token_matches_timm() {
    run_case("vit_nocls_80x48.safetensors");
}

#[test]
fn vit_base_256x192_matches_timm() {
    run_case("vit_base_256x192.safetensors");
}
