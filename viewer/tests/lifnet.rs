//! LIF-Net in the viewer (the reduced fixture model, seeded weights, a synthetic SMPL model
//! file): the run is submitted from the frame loop and lands in the image panel's overlay (the
//! box, the crop, the 2-D joints on SMPL's tree, the projected COCO-17 keypoints), the side
//! panel lists the profiler's stages (or says the adapter has no timestamps), the memory report
//! and the wall times, and the modality toggle re-runs the model: three different results.

mod common;

use std::cell::Cell;
use std::rc::Rc;
use std::time::Duration;

use common::egui::Vec2;
use egui_kittest::kittest::Queryable;
use posefuse::engine::wgpu;
use posefuse::models::lifnet::Modality;
use posefuse_viewer::runs::{ModelSpec, RunState};
use posefuse_viewer::ViewerOptions;

#[test]
fn lifnet_overlay_side_panel_and_modality_toggle() {
    let (spec, frame) = common::lifnet();
    // A plain grey frame (the weights are seeded: what it shows does not matter), so the
    // overlay's colours are counted without the picture's.
    let frame = posefuse_viewer::scene::Image {
        rgb: vec![90; frame.rgb.len()],
        ..frame
    };
    let opts = ViewerOptions {
        image: Some(frame),
        points: spec.points.clone().unwrap(),
        model: Some(ModelSpec::Pose(Box::new(spec))),
        ..Default::default()
    };
    // 0: the image panel, 1: the side panel.
    let mode = Rc::new(Cell::new(0));
    let m = mode.clone();
    let mut h = common::harness(Vec2::new(272.0, 208.0), opts, move |v, ui| {
        if m.get() == 0 {
            v.image_ui(ui, Vec2::new(256.0, 192.0));
        } else {
            v.info_ui(ui);
        }
    });
    h.run();
    let fusion = {
        let v = h.state_mut().as_mut().unwrap();
        let l = v.lifnet().expect("a pose model");
        assert_eq!(l.active(), Modality::Fusion);
        let r = l.result(Modality::Fusion).unwrap().as_ref().unwrap();
        assert_eq!(r.estimate.body.keypoints2d.len(), 45);
        assert!(r.estimate.body.in_camera);
        r.estimate.clone()
    };
    h.snapshot_options("lifnet_overlay", &common::snapshot());
    let joints = common::count(&mut h, |[r, g, b, _]| r > 230 && (120..185).contains(&g) && b < 50);
    let boxes = common::count(&mut h, |[r, g, b, _]| r < 80 && g > 150 && b > 150);
    let rings = common::count(&mut h, |[r, g, b, _]| r > 200 && g < 70 && b > 200);
    // The seeded body is small and far: its joints fall within a few pixels.
    assert!(joints > 5, "{joints} joint pixels");
    assert!(boxes > 100, "{boxes} box pixels");
    assert!(rings > 20, "{rings} projected keypoint pixels");
    // Toggling the skeleton off removes the joints.
    h.state_mut().as_mut().unwrap().toggles.skeleton = false;
    h.run();
    let off = common::count(&mut h, |[r, g, b, _]| r > 230 && (120..185).contains(&g) && b < 50);
    assert!(off < joints / 2, "{off} joint pixels with the skeleton off");

    mode.set(1);
    h.set_size(Vec2::new(420.0, 900.0));
    h.run();
    assert!(h.query_by_label_contains("adapter: ").is_some());
    assert!(h.query_by_label_contains("submit to ready").is_some());
    assert!(h.query_by_label_contains("lifnet: ").is_some(), "the memory report");
    let timestamps = h
        .state()
        .as_ref()
        .unwrap()
        .gpu()
        .device()
        .features()
        .contains(wgpu::Features::TIMESTAMP_QUERY);
    if timestamps {
        assert!(h.query_by_label_contains("GPU time per stage (profiler)").is_some());
        assert!(h.query_all_by_label_contains("stage ").count() >= 2, "the stages");
    } else {
        assert!(h.query_by_label_contains("no timestamp queries").is_some());
    }

    // The toggle: image, then lidar, each compiled on first use and submitted.
    let mut results = vec![fusion];
    for name in ["image", "lidar"] {
        h.get_by_label(name).click();
        // The spinner keeps repainting: step rather than run to a settled frame.
        h.run_steps(2);
        let v = h.state_mut().as_mut().unwrap();
        let m = v.lifnet().unwrap().active();
        assert_eq!(posefuse_viewer::runs::lifnet::modality_name(m), name);
        assert!(v.lifnet().unwrap().is_running(m), "{name}: not re-run");
        assert_eq!(v.wait_for_models(Duration::from_secs(600)), RunState::Done);
        let r = v.lifnet().unwrap().result(m).unwrap().as_ref().unwrap();
        results.push(r.estimate.clone());
    }
    for i in 0..3 {
        for j in i + 1..3 {
            assert_ne!(results[i].pred_cam, results[j].pred_cam, "modalities {i} and {j}");
        }
    }
    // Back to fusion: submitted again (its estimator is kept), the same estimate.
    h.get_by_label("fusion").click();
    h.run_steps(2);
    let v = h.state_mut().as_mut().unwrap();
    assert!(v.lifnet().unwrap().is_running(Modality::Fusion));
    assert_eq!(v.wait_for_models(Duration::from_secs(600)), RunState::Done);
    let again = v
        .lifnet()
        .unwrap()
        .result(Modality::Fusion)
        .unwrap()
        .as_ref()
        .unwrap()
        .estimate
        .clone();
    assert_eq!(again, results[0]);
    assert!(v.lifnet_mesh().is_some(), "the body on the GPU for the 3-D view");
    // The frame loop binds the shown modality's body in the 3-D view (mesh and skeleton from
    // the engine's buffers), at the estimate's translation into the camera.
    v.tick();
    let t = again.body.camera_translation.unwrap();
    assert_eq!(v.body_in_view(), Some((Modality::Fusion, t)));
    assert_eq!(v.scene_error(), None);
}

/// `pose` without `--bbox`: BlazePose finds the person on a worker thread first and LIF-Net
/// (image modality) crops its body box: the result's box is exactly BlazePose's.
#[test]
fn lifnet_crops_blazepose_s_box_without_a_given_one() {
    let (mut spec, _) = common::lifnet();
    spec.bbox = None;
    spec.modality = Modality::Image;
    spec.points = None;
    let frame = common::astronaut();
    let opts = ViewerOptions {
        image: Some(frame.clone()),
        model: Some(ModelSpec::Pose(Box::new(spec))),
        ..Default::default()
    };
    let mut h = common::harness(Vec2::new(272.0, 272.0), opts, |v, ui| {
        v.image_ui(ui, Vec2::new(256.0, 256.0))
    });
    h.run();
    let v = h.state_mut().as_mut().unwrap();
    let gpu = v.gpu().clone();
    let l = v.lifnet().unwrap();
    assert!(!l.available(Modality::Fusion) && !l.available(Modality::Lidar));
    let r = l.result(Modality::Image).unwrap().as_ref().unwrap();
    let mut bp = posefuse::keypoints::BlazePose::open(
        &gpu,
        &posefuse::keypoints::default_model_dir(),
        posefuse::keypoints::LandmarkModel::Lite,
        Default::default(),
    )
    .unwrap();
    let person = bp.estimate(&frame.frame()).unwrap().pose.expect("BlazePose finds her");
    assert_eq!(r.bbox, Some(person.body_box()));
    assert_eq!(r.estimate.crop.as_ref().unwrap().center, {
        let b = person.body_box();
        [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0]
    });
}
