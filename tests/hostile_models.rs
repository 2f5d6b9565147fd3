//! Issue 10, sections 3 and 4, on the models: sizes from configs are checked (overflow-checked,
//! bounded, with the limit in the message) before anything is allocated or computed; the
//! panics found on outside data are clean errors; intrinsics must be normal positive numbers;
//! the RGB-D pipeline splits found people into passes; one LIF-Net checkpoint runs in every
//! modality. Every test here failed on commit 19cb893 (wrong results with exit 0, a panic, an
//! unbounded allocation or a refused checkpoint).

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use posefuse::engine::{weights::seeded_tensor, CompiledGraph, Weights};
use posefuse::models::{self, ModelError};
use posefuse::rgbd::{DepthMap, Person, RgbdError, VoxelPoseEstimator};

// ---- helpers ---------------------------------------------------------------------------------

use common::{assert_one_line_error, exit, p, run_cmd, save_mixed, test_dir};

/// Runs the binary.
fn posefuse(args: &[&str]) -> (Option<i32>, String, String) {
    run_cmd(Command::new(env!("CARGO_BIN_EXE_posefuse")).args(args))
}

/// The fields of a config error: (model, key or rule, what is accepted, what was given).
fn config_error(
    case: &str,
    result: Result<impl std::fmt::Debug, ModelError>,
) -> (&'static str, String, String, String) {
    match result {
        Err(ModelError::Config {
            model,
            what,
            expected,
            found,
        }) => (model, what, expected, found),
        other => panic!("{case}: expected a config error, got {other:?}"),
    }
}

// ---- 1. config sizes -------------------------------------------------------------------------

