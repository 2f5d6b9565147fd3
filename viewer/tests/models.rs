//! VoxelPoseNet-SE and PVNet / mm-PVNet in the viewer on the engine's golden fixtures (seeded
//! weights): the runs land in the overlays (VoxelPoseNet-SE's input skeleton with confidences
//! and its projected 3-D keypoints over the depth; PVNet's mask tint, voted keypoints and inlier
//! heat map over the frame), the side panel reports them; the object overlay's projected box
//! and axes on a known pose; the heat map's inlier test on a vector field of known votes.

mod common;

use std::collections::HashMap;

use common::egui::{self, Vec2};
use egui_kittest::kittest::Queryable;
use posefuse::engine::Weights;
use posefuse::geometry::pnp::Intrinsics;
use posefuse::glam::{DMat3, DVec3};
use posefuse::models;
use posefuse::object::{ObjectMaps, ObjectNetwork, ObjectPose, PnpChoice};
use posefuse_viewer::overlay::{self, Placement, Toggles};
use posefuse_viewer::runs::object::{inlier_heat, ObjectResult, ObjectSpec};
use posefuse_viewer::runs::rgbd::RgbdSpec;
use posefuse_viewer::runs::{ModelSpec, RunReport, Stages};
use posefuse_viewer::scene::Depth;
use posefuse_viewer::ViewerOptions;

#[test]
fn voxelposenet_overlay_over_the_depth_and_its_panel() {
    let fx = common::rgbd();
    let (config, weights, depth, people, intrinsics) = (fx.config, fx.weights, fx.depth, fx.people, fx.intrinsics);
    let spec = RgbdSpec {
        config: models::voxelposenet::Config::from_json(&config).unwrap(),
        weights,
        people: Some(people),
        detector: (Default::default(), posefuse::keypoints::LandmarkModel::Lite),
        intrinsics,
    };
    let opts = ViewerOptions {
        depth: Some(Depth {
            width: depth.width,
            height: depth.height,
            metres: depth.metres,
        }),
        model: Some(ModelSpec::Rgbd(Box::new(spec))),
        ..Default::default()
    };
    let panel = std::rc::Rc::new(std::cell::Cell::new(false));
    let p = panel.clone();
    let mut h = common::harness(Vec2::new(272.0, 232.0), opts, move |v, ui| {
        if p.get() {
            v.info_ui(ui)
        } else {
            v.depth_ui(ui, Vec2::new(256.0, 212.0))
        }
    });
    h.run();
    let found = {
        let r = h.state_mut().as_mut().unwrap().rgbd_result().unwrap().as_ref().unwrap();
        r.people.iter().filter(|p| p.found).count()
    };
    assert!(found > 0, "no person found");
    // Bones white over the jet colours (which have no white), projected keypoints magenta
    // (not a jet colour either).
    let bones = common::count(&mut h, |[r, g, b, _]| r > 235 && g > 235 && b > 235);
    let rings = common::count(&mut h, |[r, g, b, _]| r > 200 && g < 70 && b > 200);
    assert!(bones > 150, "{bones} bone pixels");
    assert!(rings > 30, "{rings} projected keypoint pixels");
    h.snapshot_options("rgbd_overlay", &common::snapshot());
    panel.set(true);
    h.set_size(Vec2::new(420.0, 700.0));
    h.run();
    assert!(h
        .query_by_label_contains(&format!("{found} of 4 people found"))
        .is_some());
    assert!(h.query_by_label_contains("network: ").is_some(), "the memory report");
    // The estimator is compiled with the profiler: its stages (the roots graph's, then the
    // keypoint network's), or the adapter's lack of timestamps.
    let timestamps = h.state().as_ref().unwrap().gpu().supports_timestamps();
    if timestamps {
        assert!(h.query_by_label_contains("GPU time per stage (profiler)").is_some());
        assert!(
            h.query_by_label_contains("stage roots").is_some(),
            "the roots graph's stage"
        );
        assert!(
            h.query_all_by_label_contains("stage ").count() >= 2,
            "the network's stages"
        );
    } else {
        assert!(h.query_by_label_contains("no timestamp queries").is_some());
    }
}

