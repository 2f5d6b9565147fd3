//! The viewer's panels and its [`eframe::App`].
//!
//! - Left side panel: the adapter, BlazePose's state and per-stage timings, the engine's memory
//!   reports, the frame time.
//! - Central panel: the frame with BlazePose's 2-D overlay (drawn with egui painter shapes over
//!   the image texture), the depth as a jet colour map, and the 3-D view.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use eframe::egui::{self, Color32, Pos2, Rect, Stroke, StrokeKind, Vec2};
use eframe::egui_wgpu;
use posefuse::engine::Gpu;
use posefuse::keypoints::{KeypointEstimate, LandmarkModel};
use posefuse::models::blazepose::landmarks::{BODY_LANDMARKS, CONNECTIONS};

use crate::cloud::{DepthCloud, Intrinsics};
use crate::scene::{Depth, Image};
use crate::view3d::View3d;
use crate::worker::{Job, Outcome};

/// What the viewer shows.
#[derive(Clone, Debug, Default)]
pub struct ViewerOptions {
    /// The frame.
    pub image: Option<Image>,
    /// A depth map (shown as a colour map).
    pub depth: Option<Depth>,
    /// A point cloud (shown in the 3-D view).
    pub points: Vec<[f32; 3]>,
    /// Run BlazePose on the frame, with the models in this directory.
    pub keypoints: Option<PathBuf>,
    /// Back-project the depth into the 3-D view with these intrinsics (`None`:
    /// [`Intrinsics::guess`]).
    pub intrinsics: Option<Intrinsics>,
}

/// A texture and its size in pixels.
struct Picture {
    texture: egui::TextureHandle,
    size: Vec2,
}

impl Picture {
    fn new(ctx: &egui::Context, name: &str, w: usize, h: usize, rgb: &[u8]) -> Picture {
        let image = egui::ColorImage::from_rgb([w, h], rgb);
        Picture {
            texture: ctx.load_texture(name, image, egui::TextureOptions::LINEAR),
            size: Vec2::new(w as f32, h as f32),
        }
    }

    /// Draws the picture scaled to fit `max` (keeping its aspect); the rect it took.
    fn show(&self, ui: &mut egui::Ui, max: Vec2) -> Rect {
        let scale = (max.x / self.size.x).min(max.y / self.size.y).max(0.01);
        let (rect, _) = ui.allocate_exact_size(self.size * scale, egui::Sense::hover());
        let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
        ui.painter().image(self.texture.id(), rect, uv, Color32::WHITE);
        rect
    }
}

/// The landmark colour for a visibility: red (0) to green (1), as `posefuse keypoints` draws.
pub fn visibility_colour(v: f32) -> Color32 {
    let v = if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
    Color32::from_rgb(((1.0 - v) * 255.0) as u8, (v * 255.0) as u8, 0)
}

/// Draws BlazePose's estimate over a frame of `frame_size` pixels shown in `rect`: each
/// detection's box (blue), the person box from the landmarks (cyan), the ROI (yellow), the
/// skeleton (white) and the joints coloured by visibility.
pub fn draw_keypoints(painter: &egui::Painter, rect: Rect, frame_size: [usize; 2], est: &KeypointEstimate) {
    let (w, h) = (frame_size[0] as f32, frame_size[1] as f32);
    let s = rect.width() / w;
    let to_screen = |x: f32, y: f32| rect.min + Vec2::new(x * s, y * s);
    for d in &est.detections {
        let r = Rect::from_min_max(
            to_screen(d.xmin * w, d.ymin * h),
            to_screen((d.xmin + d.width) * w, (d.ymin + d.height) * h),
        );
        painter.rect_stroke(
            r,
            0.0,
            Stroke::new(1.5, Color32::from_rgb(0, 128, 255)),
            StrokeKind::Middle,
        );
    }
    let Some(p) = &est.pose else { return };
    let b = p.body_box();
    let body = Rect::from_min_max(to_screen(b[0] as f32, b[1] as f32), to_screen(b[2] as f32, b[3] as f32));
    painter.rect_stroke(
        body,
        0.0,
        Stroke::new(1.5, Color32::from_rgb(0, 230, 230)),
        StrokeKind::Middle,
    );
    let (cx, cy) = (p.roi.x_center * w, p.roi.y_center * h);
    let (hw, hh) = (p.roi.width * w / 2.0, p.roi.height * h / 2.0);
    let (sn, cs) = p.roi.rotation.sin_cos();
    let corner = |u: f32, v: f32| to_screen(cx + u * cs - v * sn, cy + u * sn + v * cs);
    let corners = [corner(-hw, -hh), corner(hw, -hh), corner(hw, hh), corner(-hw, hh)];
    for i in 0..4 {
        painter.line_segment(
            [corners[i], corners[(i + 1) % 4]],
            Stroke::new(1.0, Color32::from_rgb(255, 220, 0)),
        );
    }
    let px: Vec<Pos2> = p.pixels().iter().map(|q| to_screen(q.x, q.y)).collect();
    for [a, b] in CONNECTIONS {
        painter.line_segment([px[a], px[b]], Stroke::new(2.0, Color32::WHITE));
    }
    for (i, q) in px.iter().enumerate().take(BODY_LANDMARKS) {
        painter.circle_filled(*q, 3.5, visibility_colour(p.landmarks[i].visibility));
    }
}

