//! DTTDNet (models::dttdnet) against tools/ref/gen_dttdnet.py, augcog/DTTD2's `PoseNet`
//! rewritten from model/posefusion.py, pointae.py, model_utils.py, pspnet.py and resnet.py
//! (keys, shapes and outputs checked equal to the original modules' when the fixture was
//! made), on seeded weights: a reduced case (B = 2, crop 32 × 40, N = 63 (odd: no Nyquist
//! bin), base_latent 64, 2 + 1 layers, O = 3, rows with other objects) and the released
//! `m8p4_filter.pth` config (N = 1000, O = 20, 256 / 512, 8 + 4 layers; 238 keys) at a 40 × 40
//! crop. Per-point outputs and the selection within relative L2 1e-4; the FFT filter alone
//! against `torch.fft` (N = 1000, even: the Nyquist bin) and inside the reduced net (its
//! input and output); bad inputs are typed errors.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Graph, Weights};
use posefuse::models::dttdnet::{self, FilterLayer};
use posefuse::models::{self, ModelError, WeightReader, WeightScope};

fn check(what: &str, got: &[f32], want: &[f32]) {
    let (max_abs, rel) = common::errors(got, want);
    println!("{what}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
    common::assert_close(what, got, want, common::REL_L2_TOL);
}

fn run_case(case: &str) {
    let fx = common::fixture("dttdnet.safetensors");
    let meta = fx.metadata();
    let cfg: serde_json::Value = serde_json::from_str(&meta[&format!("{case}.config")]).unwrap();
    let shapes: HashMap<String, Vec<usize>> = ["image_crop", "points", "choose", "object"]
        .iter()
        .map(|n| (n.to_string(), fx.shape(&format!("{case}.{n}")).unwrap().to_vec()))
        .collect();
    let specs = models::expected_weights("dttdnet", &cfg, &shapes, None).unwrap();
    let theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta[&format!("{case}.keys")]).unwrap();
    assert_eq!(specs, theirs, "loader keys (in checkpoint order) differ from DTTDNet's");
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let input = |n: &str| fx.f32(&format!("{case}.{n}")).unwrap().1;
    let input_i32 = |n: &str| fx.i32(&format!("{case}.{n}")).unwrap().1;
    let graph = models::build("dttdnet", &cfg, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image_crop", &input("image_crop")).unwrap();
    c.set_input("points", &input("points")).unwrap();
    c.set_input_i32("choose", &input_i32("choose")).unwrap();
    c.set_input_i32("object", &input_i32("object")).unwrap();
    let names = [
        "quaternions",
        "translations",
        "confidences",
        "rotation",
        "translation",
        "confidence",
    ];
    let mut read = names.to_vec();
    read.push("index");
    let t = std::time::Instant::now();
    let out = c.run_and_read(&read).unwrap();
    println!("{case}: run {:.2} s", t.elapsed().as_secs_f64());
    for name in names {
        check(&format!("{case} {name}"), &out.f32(name).unwrap(), &input(name));
    }
    assert_eq!(
        out.i32("index").unwrap(),
        input_i32("index"),
        "{case}: most confident point"
    );
}

#[test]
fn dttdnet_matches_the_reference_reduced() {
    run_case("small");
}

#[test]
fn dttdnet_matches_the_reference_at_the_released_config() {
    run_case("released");
}

/// `FilterLayer` alone: `(B, N, C)` → `(B, N, C)`, weights under `prefix`.
fn run_filter(weights: &Weights, prefix: &str, x: &[f32], shape: &[usize]) -> Vec<f32> {
    let mut g = Graph::new();
    let input = g.input("x", shape).unwrap();
    let mut r = WeightReader::new(weights, "dttdnet");
    let filter = FilterLayer::load(WeightScope::new(&mut r, &mut g).pp(prefix), shape[1], shape[2]).unwrap();
    r.finish().unwrap();
    let y = filter.forward(&mut g, input).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    c.set_input("x", x).unwrap();
    c.run_and_read(&["y"]).unwrap().f32("y").unwrap()
}

#[test]
fn the_filter_matches_torch_fft() {
    let fx = common::fixture("dttdnet.safetensors");
    let meta = fx.metadata();
    let seed = meta["seed"].parse().unwrap();
    // Alone, N = 1000 (even: the Nyquist bin's imaginary part is dropped), C = 8.
    let keys: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["filter.keys"]).unwrap();
    let weights = Weights::seeded(&keys, seed).unwrap();
    let (shape, x) = fx.f32("filter.input").unwrap();
    let t = std::time::Instant::now();
    let got = run_filter(&weights, "filter", &x, &shape);
    println!("filter {shape:?}: {:.3} s with compile", t.elapsed().as_secs_f64());
    check("filter alone", &got, &fx.f32("filter.output").unwrap().1);
    // Inside the reduced net (N = 63, odd), on its own `pt_emb`.
    let cfg: serde_json::Value = serde_json::from_str(&meta["small.config"]).unwrap();
    let specs = models::expected_weights("dttdnet", &cfg, &HashMap::new(), None).unwrap();
    let filter_keys: Vec<_> = specs
        .into_iter()
        .filter(|(k, _)| k.starts_with("filter_enhance."))
        .collect();
    let weights = Weights::seeded(&filter_keys, seed).unwrap();
    let (shape, x) = fx.f32("small.pt_emb").unwrap();
    let got = run_filter(&weights, "filter_enhance", &x, &shape);
    check("filter in the reduced net", &got, &fx.f32("small.filtered").unwrap().1);

    // The released size (N = 1000, C = 256), timed: the DFT-by-matmul cost beside the net's.
    let keys = vec![
        ("f.complex_weight".to_string(), vec![1, 501, 256, 2]),
        ("f.LayerNorm.weight".to_string(), vec![256]),
        ("f.LayerNorm.bias".to_string(), vec![256]),
    ];
    let weights = Weights::seeded(&keys, seed).unwrap();
    let mut g = Graph::new();
    let input = g.input("x", &[1, 1000, 256]).unwrap();
    let mut r = WeightReader::new(&weights, "dttdnet");
    let filter = FilterLayer::load(WeightScope::new(&mut r, &mut g).pp("f"), 1000, 256).unwrap();
    r.finish().unwrap();
    let y = filter.forward(&mut g, input).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    let x = posefuse::engine::weights::seeded_tensor("x", &[1, 1000, 256], 5);
    c.set_input("x", &x).unwrap();
    c.run_and_read(&["y"]).unwrap();
    let t = std::time::Instant::now();
    let y = c.run_and_read(&["y"]).unwrap().f32("y").unwrap();
    println!("filter (1, 1000, 256): {:.3} s per run", t.elapsed().as_secs_f64());
    assert!(y.iter().all(|v| v.is_finite()));
}

