//! torchvision maxvit_t (models::maxvit, batch norms folded at load) against
//! tools/ref/gen_maxvit.py on seeded weights: batch 2 at 224 × 224; the last stage's
//! features, the pooled features and the logits, relative L2 below 1e-4. The loader's keys
//! equal torchvision's state_dict (without num_batches_tracked); the relative-position index
//! buffers are torchvision's (stored once in the fixture, as i32), and a changed one, a wrong
//! input size and an input size torchvision rejects are typed errors.

mod common;

use std::collections::HashMap;
use std::time::Instant;

use posefuse::engine::{weights::seeded_tensor, CompiledGraph, GraphError, Weights};
use posefuse::models::{self, ModelError};

#[test]
fn maxvit_t_matches_torchvision() {
    let fx = common::fixture("maxvit_t.safetensors");
    let meta = fx.metadata();
    let seed: u64 = meta["seed"].parse().unwrap();
    let shape: Vec<usize> = serde_json::from_str(&meta["image_shape"]).unwrap();
    let scale: f32 = meta["image_scale"].parse().unwrap();
    let image: Vec<f32> = seeded_tensor("image", &shape, seed + 1)
        .iter()
        .map(|v| v * scale)
        .collect();
    let (index_shape, index) = fx.i32("relative_position_index").unwrap();
    assert_eq!(index_shape, [49, 49]);
    assert_eq!(index, models::maxvit::relative_position_index(7), "torchvision's index");

    let config = serde_json::json!({});
    let shapes = HashMap::from([("image".to_string(), shape.clone())]);
    let specs = models::expected_weights("maxvit", &config, &shapes, None).unwrap();
    let mut ours = specs.clone();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from torchvision's");

    let w = models::maxvit::seeded_weights(&specs, seed).unwrap();
    let t = Instant::now();
    let graph = models::build("maxvit", &config, &w, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    c.run().unwrap();
    println!("build + compile + run: {:.1} s", t.elapsed().as_secs_f64());
    for name in ["features", "pooled", "logits"] {
        let (want_shape, want) = fx.f32(name).unwrap();
        let got_shape: Vec<usize> = c.outputs().find(|(n, _, _)| *n == name).unwrap().1.to_vec();
        assert_eq!(got_shape, want_shape, "{name} shape");
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(name, &got, &want, common::REL_L2_TOL);
    }

    // Without the classifier the same weights load (its keys ignored) and `logits` is gone.
    let headless = serde_json::json!({"classifier": false});
    let graph = models::build("maxvit", &headless, &w, &shapes).unwrap();
    let c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    let names: Vec<&str> = c.outputs().map(|(n, _, _)| n).collect();
    assert_eq!(names, ["features", "pooled"]);

    // The input size is fixed at build: 448 × 448 against the default 224 is an input error.
    let big = HashMap::from([("image".to_string(), vec![1, 3, 448, 448])]);
    let err = models::build("maxvit", &config, &w, &big).err().unwrap();
    assert!(
        matches!(&err, ModelError::Input { name, expected, .. } if name == "image" && expected.contains("224")),
        "{err}"
    );
    // A size torchvision rejects (a stage input not divisible by 7) is a config error.
    let err = models::build("maxvit", &serde_json::json!({"input_size": 256}), &w, &big)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::Config { what, .. } if what == "input_size"),
        "{err}"
    );
    // A relative_position_index buffer that is not torchvision's is refused, naming the key.
    let mut bad = index.clone();
    bad[1] = 7;
    let mut specs_bad = specs.clone();
    let key = "blocks.1.layers.0.layers.grid_attention.attn_layer.1.relative_position_index";
    specs_bad.retain(|(k, _)| k != key);
    let mut tensors: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    let mut ints = vec![(key.to_string(), vec![49, 49], bad)];
    for (k, s) in &specs_bad {
        if k.ends_with("relative_position_index") {
            ints.push((k.clone(), s.clone(), index.clone()));
        } else {
            tensors.push((k.clone(), s.clone(), seeded_tensor(k, s, seed)));
        }
    }
    let w_bad = Weights::from_f32_i32(tensors, ints).unwrap();
    let err = models::build("maxvit", &config, &w_bad, &shapes).err().unwrap();
    assert!(
        matches!(&err, ModelError::Graph(GraphError::Value { node, what, .. }) if node == key && what == "entry (0, 1)"),
        "{err}"
    );
}
