//! VoxelPoseNet-SE against the PyTorch module of tools/ref/gen_voxelposenet.py on seeded
//! weights: a reduced network (S = 16, K = 4, widths 8/12/16, batch 2; every output) and the
//! paper's network (S = 64, K = 18, widths 64/128/256; every 97th output value and each
//! keypoint's argmax). Tolerance: relative L2 below 1e-4.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models::{self, ModelError};

fn seeded(fx: &Weights, config: &serde_json::Value, shapes: &HashMap<String, Vec<usize>>) -> Weights {
    let meta = fx.metadata();
    let expected = models::expected_weights("voxelposenet-net", config, shapes, None).unwrap();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    let mut ours = expected.clone();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs, "loader keys differ from the reference's state_dict");
    let seed: u64 = meta["seed"].parse().unwrap();
    Weights::seeded(&expected, seed).unwrap()
}

fn run(fx: &Weights, volume: (Vec<usize>, Vec<f32>)) -> CompiledGraph {
    let config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let shapes = HashMap::from([("volume".to_string(), volume.0.clone())]);
    let weights = seeded(fx, &config, &shapes);
    let graph = models::build("voxelposenet-net", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("volume", &volume.1).unwrap();
    c.run().unwrap();
    c
}

#[test]
fn reduced_network_batch_2_matches_reference() {
    let fx = common::fixture("voxelposenet_reduced.safetensors");
    let mut c = run(&fx, fx.f32("volume").unwrap());
    for name in ["scoremaps", "side1", "side2"] {
        let (_, want) = fx.f32(name).unwrap();
        let got = c.read_output(name).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("reduced {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(name, &got, &want, common::REL_L2_TOL);
    }
}

#[test]
fn chunked_batch_matches_the_whole_batch() {
    // chunk_bytes of one volume: the batch of 2 runs as two chunks, then is concatenated.
    let fx = common::fixture("voxelposenet_reduced.safetensors");
    let mut config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let cfg = models::voxelposenet::Config::from_json(&config).unwrap();
    config["chunk_bytes"] = cfg.element_bytes().into();
    assert_eq!(
        models::voxelposenet::Config::from_json(&config)
            .unwrap()
            .chunk_elements(),
        1
    );
    let volume = fx.f32("volume").unwrap();
    let shapes = HashMap::from([("volume".to_string(), volume.0.clone())]);
    let weights = seeded(&fx, &config, &shapes);
    let graph = models::build("voxelposenet-net", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("volume", &volume.1).unwrap();
    c.run().unwrap();
    let (_, want) = fx.f32("scoremaps").unwrap();
    common::assert_close(
        "chunked scoremaps",
        &c.read_output("scoremaps").unwrap(),
        &want,
        common::REL_L2_TOL,
    );
    // More volumes than one binding holds are refused with the limit.
    let cfg = models::voxelposenet::Config::from_json(&serde_json::json!({})).unwrap();
    assert_eq!(cfg.max_batch(), 6);
    let too_many = HashMap::from([("volume".to_string(), vec![7, 19, 64, 64, 64])]);
    let err = models::build("voxelposenet-net", &serde_json::json!({}), &weights, &too_many)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::Input { name, expected, .. } if name == "volume" && expected.contains("at most 6 volumes")),
        "{err}"
    );
    // A grid whose one volume exceeds chunk_bytes is a config error naming the largest S.
    config["grid_size"] = 64.into();
    config["chunk_bytes"] = (1 << 20).into();
    let err = models::voxelposenet::Config::from_json(&config).unwrap_err();
    assert!(
        matches!(&err, ModelError::Config { what, expected, .. } if what == "grid_size" && expected.contains("at most")),
        "{err}"
    );
}

#[test]
fn paper_network_s64_k18_matches_reference() {
    let fx = common::fixture("voxelposenet_full.safetensors");
    let (k, s) = (18, 64);
    let t = std::time::Instant::now();
    let mut c = run(&fx, (vec![1, 1 + k, s, s, s], common::synthetic_volume(k, s)));
    println!("S = 64 network: compile + first run {:.1} s", t.elapsed().as_secs_f64());
    for name in ["scoremaps", "side1", "side2"] {
        let (_, want) = fx.f32(&format!("{name}_every_97")).unwrap();
        let all = c.read_output(name).unwrap();
        let got: Vec<f32> = all.iter().step_by(97).copied().collect();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("full {name}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(name, &got, &want, common::REL_L2_TOL);
    }
    // Each keypoint's peak: ours at the reference's index is the reference's value, and our
    // own peak is no higher than that value allows (near-ties may pick another voxel).
    let scores = c.read_output("scoremaps").unwrap();
    let (_, index) = fx.i32("argmax_index").unwrap();
    let (_, value) = fx.f32("argmax_value").unwrap();
    let scale = scores.iter().map(|v| v.abs()).fold(0f32, f32::max);
    for i in 0..k {
        let plane = &scores[i * s * s * s..(i + 1) * s * s * s];
        let ours = plane.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let at = plane[index[i] as usize];
        assert!(
            (at - value[i]).abs() < 1e-4 * scale,
            "keypoint {i}: {at} vs {}",
            value[i]
        );
        assert!(
            (ours - value[i]).abs() < 1e-4 * scale,
            "keypoint {i}: peak {ours} vs {}",
            value[i]
        );
    }
}
