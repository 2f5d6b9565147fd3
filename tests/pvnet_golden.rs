//! PVNet (models::pvnet, batch norm folded at load) against tools/ref/gen_pvnet.py, clean-pvnet's
//! network rewritten from its source, on seeded weights with non-trivial running statistics:
//! a reduced (2, 3, 40, 48) input with K = 9, seg_dim 2; `seg` and `vertex` within relative L2
//! 1e-4. The loader's keys equal the reference's state_dict (without num_batches_tracked); an
//! image size that is not a multiple of 8 is a clear input error.
//!
//! The full size, (1, 3, 480, 640) with the same weights (`pvnet_480x640.safetensors`): the image
//! is regenerated from its seed, the outputs are checked on every 5th row and column (rel L2 1e-4)
//! and whole, per channel, by their sum (within 1e-5 of the channel's sum of |x|) and sum of
//! squares (relative 1e-5).

mod common;

use std::collections::HashMap;

use posefuse::engine::weights::seeded_tensor;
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

/// Per-channel (sum, sum of |x|, sum of squares) of `x (1, C, H, W)`, in f64.
fn channel_stats(x: &[f32], channels: usize) -> Vec<[f64; 3]> {
    x.chunks(x.len() / channels)
        .map(|c| {
            c.iter().fold([0.0; 3], |[s, a, q], &v| {
                let v = v as f64;
                [s + v, a + v.abs(), q + v * v]
            })
        })
        .collect()
}

#[test]
fn pvnet_matches_clean_pvnet_at_480x640() {
    let fx = common::fixture("pvnet_480x640.safetensors");
    let meta = fx.metadata();
    let shape: Vec<usize> = serde_json::from_str(&meta["image_shape"]).unwrap();
    let scale: f32 = meta["image_scale"].parse().unwrap();
    let image: Vec<f32> = seeded_tensor("image", &shape, meta["image_seed"].parse().unwrap())
        .iter()
        .map(|v| v * scale)
        .collect();
    let stride: usize = meta["stride"].parse().unwrap();
    let config = serde_json::json!({
        "num_keypoints": meta["num_keypoints"].parse::<usize>().unwrap(),
        "seg_dim": meta["seg_dim"].parse::<usize>().unwrap(),
    });
    let shapes = HashMap::from([("image".to_string(), shape.clone())]);
    let specs = models::expected_weights("pvnet", &config, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let graph = models::build("pvnet", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    let t = std::time::Instant::now();
    let out = c.run_and_read(&["seg", "vertex"]).unwrap();
    println!("480x640 run: {:.2} s", t.elapsed().as_secs_f64());
    let (h, w) = (shape[2], shape[3]);
    for name in ["seg", "vertex"] {
        let got = out.f32(name).unwrap();
        let (sub_shape, want) = fx.f32(&format!("{name}_sub")).unwrap();
        let ch = sub_shape[1];
        assert_eq!(got.len(), ch * h * w, "{name} size");
        assert_eq!(
            sub_shape[2..],
            [h.div_ceil(stride), w.div_ceil(stride)],
            "{name}_sub shape"
        );
        let sub: Vec<f32> = (0..ch)
            .flat_map(|k| (0..h).step_by(stride).map(move |y| (k, y)))
            .flat_map(|(k, y)| (0..w).step_by(stride).map(move |x| (k * h + y) * w + x))
            .map(|i| got[i])
            .collect();
        let (max_abs, rel) = common::errors(&sub, &want);
        println!("{name} every {stride}th row and column: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(name, &sub, &want, common::REL_L2_TOL);
        let [sum, abs_sum, sq_sum] = ["sum", "abs_sum", "sq_sum"].map(|s| fx.f32(&format!("{name}_{s}")).unwrap().1);
        let (mut worst_sum, mut worst_sq) = (0f64, 0f64);
        for (k, [s, _, q]) in channel_stats(&got, ch).into_iter().enumerate() {
            worst_sum = worst_sum.max((s - sum[k] as f64).abs() / abs_sum[k] as f64);
            worst_sq = worst_sq.max((q - sq_sum[k] as f64).abs() / sq_sum[k] as f64);
        }
        println!("{name} whole: sum off by {worst_sum:.2e} of Σ|x|, sum of squares by {worst_sq:.2e} (worst channel)");
        assert!(worst_sum <= 1e-5, "{name}: channel sum off by {worst_sum:.2e} of Σ|x|");
        assert!(worst_sq <= 1e-5, "{name}: channel sum of squares off by {worst_sq:.2e}");
    }
}

/// `decode: true` votes the keypoints in the same graph: the same numbers as voting on the
/// network's own `seg` (argmax) and `vertex` with `Graph::ransac_voting` (itself checked
/// against NumPy in tests/ransac_golden.rs); seg_dim other than 2 cannot decode.
#[test]
fn pvnet_decodes_in_one_graph() {
    let fx = common::fixture("pvnet.safetensors");
    let meta = fx.metadata();
    let (shape, image) = fx.f32("image").unwrap();
    let shapes = HashMap::from([("image".to_string(), shape.clone())]);
    let config = serde_json::json!({"decode": true, "voting": {"num_hypotheses": 64, "seed": 3}});
    let specs = models::expected_weights("pvnet", &config, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let graph = models::build("pvnet", &config, &weights, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
    c.set_input("image", &image).unwrap();
    let out = c
        .run_and_read(&["seg", "vertex", "keypoints", "inlier_counts", "status"])
        .unwrap();
    let (seg, vertex) = (out.f32("seg").unwrap(), out.f32("vertex").unwrap());
    let (b, h, w) = (shape[0], shape[2], shape[3]);
    let plane = h * w;
    let mask: Vec<f32> = (0..b * plane)
        .map(|i| {
            let (n, p) = (i / plane, i % plane);
            let (bg, fg) = (seg[(2 * n) * plane + p], seg[(2 * n + 1) * plane + p]);
            if fg > bg {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut g = posefuse::engine::Graph::new();
    let m = g.input("mask", &[b, h, w]).unwrap();
    let v = g.input("vertex", &[b, 18, h, w]).unwrap();
    let options = posefuse::engine::RansacOptions {
        hypotheses: 64,
        seed: 3,
        ..Default::default()
    };
    let kp = g.ransac_voting(m, v, options).unwrap();
    g.output("kp", kp).unwrap();
    let mut r = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    r.set_input("mask", &mask).unwrap();
    r.set_input("vertex", &vertex).unwrap();
    let want = r.run_and_read(&["kp"]).unwrap().f32("kp").unwrap();
    let got = out.f32("keypoints").unwrap();
    let counts = out.i32("inlier_counts").unwrap();
    let status = out.i32("status").unwrap();
    for (i, row) in want.chunks(4).enumerate() {
        assert_eq!((counts[i], status[i]), (row[2] as i32, row[3] as i32), "keypoint {i}");
        assert_eq!((got[2 * i], got[2 * i + 1]), (row[0], row[1]), "keypoint {i}");
    }
    assert!(
        status.iter().filter(|&&s| s == 2).count() >= 9,
        "voting ran on real foreground: {status:?}"
    );
    let bad = serde_json::json!({"decode": true, "seg_dim": 3});
    assert!(models::build("pvnet", &bad, &weights, &shapes).is_err());
}