/// Every size, width and count a config gives is bounded, and products are overflow-checked:
/// the error names the key and the limit. Before, each of these was accepted: `nsample` 2^58
/// wrapped a byte count to 0 (wrong features, exit 0), `root_search_radius` 2^32 + 5 ran as 5,
/// `grid_size` 2^21 passed its overflowing size check, `mlp_ratio` 1e30 gave a hidden width of
/// 2^64 − 1, `npoint` 2^40 grew a chunk list to 10 GB, and the others built graphs of absurd
/// depth or wrapped widths.
#[test]
fn config_sizes_are_refused_with_their_limits() {
    use serde_json::json;
    let pn = |level: serde_json::Value| json!({"sa": [level, {"group_all": true, "mlp": [32]}]});
    let vit = |extra: serde_json::Value| {
        let mut v = json!({"img_size": [32, 32], "patch_size": 16, "embed_dim": 64, "depth": 1,
                           "num_heads": 2, "mlp_ratio": 4.0});
        for (k, x) in extra.as_object().unwrap() {
            v[k] = x.clone();
        }
        v
    };
    let two_58 = 1u64 << 58;
    let two_40 = 1u64 << 40;
    // (case, runner, config, (the error's model, key, a part of what is accepted: the limit,
    // the value given)).
    type Want = (&'static str, &'static str, &'static str, &'static str);
    let cases: Vec<(&str, &str, serde_json::Value, Want)> = vec![
        (
            "pointnet2 nsample 2^58",
            "pointnet2",
            pn(json!({"npoint": 16, "radius": 0.2, "nsample": two_58, "mlp": [16]})),
            ("pointnet2", "sa[0].nsample", "1 to 16777216", "288230376151711744"),
        ),
        (
            "pointnet2 npoint 2^40",
            "pointnet2",
            pn(json!({"npoint": two_40, "radius": 0.2, "nsample": 8, "mlp": [16]})),
            ("pointnet2", "sa[0].npoint", "1 to 16777216", "1099511627776"),
        ),
        (
            "pointnet2 nsample past one chunk",
            "pointnet2",
            pn(json!({"npoint": 16, "radius": 0.2, "nsample": 1 << 20, "mlp": [64]})),
            ("pointnet2", "sa[0].nsample", "at most 524288 (", "1048576"),
        ),
        (
            "pointnet2 multi-scale nsamples 2^58",
            "pointnet2",
            pn(json!({"npoint": 16, "radii": [0.1, 0.2], "nsamples": [4, two_58], "mlps": [[8], [8]]})),
            ("pointnet2", "sa[0].nsample", "1 to 16777216", "288230376151711744"),
        ),
        (
            "pointnet2 mlp width 2^40",
            "pointnet2",
            pn(json!({"npoint": 16, "radius": 0.2, "nsample": 8, "mlp": [two_40]})),
            ("pointnet2", "sa[0] mlp[0]", "1 to 16777216", "1099511627776"),
        ),
        (
            "pointnet2 in_channels 2^40",
            "pointnet2",
            json!({"sa": [{"group_all": true, "mlp": [8]}], "in_channels": two_40}),
            ("pointnet2", "in_channels", "0 to 16777216", "1099511627776"),
        ),
        (
            "voxelposenet root_search_radius 2^32 + 5",
            "voxelposenet-net",
            json!({"root_search_radius": (1u64 << 32) + 5}),
            ("voxelposenet", "root_search_radius", "at most 32767 pixels", "4294967301"),
        ),
        (
            "voxelposenet grid_size 2^21",
            "voxelposenet-net",
            json!({"grid_size": 1u64 << 21}),
            (
                "voxelposenet",
                "grid_size",
                "at most 72 for chunk_bytes 134217728",
                "2097152 (the volume's size overflows)",
            ),
        ),
        (
            "voxelposenet num_keypoints 2^46 (wrapped the old size check to 68 MB)",
            "voxelposenet-net",
            json!({"num_keypoints": 1u64 << 46}),
            ("voxelposenet", "num_keypoints", "1 to 16777216", "70368744177664"),
        ),
        (
            "voxelposenet channels 2^62",
            "voxelposenet-net",
            json!({"channels": [1u64 << 62, 8, 8]}),
            ("voxelposenet", "channels[0]", "1 to 16777216", "4611686018427387904"),
        ),
        (
            "vit mlp_ratio 1e30",
            "vit",
            vit(json!({"mlp_ratio": 1e30})),
            (
                "vit",
                "mlp_ratio",
                "hidden width ⌊embed_dim · mlp_ratio⌋ from 1 to 16777216",
                "1000000000000000000000000000000 (embed_dim 64 · 1000000000000000000000000000000 = 6.400000096303784e31)",
            ),
        ),
        (
            "vit mlp_ratio giving a hidden width of 0",
            "vit",
            vit(json!({"mlp_ratio": 0.001})),
            (
                "vit",
                "mlp_ratio",
                "hidden width ⌊embed_dim · mlp_ratio⌋ from 1 to 16777216",
                "0.001 (embed_dim 64 · 0.001 = 6.400000303983688e-2)",
            ),
        ),
        (
            "vit depth 2^40",
            "vit",
            vit(json!({"depth": two_40})),
            ("vit", "depth", "0 to 1024", "1099511627776"),
        ),
        (
            "vit embed_dim 2^40",
            "vit",
            vit(json!({"embed_dim": two_40, "num_heads": 1})),
            ("vit", "embed_dim", "1 to 16777216", "1099511627776"),
        ),
        (
            "vit img_size 2^40",
            "vit",
            vit(json!({"img_size": [two_40, 16], "patch_size": 16})),
            ("vit", "img_size[0]", "1 to 16777216", "1099511627776"),
        ),
        (
            "vit patch grid beyond the token cap",
            "vit",
            vit(json!({"img_size": [1 << 13, 1 << 13], "patch_size": 1})),
            ("vit", "patch grid (tokens)", "at most 16777216", "8192 × 8192 = 67108864"),
        ),
        (
            "resnet18 width 2^61",
            "resnet18",
            json!({"width": 1u64 << 61}),
            ("resnet18", "width", "1 to 16777216", "2305843009213693952"),
        ),
        (
            "resnet18 layers 2^40",
            "resnet18",
            json!({"layers": [two_40, 2, 2, 2]}),
            ("resnet18", "layers[0]", "1 to 1024", "1099511627776"),
        ),
        (
            "resnet18 num_classes 2^40",
            "resnet18",
            json!({"num_classes": two_40}),
            ("resnet18", "num_classes", "1 to 16777216", "1099511627776"),
        ),
        (
            "hmr2 head with one joint",
            "hmr2",
            json!({"vit": vit(json!({})), "head": {"joints": 1}}),
            ("hmr2", "head.joints", "2 to 2796202", "1"),
        ),
        (
            "hmr2 head depth 2^40",
            "hmr2",
            json!({"vit": vit(json!({})), "head": {"depth": two_40}}),
            ("hmr2", "head.depth", "0 to 1024", "1099511627776"),
        ),
        (
            "hmr2 head inner width 2^48",
            "hmr2",
            json!({"vit": vit(json!({})), "head": {"heads": 1 << 24, "dim_head": 1 << 24}}),
            (
                "hmr2",
                "head inner width (heads · dim_head)",
                "at most 16777216",
                "16777216 × 16777216 = 281474976710656",
            ),
        ),
        (
            "hmr2 head subnormal focal length",
            "hmr2",
            json!({"vit": vit(json!({})), "head": {"focal_length": 1e-40}}),
            (
                "hmr2",
                "head.focal_length",
                "a normal positive number",
                "0.0000000000000000000000000000000000000001",
            ),
        ),
        (
            "hmr2 head crop size 0",
            "hmr2",
            json!({"vit": vit(json!({})), "head": {"crop_size": 0.0}}),
            ("hmr2", "head.crop_size", "a normal positive number", "0"),
        ),
        (
            "lifnet with a hostile pointnet2",
            "lifnet",
            json!({"vit": vit(json!({})), "pointnet2": pn(json!({"npoint": 16, "radius": 0.2, "nsample": two_58, "mlp": [16]}))}),
            ("pointnet2", "sa[0].nsample", "1 to 16777216", "288230376151711744"),
        ),
        (
            "smpl num_betas 2^40",
            "smpl",
            json!({"num_betas": two_40}),
            ("smpl", "num_betas", "1 to 16777216", "1099511627776"),
        ),
    ];
    let inputs = HashMap::from([("image".to_string(), vec![1, 3, 32, 32])]);
    let empty = Weights::from_f32(Vec::new()).unwrap();
    for (case, model, config, (want_model, key, limit, value)) in cases {
        let t = Instant::now();
        // What `posefuse keys` and `posefuse run` do first.
        let (m, what, expected, found) = if model == "smpl" {
            config_error(case, models::smpl::Config::from_json(&config))
        } else {
            let keys = config_error(case, models::expected_weights(model, &config, &inputs, None));
            let built = config_error(case, models::build(model, &config, &empty, &inputs).map(|_| ()));
            assert_eq!(keys, built, "{case}");
            keys
        };
        assert_eq!((m, what.as_str(), found.as_str()), (want_model, key, value), "{case}");
        assert!(expected.contains(limit), "{case}: expected {limit:?} in {expected:?}");
        assert!(!expected.contains("18446744073709551615"), "{case}: {expected}");
        assert!(t.elapsed().as_secs_f64() < 1.0, "{case}: took {:?}", t.elapsed());
    }
}

