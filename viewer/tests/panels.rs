//! The viewer's panels rendered headless on the test machine's wgpu adapter (lavapipe in CI)
//! with `egui_kittest`, compared with the committed snapshots in `tests/snapshots/`
//! (`UPDATE_SNAPSHOTS=1 cargo test -p posefuse-viewer` rewrites them). The engine runs on the
//! renderer's own device, as in the app.

use std::time::Duration;

use eframe::egui::{self, Vec2};
use eframe::egui_wgpu;
use egui_kittest::kittest::Queryable;
use egui_kittest::{Harness, SnapshotOptions};
use posefuse_viewer::scene::{Depth, Image};
use posefuse_viewer::{Viewer, ViewerOptions};

/// A render state like the app's (the viewer's device descriptor), on the adapter egui_kittest
/// prefers (a CPU one where there is one).
fn render_state() -> egui_wgpu::RenderState {
    let mut setup = match egui_kittest::wgpu::default_wgpu_setup() {
        egui_wgpu::WgpuSetup::CreateNew(s) => s,
        other => panic!("unexpected setup {other:?}"),
    };
    setup.device_descriptor = std::sync::Arc::new(posefuse_viewer::device_descriptor);
    egui_kittest::wgpu::create_render_state(
        egui_wgpu::WgpuSetup::CreateNew(setup),
        egui_wgpu::RendererOptions::PREDICTABLE,
    )
}

/// The fixture frame: the bundled astronaut photo at 256 × 256 (BlazePose finds her).
fn astronaut() -> Image {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/astronaut.png");
    let img = image::open(path).expect("assets/astronaut.png").to_rgb8();
    let small = image::imageops::resize(&img, 256, 256, image::imageops::FilterType::Triangle);
    Image {
        width: 256,
        height: 256,
        rgb: small.into_raw(),
    }
}

/// A synthetic depth map: a tilted plane from 1 m to 3 m with a hole (no depth).
fn depth() -> Depth {
    let (w, h) = (96, 64);
    let mut metres = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let hole = (40..56).contains(&x) && (20..36).contains(&y);
            metres.push(if hole {
                0.0
            } else {
                1.0 + 2.0 * x as f32 / (w - 1) as f32
            });
        }
    }
    Depth {
        width: w,
        height: h,
        metres,
    }
}

/// A synthetic cloud: a helix of 2000 points around the z axis.
fn helix() -> Vec<[f32; 3]> {
    (0..2000)
        .map(|i| {
            let t = i as f32 * 0.01;
            [1.5 * (3.0 * t).cos(), 1.5 * (3.0 * t).sin(), t * 0.15]
        })
        .collect()
}

fn options() -> SnapshotOptions {
    // Rasteriser noise: small colour differences on edges; a few hundred pixels may differ.
    SnapshotOptions::new().threshold(1.0).max_failed_pixels(300)
}

/// A harness drawing `panel` of a viewer made on the harness's own context and render state.
fn harness<'a>(
    size: Vec2,
    options: ViewerOptions,
    wait: bool,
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
                    if wait {
                        let r = v.wait_for_keypoints(Duration::from_secs(600));
                        assert!(matches!(r, Some(Ok(_))), "BlazePose: {r:?}");
                    }
                    v
                });
                panel(viewer, ui);
            },
            None,
        )
}

#[test]
fn image_panel_draws_the_blazepose_overlay() {
    let opts = ViewerOptions {
        image: Some(astronaut()),
        keypoints: Some(posefuse::keypoints::default_model_dir()),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(272.0, 272.0), opts, true, |v, ui| {
        v.image_ui(ui, Vec2::new(256.0, 256.0))
    });
    h.run();
    let o = h.state_mut().as_mut().unwrap().keypoints().unwrap().unwrap();
    assert!(o.estimate.pose.is_some(), "BlazePose found no one in the fixture");
    h.snapshot_options("image_overlay", &options());
}

#[test]
fn depth_panel_is_the_jet_colour_map() {
    let opts = ViewerOptions {
        depth: Some(depth()),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(220.0, 140.0), opts, false, |v, ui| {
        v.depth_ui(ui, Vec2::new(200.0, 120.0))
    });
    h.run();
    assert!(h
        .query_by_label_contains("depth 1.00 m (blue) to 3.00 m (red)")
        .is_some());
    h.snapshot_options("depth_jet", &options());
}

#[test]
fn view3d_draws_points_grid_and_axes() {
    let opts = ViewerOptions {
        points: helix(),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(240.0, 180.0), opts, false, |v, ui| {
        v.view3d_ui(ui, Vec2::new(240.0, 180.0))
    });
    h.run();
    assert_eq!(h.state().as_ref().unwrap().point_count(), 2000);
    let img = h.render().expect("render");
    // The helix is drawn (jet colours: strongly saturated pixels) over the dark background.
    let coloured = img
        .pixels()
        .filter(|p| {
            let [r, g, b, _] = p.0;
            r.max(g).max(b) as i32 - r.min(g).min(b) as i32 > 120
        })
        .count();
    assert!(coloured > 500, "{coloured} coloured pixels");
    h.snapshot_options("view3d", &options());
}

