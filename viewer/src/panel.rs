//! The side panel's model sections: each run's state (a spinner while in flight), its wall
//! times, the engine profiler's per-stage GPU times, its memory reports, LIF-Net's modality
//! toggle, and the overlay toggles.

use std::time::Duration;

use eframe::egui::{self, Color32};
use posefuse::engine::{wgpu, MemoryReport};

use crate::runs::lifnet::{modality_name, PoseStatus, MODALITIES};
use crate::runs::{RunReport, Stages};
use crate::worker::Job;
use crate::Viewer;

const ERROR: Color32 = Color32::from_rgb(255, 90, 90);

fn running(ui: &mut egui::Ui, what: &str, elapsed: Duration) {
    ui.horizontal(|ui| {
        ui.spinner();
        ui.label(format!("{what}… {:.1} s", elapsed.as_secs_f32()));
    });
}

fn mib(b: u64) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

/// One memory report as the panel prints it.
pub fn memory_line(name: &str, r: &MemoryReport) -> String {
    format!(
        "{name}: {} nodes, {} dispatches, weights {:.2} MiB, intermediates {:.2} MiB peak ({} buffers, {:.2} MiB without reuse)",
        r.nodes,
        r.dispatches,
        mib(r.weight_bytes),
        mib(r.peak_intermediate_bytes),
        r.intermediate_buffers,
        mib(r.intermediate_bytes_without_reuse)
    )
}

fn timings_grid<'a>(ui: &mut egui::Ui, id: &str, rows: impl IntoIterator<Item = (&'a str, Duration)>) {
    egui::Grid::new(id).num_columns(2).show(ui, |ui| {
        for (stage, d) in rows {
            ui.label(stage);
            ui.label(format!("{:.1} ms", d.as_secs_f64() * 1e3));
            ui.end_row();
        }
    });
}

/// A finished run's wall times, GPU stages and memory.
pub fn report_ui(ui: &mut egui::Ui, id: &str, r: &RunReport) {
    timings_grid(ui, &format!("{id} wall"), r.wall.iter().map(|(s, d)| (s.as_str(), *d)));
    match &r.stages {
        Stages::Measured(stages) => {
            ui.label("GPU time per stage (profiler):");
            egui::Grid::new(format!("{id} stages")).num_columns(3).show(ui, |ui| {
                for (stage, micros, nodes) in stages {
                    ui.label(format!("stage {stage}"));
                    ui.label(format!("{:.2} ms", micros / 1e3));
                    ui.label(format!("{nodes} nodes"));
                    ui.end_row();
                }
            });
        }
        Stages::Unsupported => {
            ui.label("GPU time per stage: unavailable (this adapter has no timestamp queries)");
        }
        Stages::NotExposed => {
            ui.label("GPU time per stage: not exposed by this estimator (wall times above)");
        }
        Stages::Failed(e) => {
            ui.colored_label(ERROR, format!("GPU time per stage: {e}"));
        }
    }
    if !r.memory.is_empty() {
        ui.strong("engine memory");
        for (name, m) in &r.memory {
            ui.label(memory_line(name, m));
        }
    }
}

/// The whole model part of the side panel.
pub fn info_ui(v: &mut Viewer, ui: &mut egui::Ui) {
    ui.heading("posefuse");
    let a = v.gpu().adapter();
    ui.label(format!("adapter: {}", a.name));
    ui.label(format!("{} · {}", a.backend, a.device_type));
    if !a.driver.is_empty() {
        ui.label(format!("driver: {}", a.driver));
    }
    let timestamps = v.gpu().device().features().contains(wgpu::Features::TIMESTAMP_QUERY);
    ui.label(if timestamps {
        "GPU timestamps: yes (per-stage times)"
    } else {
        "GPU timestamps: unsupported (no per-stage times)"
    });
    ui.separator();
    blazepose_ui(v, ui);
    lifnet_ui(v, ui);
    rgbd_ui(v, ui);
    object_ui(v, ui);
    ui.separator();
    ui.strong("overlays");
    v.toggles.ui(ui);
}

/// A worker job's section: its title, a spinner while it runs, its error, or `done` of its
/// result.
fn job_section<T>(ui: &mut egui::Ui, title: &str, job: &mut Job<T>, done: impl FnOnce(&mut egui::Ui, &T)) {
    ui.strong(title);
    let elapsed = job.elapsed();
    match job.poll() {
        None => running(ui, "running", elapsed),
        Some(Err(e)) => {
            ui.colored_label(ERROR, e.as_str());
        }
        Some(Ok(r)) => done(ui, r),
    }
    ui.separator();
}

