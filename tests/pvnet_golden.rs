//! PVNet (models::pvnet, batch norm folded at load) against tools/ref/gen_pvnet.py, clean-pvnet's
//! network rewritten from its source, on seeded weights with non-trivial running statistics:
//! a reduced (2, 3, 40, 48) input with K = 9, seg_dim 2; `seg` and `vertex` within relative L2
//! 1e-4. The loader's keys equal the reference's state_dict (without num_batches_tracked); an
//! image size that is not a multiple of 8 is a clear input error.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models::{self, ModelError};

#[test]
fn pvnet_matches_clean_pvnet() {
    let fx = common::fixture("pvnet.safetensors");
    let meta = fx.metadata();
    let config = serde_json::json!({
        "num_keypoints": meta["num_keypoints"].parse::<usize>().unwrap(),
        "seg_dim": meta["seg_dim"].parse::<usize>().unwrap(),
    });
    let (shape, image) = fx.f32("image").unwrap();
    let shapes = HashMap::from([("image".to_string(), shape.clone())]);
    let specs = models::expected_weights("pvnet", &config, &shapes, None).unwrap();
    let mut ours = specs.clone();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from clean-pvnet's");
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let graph = models::build("pvnet", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    c.run().unwrap();
    for name in ["seg", "vertex"] {
        let (want_shape, want) = fx.f32(name).unwrap();
        let got_shape: Vec<usize> = c.outputs().find(|(n, _, _)| *n == name).unwrap().1.to_vec();
        assert_eq!(got_shape, want_shape, "{name} shape");
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(name, &got, &want, common::REL_L2_TOL);
    }

    // H or W not a multiple of 8 is a typed input error naming the rule.
    for bad in [vec![1, 3, 44, 48], vec![1, 3, 40, 50], vec![1, 4, 40, 48]] {
        let shapes = HashMap::from([("image".to_string(), bad.clone())]);
        let err = models::build("pvnet", &config, &weights, &shapes).err().unwrap();
        assert!(
            matches!(&err, ModelError::Input { name, expected, .. } if name == "image" && expected.contains("multiples of 8")),
            "{bad:?}: {err}"
        );
    }
}
