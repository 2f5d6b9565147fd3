//! Shared by the 3-D scene tests and the 3-D view's frame-time bench: the render state the
//! viewer's tests use, a harness drawing one [`View3d`], pixel classes of the view's colours
//! and a LIF-Net + synthetic SMPL body run on the renderer's device.
#![allow(dead_code)]

use std::collections::HashMap;

use eframe::egui::Vec2;
use eframe::egui_wgpu;
use egui_kittest::{Harness, SnapshotOptions};
use posefuse::engine::{weights::seeded_tensor, Gpu, Weights};
use posefuse::pose::{Frame, PoseEstimate, PoseEstimator};
use posefuse_viewer::view3d::View3d;

/// A render state like the app's (the viewer's device descriptor), on the adapter egui_kittest
/// prefers (a CPU one where there is one).
pub fn render_state() -> egui_wgpu::RenderState {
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

/// Rasteriser noise: small colour differences on edges; a few hundred pixels may differ.
pub fn snapshot_options() -> SnapshotOptions {
    SnapshotOptions::new().threshold(1.0).max_failed_pixels(300)
}

/// A harness of `size` points drawing `view` (installed on `rs`) over the whole of it.
pub fn harness<'a>(rs: egui_wgpu::RenderState, size: Vec2, view: View3d) -> Harness<'a, View3d> {
    Harness::builder()
        .with_size(size)
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(
            move |ui, view: &mut View3d| {
                view.show(ui, size);
            },
            view,
        )
}

/// The mesh's shaded skin colour `(0.92, 0.72, 0.58) · shade`: blue present, and red and green
/// in the base colour's ratios to it (which the jet ramp's colours and the lines never have).
pub fn is_mesh(p: &image::Rgba<u8>) -> bool {
    let [r, g, b, _] = p.0.map(f32::from);
    b > 25.0 && (1.4..1.8).contains(&(r / b)) && (1.1..1.4).contains(&(g / b))
}

/// Pixels of `img` that `class` accepts.
pub fn count(img: &image::RgbaImage, class: impl Fn(&image::Rgba<u8>) -> bool) -> usize {
    img.pixels().filter(|p| class(p)).count()
}

/// The reduced LIF-Net of the repository's `tests/fixtures/lifnet_pose.safetensors` (a
/// one-block ViT of width 64), image-only, with its seeded weights (the fixture's `seed`, its
/// `init_cam_offset` on the camera head) and a synthetic 6890-vertex SMPL model (its
/// `smpl_seed`) merged in, compiled on `gpu`; and SMPL's parents.
pub fn body_estimator(gpu: &Gpu) -> (PoseEstimator, Vec<i32>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/lifnet_pose.safetensors");
    let fx = Weights::open(&path).expect("tests/fixtures/lifnet_pose.safetensors");
    let meta = fx.metadata();
    let mut config: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    config["fusion"]["modality"] = "image".into();
    let shapes = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let specs = posefuse::models::expected_weights("lifnet", &config, &shapes, None).unwrap();
    let seed: u64 = meta["seed"].parse().unwrap();
    let offset: Vec<f32> = serde_json::from_str(&meta["init_cam_offset"]).unwrap();
    let mut floats: Vec<_> = specs
        .iter()
        .map(|(k, s)| {
            let mut v = seeded_tensor(k, s, seed);
            if k.ends_with("init_cam") {
                // Keeps the camera's depth finite and positive, as the fixture does.
                v.iter_mut().zip(&offset).for_each(|(x, o)| *x += o);
            }
            (k.clone(), s.clone(), v)
        })
        .collect();
    let smpl = posefuse::models::smpl::synthetic_model(6890, meta["smpl_seed"].parse().unwrap(), 10, 0).unwrap();
    for k in ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"] {
        let (s, d) = smpl.f32(k).unwrap();
        floats.push((k.to_string(), s, d));
    }
    let (ps, parents) = smpl.i32("parents").unwrap();
    let (fs, faces) = smpl.i32("faces").unwrap();
    let ints = vec![
        ("parents".to_string(), ps, parents.clone()),
        ("faces".to_string(), fs, faces),
    ];
    let weights = Weights::from_f32_i32(floats, ints).unwrap();
    let config = posefuse::models::lifnet::Config::from_json(&config).unwrap();
    (PoseEstimator::new(gpu, &config, &weights, 512).unwrap(), parents)
}

/// One estimate on a 320 × 240 pattern frame (`variant` picks one) with a person box in it.
pub fn estimate(est: &mut PoseEstimator, variant: usize) -> PoseEstimate {
    let (w, h) = (320, 240);
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|i| ((i * (7 + 4 * variant) + 53 * variant) % 251) as u8)
        .collect();
    let frame = Frame::from_rgb8(w, h, &rgb).unwrap();
    est.estimate(Some((&frame, [100.0, 30.0, 190.0, 220.0])), None).unwrap()
}

/// Camera-frame points turned into the 3-D view's z-up world: (x, z, −y).
pub fn z_up(p: posefuse::glam::Vec3) -> [f32; 3] {
    [p.x, p.z, -p.y]
}
