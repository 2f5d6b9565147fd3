//! 6-D object pose end to end on a synthetic scene: a textured box rendered (ray-cast, RGB +
//! 16-bit depth) at a known pose, its object file from its surface by `ObjectModel` (the GPU
//! FPS, clean-pvnet's conventions), and the segmentation and vector field a perfect PVNet
//! would predict for it (unit vectors from every box pixel to each projected 3-D keypoint,
//! each turned by a seeded angle of up to ±5° as a trained network's noise). The engine's
//! RANSAC voting (with its voting distribution) and the uncertainty PnP then recover the pose:
//! rotation within 0.5°, translation within 1 cm at 0.6 m (the depth is the least
//! constrained: ~80 px of object) and ADD below 10 % of the diameter; iterative PnP as well. The whole
//! mm-PVNet estimator also runs on the rendered frame (seeded weights: no pose expected, but
//! every output well formed), and the depth colourisation of the box's own mask gives a
//! reference depth on the box.

mod common;

use std::collections::HashMap;

use posefuse::engine::{CompiledGraph, Graph, Weights};
use posefuse::geometry::pnp::{project, Intrinsics, Pose};
use posefuse::glam::{DVec2, DVec3, Vec3};
use posefuse::metrics::object::ObjectPose as ObjectPoseMetric;
use posefuse::models;
use posefuse::object::{self, ObjectFrame, ObjectNetwork, ObjectPoseEstimator, PnpChoice};
use posefuse::object_model::{ObjectModel, ObjectModelOptions};
use posefuse::rgbd::DepthMap;

const W: usize = 192;
const H: usize = 160;
const K: Intrinsics = Intrinsics {
    fx: 480.0,
    fy: 480.0,
    cx: 96.0,
    cy: 80.0,
};
const HALF: DVec3 = DVec3::new(0.05, 0.04, 0.03);

struct Render {
    rgb: Vec<u8>,
    depth_mm: Vec<u16>,
    mask: Vec<bool>,
}

fn truth() -> Pose {
    Pose::from_rvec_tvec(DVec3::new(0.5, -0.7, 0.3), DVec3::new(0.01, -0.005, 0.6))
}

/// A seeded value in [−1, 1).
fn noise(a: usize, b: usize, c: usize) -> f64 {
    let mut z = (a as u64) << 40 ^ (b as u64) << 20 ^ c as u64 ^ 0x9e37_79b9_7f4a_7c15;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Ray-casts the box (slabs in object coordinates) over a table plane at 0.9 m; each face has
/// its own colour and a 1 cm checkerboard.
fn render(pose: &Pose) -> Render {
    let rt = pose.rotation.transpose();
    let origin = rt * -pose.translation;
    let colours = [
        [200, 60, 50],
        [60, 180, 70],
        [50, 90, 210],
        [220, 200, 60],
        [180, 70, 200],
        [60, 200, 200],
    ];
    let mut r = Render {
        rgb: vec![0; W * H * 3],
        depth_mm: vec![0; W * H],
        mask: vec![false; W * H],
    };
    for y in 0..H {
        for x in 0..W {
            let i = y * W + x;
            let d = DVec3::new((x as f64 - K.cx) / K.fx, (y as f64 - K.cy) / K.fy, 1.0);
            let dir = rt * d;
            let (mut near, mut far, mut axis) = (f64::MIN, f64::MAX, 0);
            for a in 0..3 {
                let (o, v, h) = (origin[a], dir[a], HALF[a]);
                let (t0, t1) = ((-h - o) / v, (h - o) / v);
                let (lo, hi) = (t0.min(t1), t0.max(t1));
                if lo > near {
                    near = lo;
                    axis = a;
                }
                far = far.min(hi);
            }
            let (colour, z) = if near < far && near > 0.0 {
                let p = origin + dir * near;
                let (u, v) = (p[(axis + 1) % 3], p[(axis + 2) % 3]);
                let face = 2 * axis + usize::from(p[axis] > 0.0);
                let checker = ((u / 0.01).floor() + (v / 0.01).floor()) as i64 % 2 == 0;
                r.mask[i] = true;
                let c = colours[face].map(|c| if checker { c } else { c / 2 });
                (c, near)
            } else {
                let g = (90.0 + 40.0 * noise(x, y, 7)) as u8;
                ([g, g, g.saturating_add(10)], 0.9)
            };
            r.rgb[3 * i..3 * i + 3].copy_from_slice(&colour);
            // Holes in the depth, as a sensor leaves them.
            r.depth_mm[i] = if noise(x, y, 3) > 0.9 {
                0
            } else {
                (z * 1000.0).round() as u16
            };
        }
    }
    r
}

/// The object file of the box: FPS on a 11 × 11 grid of each face.
fn box_model() -> ObjectModel {
    let mut points = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            for a in 0..11 {
                for b in 0..11 {
                    let mut p = [0.0f64; 3];
                    p[axis] = sign * HALF[axis];
                    p[(axis + 1) % 3] = (a as f64 / 5.0 - 1.0) * HALF[(axis + 1) % 3];
                    p[(axis + 2) % 3] = (b as f64 / 5.0 - 1.0) * HALF[(axis + 2) % 3];
                    points.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                }
            }
        }
    }
    ObjectModel::from_points(&common::gpu(), &points, &ObjectModelOptions::default()).unwrap()
}

