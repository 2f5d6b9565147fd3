//! torchvision resnet18 (models::resnet, batch norm folded at load) against
//! tools/ref/gen_resnet.py on seeded weights: the realistic 224 × 224 input (batch 1) and a
//! reduced 64 × 48 one (batch 2); layer4 features and logits, relative L2 below 1e-4. The
//! loader's keys equal torchvision's state_dict (without num_batches_tracked).

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models::{self, ModelError};

#[test]
fn resnet18_matches_torchvision() {
    let fx = common::fixture("resnet18.safetensors");
    let meta = fx.metadata();
    let config = serde_json::json!({});
    for case in ["full_224", "reduced_64x48"] {
        let (shape, image) = fx.f32(&format!("{case}.image")).unwrap();
        let shapes = HashMap::from([("image".to_string(), shape.clone())]);
        let specs = models::expected_weights("resnet18", &config, &shapes, None).unwrap();
        let mut ours = specs.clone();
        let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
        ours.sort();
        theirs.sort();
        assert_eq!(ours, theirs, "loader keys differ from torchvision's");
        let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
        let graph = models::build("resnet18", &config, &weights, &shapes).unwrap();
        let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
        c.set_input("image", &image).unwrap();
        c.run().unwrap();
        for name in ["features", "logits"] {
            let (want_shape, want) = fx.f32(&format!("{case}.{name}")).unwrap();
            let got_shape: Vec<usize> = c.outputs().find(|(n, _, _)| *n == name).unwrap().1.to_vec();
            assert_eq!(got_shape, want_shape, "{case} {name} shape");
            let got = c.read_output(name).unwrap();
            let (max_abs, rel) = common::errors(&got, &want);
            println!("{case} {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
            common::assert_close(&format!("{case} {name}"), &got, &want, common::REL_L2_TOL);
        }
    }
    // Too small an image for five stride-2 stages is a clear error.
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 16, 16])]);
    let specs = models::expected_weights("resnet18", &config, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    let err = models::build("resnet18", &config, &weights, &shapes).err().unwrap();
    assert!(
        matches!(&err, ModelError::Input { name, expected, .. } if name == "image" && expected.contains("H ≥ 32")),
        "{err}"
    );
}