/// `npoint` and `nsample` are checked against the points a level receives when the graph is
/// built (before, FPS repeated points and the ball query padded past the cloud, where
/// yanx27's query_ball_point fails); the limits themselves still build.
#[test]
fn pointnet2_counts_beyond_the_cloud_are_refused() {
    let cfg = |npoint: usize, nsample: usize| {
        serde_json::json!({"sa": [{"npoint": npoint, "radius": 0.3, "nsample": nsample, "mlp": [8]},
                                  {"group_all": true, "mlp": [16]}]})
    };
    let points = HashMap::from([("points".to_string(), vec![2, 32, 3])]);
    let weights = Weights::seeded(
        &models::expected_weights("pointnet2", &cfg(8, 8), &points, None).unwrap(),
        3,
    )
    .unwrap();
    assert!(models::build("pointnet2", &cfg(32, 32), &weights, &points).is_ok());
    for (npoint, nsample, key) in [(33, 8, "sa[0].npoint"), (16, 33, "sa[0].nsample")] {
        let (model, what, expected, found) = config_error(
            key,
            models::build("pointnet2", &cfg(npoint, nsample), &weights, &points).map(|_| ()),
        );
        assert_eq!(
            (model, what.as_str(), expected.as_str(), found.as_str()),
            ("pointnet2", key, "at most the 32 points this level receives", "33")
        );
    }
}

/// Seeded weights of a small PointNet++ with the `mlp` of `config` (nsample and npoint do not
/// change the parameter set), and an input cloud.
fn pointnet2_files(dir: &Path, mlp: &[usize]) -> (PathBuf, PathBuf) {
    let sane = serde_json::json!({"sa": [{"npoint": 8, "radius": 0.3, "nsample": 4, "mlp": mlp},
                                         {"group_all": true, "mlp": [32]}]});
    let shapes = HashMap::from([("points".to_string(), vec![1, 64, 3])]);
    let specs = models::expected_weights("pointnet2", &sane, &shapes, None).unwrap();
    let floats: Vec<_> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, 5)))
        .collect();
    let (w, input) = (
        dir.join(format!("w{}.safetensors", mlp[0])),
        dir.join("points.safetensors"),
    );
    save_mixed(&w, &floats, &[]);
    save_mixed(
        &input,
        &[("points".into(), vec![1, 64, 3], seeded_tensor("points", &[1, 64, 3], 6))],
        &[],
    );
    (w, input)
}

