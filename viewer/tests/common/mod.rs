//! What the viewer's model tests share: the harness on the test adapter's render state, and
//! the seeded fixtures of the engine's golden tests (small configs, cheap on lavapipe).
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use egui::Vec2;
use egui_kittest::{Harness, SnapshotOptions};
use posefuse::engine::Weights;
use posefuse::models;
use posefuse_viewer::runs::lifnet::PoseSpec;
use posefuse_viewer::runs::RunState;
use posefuse_viewer::scene::Image;
use posefuse_viewer::{Viewer, ViewerOptions};

pub use eframe::egui;

/// The engine's test helpers (seeded weights, synthetic frames, safetensors files); their
/// fixture paths are the engine crate's, so fixtures are opened with [`fixture`] here.
#[path = "../../../tests/common/mod.rs"]
pub mod engine;

/// The 3-D scene tests' helpers; their render state (the test adapter with the viewer's
/// device descriptor) is this harness's too.
#[path = "../support/mod.rs"]
pub mod support;

pub use support::render_state;

/// The fixture frame: the bundled astronaut photo at 256 × 256 (BlazePose finds her).
pub fn astronaut() -> Image {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/astronaut.png");
    let img = image::open(path).expect("assets/astronaut.png").to_rgb8();
    let small = image::imageops::resize(&img, 256, 256, image::imageops::FilterType::Triangle);
    Image {
        width: 256,
        height: 256,
        rgb: small.into_raw(),
    }
}

/// Rasteriser noise: small colour differences on edges; a few hundred pixels may differ.
pub fn snapshot() -> SnapshotOptions {
    SnapshotOptions::new().threshold(1.0).max_failed_pixels(300)
}

/// A harness drawing `panel` of a viewer made on its first frame, its models waited for.
pub fn harness<'a>(
    size: Vec2,
    options: ViewerOptions,
    mut panel: impl FnMut(&mut Viewer, &mut egui::Ui) + 'a,
) -> Harness<'a, Option<Viewer>> {
    let rs = render_state();
    let rs_app = rs.clone();
    let mut options = Some(options);
    Harness::builder()
        .with_size(size)
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(
            move |ui, state: &mut Option<Viewer>| {
                let viewer = state.get_or_insert_with(|| {
                    let mut v = Viewer::new(ui.ctx(), &rs_app, options.take().expect("once"));
                    let s = v.wait_for_models(Duration::from_secs(600));
                    assert!(matches!(s, RunState::Done | RunState::Idle), "the model runs: {s:?}");
                    v
                });
                panel(viewer, ui);
            },
            None,
        )
}

/// Pixels of the last render matching `f`.
pub fn count(h: &mut Harness<'_, Option<Viewer>>, f: impl Fn([u8; 4]) -> bool) -> usize {
    h.render().expect("render").pixels().filter(|p| f(p.0)).count()
}

/// A fixture of the engine's tests/fixtures.
pub fn fixture(name: &str) -> Weights {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures")
        .join(name);
    Weights::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// tools/ref/hmr2_crop.py's synthetic frame, `w × h`.
pub fn synthetic_frame(w: usize, h: usize) -> Image {
    Image {
        width: w,
        height: h,
        rgb: engine::synthetic_frame(h, w),
    }
}

/// Named f32 and i32 tensors, as `Weights::from_f32_i32` and `engine::save_mixed` take them.
pub type Tensors = (Vec<(String, Vec<usize>, Vec<f32>)>, Vec<(String, Vec<usize>, Vec<i32>)>);

/// The reduced LIF-Net of tests/fixtures/lifnet_pose.safetensors (fusion): its config, seeded
/// head weights (tests/common's `seeded_head_weights`) and a synthetic SMPL model file.
pub fn lifnet_tensors() -> (serde_json::Value, Tensors, Tensors) {
    let fx = fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let shapes = HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 512, 3]),
    ]);
    let specs = models::expected_weights("lifnet", &config, &shapes, None).unwrap();
    let net = engine::seeded_head_weights(meta, &specs);
    let smpl = models::smpl::synthetic_model(6890, meta["smpl_seed"].parse().unwrap(), 10, 0).unwrap();
    let floats = ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"]
        .iter()
        .map(|k| {
            let (s, d) = smpl.f32(k).unwrap();
            (k.to_string(), s, d)
        })
        .collect();
    let ints = vec![
        ("parents".to_string(), vec![24], smpl.i32("parents").unwrap().1),
        (
            "faces".to_string(),
            smpl.i32("faces").unwrap().0,
            smpl.i32("faces").unwrap().1,
        ),
    ];
    (config, (net, Vec::new()), (floats, ints))
}