#[test]
fn side_panel_shows_adapter_timings_and_memory() {
    let opts = ViewerOptions {
        image: Some(astronaut()),
        keypoints: Some(posefuse::keypoints::default_model_dir()),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(400.0, 500.0), opts, true, |v, ui| v.info_ui(ui));
    h.run();
    assert!(h.query_by_label_contains("adapter: ").is_some());
    assert!(h.query_by_label_contains("person found").is_some());
    assert!(h.query_by_label_contains("estimate (steady state)").is_some());
    assert!(h.query_by_label_contains("detector: ").is_some());
    assert!(h.query_by_label_contains("landmarks: ").is_some());
}

#[test]
fn view3d_draws_the_depth_from_the_engine_buffer() {
    let opts = ViewerOptions {
        depth: Some(depth()),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(240.0, 180.0), opts, false, |v, ui| {
        v.view3d_ui(ui, Vec2::new(240.0, 180.0))
    });
    h.run();
    let viewer = h.state().as_ref().unwrap();
    let cloud = viewer.depth_cloud().expect("a depth map").expect("the engine's cloud");
    assert_eq!(cloud.len(), 96 * 64);
    assert_eq!(viewer.point_count(), 96 * 64);
    let img = h.render().expect("render");
    let coloured = img
        .pixels()
        .filter(|p| {
            let [r, g, b, _] = p.0;
            r.max(g).max(b) as i32 - r.min(g).min(b) as i32 > 120
        })
        .count();
    assert!(coloured > 500, "{coloured} coloured pixels");
    h.snapshot_options("view3d_depth", &options());
    // The frame path reads nothing back: the cloud is drawn from the engine's buffer, so more
    // frames start no host download on the engine's device.
    let before = h.state().as_ref().unwrap().gpu().downloads();
    for _ in 0..3 {
        h.run();
        h.render().expect("render");
    }
    assert_eq!(
        h.state().as_ref().unwrap().gpu().downloads(),
        before,
        "host downloads on the frame path"
    );
}

/// VoxelPoseNet-SE on the fixture of `tests/rgbd_golden.rs` (four synthetic people, seeded
/// weights) run on the viewer's device; its keypoint buffers drawn by the 3-D view as they are.
#[test]
fn view3d_draws_voxelposenet_keypoints_from_the_engine_buffers() {
    use posefuse::engine::Weights;
    use posefuse::rgbd::{DepthMap, VoxelPoseEstimator};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/rgbd.safetensors");
    let fx = Weights::open(&path).expect("tests/fixtures/rgbd.safetensors");
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let k = config["num_keypoints"].as_u64().unwrap() as usize;
    let s = config["grid_size"].as_u64().unwrap() as usize;
    let shapes = std::collections::HashMap::from([("volume".to_string(), vec![1, 1 + k, s, s, s])]);
    let specs = posefuse::models::expected_weights("voxelposenet-net", &config, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let config = posefuse::models::voxelposenet::Config::from_json(&config).unwrap();
    let (ds, depth) = fx.f32("depth").unwrap();
    let (ks, kp) = fx.f32("keypoints2d").unwrap();
    let (_, intr) = fx.f32("intrinsics").unwrap();
    let people: Vec<Vec<[f32; 3]>> = kp
        .chunks(ks[1] * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    let depth = DepthMap {
        width: ds[1],
        height: ds[0],
        metres: depth,
    };
    let intrinsics = [intr[0], intr[1], intr[2], intr[3]];
    let found = std::rc::Rc::new(std::cell::Cell::new(0));
    let found_in_ui = found.clone();
    let mut h = harness(Vec2::new(240.0, 180.0), ViewerOptions::default(), false, |v, ui| {
        if found_in_ui.get() == 0 {
            let mut est = VoxelPoseEstimator::new(v.gpu(), &config, weights.clone()).unwrap();
            let out = est.estimate(&depth, &people, intrinsics).unwrap();
            let joints: Vec<[f32; 3]> = out
                .iter()
                .filter(|p| p.found)
                .flat_map(|p| p.keypoints3d.iter().map(|q| [q[0], q[2], -q[1]]))
                .collect();
            found_in_ui.set(out.iter().filter(|p| p.found).count());
            let buffers = est.keypoint_buffers().expect("people");
            assert_eq!(
                buffers.index_count as usize,
                out.len() * 2 * posefuse::rgbd::COCO18_BONES.len()
            );
            let rs = v.render_state().clone();
            let view = v.view3d_mut();
            view.set_engine_keypoints(&rs, &buffers);
            view.camera = posefuse_viewer::view3d::OrbitCamera::framing(&joints);
        }
        v.view3d_ui(ui, Vec2::new(240.0, 180.0))
    });
    h.run();
    assert!(found.get() > 0);
    let img = h.render().expect("render");
    // Joints magenta, bones orange.
    let magenta = img
        .pixels()
        .filter(|p| p.0[0] > 200 && p.0[1] < 120 && p.0[2] > 180)
        .count();
    let orange = img
        .pixels()
        .filter(|p| p.0[0] > 200 && (120..190).contains(&p.0[1]) && p.0[2] < 80)
        .count();
    assert!(magenta > 50 && orange > 20, "{magenta} joint and {orange} bone pixels");
    h.snapshot_options("view3d_keypoints", &options());
}