/// `run pointnet2` with the configs that were silently wrong (`npoint` 64, `nsample` 2^58, mlp
/// [16]: the (1, 64, 2^58) ball query wrapped to 0 elements, exit 0 with wrong features),
/// panicked (the same with mlp [64]: the grouped-tensor lowering divided by the wrapped
/// `nsample × channels` = 0) or allocated without bound (`npoint` 2^40: 10 GB RSS before
/// aborting): one-line errors naming the key, fast.
#[test]
fn cli_pointnet2_hostile_configs_are_one_line_errors() {
    let _ = common::gpu();
    let dir = test_dir("hostile", "pn");
    let out = dir.join("out.safetensors");
    for (what, mlp, level, needle) in [
        (
            "nsample 2^58, mlp [16]",
            16,
            serde_json::json!({"npoint": 64, "radius": 0.3, "nsample": 1u64 << 58, "mlp": [16]}),
            "sa[0].nsample",
        ),
        (
            "nsample 2^58, mlp [64] (the divide by zero)",
            64,
            serde_json::json!({"npoint": 64, "radius": 0.3, "nsample": 1u64 << 58, "mlp": [64]}),
            "sa[0].nsample",
        ),
        (
            "nsample 2^60, mlp [16]",
            16,
            serde_json::json!({"npoint": 8, "radius": 0.3, "nsample": 1u64 << 60, "mlp": [16]}),
            "sa[0].nsample",
        ),
        (
            "npoint 2^40",
            16,
            serde_json::json!({"npoint": 1u64 << 40, "radius": 0.3, "nsample": 4, "mlp": [16]}),
            "sa[0].npoint",
        ),
        (
            "npoint above the cloud's 64 points",
            16,
            serde_json::json!({"npoint": 65, "radius": 0.3, "nsample": 4, "mlp": [16]}),
            "at most the 64 points",
        ),
    ] {
        let (w, input) = pointnet2_files(&dir, &[mlp]);
        let cfg = dir.join("pn.json");
        let config = serde_json::json!({"sa": [level, {"group_all": true, "mlp": [32]}]});
        std::fs::write(&cfg, config.to_string()).unwrap();
        let t = Instant::now();
        let r = posefuse(&[
            "run",
            "pointnet2",
            "--config",
            p(&cfg),
            "--weights",
            p(&w),
            "--input",
            p(&input),
            "--output",
            p(&out),
        ]);
        assert_one_line_error(what, exit::DATA, r.0, &r.2, &[needle]);
        assert!(t.elapsed().as_secs_f64() < 30.0, "{what}: {:?}", t.elapsed());
        assert!(!out.exists(), "{what}: an output was written");
    }
}

/// `posefuse keys vit` with `mlp_ratio` 1e30 listed `blocks.0.mlp.fc1.weight` with a shape of
/// 2^64 − 1 rows; now a one-line error naming the ratio and the hidden width it gives.
#[test]
fn cli_keys_refuse_a_hidden_width_that_is_not_a_sane_integer() {
    let dir = test_dir("hostile", "keys");
    let cfg = dir.join("vit.json");
    std::fs::write(
        &cfg,
        r#"{"img_size": [32, 32], "patch_size": 16, "embed_dim": 64, "depth": 1, "num_heads": 2, "mlp_ratio": 1e30}"#,
    )
    .unwrap();
    let r = posefuse(&["keys", "vit", "--config", p(&cfg), "--input-shape", "image=1,3,32,32"]);
    assert_one_line_error("keys vit", exit::DATA, r.0, &r.2, &["mlp_ratio", "hidden width"]);
    assert!(!r.1.contains("18446744073709551615"), "{}", r.1);
}

// ---- 2. the panics ---------------------------------------------------------------------------

/// `keypoints2d` with K = 0 keypoints: `run voxelposenet` split the tensor into chunks of
/// 0 values and panicked. `posefuse::rgbd::people_from_tensor` is the checked split.
#[test]
fn a_keypoint_tensor_without_keypoints_is_an_error() {
    use posefuse::rgbd::people_from_tensor;
    for (shape, len) in [
        (vec![2, 0, 3], 0),
        (vec![0, 0, 3], 0),
        (vec![2, 18, 2], 72),
        (vec![2, 18, 3], 100),
    ] {
        let err = people_from_tensor(&shape, &vec![0.0; len]).unwrap_err();
        assert!(
            matches!(&err, RgbdError::Input { what, .. } if what == "keypoints2d"),
            "{shape:?}: {err}"
        );
    }
    assert!(people_from_tensor(&[0, 18, 3], &[]).unwrap().is_empty());
    let people = people_from_tensor(&[2, 1, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
    assert_eq!(people, vec![vec![[1.0, 2.0, 3.0]], vec![[4.0, 5.0, 6.0]]]);
}

/// The same through the binary. `src/main.rs` (another developer's file in this step) still
/// splits the tensor itself: this passes once `run_voxelposenet` calls
/// `posefuse::rgbd::people_from_tensor(&ks, &kp)`.
#[test]
fn cli_run_voxelposenet_with_zero_keypoints_is_a_one_line_error() {
    let _ = common::gpu();
    let dir = test_dir("hostile", "k0");
    let cfg = dir.join("vpn.json");
    let config = serde_json::json!({"grid_size": 8, "channels": [4, 4, 4]});
    std::fs::write(&cfg, config.to_string()).unwrap();
    let specs = models::expected_weights("voxelposenet-net", &config, &HashMap::new(), None).unwrap();
    let w = dir.join("w.safetensors");
    save_mixed(
        &w,
        &specs
            .iter()
            .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, 1)))
            .collect::<Vec<_>>(),
        &[],
    );
    let input = dir.join("in.safetensors");
    save_mixed(
        &input,
        &[
            ("depth".into(), vec![8, 8], vec![1.0; 64]),
            ("keypoints2d".into(), vec![2, 0, 3], vec![]),
            ("intrinsics".into(), vec![4], vec![100.0, 100.0, 4.0, 4.0]),
        ],
        &[],
    );
    let out = dir.join("out.safetensors");
    let r = posefuse(&[
        "run",
        "voxelposenet",
        "--config",
        p(&cfg),
        "--weights",
        p(&w),
        "--input",
        p(&input),
        "--output",
        p(&out),
    ]);
    assert_one_line_error("run voxelposenet K = 0", exit::DATA, r.0, &r.2, &["keypoints2d"]);
}

