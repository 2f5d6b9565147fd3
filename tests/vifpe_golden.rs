//! VIFPE (models::vifpe) against tools/ref/gen_vifpe.py, our reading of the paper in PyTorch on
//! torchvision's maxvit_t encoders, seeded weights with non-trivial BN statistics, batch 2 at
//! 224 × 224 (inputs regenerated from their seeds): every regressor's position and
//! log-quaternion and both weight maps within relative L2 1e-4; the keys equal the reference
//! module's; mismatched or wrong-sized inputs are typed errors.

mod common;

use std::collections::HashMap;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::CompiledGraph;
use posefuse::models::{self, ModelError};

#[test]
fn vifpe_matches_the_reference() {
    let fx = common::fixture("vifpe.safetensors");
    let meta = fx.metadata().clone();
    let shape: Vec<usize> = serde_json::from_str(&meta["shape"]).unwrap();
    let scale: f32 = meta["scale"].parse().unwrap();
    let seed: u64 = meta["seed"].parse().unwrap();
    let input = |name: &str| -> Vec<f32> {
        seeded_tensor(name, &shape, seed + 1)
            .iter()
            .map(|v| v * scale)
            .collect()
    };
    let config = serde_json::json!({"hidden": meta["hidden"].parse::<usize>().unwrap()});
    let shapes = HashMap::from([("ir".to_string(), shape.clone()), ("rgb".to_string(), shape.clone())]);
    let specs = models::expected_weights("vifpe", &config, &shapes, None).unwrap();
    let mut ours = specs.clone();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from the reference module's");
    let weights = models::maxvit::seeded_weights(&specs, seed).unwrap();
    let graph = models::build("vifpe", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("ir", &input("ir")).unwrap();
    c.set_input("rgb", &input("rgb")).unwrap();
    let pairs = [
        ("position", "fused.position"),
        ("log_quaternion", "fused.log_quaternion"),
        ("ir_position", "ir.position"),
        ("ir_log_quaternion", "ir.log_quaternion"),
        ("rgb_position", "rgb.position"),
        ("rgb_log_quaternion", "rgb.log_quaternion"),
        ("weight_ir", "weight_ir"),
        ("weight_rgb", "weight_rgb"),
    ];
    let names: Vec<&str> = pairs.iter().map(|p| p.0).collect();
    let out = c.run_and_read(&names).unwrap();
    for (ours, theirs) in pairs {
        let (_, want) = fx.f32(theirs).unwrap();
        let got = out.f32(ours).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{ours}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(ours, &got, &want, common::REL_L2_TOL);
    }

    // Bad shapes: another size, another batch for one modality, a missing modality.
    for (ir, rgb, name) in [
        (vec![1, 3, 256, 256], vec![1, 3, 256, 256], "ir"),
        (vec![2, 3, 224, 224], vec![1, 3, 224, 224], "rgb"),
        (vec![1, 1, 224, 224], vec![1, 3, 224, 224], "ir"),
    ] {
        let shapes = HashMap::from([("ir".to_string(), ir.clone()), ("rgb".to_string(), rgb.clone())]);
        let err = models::build("vifpe", &config, &weights, &shapes).err().unwrap();
        assert!(
            matches!(&err, ModelError::Input { name: n, .. } if n == name),
            "{ir:?} {rgb:?}: {err}"
        );
    }
    let shapes = HashMap::from([("ir".to_string(), shape.clone())]);
    let err = models::build("vifpe", &config, &weights, &shapes).err().unwrap();
    assert!(matches!(&err, ModelError::Input { name, .. } if name == "rgb"), "{err}");
}