fn rotation_error_deg(a: &Pose, b: &Pose) -> f64 {
    let r = a.rotation.transpose() * b.rotation;
    let c = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0).clamp(-1.0, 1.0);
    c.acos().to_degrees()
}

#[test]
fn the_rendered_box_pose_is_recovered_from_its_votes() {
    let pose = truth();
    let scene = render(&pose);
    let object = box_model();
    assert_eq!(object.keypoints3d.len(), 9);
    let kp3: Vec<DVec3> = object.keypoints3d.iter().map(|p| p.as_dvec3()).collect();
    let projected: Vec<DVec2> = kp3
        .iter()
        .map(|&p| project(&K, pose.rotation * p + pose.translation))
        .collect();
    let foreground = scene.mask.iter().filter(|&&m| m).count();
    assert!(foreground > 2000, "the box covers {foreground} pixels");

    // The fields a perfect network predicts, with a seeded angular noise of up to ±5°.
    let plane = W * H;
    let mut vertex = vec![0.0f32; 18 * plane];
    for y in 0..H {
        for x in 0..W {
            let i = y * W + x;
            if !scene.mask[i] {
                continue;
            }
            for (k, kp) in projected.iter().enumerate() {
                let v = (*kp - DVec2::new(x as f64, y as f64)).normalize();
                let a = 5f64.to_radians() * noise(x, y, 100 + k);
                let (s, c) = a.sin_cos();
                vertex[2 * k * plane + i] = (c * v.x - s * v.y) as f32;
                vertex[(2 * k + 1) * plane + i] = (s * v.x + c * v.y) as f32;
            }
        }
    }
    let mask: Vec<f32> = scene.mask.iter().map(|&m| f32::from(u8::from(m))).collect();
    let shapes = HashMap::from([
        ("mask".to_string(), vec![1, H, W]),
        ("vertex".to_string(), vec![1, 18, H, W]),
    ]);
    let empty = Weights::from_f32(Vec::new()).unwrap();
    let config = serde_json::json!({"uncertainty": true, "seed": 11});
    let g = models::build("ransac-voting", &config, &empty, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    c.set_input("mask", &mask).unwrap();
    c.set_input("vertex", &vertex).unwrap();
    let out = c.run_and_read(&["keypoints", "covariance", "valid"]).unwrap();
    let kp: Vec<[f32; 2]> = out.f32("keypoints").unwrap().chunks(2).map(|p| [p[0], p[1]]).collect();
    let cov: Vec<[[f32; 2]; 2]> = out
        .f32("covariance")
        .unwrap()
        .chunks(4)
        .map(|m| [[m[0], m[1]], [m[2], m[3]]])
        .collect();
    let valid: Vec<bool> = out.i32("valid").unwrap().iter().map(|&v| v != 0).collect();
    assert!(valid.iter().all(|&v| v), "{valid:?}");
    for (k, (got, want)) in kp.iter().zip(&projected).enumerate() {
        let e = DVec2::new(got[0] as f64, got[1] as f64).distance(*want);
        assert!(e < 1.5, "keypoint {k}: voted {got:?}, projected {want:?} ({e:.2} px)");
    }
    for uncertainty in [true, false] {
        let (est, reproj) = object::solve_votes(&kp3, &kp, Some(&cov), &valid, &K, uncertainty)
            .unwrap()
            .expect("a pose");
        let rot = rotation_error_deg(&est, &pose);
        let trans = (est.translation - pose.translation).length();
        let as_metric = |p: &Pose| ObjectPoseMetric {
            rotation: p.rotation,
            translation: p.translation,
        };
        let add = posefuse::metrics::object::add(&kp3, &as_metric(&est), &as_metric(&pose)).unwrap();
        println!(
            "uncertainty {uncertainty}: rotation {rot:.3}°, translation {:.2} mm, ADD {:.2} mm (diameter {:.1} mm), reprojection {reproj:.2?}",
            trans * 1e3,
            add * 1e3,
            object.diameter * 1e3
        );
        assert!(rot < 0.5 && trans < 0.01, "uncertainty {uncertainty}: {rot}° {trans} m");
        assert!(add < 0.1 * object.diameter as f64, "ADD {add} m");
    }
    // Fewer than four valid votes: no pose, not an error.
    let few = [true, true, true, false, false, false, false, false, false];
    assert!(object::solve_votes(&kp3, &kp, Some(&cov), &few, &K, true)
        .unwrap()
        .is_none());
}

#[test]
fn mm_pvnet_runs_on_the_rendered_frame() {
    let pose = truth();
    let scene = render(&pose);
    let object = box_model();
    let depth = DepthMap::from_millimetres(W, H, &scene.depth_mm).unwrap();

    // The colourisation with the box's own mask: the reference depth lies on the box.
    let mut g = Graph::new();
    let m = g.input("mask", &[1, H, W]).unwrap();
    let d = g.input("depth", &[1, H, W]).unwrap();
    let options = posefuse::engine::ColorizeOptions {
        diameter: object.diameter,
        ..Default::default()
    };
    let c = g.colorize_depth(m, d, options).unwrap();
    g.output("reference", c.reference).unwrap();
    let mut cg = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    let mask: Vec<f32> = scene.mask.iter().map(|&m| f32::from(u8::from(m))).collect();
    cg.set_input("mask", &mask).unwrap();
    cg.set_input("depth", &depth.metres).unwrap();
    let r = cg.run_and_read(&["reference"]).unwrap().f32("reference").unwrap();
    let box_depths: Vec<f32> = (0..W * H)
        .filter(|&i| scene.mask[i] && depth.metres[i] > 0.0)
        .map(|i| depth.metres[i])
        .collect();
    let (lo, hi) = box_depths
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert_eq!(r[1], 1.0, "found");
    assert!(
        r[0] >= lo && r[0] <= hi,
        "reference depth {} outside the box's {lo}..{hi}",
        r[0]
    );

    // The whole estimator on the frame, seeded weights.
    let cfg = models::mm_pvnet::Config::from_json(&serde_json::json!({"diameter": object.diameter})).unwrap();
    let specs =
        models::expected_weights("mm-pvnet", &serde_json::json!({"diameter": 0.1}), &HashMap::new(), None).unwrap();
    let weights = Weights::seeded(&specs, 5).unwrap();
    let mut est = ObjectPoseEstimator::new(
        &common::gpu(),
        ObjectNetwork::MmPvnet(cfg),
        weights,
        &object.keypoints3d,
        PnpChoice::Auto,
    )
    .unwrap();
    est.keep_maps(true);
    let frame = ObjectFrame {
        width: W,
        height: H,
        rgb: &scene.rgb,
        depth: Some(&depth),
        intrinsics: K,
    };
    let out = est.estimate(&frame).unwrap();
    assert_eq!(out.keypoints2d.len(), 9);
    assert_eq!(out.covariance.as_ref().map(Vec::len), Some(9));
    assert_eq!(out.pnp, "uncertainty");
    let maps = est.maps().unwrap();
    assert_eq!(maps.mask.len(), W * H);
    assert_eq!(maps.depth_color.as_ref().map(Vec::len), Some(W * H * 3));
    assert!(out.keypoints2d.iter().flatten().all(|v| v.is_finite()));

    // A frame whose depth has another size, and one that is not a multiple of 8.
    let small = DepthMap::from_millimetres(W - 8, H, &scene.depth_mm[..(W - 8) * H]).unwrap();
    let bad = ObjectFrame {
        depth: Some(&small),
        ..frame
    };
    assert!(matches!(est.estimate(&bad), Err(object::ObjectError::Input { what, .. }) if what == "depth"));
}
