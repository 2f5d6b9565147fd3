//! PointNet++ against the pure-PyTorch reference of tools/ref/gen_pointnet2.py: sampling and
//! ball-query indices must match exactly, grouping exactly (it only gathers and subtracts),
//! encoders to a relative L2 error below 1e-4 with every level's indices identical.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, DType, Graph, MemoryBudget, Weights};
use posefuse::models::{self, ModelError};

const FIXTURE: &str = "pointnet2.safetensors";

fn case_meta(fx: &Weights, name: &str) -> serde_json::Value {
    serde_json::from_str(&fx.metadata()[name]).unwrap()
}

fn f32_of(fx: &Weights, key: &str) -> (Vec<usize>, Vec<f32>) {
    fx.f32(key).unwrap_or_else(|e| panic!("{key}: {e}"))
}

/// Builds a one-op graph over the case's tensors and returns the op's output.
fn run_op(
    case: &str,
    build: impl Fn(&mut Graph, &HashMap<String, posefuse::engine::Value>) -> posefuse::engine::Value,
) -> (Vec<f32>, Vec<i32>) {
    let fx = common::fixture(FIXTURE);
    let mut g = Graph::new();
    let mut values = HashMap::new();
    let mut data = Vec::new();
    for key in fx
        .keys()
        .filter(|k| k.starts_with(&format!("{case}.")) && !k.ends_with(".out"))
    {
        let short = key[case.len() + 1..].to_string();
        let v = if short == "index" {
            let (s, d) = fx.i32(key).unwrap();
            let v = g.input_i32(&short, &s).unwrap();
            data.push((short.clone(), None, Some(d)));
            v
        } else {
            let (s, d) = f32_of(&fx, key);
            let v = g.input(&short, &s).unwrap();
            data.push((short.clone(), Some(d), None));
            v
        };
        values.insert(short, v);
    }
    let out = build(&mut g, &values);
    let dtype = g.dtype(out);
    g.output("out", out).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    for (name, f, i) in data {
        match (f, i) {
            (Some(f), _) => c.set_input(&name, &f).unwrap(),
            (_, Some(i)) => c.set_input_i32(&name, &i).unwrap(),
            _ => unreachable!(),
        }
    }
    c.run().unwrap();
    match dtype {
        DType::I32 => (Vec::new(), c.read_output_i32("out").unwrap()),
        DType::F32 => (c.read_output("out").unwrap(), Vec::new()),
    }
}

fn check_fps(case: &str) {
    let fx = common::fixture(FIXTURE);
    let npoint = case_meta(&fx, case)["npoint"].as_u64().unwrap() as usize;
    let (_, got) = run_op(case, |g, v| g.farthest_point_sample(v["points"], npoint).unwrap());
    let (_, want) = fx.i32(&format!("{case}.out")).unwrap();
    assert_eq!(got, want, "{case}: sampled indices differ");
}

#[test]
fn farthest_point_sample_matches_reference() {
    for case in ["fps_random", "fps_duplicates", "fps_identical", "fps_fewer_points"] {
        check_fps(case);
    }
}

#[test]
fn farthest_point_sample_beyond_workgroup_memory_matches_reference() {
    // 5000 points > FPS_RESIDENT_POINTS: distances live in a scratch buffer.
    const { assert!(5000 > posefuse::engine::FPS_RESIDENT_POINTS) };
    check_fps("fps_large");
}

#[test]
fn ball_query_matches_reference() {
    let fx = common::fixture(FIXTURE);
    for case in ["ball_random", "ball_full", "ball_edges"] {
        let m = case_meta(&fx, case);
        let radius = m["radius"].as_f64().unwrap() as f32;
        let nsample = m["nsample"].as_u64().unwrap() as usize;
        let (_, got) = run_op(case, |g, v| {
            g.ball_query(v["points"], v["centroids"], radius, nsample).unwrap()
        });
        let (_, want) = fx.i32(&format!("{case}.out")).unwrap();
        assert_eq!(got, want, "{case}: neighbour indices differ");
    }
    // The edge case's three balls: only the centroid itself, a normal one, none at all.
    let (_, want) = fx.i32("ball_edges.out").unwrap();
    assert_eq!(&want[..8], &[7; 8]);
    assert_eq!(&want[16..], &[0; 8]);
}

#[test]
fn grouping_matches_reference_in_both_orders() {
    let fx = common::fixture(FIXTURE);
    for case in ["group_ssg", "group_msg", "group_xyz_only"] {
        let xyz_first = case_meta(&fx, case)["xyz_first"].as_bool().unwrap();
        let (got, _) = run_op(case, |g, v| {
            g.group_points(
                v["points"],
                v["centroids"],
                v["index"],
                v.get("features").copied(),
                xyz_first,
            )
            .unwrap()
        });
        let (_, want) = f32_of(&fx, &format!("{case}.out"));
        assert_eq!(got, want, "{case}: grouped values differ");
    }
}

