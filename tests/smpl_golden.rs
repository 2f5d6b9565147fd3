//! SMPL skinning against `smplx.lbs.lbs` (+ VertexJointSelector, COCO-17, an extra regressor)
//! on synthetic SMPL-format models (fixtures from tools/ref/gen_smpl.py). Tolerance: relative
//! L2 error below 1e-5 on vertices and joints (batch 32 at 6890 vertices: every 7th vertex, all
//! joints, to keep the fixture small).

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Weights};
use posefuse::models::{self, smpl, ModelError};

const FIXTURE: &str = "smpl.safetensors";
const SKIN_TOL: f64 = 1e-5;

fn model_for(meta: &serde_json::Value) -> Weights {
    let v = meta["vertices"].as_u64().unwrap() as usize;
    let seed = meta["seed"].as_u64().unwrap();
    let extra = meta["extra_joints"].as_u64().unwrap() as usize;
    let w = smpl::synthetic_model(v, seed, 10, extra).unwrap();
    // The engine's synthetic model must be the reference's, tensor by tensor.
    for (k, want) in meta["model_abs_sums"].as_object().unwrap() {
        let (_, data) = w.f32(k).unwrap();
        let got: f64 = data.iter().map(|x| (*x as f64).abs()).sum();
        let want = want.as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-9 * want.max(1.0),
            "synthetic {k}: |sum| {got} vs {want}"
        );
    }
    w
}

fn run_case(case: &str) {
    run_case_with(case, None);
}

fn run_case_with(case: &str, chunk_bytes: Option<u64>) {
    let fx = common::fixture(FIXTURE);
    let meta: serde_json::Value = serde_json::from_str(&fx.metadata()[case]).unwrap();
    let model = model_for(&meta);
    let mut config = meta["config"].clone();
    if let Some(c) = chunk_bytes {
        config["chunk_bytes"] = c.into();
    }
    let names = ["betas", "global_orient", "body_pose", "transl"];
    let mut shapes = HashMap::new();
    let mut data = Vec::new();
    for n in names {
        if let Ok((s, d)) = fx.f32(&format!("{case}.{n}")) {
            shapes.insert(n.to_string(), s);
            data.push((n, d));
        }
    }
    let graph = models::build("smpl", &config, &model, &shapes).unwrap();
    if chunk_bytes.is_some() {
        let whole = models::build("smpl", &meta["config"], &model, &shapes).unwrap();
        assert!(
            graph.node_count() > whole.node_count(),
            "{case}: the chunk budget did not split the batch"
        );
    }
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    for (n, d) in &data {
        c.set_input(n, d).unwrap();
    }
    c.run().unwrap();
    let outputs: Vec<String> = c.outputs().map(|(n, _, _)| n.to_string()).collect();
    // Large cases store every `vertex_stride`-th vertex (`vertices_sub`); the joints, regressed
    // from all of them, are whole.
    let stride = meta["vertex_stride"].as_u64().unwrap_or(1) as usize;
    for name in &outputs {
        let sub = name == "vertices" && stride > 1;
        let key = if sub {
            format!("{case}.vertices_sub")
        } else {
            format!("{case}.{name}")
        };
        let (want_shape, want) = fx
            .f32(&key)
            .unwrap_or_else(|_| panic!("{key}: the reference has no such output"));
        let mut got_shape = c.outputs().find(|(n, _, _)| n == name).unwrap().1.to_vec();
        let mut got = c.read_output(name).unwrap();
        if sub {
            let (b, v) = (got_shape[0], got_shape[1]);
            got = (0..b)
                .flat_map(|i| (0..v).step_by(stride).map(move |j| (i, j)))
                .flat_map(|(i, j)| got[(i * v + j) * 3..(i * v + j) * 3 + 3].to_vec())
                .collect();
            got_shape[1] = v.div_ceil(stride);
        }
        assert_eq!(got_shape, want_shape, "{key}: shape");
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{key}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&key, &got, &want, SKIN_TOL);
    }
    // Every output the reference has, we have.
    for k in fx.keys().filter(|k| k.starts_with(&format!("{case}."))) {
        let n = &k[case.len() + 1..];
        let n = if n == "vertices_sub" { "vertices" } else { n };
        assert!(
            names.contains(&n) || outputs.iter().any(|o| o == n),
            "{case}: missing output {n}"
        );
    }
}

