//! Frame time of the viewer's 3-D view, headless on the test machine's adapter (lavapipe in
//! CI) with egui_kittest's render state and egui-wgpu's renderer, as the app draws it: one
//! egui pass with the view filling a 1024 × 720 window, tessellated, the callback's prepare
//! (the scene into its offscreen colour + depth target) and egui's pass (the blit), submitted,
//! then waited on (`device.poll`). No read-back: a frame's image stays on the GPU, as on screen.
//!
//! Scenes, all through one camera, after egui's frame alone (the baseline): the grid alone;
//! 100 k points (uploaded once); LIF-Net's skinned mesh (6890 vertices, 13 780 faces of a
//! synthetic SMPL model) drawn from the engine's output buffer, alone and with the 100 k
//! points; the same for a sphere of 6890 vertices with small faces (an engine tensor). Prints
//! the median and the 10th / 90th percentiles over `FRAMES` frames, taken in `ROUNDS` rounds
//! over the scenes, each after `WARMUP` frames, and the process's CPU time per frame (all
//! threads: on lavapipe that is the rendering's cost, whatever else loads the machine).
//!
//! `cargo bench -p posefuse-viewer --bench view3d` (`FRAMES=n` to change the count).

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::{Duration, Instant};

use eframe::egui;
use eframe::egui_wgpu::{self, wgpu};
use posefuse::glam::Vec3;
use posefuse_viewer::view3d::{OrbitCamera, View3d};

const WIDTH: u32 = 1024;
const HEIGHT: u32 = 720;
const WARMUP: usize = 5;
const ROUNDS: usize = 3;

/// One frame as the app renders it, waited on: the time from the UI pass to the GPU's end.
/// `view: None`: egui's frame alone, the same size, without the 3-D view (the baseline).
fn frame(
    rs: &egui_wgpu::RenderState,
    ctx: &egui::Context,
    mut view: Option<&mut View3d>,
    target: &wgpu::TextureView,
) -> Duration {
    let start = Instant::now();
    let size = egui::vec2(WIDTH as f32, HEIGHT as f32);
    let input = egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, size)),
        ..Default::default()
    };
    let output = ctx.run_ui(input, |ui| match view.as_deref_mut() {
        Some(view) => {
            view.show(ui, size);
        }
        None => {
            ui.painter()
                .rect_filled(ui.max_rect(), 0.0, egui::Color32::from_rgb(18, 18, 24));
        }
    });
    let screen = egui_wgpu::ScreenDescriptor {
        size_in_pixels: [WIDTH, HEIGHT],
        pixels_per_point: 1.0,
    };
    let jobs = ctx.tessellate(output.shapes, 1.0);
    let mut renderer = rs.renderer.write();
    for (id, deltas) in &output.textures_delta.set {
        for delta in deltas {
            renderer.update_texture(&rs.device, &rs.queue, *id, delta);
        }
    }
    let mut encoder = rs.device.create_command_encoder(&Default::default());
    let user = renderer.update_buffers(&rs.device, &rs.queue, &mut encoder, &jobs, &screen);
    {
        let mut pass = encoder
            .begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("bench egui pass"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: target,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                ..Default::default()
            })
            .forget_lifetime();
        renderer.render(&mut pass, &jobs, &screen);
    }
    rs.queue.submit(user.into_iter().chain([encoder.finish()]));
    rs.device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("the frame finishes");
    start.elapsed()
}

/// `n` points uniform in a ball of radius 1.5 m about `centre` (a fixed LCG: the same cloud
/// every run).
fn ball(n: usize, centre: Vec3) -> Vec<[f32; 3]> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let p = Vec3::new(next(), next(), next());
        if p.length_squared() <= 1.0 {
            out.push((centre + 1.5 * p).to_array());
        }
    }
    out
}

/// A sphere of radius 0.5 m, 65 rings × 106 segments = 6890 vertices, 13 568 faces: a mesh of
/// the body's size with small faces, as a real SMPL mesh has (the synthetic model's random
/// faces span the whole body, a fill-rate worst case). An engine tensor `(1, V, 3)` in a
/// `VERTEX` buffer, and its `INDEX` buffer.
fn sphere(device: &wgpu::Device) -> (posefuse::engine::Tensor, wgpu::Buffer, u32) {
    use wgpu::util::DeviceExt;
    let (rings, segments) = (65u32, 106u32);
    let mut v = Vec::new();
    for i in 0..rings {
        let theta = std::f32::consts::PI * (i as f32 + 0.5) / rings as f32;
        for j in 0..segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            v.push([
                0.5 * theta.sin() * phi.cos(),
                0.5 * theta.cos(),
                0.5 * theta.sin() * phi.sin(),
            ]);
        }
    }
    let mut f = Vec::new();
    for i in 0..rings - 1 {
        for j in 0..segments {
            let (a, b) = (i * segments + j, i * segments + (j + 1) % segments);
            let (c, d) = (a + segments, b + segments);
            f.extend_from_slice(&[a, b, c, b, d, c]);
        }
    }
    let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("bench sphere"),
        contents: bytemuck::cast_slice(&v),
        usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    });
    let tensor = posefuse::engine::Tensor::from_buffer(buffer, 0, &[1, v.len(), 3], posefuse::engine::DType::F32)
        .expect("a tensor over the buffer");
    let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("bench sphere faces"),
        contents: bytemuck::cast_slice(&f),
        usage: wgpu::BufferUsages::INDEX,
    });
    (tensor, indices, f.len() as u32)
}

