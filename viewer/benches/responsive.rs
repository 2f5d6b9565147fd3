//! The viewer's responsiveness while LIF-Net runs: a ViT-S LIF-Net (seeded weights, a
//! synthetic 6890-vertex SMPL body) on the viewer's own device, the whole window (side panel,
//! image with overlays, 3-D view) stepped headless with `egui_kittest`, one frame after the
//! other. Per phase it reports the UI's frame time (the CPU side: `Harness::step`, what "never
//! block the frame" is about) and the frame time with the frame rendered and read back
//! (`step` + `render`: the frame's GPU work queues behind the model's on the one queue), and
//! the run's own latency (submit to ready).
//!
//! Phases: compiling fusion (worker thread) and its first run; idle; fusion re-submitted
//! (compiled: the pure in-flight case), once stepping frames without rendering them (the UI
//! thread alone) and once rendering each; image compiled and run.
//!
//! `cargo bench -p posefuse-viewer --bench responsive` (lavapipe: under a minute).

use std::time::{Duration, Instant};

use eframe::egui::Vec2;
#[path = "../tests/common/mod.rs"]
mod common;

use common::{astronaut, render_state};
use egui_kittest::Harness;
use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::Weights;
use posefuse::models::{self, lifnet::Modality};
use posefuse_viewer::runs::lifnet::PoseSpec;
use posefuse_viewer::runs::ModelSpec;
use posefuse_viewer::{Viewer, ViewerOptions};

/// ViT-S LIF-Net (`{"vit": "small"}`), seeded, with a synthetic SMPL model file.
fn spec() -> PoseSpec {
    let config = serde_json::json!({"vit": "small"});
    let shapes = std::collections::HashMap::from([
        ("image".to_string(), vec![1, 3, 256, 192]),
        ("points".to_string(), vec![1, 512, 3]),
    ]);
    let specs = models::expected_weights("lifnet", &config, &shapes, None).unwrap();
    let mut floats: Vec<(String, Vec<usize>, Vec<f32>)> = specs
        .iter()
        .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, 5)))
        .collect();
    let smpl = models::smpl::synthetic_model(6890, 41, 10, 0).unwrap();
    for k in ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"] {
        let (s, d) = smpl.f32(k).unwrap();
        floats.push((k.to_string(), s, d));
    }
    let ints = ["parents", "faces"]
        .iter()
        .map(|k| {
            let (s, d) = smpl.i32(k).unwrap();
            (k.to_string(), s, d)
        })
        .collect();
    let points = seeded_tensor("points", &[2000, 3], 7)
        .chunks(3)
        .map(|c| [c[0] * 0.4, c[1] * 0.9, 4.0 + c[2] * 0.3])
        .collect();
    PoseSpec {
        config,
        modality: Modality::Fusion,
        weights: Weights::from_f32_i32(floats, ints).unwrap(),
        bbox: Some([60.0, 20.0, 200.0, 250.0]),
        detector: (Default::default(), posefuse::keypoints::LandmarkModel::Lite),
        points: Some(points),
        lidar: Default::default(),
        num_points: 512,
    }
}

/// Frame times of one phase.
#[derive(Default)]
struct Phase {
    ui: Vec<Duration>,
    rendered: Vec<Duration>,
}

fn stats(v: &[Duration]) -> String {
    let mut v: Vec<f64> = v.iter().map(|d| d.as_secs_f64() * 1e3).collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return "no frames".into();
    }
    format!(
        "median {:.1} ms, max {:.1} ms over {} frames",
        v[v.len() / 2],
        v[v.len() - 1],
        v.len()
    )
}

