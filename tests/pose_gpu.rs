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
    // The typed body: in the frame's camera, the joints projected into the frame.
    let body = &pose.body;
    let t = body
        .camera_translation
        .expect("the image places the body in the camera");
    assert!(body.in_camera && t.z > 0.0, "{t}");
    assert_eq!(
        (body.vertices.len(), body.joints.len(), body.keypoints_coco17.len()),
        (6890, 45, 17)
    );
    let f = pose.focal_length.unwrap();
    assert_eq!(f, 5000.0 / 256.0 * w.max(h) as f64);
    assert_eq!(body.keypoints2d.len(), 45);
    for (p, px) in body.joints.iter().zip(&body.keypoints2d) {
        let want = [
            f * p.x as f64 / p.z as f64 + w as f64 / 2.0,
            f * p.y as f64 / p.z as f64 + h as f64 / 2.0,
        ];
        assert!(
            (px.x as f64 - want[0]).abs() < 1e-3 && (px.y as f64 - want[1]).abs() < 1e-3,
            "{px} vs {want:?}"
        );
    }
    // Rotations: orthonormal with determinant 1 (the head's 6-D → Gram–Schmidt).
    for m in std::iter::once(&body.global_orient).chain(&body.body_pose) {
        assert!((m.determinant() - 1.0).abs() < 1e-4, "{m}");
        assert!(
            (*m * m.transpose()).abs_diff_eq(posefuse::glam::Mat3::IDENTITY, 1e-4),
            "{m}"
        );
    }
    assert_eq!(
        (body.body_pose.len(), body.betas.len(), pose.pred_pose_6d.len()),
        (23, 10, 24 * 6)
    );
    let mesh = est.mesh_buffers().expect("an SMPL model file is among the weights");
    let on_gpu = read(
        &gpu,
        mesh.vertices.buffer(),
        mesh.vertices.offset(),
        mesh.vertices.size(),
    );
    // The buffer holds SMPL's frame; the host body is the same f32s moved by the translation.
    let moved: Vec<_> = bytemuck::cast_slice::<u8, [f32; 3]>(&on_gpu)
        .iter()
        .map(|p| posefuse::glam::Vec3::new(p[0] + t.x, p[1] + t.y, p[2] + t.z))
        .collect();
    assert_eq!(&moved, &body.vertices, "vertex buffer ≠ host estimate");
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

/// `submit` (the crop kept on the GPU, polled with `try_take`) gives exactly what the
/// blocking `estimate` gives, and the model refuses another run while one is pending.
#[test]
fn submit_and_poll_equals_estimate() {
    let fx = common::fixture("lifnet_pose.safetensors");
    let [h, w]: [usize; 2] = serde_json::from_str(&fx.metadata()["frame"]).unwrap();
    let b: Vec<f64> = serde_json::from_str(&fx.metadata()["bbox"]).unwrap();
    let bbox = [b[0], b[1], b[2], b[3]];
    let frame = Frame::from_rgb8(w, h, &common::synthetic_frame(h, w)).unwrap();
    let (mut est, _) = estimator(None).unwrap();
    let blocking = est.estimate(Some((&frame, bbox)), None).unwrap();
    let mut pending = est.submit(Some((&frame, bbox)), None).unwrap();
    assert!(matches!(
        est.submit(Some((&frame, bbox)), None),
        Err(PoseError::Executor(posefuse::engine::ExecError::Busy))
    ));
    let start = std::time::Instant::now();
    let polled = loop {
        match pending.try_take() {
            Ok(r) => break r.unwrap(),
            Err(p) => pending = p,
        }
        assert!(start.elapsed().as_secs() < 600, "the run did not finish");
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    assert_eq!(polled, blocking);
    // The same again through wait, and a refused input leaves the model usable.
    assert!(est.submit(Some((&frame, [-50.0, -50.0, -10.0, -10.0])), None).is_err());
    assert_eq!(
        est.submit(Some((&frame, bbox)), None).unwrap().wait().unwrap(),
        blocking
    );
}
