//! VoxelPoseNet-SE's RGB-D pipeline (`posefuse::rgbd`) against tools/ref/gen_rgbd.py's NumPy
//! implementation of the five steps around the PyTorch network, on a synthetic frame of four
//! people (spheres at known joints): the root rule with its fallbacks (neck; right hip when
//! the neck is unsure; NaN counted as 0; nobody confident → not found), the depth search
//! around a hole, the occupancy grid and keypoint Gaussians of every found person, and the
//! decoded keypoints (both branches of the C3D ≥ C2D rule). Also the bad inputs.

mod common;

use std::collections::HashMap;

use posefuse::engine::{wgpu, CompileOptions, Weights};
use posefuse::models::{self, ModelError};
use posefuse::rgbd::{DepthMap, RgbdError, VoxelPoseEstimator};

fn estimator(fx: &Weights) -> VoxelPoseEstimator {
    estimator_with(fx, CompileOptions::default())
}

fn estimator_with(fx: &Weights, options: CompileOptions) -> VoxelPoseEstimator {
    let meta = fx.metadata();
    let config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let k = config["num_keypoints"].as_u64().unwrap() as usize;
    let s = config["grid_size"].as_u64().unwrap() as usize;
    let shapes = HashMap::from([("volume".to_string(), vec![1, 1 + k, s, s, s])]);
    let specs = models::expected_weights("voxelposenet-net", &config, &shapes, None).unwrap();
    let mut ours = specs.clone();
    let mut theirs: Vec<(String, Vec<usize>)> = serde_json::from_str(&meta["keys"]).unwrap();
    ours.sort();
    theirs.sort();
    assert_eq!(ours, theirs);
    let weights = Weights::seeded(&specs, meta["seed"].parse().unwrap()).unwrap();
    let config = posefuse::models::voxelposenet::Config::from_json(&config).unwrap();
    VoxelPoseEstimator::with_options(&common::gpu(), &config, weights, options).unwrap()
}