/// The reduced LIF-Net (see [`lifnet_tensors`]) as the viewer's spec, with the fixture's frame,
/// box, points and extrinsic.
pub fn lifnet() -> (PoseSpec, Image) {
    let fx = fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let (config, (mut floats, _), (smpl_floats, ints)) = lifnet_tensors();
    floats.extend(smpl_floats);
    let weights = Weights::from_f32_i32(floats, ints).unwrap();
    let [h, w]: [usize; 2] = serde_json::from_str(&meta["frame"]).unwrap();
    let b: Vec<f64> = serde_json::from_str(&meta["bbox"]).unwrap();
    let (_, raw) = fx.f32("raw_points").unwrap();
    let extrinsic: [[f32; 4]; 4] = serde_json::from_str(&meta["extrinsic"]).unwrap();
    let mut lidar = posefuse::pose::LidarSettings::default();
    lidar.preprocess.extrinsic = extrinsic;
    let spec = PoseSpec {
        config,
        modality: models::lifnet::Modality::Fusion,
        weights,
        bbox: Some([b[0], b[1], b[2], b[3]]),
        detector: (
            posefuse::keypoints::default_model_dir(),
            posefuse::keypoints::LandmarkModel::Lite,
        ),
        points: Some(raw.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()),
        lidar,
        num_points: 512,
    };
    (spec, synthetic_frame(w, h))
}

/// The fixture of tests/rgbd_golden.rs.
pub struct RgbdFixture {
    /// VoxelPoseNet-SE's config as JSON.
    pub config: serde_json::Value,
    /// Seeded weights.
    pub weights: Weights,
    /// The depth map.
    pub depth: posefuse::rgbd::DepthMap,
    /// Four synthetic people's COCO-18 keypoints.
    pub people: Vec<Vec<[f32; 3]>>,
    /// fx, fy, cx, cy.
    pub intrinsics: [f32; 4],
}

/// VoxelPoseNet-SE's fixture (tests/rgbd_golden.rs's), seeded weights.
pub fn rgbd() -> RgbdFixture {
    let fx = fixture("rgbd.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let k = config["num_keypoints"].as_u64().unwrap() as usize;
    let s = config["grid_size"].as_u64().unwrap() as usize;
    let shapes = HashMap::from([("volume".to_string(), vec![1, 1 + k, s, s, s])]);
    let specs = models::expected_weights("voxelposenet-net", &config, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let (ds, metres) = fx.f32("depth").unwrap();
    let (ks, kp) = fx.f32("keypoints2d").unwrap();
    let (_, intr) = fx.f32("intrinsics").unwrap();
    let people = kp
        .chunks(ks[1] * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    let depth = posefuse::rgbd::DepthMap {
        width: ds[1],
        height: ds[0],
        metres,
    };
    RgbdFixture {
        config,
        weights,
        depth,
        people,
        intrinsics: [intr[0], intr[1], intr[2], intr[3]],
    }
}

/// A box object of 9 keypoints (its 8 corners and centre), clean-pvnet's corner order.
pub fn box_object() -> posefuse::object_model::ObjectModel {
    let corners: [posefuse::glam::Vec3; 8] = std::array::from_fn(|i| {
        let s = |bit: usize| if i & bit != 0 { 0.05 } else { -0.05 };
        posefuse::glam::Vec3::new(s(4), s(2), s(1))
    });
    let mut keypoints3d = corners.to_vec();
    keypoints3d.push(posefuse::glam::Vec3::ZERO);
    posefuse::object_model::ObjectModel {
        name: Some("box".into()),
        keypoints3d,
        corners3d: corners,
        diameter: 0.17,
    }
}