/// A converted SMPL file with one joint (a root and no body): `posedirs` is (V, 3, 0).
fn save_one_joint_smpl(path: &Path) {
    let v = 8;
    let t = |k: &str, s: &[usize]| (k.to_string(), s.to_vec(), seeded_tensor(k, s, 2));
    save_mixed(
        path,
        &[
            t("v_template", &[v, 3]),
            t("shapedirs", &[v, 3, 10]),
            ("posedirs".into(), vec![v, 3, 0], vec![]),
            t("J_regressor", &[1, v]),
            ("weights".into(), vec![v, 1], vec![1.0; v]),
        ],
        &[
            ("parents".into(), vec![1], vec![-1]),
            ("faces".into(), vec![2, 3], vec![0, 1, 2, 2, 3, 4]),
        ],
    );
}

/// `run smpl` and `pose --smpl` with a one-joint model file panicked (the empty pose basis);
/// now both are one-line errors saying a model needs a root and a body joint.
#[test]
fn cli_an_smpl_file_with_one_joint_is_a_one_line_error() {
    let _ = common::gpu();
    let dir = test_dir("hostile", "smpl1");
    let model = dir.join("one_joint.safetensors");
    save_one_joint_smpl(&model);
    let cfg = dir.join("smpl.json");
    std::fs::write(&cfg, r#"{"vertex_joints": "none"}"#).unwrap();
    let input = dir.join("pose.safetensors");
    save_mixed(
        &input,
        &[
            ("betas".into(), vec![1, 10], vec![0.0; 10]),
            ("global_orient".into(), vec![1, 3], vec![0.0; 3]),
            ("body_pose".into(), vec![1, 3], vec![0.0; 3]),
        ],
        &[],
    );
    let out = dir.join("body.safetensors");
    let r = posefuse(&[
        "run",
        "smpl",
        "--config",
        p(&cfg),
        "--weights",
        p(&model),
        "--input",
        p(&input),
        "--output",
        p(&out),
    ]);
    assert_one_line_error("run smpl", exit::DATA, r.0, &r.2, &["J ≥ 2 joints", "J = 1"]);

    // pose --smpl: HMR2 alone (modality image) from the lifnet_pose fixture's seeded weights.
    let fx = common::fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let shapes = HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 512, 3]),
    ]);
    let lifnet = common::seeded_head_weights(
        meta,
        &models::expected_weights("lifnet", &config, &shapes, None).unwrap(),
    );
    let weights = dir.join("lifnet.safetensors");
    save_mixed(&weights, &lifnet, &[]);
    let lifnet_cfg = dir.join("lifnet.json");
    std::fs::write(&lifnet_cfg, config.to_string()).unwrap();
    let frame = dir.join("frame.png");
    image::RgbImage::from_raw(64, 48, common::synthetic_frame(48, 64))
        .unwrap()
        .save(&frame)
        .unwrap();
    let r = posefuse(&[
        "pose",
        "--image",
        p(&frame),
        "--bbox",
        "10,5,50,45",
        "--config",
        p(&lifnet_cfg),
        "--modality",
        "image",
        "--weights",
        p(&weights),
        "--smpl",
        p(&model),
    ]);
    assert_one_line_error("pose --smpl", exit::DATA, r.0, &r.2, &["J ≥ 2 joints", "J = 1"]);
}

// ---- 3. values: intrinsics, passes, one checkpoint ------------------------------------------