/// CPU time of this process, all threads (lavapipe's rasteriser threads included), from
/// `/proc/self/stat` (utime + stime, in clock ticks of 10 ms); `None` off Linux. Unlike wall
/// time, it is not stretched by other processes competing for the cores.
fn cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) closed by ')'.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i].as_secs_f64() * 1e3
}

fn main() {
    let frames: usize = std::env::var("FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(30);
    let rs = support::render_state();
    let gpu = posefuse_viewer::engine_gpu(&rs);
    let (mut est, _) = support::body_estimator(&gpu);
    let pose = support::estimate(&mut est, 0);
    let t = pose.body.camera_translation.expect("the image places the body");
    let world: Vec<[f32; 3]> = pose.body.vertices.iter().map(|&p| support::z_up(p)).collect();
    let centre = Vec3::from_array(support::z_up(t));
    let mut camera = OrbitCamera::framing(&world);
    camera.target = centre;
    camera.distance = 5.0;
    let cloud = ball(100_000, centre);
    let mesh = est.mesh_buffers().expect("an SMPL model among the weights");
    let target = rs
        .device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("bench frame"),
            size: wgpu::Extent3d {
                width: WIDTH,
                height: HEIGHT,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: rs.target_format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&Default::default());
    let ctx = egui::Context::default();
    println!(
        "viewer 3-D view, {WIDTH} × {HEIGHT}, {} ({:?}), {frames} frames in {ROUNDS} rounds, {WARMUP} warm-up frames each",
        rs.adapter.get_info().name,
        rs.adapter.get_info().backend
    );
    println!("| scene | median ms | p10 ms | p90 ms | CPU ms / frame |");
    println!("|---|---:|---:|---:|---:|");
    // The frames' wall times and the CPU time they took.
    let times = |view: &mut Option<View3d>, frames: usize| -> (Vec<Duration>, Option<Duration>) {
        let downloads = gpu.downloads();
        for _ in 0..WARMUP {
            frame(&rs, &ctx, view.as_mut(), &target);
        }
        let cpu = cpu_time();
        let times = (0..frames).map(|_| frame(&rs, &ctx, view.as_mut(), &target)).collect();
        let cpu = cpu.zip(cpu_time()).map(|(a, b)| b - a);
        assert_eq!(gpu.downloads(), downloads, "no read-back on the frame path");
        (times, cpu)
    };
    let row = |name: &str, times: &[Duration], cpu: Option<Duration>| {
        let cpu = cpu.map_or("–".to_string(), |c| {
            format!("{:.1}", c.as_secs_f64() * 1e3 / times.len() as f64)
        });
        println!(
            "| {name} | {:.2} | {:.2} | {:.2} | {cpu} |",
            percentile(times, 0.5),
            percentile(times, 0.1),
            percentile(times, 0.9)
        );
    };
    let (sphere_vertices, sphere_faces, sphere_indices) = sphere(&rs.device);
    let sphere = posefuse::pose::MeshBuffers {
        vertices: sphere_vertices,
        indices: &sphere_faces,
        index_count: sphere_indices,
    };
    let scenes = [
        ("egui alone (no 3-D view)", false, None),
        ("grid only", false, None),
        ("100 k points", true, None),
        ("LIF-Net mesh, 6890 v / 13 780 random f", false, Some(&mesh)),
        ("LIF-Net mesh + 100 k points", true, Some(&mesh)),
        ("sphere mesh, 6890 v / 13 568 f", false, Some(&sphere)),
        ("sphere mesh + 100 k points", true, Some(&sphere)),
    ];
    // Rounds over the scenes, so that the load of other processes drifting during the run
    // spreads over all of them rather than landing on one.
    let mut pooled: Vec<(Vec<Duration>, Option<Duration>)> = vec![(Vec::new(), Some(Duration::ZERO)); scenes.len()];
    for _ in 0..ROUNDS {
        for (i, &(_, points, with_mesh)) in scenes.iter().enumerate() {
            // A fresh install per scene: the resources replace the last scene's.
            let mut view = (i > 0).then(|| View3d::install(&rs, if points { &cloud } else { &[] }));
            if let Some(view) = view.as_mut() {
                view.camera = camera;
                if let Some(mesh) = with_mesh {
                    view.set_engine_mesh(&rs, mesh, t).expect("the engine's mesh");
                }
            }
            let (t, cpu) = times(&mut view, frames.div_ceil(ROUNDS));
            pooled[i].0.extend(t);
            pooled[i].1 = pooled[i].1.zip(cpu).map(|(a, b)| a + b);
        }
    }
    for ((name, ..), (mut times, cpu)) in scenes.iter().zip(pooled) {
        times.sort();
        row(name, &times, cpu);
    }
}