#[test]
fn axis_angle_batch_32_with_extra_regressor_matches_smplx() {
    run_case("reduced_axis_angle_b32");
}

#[test]
fn rotation_matrices_batch_32_match_smplx() {
    run_case("reduced_rotmat_b32");
}

#[test]
fn rot6d_hmr2_layout_batch_32_matches_smplx() {
    run_case("reduced_rot6d_b32");
}

#[test]
fn rot6d_spin_layout_without_translation_matches_smplx() {
    run_case("reduced_rot6d_spin_b1");
}

#[test]
fn full_size_all_formats_with_45_joints_and_coco17_match_smplx() {
    for case in ["full_axis_angle_b1", "full_rotmat_b1", "full_rot6d_b1"] {
        run_case(case);
    }
}

#[test]
fn full_size_batch_32_matches_smplx() {
    run_case("full_axis_angle_b32");
}

#[test]
fn batch_chunked_skinning_matches_smplx() {
    // 3 MiB chunks: 9 batch elements of 6890 vertices per chunk, so 32 takes four.
    run_case_with("full_axis_angle_b32", Some(3 << 20));
    run_case_with("reduced_rotmat_b32", Some(12 * 300 * 4 * 5));
}

#[test]
fn vertices_stay_on_the_gpu_as_a_vertex_buffer() {
    let model = smpl::synthetic_model(300, 1, 10, 0).unwrap();
    let shapes = HashMap::from([
        ("betas".to_string(), vec![2, 10]),
        ("global_orient".to_string(), vec![2, 3]),
        ("body_pose".to_string(), vec![2, 69]),
    ]);
    let graph = models::build("smpl", &serde_json::json!({}), &model, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("betas", &[0.0; 20]).unwrap();
    c.set_input("global_orient", &[0.0; 6]).unwrap();
    c.set_input("body_pose", &[0.0; 138]).unwrap();
    c.run().unwrap();
    let t = c.output("vertices").unwrap();
    assert!(t
        .buffer()
        .usage()
        .contains(posefuse::engine::wgpu::BufferUsages::VERTEX));
    assert_eq!(t.shape().dims(), &[2, 300, 3]);
    // Zero pose and shape: every A_j is [I | 0] (up to the 1e-8 in Rodrigues), so each vertex
    // is its template position times its weight sum (the synthetic weights are not normalised).
    let (_, template) = model.f32("v_template").unwrap();
    let (_, weights) = model.f32("weights").unwrap();
    let want: Vec<f32> = (0..900)
        .map(|i| template[i] * weights[i / 3 * 24..i / 3 * 24 + 24].iter().sum::<f32>())
        .collect();
    let got = c.read_output("vertices").unwrap();
    common::assert_close("rest pose", &got[..900], &want, 1e-6);
    common::assert_close("rest pose, batch 1", &got[900..], &want, 1e-6);
}

#[test]
fn bad_model_files_and_inputs_are_clear_errors() {
    let model = smpl::synthetic_model(300, 1, 10, 0).unwrap();
    let good = HashMap::from([
        ("betas".to_string(), vec![2, 10]),
        ("global_orient".to_string(), vec![2, 3]),
        ("body_pose".to_string(), vec![2, 69]),
    ]);
    let cfg = serde_json::json!({});
    assert!(models::build("smpl", &cfg, &model, &good).is_ok());
    for (name, shape) in [
        ("body_pose", vec![2, 72]),
        ("global_orient", vec![3, 3]),
        ("betas", vec![2, 11]),
    ] {
        let mut s = good.clone();
        s.insert(name.to_string(), shape);
        let err = models::build("smpl", &cfg, &model, &s).expect_err("must fail");
        assert!(matches!(err, ModelError::Input { .. }), "{name}: {err}");
    }
    let err = models::build("smpl", &serde_json::json!({"num_betas": 11}), &model, &good).expect_err("must fail");
    assert!(
        matches!(&err, ModelError::Config { what, .. } if what == "num_betas"),
        "{err}"
    );
    let not_smpl = Weights::from_f32(vec![("x".into(), vec![1], vec![0.0])]).unwrap();
    let err = models::build("smpl", &cfg, &not_smpl, &good).expect_err("must fail");
    assert!(
        matches!(&err, ModelError::ModelFile { what, .. } if what == "v_template"),
        "{err}"
    );
}
