//! mm-PVNet (models::mm_pvnet) against tools/ref/gen_mm_pvnet.py, our reading of the paper in
//! PyTorch on clean-pvnet's modules with the depth colourisation in NumPy + OpenCV, on seeded
//! weights at (2, 3, 32, 40), K = 9, D = 0.15 m. Both ways of choosing the colourisation's
//! mask: the RGB network's argmax (the image is drawn so no logit margin is below 1e-3) and a
//! given mask. The colourised depth must equal the reference's exactly (as 8-bit levels), the
//! reference depth to 1e-6, `seg` / `vertex` / `rgb_seg` within relative L2 1e-4. Bad inputs
//! are typed errors.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, MemoryBudget, Weights};
use posefuse::models::{self, mm_pvnet, ModelError};

fn config(meta: &HashMap<String, String>) -> serde_json::Value {
    serde_json::json!({
        "num_keypoints": meta["num_keypoints"].parse::<usize>().unwrap(),
        "diameter": meta["diameter"].parse::<f32>().unwrap(),
        "neighbours": meta["neighbours"].parse::<usize>().unwrap(),
        "voting": {"num_hypotheses": 64, "uncertainty_rounds": 4, "round_hypotheses": 64},
    })
}

fn build(
    json: &serde_json::Value,
    weights: &Weights,
    shapes: &HashMap<String, Vec<usize>>,
) -> Result<posefuse::engine::Graph, ModelError> {
    let cfg = mm_pvnet::Config::from_json(json)?;
    mm_pvnet::build_graph(&cfg, weights, shapes, MemoryBudget::PORTABLE)
}

fn levels(v: &[f32]) -> Vec<i32> {
    v.iter().map(|x| (x * 255.0).round() as i32).collect()
}

#[test]
fn mm_pvnet_matches_the_reference() {
    let fx = common::fixture("mm_pvnet.safetensors");
    let meta = fx.metadata().clone();
    let json = config(&meta);
    let (image_shape, image) = fx.f32("image").unwrap();
    let (depth_shape, depth) = fx.f32("depth").unwrap();
    let (_, mask) = fx.f32("mask").unwrap();
    let shapes = HashMap::from([
        ("image".to_string(), image_shape.clone()),
        ("depth".to_string(), depth_shape.clone()),
    ]);
    let specs = models::expected_weights("mm-pvnet", &json, &shapes, None).unwrap();
    let mut ours = specs.clone();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from the reference module's");
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let gpu = common::gpu();

    for case in ["pred", "given"] {
        let mut shapes = shapes.clone();
        if case == "given" {
            shapes.insert("mask".into(), depth_shape.clone());
        }
        let graph = build(&json, &weights, &shapes).unwrap();
        let mut c = CompiledGraph::compile(&gpu, &graph).unwrap();
        c.set_input("image", &image).unwrap();
        c.set_input("depth", &depth).unwrap();
        if case == "given" {
            c.set_input("mask", &mask).unwrap();
        }
        let names = [
            "seg",
            "vertex",
            "rgb_seg",
            "depth_color",
            "reference_depth",
            "found",
            "keypoints",
            "covariance",
        ];
        let out = c.run_and_read(&names).unwrap();
        let (_, want) = fx.f32(&format!("{case}_depth_color")).unwrap();
        let got = out.f32("depth_color").unwrap();
        let (g, w) = (levels(&got), levels(&want));
        let differ = g.iter().zip(&w).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{case}: {differ} colourised levels differ");
        let (_, reference) = fx.f32(&format!("{case}_reference")).unwrap();
        let (rd, found) = (out.f32("reference_depth").unwrap(), out.f32("found").unwrap());
        for b in 0..2 {
            assert!(
                (rd[b] - reference[2 * b]).abs() <= 1e-6 * reference[2 * b],
                "{case} d_ref {b}: {rd:?} vs {reference:?}"
            );
            assert_eq!(found[b], reference[2 * b + 1], "{case} found {b}");
        }
        let mut tensors = vec!["seg", "vertex"];
        if case == "pred" {
            tensors.push("rgb_seg");
        }
        for name in tensors {
            let (_, want) = fx.f32(&format!("{case}_{name}")).unwrap();
            let got = out.f32(name).unwrap();
            let (max_abs, rel) = common::errors(&got, &want);
            println!("{case} {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
            common::assert_close(&format!("{case} {name}"), &got, &want, common::REL_L2_TOL);
        }
        assert_eq!(out.f32("keypoints").unwrap().len(), 2 * 9 * 2);
        assert_eq!(out.f32("covariance").unwrap().len(), 2 * 9 * 4);
    }
}

#[test]
fn mm_pvnet_refuses_bad_inputs() {
    let image = vec![1, 3, 32, 40];
    let json = serde_json::json!({"diameter": 0.1});
    let cfg = mm_pvnet::Config::from_json(&json).unwrap();
    let specs = models::expected_weights("mm-pvnet", &json, &HashMap::new(), None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    let cases = [
        (vec![1, 3, 36, 40], vec![1, 36, 40], None, "image"),
        (image.clone(), vec![1, 32, 48], None, "depth"),
        (image.clone(), vec![1, 1, 32, 40], None, "depth"),
        (image.clone(), vec![1, 32, 40], Some(vec![1, 32, 41]), "mask"),
    ];
    for (i, d, m, want) in cases {
        let mut shapes = HashMap::from([("image".to_string(), i.clone()), ("depth".to_string(), d.clone())]);
        if let Some(m) = m {
            shapes.insert("mask".into(), m);
        }
        let err = mm_pvnet::build_graph(&cfg, &weights, &shapes, MemoryBudget::PORTABLE)
            .err()
            .unwrap();
        assert!(
            matches!(&err, ModelError::Input { name, .. } if name == want),
            "{i:?} {d:?}: {err}"
        );
    }
    for bad in [serde_json::json!({"diameter": 0.0}), serde_json::json!({})] {
        let err = mm_pvnet::Config::from_json(&bad).err().unwrap();
        assert!(
            matches!(&err, ModelError::Config { what, .. } if what == "diameter"),
            "{err}"
        );
    }
    // The runner is a pipeline (its PnP runs on the host): no single graph by name.
    let shapes = HashMap::from([("image".to_string(), image), ("depth".to_string(), vec![1, 32, 40])]);
    assert!(matches!(
        models::build("mm-pvnet", &json, &weights, &shapes),
        Err(ModelError::Pipeline { name: "mm-pvnet" })
    ));
}
