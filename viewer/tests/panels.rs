//! The viewer's panels rendered headless on the test machine's wgpu adapter (lavapipe in CI)
//! with `egui_kittest`, compared with the committed snapshots in `tests/snapshots/`
//! (`UPDATE_SNAPSHOTS=1 cargo test -p posefuse-viewer` rewrites them). The engine runs on the
//! renderer's own device, as in the app.

mod common;

use common::{astronaut, harness, snapshot as options};
use eframe::egui::Vec2;
use egui_kittest::kittest::Queryable;
use posefuse_viewer::scene::Depth;
use posefuse_viewer::ViewerOptions;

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

#[test]
fn image_panel_draws_the_blazepose_overlay() {
    let opts = ViewerOptions {
        image: Some(astronaut()),
        keypoints: Some(posefuse::keypoints::default_model_dir()),
        ..Default::default()
    };
    let mut h = harness(Vec2::new(272.0, 272.0), opts, |v, ui| {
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
    let mut h = harness(Vec2::new(220.0, 140.0), opts, |v, ui| {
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
    let mut h = harness(Vec2::new(240.0, 180.0), opts, |v, ui| {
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
    let mut h = harness(Vec2::new(400.0, 500.0), opts, |v, ui| v.info_ui(ui));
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
    let mut h = harness(Vec2::new(240.0, 180.0), opts, |v, ui| {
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
    use posefuse::rgbd::VoxelPoseEstimator;
    let fx = common::rgbd();
    let (config, weights, depth, people, intrinsics) = (fx.config, fx.weights, fx.depth, fx.people, fx.intrinsics);
    let config = posefuse::models::voxelposenet::Config::from_json(&config).unwrap();
    let found = std::rc::Rc::new(std::cell::Cell::new(0));
    let found_in_ui = found.clone();
    let mut h = harness(Vec2::new(240.0, 180.0), ViewerOptions::default(), |v, ui| {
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