fn rgbd_estimator(config: &serde_json::Value, seed: u64) -> VoxelPoseEstimator {
    let specs = models::expected_weights("voxelposenet-net", config, &HashMap::new(), None).unwrap();
    let config = models::voxelposenet::Config::from_json(config).unwrap();
    VoxelPoseEstimator::new(&common::gpu(), &config, Weights::seeded(&specs, seed).unwrap()).unwrap()
}

fn rgbd_frame(fx: &Weights) -> (DepthMap, Vec<Vec<[f32; 3]>>, [f32; 4]) {
    let (ds, depth) = fx.f32("depth").unwrap();
    let (ks, kp) = fx.f32("keypoints2d").unwrap();
    let (_, intr) = fx.f32("intrinsics").unwrap();
    let people = posefuse::rgbd::people_from_tensor(&ks, &kp).unwrap();
    let depth = DepthMap {
        width: ds[1],
        height: ds[0],
        metres: depth,
    };
    (depth, people, [intr[0], intr[1], intr[2], intr[3]])
}

/// Focal lengths must be normal positive numbers and the principal point finite: a subnormal
/// fx gave `"found": true` with NaN (JSON null) coordinates. An fx so small that the
/// back-projection overflows f32 is reported, never returned as non-finite numbers.
#[test]
fn intrinsics_must_be_normal_positive_focal_lengths() {
    let fx = common::fixture("rgbd.safetensors");
    let config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let mut est = rgbd_estimator(&config, fx.metadata()["seed"].parse().unwrap());
    let (depth, people, [f, g, cx, cy]) = rgbd_frame(&fx);
    assert!(est
        .estimate(&depth, &people, [f, g, cx, cy])
        .unwrap()
        .iter()
        .any(|p| p.found));
    for (bad, key) in [
        ([1e-40, g, cx, cy], "fx = "),
        ([f, 1e-42, cx, cy], "fy = "),
        ([0.0, g, cx, cy], "fx = "),
        ([-f, g, cx, cy], "fx = "),
        ([f32::INFINITY, g, cx, cy], "fx = "),
        ([f, f32::NAN, cx, cy], "fy = "),
        ([f, g, f32::NAN, cy], "cx = "),
        ([f, g, cx, f32::NEG_INFINITY], "cy = "),
    ] {
        let err = est.estimate(&depth, &people, bad).unwrap_err();
        assert!(
            matches!(&err, RgbdError::Model(ModelError::Input { name, expected, found, .. })
                if name == "intrinsics" && expected.contains("normal positive") && found.starts_with(key)),
            "{bad:?}: {err}"
        );
    }
    // Normal, but so small that (u − cx) · z / fx overflows: an error, or finite results.
    match est.estimate(&depth, &people, [f32::MIN_POSITIVE, f32::MIN_POSITIVE, cx, cy]) {
        Err(e) => assert!(
            matches!(&e, RgbdError::Input { what, found, .. }
                if what.starts_with("person ") && found.ends_with("the computation overflows f32")),
            "{e}"
        ),
        Ok(out) => {
            for person in out.iter().filter(|p| p.found) {
                assert!(person.keypoints3d.iter().flatten().all(|v| v.is_finite()), "{person:?}");
            }
        }
    }
}

/// A frame of `count` people on a flat 2 m depth map (`k` keypoints each; the neck, keypoint
/// 1, confident except for every third person, so some are not found), 64 × 48 pixels.
fn crowd(count: usize, k: usize) -> (DepthMap, Vec<Vec<[f32; 3]>>, [f32; 4]) {
    let (w, h) = (64, 48);
    let metres: Vec<f32> = (0..w * h).map(|i| 2.0 + 0.01 * ((i * 7) % 13) as f32).collect();
    let people = (0..count)
        .map(|p| {
            (0..k)
                .map(|j| {
                    let u = 8.0 + ((p * 7 + j * 3) % 48) as f32;
                    let v = 6.0 + ((p * 5 + j * 2) % 36) as f32;
                    // The hips (8, 11) stay below the 0.5 a root fallback needs.
                    let c = if j == 1 {
                        if p % 3 == 2 {
                            0.1
                        } else {
                            0.9
                        }
                    } else if j == 8 || j == 11 {
                        0.2
                    } else {
                        0.3 + 0.05 * ((p + j) % 10) as f32
                    };
                    [u, v, c]
                })
                .collect()
        })
        .collect();
    (
        DepthMap {
            width: w,
            height: h,
            metres,
        },
        people,
        [60.0, 60.0, 32.0, 24.0],
    )
}