fn frame(fx: &Weights) -> (DepthMap, Vec<Vec<[f32; 3]>>, [f32; 4]) {
    let (ds, depth) = fx.f32("depth").unwrap();
    let (ks, kp) = fx.f32("keypoints2d").unwrap();
    let (_, intr) = fx.f32("intrinsics").unwrap();
    let people = kp
        .chunks(ks[1] * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    (
        DepthMap {
            width: ds[1],
            height: ds[0],
            metres: depth,
        },
        people,
        [intr[0], intr[1], intr[2], intr[3]],
    )
}

#[test]
fn pipeline_matches_the_numpy_reference() {
    let fx = common::fixture("rgbd.safetensors");
    let mut est = estimator(&fx);
    est.keep_volumes(true);
    let (depth, people, intrinsics) = frame(&fx);
    let out = est.estimate(&depth, &people, intrinsics).unwrap();
    let (_, found) = fx.f32("found").unwrap();
    let (_, roots) = fx.f32("roots").unwrap();
    let found_flags: Vec<bool> = out.iter().map(|p| p.found).collect();
    assert_eq!(found_flags, found.iter().map(|&f| f == 1.0).collect::<Vec<_>>());
    for (p, person) in out.iter().enumerate() {
        if let Some(r) = person.root {
            common::assert_close(&format!("root {p}"), &r, &roots[p * 5 + 1..p * 5 + 5], 1e-6);
        }
    }
    // The network inputs of the found people.
    let (vs, want) = fx.f32("volume").unwrap();
    let got = est.volumes().unwrap();
    assert_eq!(got.len(), want.len());
    let n = vs[2] * vs[3] * vs[4];
    let (mut occupied, mut mismatched) = (0, 0);
    let (mut maps_got, mut maps_want) = (Vec::new(), Vec::new());
    for (c, (g, w)) in got.chunks(n).zip(want.chunks(n)).enumerate() {
        if c % vs[1] == 0 {
            occupied += w.iter().filter(|&&v| v == 1.0).count();
            mismatched += g.iter().zip(w).filter(|(a, b)| a != b).count();
        } else {
            maps_got.extend_from_slice(g);
            maps_want.extend_from_slice(w);
        }
    }
    println!("occupancy: {occupied} voxels occupied, {mismatched} differ");
    assert!(occupied > 100, "the synthetic people occupy voxels");
    assert_eq!(mismatched, 0, "occupancy grids differ");
    // The reference stores the Gaussians as f16.
    common::assert_close("keypoint scoremaps", &maps_got, &maps_want, 1e-3);
    let (_, kp3d) = fx.f32("keypoints3d").unwrap();
    let (_, c3d) = fx.f32("confidence3d").unwrap();
    let got_kp: Vec<f32> = out
        .iter()
        .flat_map(|p| p.keypoints3d.iter().flatten().copied())
        .collect();
    let got_c: Vec<f32> = out.iter().flat_map(|p| p.confidence3d.iter().copied()).collect();
    let (max_abs, rel) = common::errors(&got_kp, &kp3d);
    println!("keypoints3d: max abs {max_abs:.3e} m, rel L2 {rel:.3e}");
    common::assert_close("keypoints3d", &got_kp, &kp3d, common::REL_L2_TOL);
    common::assert_close("confidence3d", &got_c, &c3d, common::REL_L2_TOL);
    // A second frame on the same graphs gives the same result.
    assert_eq!(est.estimate(&depth, &people, intrinsics).unwrap(), out);
    // On the GPU for a render pass: the same keypoints (zeros for the person not found) and
    // OpenPose's COCO-18 limbs per person as a line list.
    let gpu = common::gpu();
    let on_gpu = est.keypoint_buffers().expect("people were estimated");
    assert!(on_gpu.keypoints.buffer().usage().contains(wgpu::BufferUsages::VERTEX));
    assert_eq!(on_gpu.keypoints.download_blocking(&gpu).unwrap(), got_kp);
    let bones = on_gpu.bones.expect("K = 18 has the COCO-18 skeleton");
    assert!(bones.usage().contains(wgpu::BufferUsages::INDEX));
    let p = people.len() as u32;
    assert_eq!(on_gpu.index_count, p * 34);
    let indices = posefuse::engine::Tensor::from_buffer(
        bones.clone(),
        0,
        &[on_gpu.index_count as usize],
        posefuse::engine::DType::I32,
    )
    .unwrap()
    .download_i32_blocking(&gpu)
    .unwrap();
    let want: Vec<i32> = (0..p as i32)
        .flat_map(|q| {
            posefuse::rgbd::COCO18_BONES
                .iter()
                .flat_map(move |b| b.map(|j| q * 18 + j as i32))
        })
        .collect();
    assert_eq!(indices, want);
    // No people: nothing on the GPU to draw.
    assert!(est.estimate(&depth, &[], intrinsics).unwrap().is_empty());
    assert!(est.keypoint_buffers().is_none());
}

#[test]
fn bad_frames_give_clear_results_or_errors() {
    let fx = common::fixture("rgbd.safetensors");
    let mut est = estimator(&fx);
    let (depth, people, intrinsics) = frame(&fx);
    // No people: nothing to do.
    assert!(est.estimate(&depth, &[], intrinsics).unwrap().is_empty());
    // All-zero depth: nobody has a root depth.
    let zero = DepthMap {
        metres: vec![0.0; depth.metres.len()],
        ..depth.clone()
    };
    assert!(est
        .estimate(&zero, &people, intrinsics)
        .unwrap()
        .iter()
        .all(|p| !p.found));
    // Every keypoint far outside the image: no root pixel within the radius.
    let outside: Vec<Vec<[f32; 3]>> = people
        .iter()
        .map(|p| p.iter().map(|k| [k[0] + 1000.0, k[1], k[2]]).collect())
        .collect();
    assert!(est
        .estimate(&depth, &outside, intrinsics)
        .unwrap()
        .iter()
        .all(|p| !p.found));
    // Empty depth, a wrong keypoint count and bad intrinsics are errors.
    let empty = DepthMap {
        width: 0,
        height: 0,
        metres: vec![],
    };
    assert!(matches!(
        est.estimate(&empty, &people, intrinsics),
        Err(RgbdError::Input { .. })
    ));
    let short = vec![people[0][..5].to_vec()];
    let err = est.estimate(&depth, &short, intrinsics).unwrap_err();
    assert!(
        matches!(&err, RgbdError::Input { what, expected, found }
            if what == "keypoints of person 0" && expected == "18 keypoints (u, v, confidence)" && found == "5"),
        "{err}"
    );
    assert!(matches!(
        est.estimate(&depth, &people, [f32::NAN, 1.0, 0.0, 0.0]),
        Err(RgbdError::Model(ModelError::Input { name, .. })) if name == "intrinsics"
    ));
    assert!(matches!(
        DepthMap::from_millimetres(2, 2, &[1, 2, 3]),
        Err(RgbdError::Input { .. })
    ));
}

/// Compiled with the profiler, the estimate is the same and `timings` gives the roots graph's
/// nodes (`roots.` first) and then the keypoint network's; without it, none.
#[test]
fn profiled_estimates_report_both_graphs_timings() {
    let fx = common::fixture("rgbd.safetensors");
    let (depth, people, intrinsics) = frame(&fx);
    let mut plain = estimator(&fx);
    let want = plain.estimate(&depth, &people, intrinsics).unwrap();
    assert!(plain.timings().unwrap().is_none(), "not compiled with the profiler");
    let profile = CompileOptions {
        profile: true,
        ..Default::default()
    };
    let mut est = estimator_with(&fx, profile);
    assert!(est.timings().unwrap().is_none(), "before an estimate");
    let got = est.estimate(&depth, &people, intrinsics).unwrap();
    assert_eq!(got, want, "profiling changes nothing");
    if !common::gpu().supports_timestamps() {
        assert!(est.timings().unwrap().is_none());
        return;
    }
    let t = est.timings().unwrap().expect("timings of a profiled estimate");
    let roots = t.iter().take_while(|n| n.name.starts_with("roots.")).count();
    assert!(roots > 0 && roots < t.len(), "{roots} roots nodes of {}", t.len());
    assert!(t[roots..].iter().all(|n| !n.name.starts_with("roots.")));
    assert!(t.iter().all(|n| n.micros.is_finite() && n.micros >= 0.0));
}