/// The viewer: its pictures, the 3-D view, the BlazePose job and the shared engine device.
pub struct Viewer {
    gpu: Gpu,
    render_state: egui_wgpu::RenderState,
    image: Option<(Image, Picture)>,
    depth: Option<(Depth, Picture)>,
    view3d: View3d,
    cloud: Option<Result<DepthCloud, String>>,
    job: Option<Job>,
    frames: u64,
    last_frame: Option<Instant>,
    frame_time: Duration,
}

impl Viewer {
    /// The viewer on the renderer's device: textures for the frame and the depth map, the 3-D
    /// view's pipelines and points, and (with `options.keypoints`) BlazePose started on the
    /// worker thread.
    pub fn new(ctx: &egui::Context, render_state: &egui_wgpu::RenderState, options: ViewerOptions) -> Viewer {
        let gpu = crate::engine_gpu(render_state);
        let image = options.image.map(|img| {
            let pic = Picture::new(ctx, "frame", img.width, img.height, &img.rgb);
            (img, pic)
        });
        let depth = options.depth.map(|d| {
            let pic = Picture::new(ctx, "depth", d.width, d.height, &d.colourise());
            (d, pic)
        });
        let mut view3d = View3d::install(render_state, &options.points);
        let cloud = depth.as_ref().map(|(d, _)| {
            let k = options
                .intrinsics
                .unwrap_or_else(|| Intrinsics::guess(d.width, d.height));
            let cloud = DepthCloud::new(&gpu, d, k).map_err(|e| e.to_string())?;
            let points = cloud.points().map_err(|e| e.to_string())?;
            let (lo, hi) = d.range().unwrap_or((0.0, 1.0));
            let half = |extent: f32, c: f32, f: f32| (extent - c).abs().max(c.abs()) / f * hi;
            let (hx, hz) = (half(d.width as f32, k.cx, k.fx), half(d.height as f32, k.cy, k.fy));
            let bounds = [glam::Vec3::new(-hx, lo, -hz), glam::Vec3::new(hx, hi, hz)];
            view3d.set_engine_points(render_state, &points, bounds);
            Ok(cloud)
        });
        let job = match (&image, options.keypoints) {
            (Some((img, _)), Some(dir)) => {
                let ctx = ctx.clone();
                Some(Job::spawn(&gpu, dir, LandmarkModel::Lite, img.frame(), move || {
                    ctx.request_repaint()
                }))
            }
            _ => None,
        };
        Viewer {
            gpu,
            render_state: render_state.clone(),
            image,
            depth,
            view3d,
            cloud,
            job,
            frames: 0,
            last_frame: None,
            frame_time: Duration::ZERO,
        }
    }

    /// The engine's handle on the shared device.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// The renderer's state (its device is the engine's).
    pub fn render_state(&self) -> &egui_wgpu::RenderState {
        &self.render_state
    }

    /// Blocks until BlazePose (if started) has finished, at most `timeout`; its result.
    pub fn wait_for_keypoints(&mut self, timeout: Duration) -> Option<Result<Outcome, String>> {
        self.job.as_mut()?.wait(timeout).cloned()
    }

    /// BlazePose's result once it is there (never blocks).
    pub fn keypoints(&mut self) -> Option<Result<Outcome, String>> {
        self.job.as_mut()?.poll().cloned()
    }

    /// The depth's back-projected cloud on the GPU (the engine's output the 3-D view draws), or
    /// why it could not be made; `None` without a depth map.
    pub fn depth_cloud(&self) -> Option<Result<&DepthCloud, &str>> {
        self.cloud.as_ref().map(|r| r.as_ref().map_err(String::as_str))
    }

    /// Whether BlazePose was started.
    pub fn has_keypoint_job(&self) -> bool {
        self.job.is_some()
    }

    /// Frames drawn so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The last frame-to-frame time.
    pub fn frame_time(&self) -> Duration {
        self.frame_time
    }

    /// Points in the 3-D view.
    pub fn point_count(&self) -> u32 {
        self.view3d.point_count()
    }