#[test]
fn dttdnet_refuses_bad_configs_and_inputs() {
    let cfg = serde_json::json!({"num_points": 16, "num_obj": 2, "base_latent": 16, "embedding_dim": 32,
        "layer_num_m": 1, "layer_num_p": 1});
    let shapes = common::object_pose_shapes;
    let specs = models::expected_weights("dttdnet", &cfg, &shapes(16, 16, 16), None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    assert!(models::build("dttdnet", &cfg, &weights, &shapes(16, 24, 16)).is_ok());
    common::assert_input_errors(
        "dttdnet",
        &cfg,
        &weights,
        &[
            (shapes(20, 16, 16), "image_crop", "multiples of 8"),
            (shapes(16, 16, 15), "points", "num_points = 16"),
            (shapes(16, 16, 0), "points", "N ≥ 1"),
        ],
    );
    for (key, value, what) in [
        ("embedding_dim", 48, "embedding_dim"),
        ("base_latent", 18, "base_latent"),
        ("layer_num_m", 0, "layer_num_m"),
        ("num_points", 4097, "num_points"),
    ] {
        let mut bad = cfg.clone();
        bad[key] = value.into();
        let err = dttdnet::Config::from_json(&bad).unwrap_err();
        assert!(
            matches!(&err, ModelError::Config { what: w, .. } if w == what),
            "{key}: {err}"
        );
    }
    let mut plain = cfg.clone();
    plain["filter_enhance"] = false.into();
    plain["num_points"] = 4097.into();
    assert!(
        dttdnet::Config::from_json(&plain).is_ok(),
        "no filter, no DFT matrices: no such limit"
    );
    // The released checkpoint's key count; without the filter its two groups are absent.
    let released = models::expected_weights("dttdnet", &serde_json::json!({}), &HashMap::new(), None).unwrap();
    assert_eq!(released.len(), 238);
    let released_params: usize = released.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    assert_eq!(released_params, 39_824_928);
    let plain = models::expected_weights(
        "dttdnet",
        &serde_json::json!({"filter_enhance": false}),
        &HashMap::new(),
        None,
    )
    .unwrap();
    assert_eq!(plain.len(), 235);
}
