//! `PoseEstimator::mesh_buffers`: the body of the last estimate stays on the GPU for the
//! application's render pass (the vertex buffer holds exactly the host estimate's vertices, the
//! index buffer the model file's faces), and a model file whose faces point past its vertices
//! is refused.

mod common;

use std::collections::HashMap;

use posefuse::engine::{wgpu, Gpu, Weights};
use posefuse::models;
use posefuse::pose::{Frame, PoseError, PoseEstimator};

/// The reduced LIF-Net of tests/fixtures/lifnet_pose.safetensors, image-only, with a synthetic
/// SMPL model file (`faces` as given) merged in.
fn estimator(faces: Option<Vec<i32>>) -> Result<(PoseEstimator, Vec<i32>), PoseError> {
    let fx = common::fixture("lifnet_pose.safetensors");
    let meta = fx.metadata();
    let mut config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    config["fusion"]["modality"] = "image".into();
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let mut floats = common::seeded_head_weights(
        meta,
        &models::expected_weights("lifnet", &config, &shapes, None).unwrap(),
    );
    let smpl = models::smpl::synthetic_model(6890, meta["smpl_seed"].parse().unwrap(), 10, 0).unwrap();
    for k in ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"] {
        let (s, d) = smpl.f32(k).unwrap();
        floats.push((k.to_string(), s, d));
    }
    let (fs, model_faces) = smpl.i32("faces").unwrap();
    let faces = faces.unwrap_or(model_faces);
    let ints = vec![
        ("parents".to_string(), vec![24], smpl.i32("parents").unwrap().1),
        ("faces".to_string(), fs, faces.clone()),
    ];
    let weights = Weights::from_f32_i32(floats, ints).unwrap();
    let config = models::lifnet::Config::from_json(&config).unwrap();
    Ok((PoseEstimator::new(&common::gpu(), &config, &weights, 512)?, faces))
}

/// Bytes of `buffer[offset..offset + size]`, copied out through a staging buffer.
fn read(gpu: &Gpu, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Vec<u8> {
    let staging = gpu.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some("test readback"),
        size,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut enc = gpu.device().create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
    gpu.queue().submit([enc.finish()]);
    staging.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let bytes = staging.slice(..).get_mapped_range().unwrap().to_vec();
    bytes
}

#[test]
fn the_estimated_body_is_on_the_gpu_ready_to_draw() {
    let gpu = common::gpu();
    let fx = common::fixture("lifnet_pose.safetensors");
    let [h, w]: [usize; 2] = serde_json::from_str(&fx.metadata()["frame"]).unwrap();
    let bbox: Vec<f64> = serde_json::from_str(&fx.metadata()["bbox"]).unwrap();
    let frame = Frame::from_rgb8(w, h, &common::synthetic_frame(h, w)).unwrap();
    let (mut est, faces) = estimator(None).unwrap();
    let pose = est
        .estimate(Some((&frame, [bbox[0], bbox[1], bbox[2], bbox[3]])), None)
        .unwrap();
    // The typed body: the same numbers, in the frame's camera, as glam values.
    let body = pose.body(Some([w, h])).unwrap();
    let camera = |name: &str| -> Vec<posefuse::glam::Vec3> {
        pose.in_camera(name)
            .unwrap()
            .into_iter()
            .map(posefuse::glam::Vec3::from_array)
            .collect()
    };
    assert!(body.in_camera && body.camera_translation.is_some());
    assert_eq!(body.vertices, camera("vertices"));
    assert_eq!(body.joints, camera("joints"));
    assert_eq!(body.keypoints_coco17, camera("keypoints_coco17"));
    let px: Vec<_> = pose
        .joints_in_frame([w, h])
        .unwrap()
        .into_iter()
        .map(posefuse::glam::Vec2::from_array)
        .collect();
    assert_eq!((body.keypoints2d.len(), &body.keypoints2d), (45, &px));
    let g = pose.get("global_orient").unwrap();
    for r in 0..3 {
        assert_eq!(
            body.global_orient.row(r).to_array(),
            [g[3 * r], g[3 * r + 1], g[3 * r + 2]]
        );
    }
    assert_eq!((body.body_pose.len(), body.betas.len()), (23, 10));
    let host = pose.get("vertices").unwrap().to_vec();
    assert_eq!(host.len(), 6890 * 3);
    assert!(host.iter().any(|&v| v != 0.0));
    let mesh = est.mesh_buffers().expect("an SMPL model file is among the weights");
    let on_gpu = read(
        &gpu,
        mesh.vertices.buffer(),
        mesh.vertices.offset(),
        mesh.vertices.size(),
    );
    assert_eq!(
        bytemuck::cast_slice::<u8, f32>(&on_gpu),
        &host[..],
        "vertex buffer ≠ host estimate"
    );
    assert!(mesh.vertices.buffer().usage().contains(wgpu::BufferUsages::VERTEX));
    assert_eq!(mesh.index_count as usize, faces.len());
    let indices = read(&gpu, mesh.indices, 0, 4 * faces.len() as u64);
    let want: Vec<u32> = faces.iter().map(|&f| f as u32).collect();
    assert_eq!(bytemuck::cast_slice::<u8, u32>(&indices), &want[..]);
    assert!(mesh.indices.usage().contains(wgpu::BufferUsages::INDEX));
}

#[test]
fn faces_past_the_vertices_are_refused() {
    let mut faces = vec![0i32; 2 * 6890 * 3];
    faces[5] = 6890;
    match estimator(Some(faces)) {
        Err(PoseError::Input { what, found, .. }) => {
            assert_eq!(what, "model file faces");
            assert_eq!(found, "6890 at element 5");
        }
        other => panic!("{:?}", other.err()),
    }
}

/// The estimators take typed configs; one built or changed in Rust is validated by them.
#[test]
fn typed_configs_built_in_rust_are_validated() {
    let fx = common::fixture("lifnet_pose.safetensors");
    let json: serde_json::Value = serde_json::from_str(&fx.metadata()["config"]).unwrap();
    let mut cfg = models::lifnet::Config::from_json(&json).unwrap();
    cfg.pointnet2.bn_eps = -1.0;
    let empty = Weights::from_f32(vec![]).unwrap();
    match PoseEstimator::new(&common::gpu(), &cfg, &empty, 512) {
        Err(PoseError::Model(models::ModelError::Config { model, what, .. })) => {
            assert_eq!((model, what.as_str()), ("pointnet2", "bn_eps"))
        }
        other => panic!("{:?}", other.err()),
    }
    let mut vpn = models::voxelposenet::Config::from_json(&serde_json::json!({})).unwrap();
    vpn.grid_size = 12;
    match posefuse::rgbd::VoxelPoseEstimator::new(&common::gpu(), &vpn, empty) {
        Err(posefuse::rgbd::RgbdError::Model(models::ModelError::Config { what, .. })) => assert_eq!(what, "grid_size"),
        other => panic!("{:?}", other.err()),
    }
}