    /// The side panel's contents: adapter, BlazePose timings, memory, frame time.
    pub fn info_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("posefuse");
        let a = self.gpu.adapter();
        ui.label(format!("adapter: {}", a.name));
        ui.label(format!("{} · {}", a.backend, a.device_type));
        if !a.driver.is_empty() {
            ui.label(format!("driver: {}", a.driver));
        }
        ui.separator();
        ui.strong("BlazePose");
        match &mut self.job {
            None => {
                ui.label("not run");
            }
            Some(job) => {
                let elapsed = job.elapsed();
                match job.poll() {
                    None => {
                        ui.horizontal(|ui| {
                            ui.spinner();
                            ui.label(format!("running… {:.1} s", elapsed.as_secs_f32()));
                        });
                    }
                    Some(Err(e)) => {
                        ui.colored_label(Color32::from_rgb(255, 90, 90), e.as_str());
                    }
                    Some(Ok(o)) => {
                        match &o.estimate.pose {
                            Some(p) => ui.label(format!("person found, presence {:.2}", p.presence)),
                            None => ui.label(format!("no person ({} detections)", o.estimate.detections.len())),
                        };
                        egui::Grid::new("timings").num_columns(2).show(ui, |ui| {
                            for (stage, d) in &o.timings {
                                ui.label(*stage);
                                ui.label(format!("{:.1} ms", d.as_secs_f64() * 1e3));
                                ui.end_row();
                            }
                        });
                        if let Some(m) = &o.memory {
                            ui.separator();
                            ui.strong("engine memory");
                            for (name, r) in ["detector", "landmarks"].iter().zip(m) {
                                let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
                                ui.label(format!(
                                    "{name}: {} nodes, {} dispatches, weights {:.2} MiB, intermediates {:.2} MiB peak ({} buffers, {:.2} MiB without reuse)",
                                    r.nodes,
                                    r.dispatches,
                                    mib(r.weight_bytes),
                                    mib(r.peak_intermediate_bytes),
                                    r.intermediate_buffers,
                                    mib(r.intermediate_bytes_without_reuse)
                                ));
                            }
                        }
                    }
                }
            }
        }
        ui.separator();
        ui.label(format!("3-D view: {} points", self.view3d.point_count()));
        match &self.cloud {
            Some(Ok(c)) => {
                ui.label(format!(
                    "depth cloud: {} points, drawn from the engine's buffer",
                    c.len()
                ));
            }
            Some(Err(e)) => {
                ui.colored_label(Color32::from_rgb(255, 90, 90), format!("depth cloud: {e}"));
            }
            None => {}
        }
        ui.label(format!("frame time: {:.1} ms", self.frame_time.as_secs_f64() * 1e3));
    }

    /// The frame with BlazePose's overlay, fitted in `max`.
    pub fn image_ui(&mut self, ui: &mut egui::Ui, max: Vec2) {
        let Some((img, pic)) = &self.image else {
            ui.label("no image");
            return;
        };
        let rect = pic.show(ui, max);
        if let Some(Ok(o)) = self.job.as_mut().and_then(|j| j.poll()) {
            // Clipped to the picture: the rotated ROI may reach past the frame.
            draw_keypoints(
                &ui.painter().with_clip_rect(rect),
                rect,
                [img.width, img.height],
                &o.estimate,
            );
        }
    }

    /// The depth as a jet colour map with its range, fitted in `max`.
    pub fn depth_ui(&mut self, ui: &mut egui::Ui, max: Vec2) {
        let Some((d, pic)) = &self.depth else {
            ui.label("no depth (--depth)");
            return;
        };
        ui.vertical(|ui| {
            pic.show(ui, max - Vec2::new(0.0, 20.0));
            match d.range() {
                Some((lo, hi)) => ui.label(format!("depth {lo:.2} m (blue) to {hi:.2} m (red); black: none")),
                None => ui.label("no valid depth"),
            };
        });
    }

    /// The 3-D view (its camera, point size, and what it draws from the engine's buffers).
    pub fn view3d_mut(&mut self) -> &mut View3d {
        &mut self.view3d
    }

    /// The 3-D view in `size`.
    pub fn view3d_ui(&mut self, ui: &mut egui::Ui, size: Vec2) {
        self.view3d.show(ui, size);
    }

    /// The whole window: the side panel and the central panel with the views.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let now = Instant::now();
        if let Some(last) = self.last_frame {
            self.frame_time = now - last;
        }
        self.last_frame = Some(now);
        self.frames += 1;
        egui::Panel::left("info").default_size(260.0).show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| self.info_ui(ui));
        });
        egui::CentralPanel::default().show(ui, |ui| {
            let avail = ui.available_size();
            let half = Vec2::new((avail.x - 8.0) / 2.0, (avail.y - 8.0) / 2.0);
            ui.horizontal(|ui| {
                self.image_ui(ui, half);
                self.depth_ui(ui, half);
            });
            let rest = ui.available_size();
            self.view3d_ui(ui, Vec2::new(rest.x, rest.y.max(100.0)));
        });
        if self.job.as_mut().is_some_and(|j| j.poll().is_none()) {
            // The spinner animates; the worker's repaint request shows the result.
            ui.ctx().request_repaint_after(Duration::from_millis(100));
        }
    }
}

impl eframe::App for Viewer {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        Viewer::ui(self, ui);
    }
}
