//! RANSAC voting (`Graph::ransac_voting`) against tools/ref/gen_ransac.py, a NumPy
//! implementation of the same deterministic algorithm (clean-pvnet's ransac_voting_layer_v3
//! with the documented pcg_hash draws), on synthetic vector fields: three keypoints per image,
//! 2 % noise on the vectors, 20 % of the pixels pointing anywhere, unnormalised lengths; a
//! third image with 3 foreground pixels (invalid). Hypotheses within 1e-3 px (the same pixel
//! pairs: validity exact), votes equal except within rounding of the threshold (at most 1
//! per hypothesis, on at most 2 % of them), keypoints within 1e-3 px and their inlier counts
//! and status equal; the recovered keypoints within 0.5 px of the truth.

mod common;

use posefuse::engine::{pcg_hash, CompiledGraph, Graph, RansacOptions};

#[test]
fn ransac_voting_matches_the_numpy_reference() {
    assert_eq!(pcg_hash(0), 129708002);
    let fx = common::fixture("ransac.safetensors");
    let opts: serde_json::Value = serde_json::from_str(&fx.metadata()["options"]).unwrap();
    let (ms, mask) = fx.f32("mask").unwrap();
    let (vs, vertex) = fx.f32("vertex").unwrap();
    let mut g = Graph::new();
    let m = g.input("mask", &ms).unwrap();
    let v = g.input("vertex", &vs).unwrap();
    let options = RansacOptions {
        hypotheses: opts["hypotheses"].as_u64().unwrap() as usize,
        threshold: opts["threshold"].as_f64().unwrap() as f32,
        seed: opts["seed"].as_u64().unwrap() as u32,
        ..Default::default()
    };
    let stages = g.ransac_voting_stages(m, v, options).unwrap();
    g.output("hypotheses", stages.hypotheses).unwrap();
    g.output("votes", stages.votes).unwrap();
    g.output("keypoints", stages.keypoints).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    c.set_input("mask", &mask).unwrap();
    c.set_input("vertex", &vertex).unwrap();
    let out = c.run_and_read(&["hypotheses", "votes", "keypoints"]).unwrap();
    let hyps = out.f32("hypotheses").unwrap();
    let (_, want_h) = fx.f32("hypotheses").unwrap();
    for (i, (g, w)) in hyps.chunks(3).zip(want_h.chunks(3)).enumerate() {
        assert_eq!(g[2], w[2], "hypothesis {i}: validity");
        assert!(
            (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
            "hypothesis {i}: {g:?} vs {w:?}"
        );
    }
    let votes = out.i32("votes").unwrap();
    let (_, want_v) = fx.i32("votes").unwrap();
    let off: Vec<i32> = votes
        .iter()
        .zip(&want_v)
        .map(|(g, w)| (g - w).abs())
        .filter(|&d| d > 0)
        .collect();
    println!("votes: {} of {} differ", off.len(), votes.len());
    assert!(off.iter().all(|&d| d <= 1) && off.len() * 50 <= votes.len(), "{off:?}");
    let kp = out.f32("keypoints").unwrap();
    let (_, want) = fx.f32("keypoints").unwrap();
    let (_, truth) = fx.f32("truth").unwrap();
    for (i, (g, w)) in kp.chunks(4).zip(want.chunks(4)).enumerate() {
        assert_eq!((g[2], g[3]), (w[2], w[3]), "keypoint {i}: inliers and status");
        assert!(
            (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
            "keypoint {i}: {g:?} vs {w:?}"
        );
        if w[3] == 2.0 {
            let t = &truth[2 * i..2 * i + 2];
            let e = ((g[0] - t[0]).powi(2) + (g[1] - t[1]).powi(2)).sqrt();
            println!("keypoint {i}: {:.3} px from the truth, {} inliers", e, g[2]);
            assert!(e < 0.5, "keypoint {i}: {e} px from the truth");
        }
    }
    // The image with 3 foreground pixels: every keypoint invalid, zeros.
    assert!(kp[24..].iter().all(|&v| v == 0.0), "{:?}", &kp[24..]);
}

#[test]
fn bad_shapes_are_errors() {
    let mut g = Graph::new();
    let m = g.input("mask", &[1, 8, 8]).unwrap();
    let v = g.input("vertex", &[1, 3, 8, 8]).unwrap();
    assert!(
        g.ransac_voting(m, v, RansacOptions::default()).is_err(),
        "odd channel count"
    );
    let v = g.input("vertex2", &[1, 4, 8, 9]).unwrap();
    assert!(
        g.ransac_voting(m, v, RansacOptions::default()).is_err(),
        "size mismatch"
    );
    let v = g.input("vertex3", &[1, 4, 8, 8]).unwrap();
    let bad = RansacOptions {
        hypotheses: 0,
        ..Default::default()
    };
    assert!(g.ransac_voting(m, v, bad).is_err(), "no hypotheses");
}

/// Above `max_pixels` the voting pixels are hashed draws of the foreground; the voting
/// distribution (2 rounds of 32 fresh hypotheses) gives each keypoint's covariance. Same
/// reference: keypoints within 1e-3 px, inliers and status equal, covariances within 1e-3
/// relative (f32 sums against f64).
#[test]
fn subsampled_voting_and_its_distribution_match_the_reference() {
    let fx = common::fixture("ransac.safetensors");
    let opts: serde_json::Value = serde_json::from_str(&fx.metadata()["options"]).unwrap();
    let sub: serde_json::Value = serde_json::from_str(&fx.metadata()["sub_options"]).unwrap();
    let (ms, mask) = fx.f32("mask").unwrap();
    let (vs, vertex) = fx.f32("vertex").unwrap();
    let mut g = Graph::new();
    let m = g.input("mask", &ms).unwrap();
    let v = g.input("vertex", &vs).unwrap();
    let rounds: Vec<usize> = serde_json::from_value(sub["uncertainty"].clone()).unwrap();
    let options = RansacOptions {
        hypotheses: opts["hypotheses"].as_u64().unwrap() as usize,
        threshold: opts["threshold"].as_f64().unwrap() as f32,
        seed: opts["seed"].as_u64().unwrap() as u32,
        max_pixels: sub["max_pixels"].as_u64().unwrap() as usize,
        uncertainty: Some((rounds[0], rounds[1])),
        ..Default::default()
    };
    let stages = g.ransac_voting_stages(m, v, options).unwrap();
    g.output("keypoints", stages.keypoints).unwrap();
    g.output("covariance", stages.covariance.unwrap()).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    c.set_input("mask", &mask).unwrap();
    c.set_input("vertex", &vertex).unwrap();
    let out = c.run_and_read(&["keypoints", "covariance"]).unwrap();
    let kp = out.f32("keypoints").unwrap();
    let (_, want) = fx.f32("sub.keypoints").unwrap();
    for (i, (g, w)) in kp.chunks(4).zip(want.chunks(4)).enumerate() {
        assert_eq!((g[2], g[3]), (w[2], w[3]), "keypoint {i}: inliers and status");
        assert!(
            (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
            "keypoint {i}: {g:?} vs {w:?}"
        );
    }
    assert!(want[..24].chunks(4).all(|r| r[2] <= 150.0), "at most 150 voters");
    let cov = out.f32("covariance").unwrap();
    let (_, want) = fx.f32("sub.covariance").unwrap();
    for (i, (g, w)) in cov.chunks(4).zip(want.chunks(4)).enumerate() {
        let scale = w.iter().fold(1e-6f32, |a, v| a.max(v.abs()));
        let worst = g.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        println!("covariance {i}: {w:?}, max rel {:.2e}", worst / scale);
        assert!(worst <= 1e-3 * scale, "covariance {i}: {g:?} vs {w:?}");
    }
    assert!(
        want[..24].iter().any(|&v| v > 0.0),
        "the reference's covariances are not all zero"
    );
    assert!(
        cov[24..].iter().all(|&v| v == 0.0),
        "invalid keypoints have no distribution"
    );
}

/// `posefuse run ransac-voting` from files, without `--weights`, the mask an integer tensor:
/// the same keypoints, the counts and flags as integers; the third image's keypoints invalid.
#[test]
fn the_runner_takes_no_weights() {
    let _ = common::gpu();
    let dir = common::test_dir("ransac", "runner");
    let fx = common::fixture("ransac.safetensors");
    // The mask as an integer tensor (as a u8 mask file would be): read as its values.
    let (vs, vertex) = fx.f32("vertex").unwrap();
    let (ms, mask) = fx.f32("mask").unwrap();
    let mask: Vec<i32> = mask.iter().map(|&v| v as i32).collect();
    let input = dir.join("in.safetensors");
    common::save_mixed(
        &input,
        &[("vertex".to_string(), vs, vertex)],
        &[("mask".to_string(), ms, mask)],
    );
    let cfg = dir.join("rv.json");
    std::fs::write(&cfg, r#"{"num_hypotheses": 64, "seed": 7}"#).unwrap();
    let out = dir.join("out.safetensors");
    let (code, _, stderr) = common::run_cmd(std::process::Command::new(env!("CARGO_BIN_EXE_posefuse")).args([
        "run",
        "ransac-voting",
        "--config",
        common::p(&cfg),
        "--input",
        common::p(&input),
        "--output",
        common::p(&out),
    ]));
    assert_eq!(code, Some(0), "{stderr}");
    let got = posefuse::engine::Weights::open(&out).unwrap();
    let (shape, kp) = got.f32("keypoints").unwrap();
    assert_eq!(shape, [3, 3, 2]);
    let (_, want) = fx.f32("keypoints").unwrap();
    for (g, w) in kp.chunks(2).zip(want.chunks(4)) {
        assert!(
            (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
            "{g:?} vs {w:?}"
        );
    }
    let (_, counts) = got.i32("inlier_counts").unwrap();
    let (_, valid) = got.i32("valid").unwrap();
    assert_eq!(counts, want.chunks(4).map(|w| w[2] as i32).collect::<Vec<_>>());
    assert_eq!(valid, [1, 1, 1, 1, 1, 1, 0, 0, 0]);
    std::fs::remove_dir_all(&dir).ok();
}