/// Steps frames (rendering each with `render`) while `running(viewer)` holds (at most
/// `limit`), then `tail` more; the frames while it held.
fn frames(
    h: &mut Harness<'_, Option<Viewer>>,
    limit: Duration,
    tail: usize,
    render: bool,
    running: impl Fn(&mut Viewer) -> bool,
) -> Phase {
    let mut p = Phase::default();
    let start = Instant::now();
    let mut after = 0;
    while after < tail && start.elapsed() < limit {
        let t = Instant::now();
        h.step();
        let ui = t.elapsed();
        if render {
            h.render().expect("render");
        }
        let rendered = t.elapsed();
        if running(h.state_mut().as_mut().unwrap()) {
            p.ui.push(ui);
            p.rendered.push(rendered);
        } else {
            after += 1;
        }
    }
    p
}

fn main() {
    // `cargo test --benches` runs every bench binary with `--bench` absent: skip the minutes.
    if !std::env::args().any(|a| a == "--bench") {
        println!("responsive: run with `cargo bench -p posefuse-viewer --bench responsive`");
        return;
    }
    let rs = render_state();
    let adapter = rs.adapter.get_info();
    let rs_app = rs.clone();
    let mut options = Some(ViewerOptions {
        image: Some(astronaut()),
        points: spec().points.unwrap(),
        model: Some(ModelSpec::Pose(Box::new(spec()))),
        ..Default::default()
    });
    let mut h = Harness::builder()
        .with_size(Vec2::new(1024.0, 720.0))
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(
            move |ui, state: &mut Option<Viewer>| {
                state
                    .get_or_insert_with(|| Viewer::new(ui.ctx(), &rs_app, options.take().expect("once")))
                    .ui(ui);
            },
            None,
        );
    println!("adapter: {} ({:?})", adapter.name, adapter.backend);
    let limit = Duration::from_secs(900);
    let busy = |m: Modality| move |v: &mut Viewer| v.lifnet().unwrap().is_running(m);
    let latency = |h: &mut Harness<'_, Option<Viewer>>, m: Modality| {
        let v = h.state_mut().as_mut().unwrap();
        match v.lifnet().unwrap().result(m) {
            Some(Ok(r)) => {
                let mut parts: Vec<String> = r
                    .report
                    .wall
                    .iter()
                    .map(|(s, d)| format!("{s} {:.0} ms", d.as_secs_f64() * 1e3))
                    .collect();
                for (name, mem) in &r.report.memory {
                    parts.push(format!("{name}: {} nodes, {} dispatches", mem.nodes, mem.dispatches));
                }
                parts.join(", ")
            }
            Some(Err(e)) => panic!("LIF-Net: {e}"),
            None => panic!("no result"),
        }
    };
    let t = Instant::now();
    let first = frames(&mut h, limit, 1, true, busy(Modality::Fusion));
    println!(
        "fusion, compile + first run ({:.1} s): UI {}; rendered {}",
        t.elapsed().as_secs_f64(),
        stats(&first.ui),
        stats(&first.rendered)
    );
    println!("fusion: {}", latency(&mut h, Modality::Fusion));
    let mut idle = Phase::default();
    for _ in 0..30 {
        let t = Instant::now();
        h.step();
        idle.ui.push(t.elapsed());
        h.render().expect("render");
        idle.rendered.push(t.elapsed());
    }
    println!("idle: UI {}; rendered {}", stats(&idle.ui), stats(&idle.rendered));
    let phases = [
        (
            Modality::Fusion,
            false,
            "fusion re-submitted (compiled), frames not rendered",
        ),
        (
            Modality::Fusion,
            true,
            "fusion re-submitted (compiled), frames rendered",
        ),
        (Modality::Image, true, "image, compile + run, frames rendered"),
    ];
    for (m, render, what) in phases {
        h.state_mut().as_mut().unwrap().select_modality(m);
        let t = Instant::now();
        let p = frames(&mut h, limit, 1, render, busy(m));
        println!(
            "{what} ({:.1} s): UI {}; rendered {}",
            t.elapsed().as_secs_f64(),
            stats(&p.ui),
            stats(&p.rendered)
        );
        println!(
            "{}: {}",
            posefuse_viewer::runs::lifnet::modality_name(m),
            latency(&mut h, m)
        );
    }
}