/// Each person estimated alone (one pass each).
fn one_by_one(est: &mut VoxelPoseEstimator, depth: &DepthMap, people: &[Vec<[f32; 3]>], intr: [f32; 4]) -> Vec<Person> {
    people
        .iter()
        .map(|p| est.estimate(depth, std::slice::from_ref(p), intr).unwrap().remove(0))
        .collect()
}

/// More found people than one pass takes (`chunk_bytes` chosen so that 3 fit): the pipeline
/// runs them in passes and every person's result is what estimating them alone gives; the
/// kept volumes are the passes' volumes in order. `keypoints_graph` itself refuses more people
/// than a pass takes, naming the limit (it built any count before, so a large crowd failed
/// on the binding size).
#[test]
fn rgbd_splits_found_people_into_passes() {
    let fx = common::fixture("rgbd.safetensors");
    let mut config: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let s = config["grid_size"].as_u64().unwrap() as usize;
    let k = config["num_keypoints"].as_u64().unwrap() as usize;
    config["chunk_bytes"] = (3 * (1 + k) * s * s * s * 4).into();
    let cfg = models::voxelposenet::Config::from_json(&config).unwrap();
    assert_eq!(cfg.max_batch(), 3);
    let seed = 11;
    let mut est = rgbd_estimator(&config, seed);
    est.keep_volumes(true);
    let (depth, people, intr) = crowd(10, k);
    let all = est.estimate(&depth, &people, intr).unwrap();
    let found = all.iter().filter(|p| p.found).count();
    assert_eq!(found, 7, "7 of 10 found: passes of 3, 3 and 1");
    // The device-side result gathers the three passes in person order, zeros where not found.
    let on_gpu = est.keypoint_buffers().unwrap().keypoints;
    assert_eq!(on_gpu.shape().dims(), &[10, k, 3]);
    let host: Vec<f32> = all
        .iter()
        .flat_map(|p| p.keypoints3d.iter().flatten().copied())
        .collect();
    assert_eq!(on_gpu.download_blocking(&common::gpu()).unwrap(), host);
    let volumes = est.volumes().unwrap().to_vec();
    assert_eq!(volumes.len(), found * (1 + k) * s * s * s);
    let alone = one_by_one(&mut est, &depth, &people, intr);
    assert_eq!(all, alone);
    // The volumes of the passes, in order, are the people's own.
    let mut own = Vec::new();
    for p in &people {
        let r = est.estimate(&depth, std::slice::from_ref(p), intr).unwrap();
        if r[0].found {
            own.extend_from_slice(est.volumes().unwrap());
        }
    }
    assert_eq!(volumes, own);

    let weights = Weights::seeded(
        &models::expected_weights("voxelposenet-net", &config, &HashMap::new(), None).unwrap(),
        seed,
    )
    .unwrap();
    let err = models::voxelposenet::keypoints_graph(&cfg, &weights, 48, 64, 4, false)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::Input { name, expected, found, .. }
            if name == "keypoints2d" && expected.starts_with("at most 3 people per pass") && found == "4 people"),
        "{err}"
    );
}

/// At the binding limit itself: with the default 128 MiB `chunk_bytes`, S = 72 and K = 12
/// (the root joints need K ≥ 12), one pass takes ⌊128 MiB / (13 · 72³ · 4)⌋ = 6 people, and
/// 7 people's volume (136 MB) exceeds the binding every adapter supports, which is what failed
/// at S = 64, K = 18 with 7 people (whose network takes minutes per volume on lavapipe; thin
/// channels keep this one cheap). Now they run in passes of 6 and 1, and the first and the
/// seventh person (the second pass) get what they get alone.
#[test]
fn rgbd_seven_people_past_one_binding_run_in_two_passes() {
    let (s, k) = (72, 12);
    let config = serde_json::json!({"num_keypoints": k, "grid_size": s, "voxel_size": 0.06, "channels": [4, 4, 4]});
    let cfg = models::voxelposenet::Config::from_json(&config).unwrap();
    assert_eq!(cfg.max_batch(), 6);
    assert!(7 * (1 + k) * s * s * s * 4 > 128 << 20);
    let mut est = rgbd_estimator(&config, 13);
    let (depth, mut people, intr) = crowd(7, k);
    for p in people.iter_mut() {
        p[1][2] = 0.9; // everyone found
    }
    let t = Instant::now();
    let all = est.estimate(&depth, &people, intr).unwrap();
    println!(
        "7 people at S = 72, K = 12 in two passes: {:.1} s",
        t.elapsed().as_secs_f64()
    );
    assert!(all.iter().all(|p| p.found));
    let t = Instant::now();
    let first = est.estimate(&depth, &people[..1], intr).unwrap();
    let last = est.estimate(&depth, &people[6..], intr).unwrap();
    println!("persons 0 and 6 alone: {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(all[0], first[0]);
    assert_eq!(all[6], last[0]);
}

/// The LIF-Net test configuration's full checkpoint: every group (`backbone.`, `smpl_head.`,
/// `lidar_encoder.`, `fusion.lidar_proj`, `fusion.lidar_token_proj`, `fusion.attn`), seeded as
/// the fixtures are.
fn full_lifnet_checkpoint(fx: &Weights) -> (serde_json::Value, Weights) {
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let shapes = HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 256, 3]),
    ]);
    let mut specs = models::expected_weights("lifnet", &config, &shapes, None).unwrap();
    let mut sa2 = config.clone();
    sa2["fusion"]["lidar_tokens"] = "sa2".into();
    for spec in models::expected_weights("lifnet", &sa2, &shapes, None).unwrap() {
        if !specs.contains(&spec) {
            specs.push(spec);
        }
    }
    let groups = [
        "backbone.",
        "smpl_head.",
        "lidar_encoder.",
        "fusion.lidar_proj.",
        "fusion.lidar_token_proj.",
        "fusion.attn.",
    ];
    for g in groups {
        assert!(specs.iter().any(|(k, _)| k.starts_with(g)), "{g}");
    }
    (
        config,
        Weights::from_f32(common::seeded_head_weights(meta, &specs)).unwrap(),
    )
}