/// Runs one encoder case and returns the graph's node count.
fn run_encoder(case: &str, chunk_bytes: Option<u64>) -> usize {
    run_encoder_for(case, chunk_bytes, MemoryBudget::PORTABLE)
}

/// [`run_encoder`] with the graph built for a device binding `budget` bytes per tensor.
fn run_encoder_for(case: &str, chunk_bytes: Option<u64>, budget: MemoryBudget) -> usize {
    let fx = common::fixture(FIXTURE);
    let m = case_meta(&fx, case);
    let mut config = m["config"].clone();
    if let Some(c) = chunk_bytes {
        config["chunk_bytes"] = c.into();
    }
    let seed = m["seed"].as_u64().unwrap();
    let (ps, points) = f32_of(&fx, &format!("{case}.points"));
    let mut shapes = HashMap::from([("points".to_string(), ps)]);
    let features = fx.f32(&format!("{case}.features")).ok();
    if let Some((fs, _)) = &features {
        shapes.insert("features".into(), fs.clone());
    }
    let expected = models::expected_weights("pointnet2", &config, &shapes, None).unwrap();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_value(m["keys"].clone()).unwrap();
    let mut ours = expected.clone();
    ours.sort();
    theirs.sort();
    assert_eq!(
        ours, theirs,
        "{case}: loader keys differ from the reference's state_dict"
    );

    let weights = Weights::seeded(&expected, seed).unwrap();
    let graph = models::build_for("pointnet2", &config, &weights, &shapes, budget).unwrap();
    let nodes = graph.node_count();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("points", &points).unwrap();
    if let Some((_, f)) = &features {
        c.set_input("features", f).unwrap();
    }
    c.run().unwrap();
    let outputs: Vec<(String, DType)> = c.outputs().map(|(n, _, d)| (n.to_string(), d)).collect();
    assert!(outputs.iter().any(|(n, _)| n == "global_feature"));
    for (name, dtype) in outputs {
        let key = format!("{case}.{name}");
        match dtype {
            DType::I32 => {
                let (_, want) = fx.i32(&key).unwrap();
                assert_eq!(c.read_output_i32(&name).unwrap(), want, "{key}: indices differ");
            }
            DType::F32 => {
                let (_, want) = f32_of(&fx, &key);
                let got = c.read_output(&name).unwrap();
                let (max_abs, rel) = common::errors(&got, &want);
                println!("{key} (chunk {chunk_bytes:?}): max abs {max_abs:.3e}, rel L2 {rel:.3e}");
                common::assert_close(&key, &got, &want, common::REL_L2_TOL);
            }
        }
    }
    nodes
}

#[test]
fn ssg_encoder_lifnet_size_matches_reference() {
    run_encoder("ssg_lifnet", None);
}

#[test]
fn msg_encoder_with_features_matches_reference() {
    run_encoder("msg_reduced", None);
}

/// Without `chunk_bytes`, chunks follow the budget the graph is built for (the device's, in
/// the CLI): a 64 KiB device budget splits exactly as `chunk_bytes` 64 KiB does, and the
/// result still matches the reference.
#[test]
fn chunks_follow_the_device_budget_without_chunk_bytes() {
    let explicit = run_encoder("ssg_lifnet", Some(64 << 10));
    let device = run_encoder_for("ssg_lifnet", None, MemoryBudget::new(64 << 10));
    let portable = run_encoder("ssg_lifnet", None);
    assert_eq!(device, explicit);
    assert!(
        device > portable,
        "{device} nodes with a 64 KiB budget, {portable} with 128 MiB"
    );
}

#[test]
fn chunked_levels_match_unchunked_reference() {
    // 64 KiB chunks: every level of ssg_lifnet splits within a cloud (sa1, sa2 by centroids,
    // group-all by points), the MSG levels split across the batch.
    for (case, chunk) in [("ssg_lifnet", 64 << 10), ("msg_reduced", 96 << 10)] {
        let whole = run_encoder(case, None);
        let split = run_encoder(case, Some(chunk));
        assert!(
            split > whole,
            "{case}: {chunk}-byte chunks did not split the graph ({split} vs {whole} nodes)"
        );
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let cfg = serde_json::json!({"sa": [{"npoint": 4, "radius": 0.2, "nsample": 4, "mlp": [8]}]});
    let w = Weights::seeded(
        &models::expected_weights("pointnet2", &cfg, &HashMap::new(), None).unwrap(),
        1,
    )
    .unwrap();
    for shape in [vec![0, 16, 3], vec![2, 16, 4], vec![16, 3]] {
        let shapes = HashMap::from([("points".to_string(), shape.clone())]);
        let err = models::build("pointnet2", &cfg, &w, &shapes).expect_err("must fail");
        assert!(matches!(err, ModelError::Input { .. }), "{shape:?}: {err}");
    }
    let err = models::check_finite("pointnet2", "points", &[0.0, f32::NAN, 1.0]).unwrap_err();
    assert!(
        matches!(&err, ModelError::Input { name, found, .. } if name == "points" && found == "NaN at element 1"),
        "{err}"
    );
}