fn object_run(rgbd: bool) -> (ViewerOptions, usize, usize) {
    let (name, model) = if rgbd {
        ("mm_pvnet.safetensors", "mm-pvnet")
    } else {
        ("pvnet.safetensors", "pvnet")
    };
    let fx = common::fixture(name);
    let meta = fx.metadata();
    let (shape, _) = fx.f32("image").unwrap();
    let (h, w) = (shape[2], shape[3]);
    let mut json = serde_json::json!({"num_keypoints": 9});
    if rgbd {
        json["diameter"] = 0.17.into();
    }
    let mut shapes = HashMap::from([("image".to_string(), vec![1, 3, h, w])]);
    if rgbd {
        shapes.insert("depth".into(), vec![1, h, w]);
    }
    let specs = models::expected_weights(model, &json, &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let network = if rgbd {
        ObjectNetwork::MmPvnet(models::mm_pvnet::Config::from_json(&json).unwrap())
    } else {
        let mut c = models::pvnet::Config::from_json(&json).unwrap();
        c.voting.uncertainty = true;
        ObjectNetwork::Pvnet(c)
    };
    let spec = ObjectSpec {
        network,
        weights,
        object: common::box_object(),
        intrinsics: Intrinsics {
            fx: 60.0,
            fy: 60.0,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
        },
        pnp: PnpChoice::Auto,
    };
    let depth = rgbd.then(|| Depth {
        width: w,
        height: h,
        metres: (0..w * h).map(|i| 0.5 + 0.002 * (i % w) as f32).collect(),
    });
    let opts = ViewerOptions {
        image: Some(common::synthetic_frame(w, h)),
        depth,
        model: Some(ModelSpec::Object(Box::new(spec))),
        ..Default::default()
    };
    (opts, w, h)
}

/// Pixels where two renders differ.
fn changed(a: &image::RgbaImage, b: &image::RgbaImage) -> usize {
    a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count()
}

#[test]
fn pvnet_mask_votes_and_heat_map_over_the_frame() {
    for rgbd in [false, true] {
        let (opts, w, hgt) = object_run(rgbd);
        let mut h = common::harness(Vec2::new(272.0, 240.0), opts, |v, ui| {
            v.image_ui(ui, Vec2::new(256.0, 224.0))
        });
        h.run();
        let (mask, votes, heat) = {
            let r = h
                .state_mut()
                .as_mut()
                .unwrap()
                .object_result()
                .unwrap()
                .as_ref()
                .unwrap();
            assert_eq!(r.maps.mask.len(), w * hgt);
            assert_eq!(r.maps.vertex.len(), 2 * 9 * w * hgt);
            assert_eq!(r.heat.len(), w * hgt);
            assert!(r
                .heat
                .iter()
                .all(|&n| n as usize <= r.pose.valid.iter().filter(|&&v| v).count()));
            (
                r.maps.mask.iter().filter(|&&m| m).count(),
                r.pose.valid.iter().filter(|&&v| v).count(),
                r.heat.iter().filter(|&&n| n > 0).count(),
            )
        };
        assert!(mask > 0 && votes > 0, "rgbd {rgbd}: mask {mask}, {votes} valid votes");
        let scale = (256.0 / w as f64).min(224.0 / hgt as f64);
        let all = h.render().unwrap();
        let reds = all
            .pixels()
            .filter(|p| p.0[0] > 200 && p.0[1] < 70 && p.0[2] < 70)
            .count();
        assert!(reds > 10 * votes.min(3), "rgbd {rgbd}: {reds} vote pixels");
        {
            let v = h.state_mut().as_mut().unwrap();
            v.toggles = Toggles {
                mask: false,
                ..v.toggles
            };
        }
        h.run();
        let unmasked = h.render().unwrap();
        // The tint covers the mask's pixels at the picture's scale.
        let tinted = changed(&all, &unmasked) as f64;
        let want = mask as f64 * scale * scale;
        assert!(
            (tinted - want).abs() < 0.25 * want + 200.0,
            "rgbd {rgbd}: {tinted} tinted pixels, the mask covers {want}"
        );
        if !rgbd {
            h.snapshot_options("pvnet_overlay", &common::snapshot());
        }
        h.state_mut().as_mut().unwrap().toggles.heat = true;
        h.run();
        let heated = changed(&h.render().unwrap(), &unmasked) as f64;
        let want = heat as f64 * scale * scale;
        assert!(
            (heated - want).abs() < 0.25 * want + 200.0,
            "rgbd {rgbd}: {heated} heat pixels, {want} expected"
        );
    }
}

/// A vector field whose every foreground pixel points exactly at keypoints 0 and 1 and away
/// from keypoint 2: each supports 2 (the votes' own pixels, with no direction, none).
#[test]
fn inlier_heat_counts_the_supported_keypoints() {
    let (w, h) = (12usize, 10usize);
    let kps = [[3.0f32, 4.0], [9.5, 2.5], [6.0, 8.0]];
    let plane = w * h;
    let mut vertex = vec![0f32; 2 * 3 * plane];
    let mask: Vec<bool> = (0..plane).map(|i| i % w >= 2).collect();
    for i in 0..plane {
        let (x, y) = ((i % w) as f32, (i / w) as f32);
        for (k, kp) in kps.iter().enumerate() {
            let sign = if k == 2 { -1.0 } else { 1.0 };
            vertex[2 * k * plane + i] = sign * (kp[0] - x);
            vertex[(2 * k + 1) * plane + i] = sign * (kp[1] - y);
        }
    }
    let maps = ObjectMaps {
        mask: mask.clone(),
        depth_color: None,
        vertex,
    };
    let pose = ObjectPose {
        found: false,
        rotation: None,
        translation: None,
        keypoints2d: kps.to_vec(),
        covariance: None,
        inlier_counts: vec![0; 3],
        valid: vec![true; 3],
        reprojection_error: None,
        reference_depth: None,
        pnp: "iterative",
        timings: [0.0; 2],
    };
    let heat = inlier_heat(&maps, &pose, w, h, 0.99);
    for i in 0..plane {
        let at_kp0 = i == 4 * w + 3;
        let want = if !mask[i] {
            0
        } else if at_kp0 {
            1
        } else {
            2
        };
        assert_eq!(heat[i], want, "pixel {i}");
    }
    // An invalid keypoint is not tested.
    let mut one = pose.clone();
    one.valid[1] = false;
    let heat = inlier_heat(&maps, &one, w, h, 0.99);
    assert_eq!(heat[5 * w + 5], 1);
}

/// The object overlay on a known pose: the projected box's 12 edges (green) and the three
/// axes from the centre (red, green, blue), over a blank frame.
#[test]
fn object_overlay_draws_the_projected_box_and_axes() {
    let object = common::box_object();
    let rot = DMat3::from_rotation_y(0.4) * DMat3::from_rotation_x(0.3);
    let pose = ObjectPose {
        found: true,
        rotation: Some(rot),
        translation: Some(DVec3::new(0.0, 0.0, 0.5)),
        keypoints2d: vec![[0.0; 2]; 9],
        covariance: None,
        inlier_counts: vec![0; 9],
        valid: vec![false; 9],
        reprojection_error: None,
        reference_depth: None,
        pnp: "iterative",
        timings: [0.0; 2],
    };
    let result = ObjectResult {
        pose,
        maps: ObjectMaps::default(),
        heat: Vec::new(),
        object,
        intrinsics: Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 64.0,
            cy: 64.0,
        },
        report: RunReport {
            wall: Vec::new(),
            stages: Stages::NotExposed,
            memory: Vec::new(),
        },
    };
    let mut h = egui_kittest::Harness::builder()
        .with_size(Vec2::new(128.0, 128.0))
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(
            common::render_state(),
        ))
        .build_ui(move |ui| {
            let rect = egui::Rect::from_min_size(egui::Pos2::ZERO, Vec2::splat(128.0));
            let at = Placement {
                rect,
                frame_size: [128, 128],
            };
            let t = Toggles {
                projected: false,
                ..Toggles::default()
            };
            overlay::draw_object(ui.painter(), &at, &result, &t);
        });
    h.run();
    let img = h.render().unwrap();
    let count = |f: &dyn Fn([u8; 4]) -> bool| img.pixels().filter(|p| f(p.0)).count();
    let green = count(&|[r, g, b, _]| g > 180 && r < 90 && b < 120);
    let red = count(&|[r, g, b, _]| r > 200 && g < 90 && b < 90);
    let blue = count(&|[r, g, b, _]| b > 200 && r < 110 && g < 140);
    assert!(green > 300, "{green} box pixels");
    assert!(red > 20 && blue > 10, "axes: {red} red, {blue} blue pixels");
    h.snapshot_options("object_box_axes", &common::snapshot());
}