/// One full LIF-Net checkpoint runs in every modality and token choice, each against its
/// PyTorch reference (tools/ref/gen_hmr2.py; the fixtures share seed 17, so the weights are
/// the same tensors): the groups a modality does not read are ignored. Before, `lidar`
/// rejected the `fusion.attn.*` weights as unexpected (and `"global"` the sa2 projection), so
/// a sensor dropout needed a different file. Missing groups a modality reads stay errors
/// naming them.
#[test]
fn one_lifnet_checkpoint_runs_in_every_modality() {
    let fusion_fx = common::fixture("lifnet_fusion_global_b3.safetensors");
    let (config, full) = full_lifnet_checkpoint(&fusion_fx);
    for case in ["fusion_global_b3", "fusion_sa2_b1", "image_b1", "lidar_b3"] {
        let fx = common::fixture(&format!("lifnet_{case}.safetensors"));
        let case_cfg: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
        let mut shapes = HashMap::new();
        let mut data = Vec::new();
        for name in ["image", "points"] {
            if let Ok((s, d)) = fx.f32(name) {
                shapes.insert(name.to_string(), s);
                data.push((name, d));
            }
        }
        let graph = models::build("lifnet", &case_cfg, &full, &shapes)
            .unwrap_or_else(|e| panic!("{case}: the full checkpoint was refused: {e}"));
        let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
        for (name, d) in &data {
            c.set_input(name, d).unwrap();
        }
        c.run().unwrap();
        for name in ["pred_pose_6d", "betas", "pred_cam", "pred_cam_t"] {
            let (_, want) = fx.f32(name).unwrap();
            common::assert_close(
                &format!("{case} {name}"),
                &c.read_output(name).unwrap(),
                &want,
                common::REL_L2_TOL,
            );
        }
    }
    // The pipeline too: PoseEstimator compiles the full file for a LiDAR-only dropout.
    let mut lidar_cfg = config.clone();
    lidar_cfg["fusion"]["modality"] = "lidar".into();
    let typed = models::lifnet::Config::from_json(&lidar_cfg).unwrap();
    posefuse::pose::PoseEstimator::new(&common::gpu(), &typed, &full, 256).unwrap();

    // Missing groups a modality reads are still errors that name them.
    let without = |prefix: &str| {
        let kept: Vec<_> = full
            .keys()
            .filter(|k| !k.starts_with(prefix))
            .map(|k| {
                let (s, d) = full.f32(k).unwrap();
                (k.to_string(), s, d)
            })
            .collect();
        Weights::from_f32(kept).unwrap()
    };
    let shapes = HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 256, 3]),
    ]);
    let err = models::build("lifnet", &config, &without("fusion.attn."), &shapes)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::MissingGroups { missing, .. } if missing == &["fusion.attn."]),
        "{err}"
    );
    let err = models::build("lifnet", &lidar_cfg, &without("lidar_encoder."), &shapes)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::MissingGroups { missing, .. } if missing == &["lidar_encoder."]),
        "{err}"
    );
    let mut sa2 = lidar_cfg.clone();
    sa2["fusion"]["lidar_tokens"] = "sa2".into();
    let err = models::build("lifnet", &sa2, &without("fusion.lidar_token_proj."), &shapes)
        .err()
        .unwrap();
    assert!(
        matches!(&err, ModelError::MissingGroups { missing, .. } if missing == &["fusion.lidar_token_proj."]),
        "{err}"
    );
}