fn blazepose_ui(v: &mut Viewer, ui: &mut egui::Ui) {
    let Some(job) = &mut v.job else { return };
    job_section(ui, "BlazePose", job, |ui, o| {
        match &o.estimate.pose {
            Some(p) => ui.label(format!("person found, presence {:.2}", p.presence)),
            None => ui.label(format!("no person ({} detections)", o.estimate.detections.len())),
        };
        timings_grid(ui, "timings", o.timings.iter().map(|(s, d)| (*s, *d)));
        if let Some(m) = &o.memory {
            ui.separator();
            ui.strong("engine memory");
            for (name, r) in ["detector", "landmarks"].iter().zip(m) {
                ui.label(memory_line(name, r));
            }
        }
    });
}

fn lifnet_ui(v: &mut Viewer, ui: &mut egui::Ui) {
    let Some(l) = v.lifnet() else { return };
    ui.strong("LIF-Net");
    let active = l.active();
    let mut chosen = None;
    ui.horizontal(|ui| {
        ui.label("modality:");
        for m in MODALITIES {
            let enabled = l.available(m);
            let r = ui.add_enabled(enabled, egui::Button::selectable(m == active, modality_name(m)));
            if r.clicked() {
                chosen = Some(m);
            }
        }
    });
    match l.status() {
        PoseStatus::Running(what, t) => running(ui, &format!("{} {what}", modality_name(active)), t),
        PoseStatus::Done(Err(e)) => {
            ui.colored_label(ERROR, e.as_str());
        }
        PoseStatus::Done(Ok(r)) => {
            let b = &r.estimate.body;
            ui.label(format!(
                "{}: {} joints, {} vertices{}",
                modality_name(active),
                b.joints.len(),
                b.vertices.len(),
                b.camera_translation
                    .map(|t| format!(", at ({:.2}, {:.2}, {:.2}) m", t.x, t.y, t.z))
                    .unwrap_or_default()
            ));
            report_ui(ui, "lifnet", &r.report);
        }
    }
    if let Some(m) = chosen {
        v.select_modality(m);
    }
    ui.separator();
}

fn rgbd_ui(v: &mut Viewer, ui: &mut egui::Ui) {
    let Some(job) = &mut v.rgbd else { return };
    job_section(ui, "VoxelPoseNet-SE", job, |ui, r| {
        let found = r.people.iter().filter(|p| p.found).count();
        ui.label(format!("{found} of {} people found", r.people.len()));
        report_ui(ui, "rgbd", &r.report);
    });
}

fn object_ui(v: &mut Viewer, ui: &mut egui::Ui) {
    let Some(job) = &mut v.object else { return };
    job_section(ui, "object pose", job, |ui, r| {
        let valid = r.pose.valid.iter().filter(|&&v| v).count();
        match r.pose.translation {
            Some(t) if r.pose.found => ui.label(format!(
                "object found at ({:.3}, {:.3}, {:.3}) ({} PnP)",
                t.x, t.y, t.z, r.pose.pnp
            )),
            _ => ui.label("no object found"),
        };
        ui.label(format!(
            "{valid} of {} keypoints voted, inliers {:?}",
            r.pose.valid.len(),
            r.pose.inlier_counts
        ));
        report_ui(ui, "object", &r.report);
    });
}

/// The finished runs in a few lines (the screenshot mode's report).
pub fn summary(v: &mut Viewer) -> String {
    let mut out = String::new();
    if let Some(l) = v.lifnet() {
        let m = l.active();
        if let Some(Ok(r)) = l.result(m) {
            let b = &r.estimate.body;
            out += &format!(
                "lifnet {}: {} joints, {} vertices, submit to ready {:.1} ms\n",
                modality_name(m),
                b.joints.len(),
                b.vertices.len(),
                r.report.wall.last().map_or(0.0, |(_, d)| d.as_secs_f64() * 1e3)
            );
        }
    }
    if let Some(Ok(r)) = v.rgbd_result() {
        let found = r.people.iter().filter(|p| p.found).count();
        out += &format!("voxelposenet: {found} of {} people found\n", r.people.len());
    }
    if let Some(Ok(r)) = v.object_result() {
        out += &format!("object found: {}\n", r.pose.found);
    }
    out
}
