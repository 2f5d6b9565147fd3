//! The viewer's panels and its [`eframe::App`].
//!
//! - Left side panel ([`crate::panel`]): the adapter, each model's run state, wall times,
//!   per-stage GPU times and memory reports, LIF-Net's modality toggle, the overlay toggles,
//!   the frame time.
//! - Central panel: the frame with the models' 2-D overlays ([`crate::overlay`]), the depth as
//!   a jet colour map, and the 3-D view.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use eframe::egui::{self, Color32, Pos2, Rect, Vec2};
use eframe::egui_wgpu;
use posefuse::engine::Gpu;
use posefuse::glam::Vec3;
use posefuse::keypoints::LandmarkModel;
use posefuse::models::lifnet::Modality;
use posefuse::pose::MeshBuffers;
use posefuse::rgbd::DepthMap;

use crate::cloud::{DepthCloud, Intrinsics};
use crate::overlay::{self, Placement, Toggles};
use crate::runs::lifnet::LifnetRuns;
use crate::runs::object::ObjectResult;
use crate::runs::rgbd::RgbdResult;
use crate::runs::{ModelSpec, RunState};
use crate::scene::{Depth, Image};
use crate::view3d::View3d;
use crate::worker::{Job, Outcome};

pub use crate::overlay::{draw_keypoints, visibility_colour};

/// What the viewer shows.
#[derive(Clone, Default)]
pub struct ViewerOptions {
    /// The frame.
    pub image: Option<Image>,
    /// A depth map (shown as a colour map).
    pub depth: Option<Depth>,
    /// A point cloud (shown in the 3-D view).
    pub points: Vec<[f32; 3]>,
    /// Run BlazePose on the frame, with the models in this directory.
    pub keypoints: Option<PathBuf>,
    /// BlazePose's landmark model (`None`: lite).
    pub landmarks: Option<LandmarkModel>,
    /// Back-project the depth into the 3-D view with these intrinsics (`None`:
    /// [`Intrinsics::guess`]).
    pub intrinsics: Option<Intrinsics>,
    /// A model to run on the frame / depth / points (`pose`, `pose-rgbd`, `pose-object`).
    pub model: Option<ModelSpec>,
}

/// A texture and its size in pixels.
pub(crate) struct Picture {
    texture: egui::TextureHandle,
    size: Vec2,
}

impl Picture {
    fn new(ctx: &egui::Context, name: &str, image: egui::ColorImage, filter: egui::TextureOptions) -> Picture {
        let size = Vec2::new(image.size[0] as f32, image.size[1] as f32);
        Picture {
            texture: ctx.load_texture(name, image, filter),
            size,
        }
    }

    fn rgb(ctx: &egui::Context, name: &str, w: usize, h: usize, rgb: &[u8]) -> Picture {
        let image = egui::ColorImage::from_rgb([w, h], rgb);
        Picture::new(ctx, name, image, egui::TextureOptions::LINEAR)
    }

    /// A per-pixel overlay (mask, heat map): nearest filtering keeps each frame pixel's value
    /// crisp instead of blending it into its neighbours.
    fn overlay(ctx: &egui::Context, name: &str, image: egui::ColorImage) -> Picture {
        Picture::new(ctx, name, image, egui::TextureOptions::NEAREST)
    }

    /// Draws the picture scaled to fit `max` (keeping its aspect); the rect it took.
    fn show(&self, ui: &mut egui::Ui, max: Vec2) -> Rect {
        let scale = (max.x / self.size.x).min(max.y / self.size.y).max(0.01);
        let (rect, _) = ui.allocate_exact_size(self.size * scale, egui::Sense::hover());
        self.paint(ui.painter(), rect);
        rect
    }

    /// Draws the picture stretched over `rect` (an overlay texture over the frame).
    fn paint(&self, painter: &egui::Painter, rect: Rect) {
        let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
        painter.image(self.texture.id(), rect, uv, Color32::WHITE);
    }
}

/// The object run's mask and heat map as textures, made once when its result lands.
struct ObjectPictures {
    mask: Picture,
    heat: Picture,
}

/// The viewer: its pictures, the 3-D view, the model runs and the shared engine device.
pub struct Viewer {
    gpu: Gpu,
    render_state: egui_wgpu::RenderState,
    ctx: egui::Context,
    image: Option<(Image, Picture)>,
    depth: Option<(Depth, Picture)>,
    view3d: View3d,
    cloud: Option<Result<DepthCloud, String>>,
    pub(crate) job: Option<Job<Outcome>>,
    pub(crate) lifnet: Option<LifnetRuns>,
    pub(crate) rgbd: Option<Job<RgbdResult>>,
    pub(crate) object: Option<Job<ObjectResult>>,
    object_pictures: Option<ObjectPictures>,
    rgbd_drawn: bool,
    /// Which overlays are drawn.
    pub toggles: Toggles,
    frames: u64,
    last_frame: Option<Instant>,
    frame_time: Duration,
}

impl Viewer {
    /// The viewer on the renderer's device: textures for the frame and the depth map, the 3-D
    /// view's pipelines and points, BlazePose (with `options.keypoints`) and the model (with
    /// `options.model`) started without blocking.
    pub fn new(ctx: &egui::Context, render_state: &egui_wgpu::RenderState, options: ViewerOptions) -> Viewer {
        let gpu = crate::engine_gpu(render_state);
        let image = options.image.map(|img| {
            let pic = Picture::rgb(ctx, "frame", img.width, img.height, &img.rgb);
            (img, pic)
        });
        let depth = options.depth.map(|d| {
            let pic = Picture::rgb(ctx, "depth", d.width, d.height, &d.colourise());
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
        let repaint = {
            let ctx = ctx.clone();
            move || ctx.request_repaint()
        };
        let job = match (&image, options.keypoints) {
            (Some((img, _)), Some(dir)) => Some(Job::blazepose(
                &gpu,
                dir,
                options.landmarks.unwrap_or(LandmarkModel::Lite),
                img.frame(),
                repaint.clone(),
            )),
            _ => None,
        };
        let depth_map = || {
            depth.as_ref().map(|(d, _)| DepthMap {
                width: d.width,
                height: d.height,
                metres: d.metres.clone(),
            })
        };
        let (mut lifnet, mut rgbd, mut object) = (None, None, None);
        match options.model {
            None => {}
            Some(ModelSpec::Pose(spec)) => {
                lifnet = Some(LifnetRuns::new(
                    &gpu,
                    *spec,
                    image.as_ref().map(|(i, _)| i.frame()),
                    repaint,
                ));
            }
            Some(ModelSpec::Rgbd(spec)) => {
                rgbd = Some(match depth_map() {
                    Some(d) => {
                        crate::runs::rgbd::spawn(&gpu, *spec, d, image.as_ref().map(|(i, _)| i.frame()), repaint)
                    }
                    None => Job::finished("voxelposenet", Err("VoxelPoseNet-SE needs the depth".into())),
                });
            }
            Some(ModelSpec::Object(spec)) => {
                object = Some(match &image {
                    Some((i, _)) => crate::runs::object::spawn(
                        &gpu,
                        *spec,
                        (i.width, i.height, i.rgb.clone()),
                        depth_map(),
                        repaint,
                    ),
                    None => Job::finished("pvnet", Err("the object estimator needs the colour frame".into())),
                });
            }
        }
        Viewer {
            gpu,
            render_state: render_state.clone(),
            ctx: ctx.clone(),
            image,
            depth,
            view3d,
            cloud,
            job,
            lifnet,
            rgbd,
            object,
            object_pictures: None,
            rgbd_drawn: false,
            toggles: Toggles::default(),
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

    /// Advances the model runs without blocking: LIF-Net's submissions and polls, results that
    /// landed handed to the 3-D view and the overlay textures. Every panel calls it; returns
    /// whether anything is still in flight.
    pub fn tick(&mut self) -> bool {
        let mut busy = self.lifnet.as_mut().is_some_and(LifnetRuns::tick);
        // MERGE(view3d): hand the active modality's body to the 3-D view once it lands, e.g.
        // `if let Some((mesh, t)) = self.lifnet_mesh() { self.view3d.set_engine_mesh(&rs, &mesh, t) }`
        // (the mesh stays in the engine's buffers; `lifnet_mesh` gives them).
        if let Some(job) = &mut self.rgbd {
            match job.poll() {
                None => busy = true,
                Some(Ok(r)) if !self.rgbd_drawn => {
                    if let Some(buffers) = r.estimator.keypoint_buffers() {
                        self.view3d.set_engine_keypoints(&self.render_state, &buffers);
                    }
                    self.rgbd_drawn = true;
                }
                Some(_) => {}
            }
        }
        if let Some(job) = &mut self.object {
            match job.poll() {
                None => busy = true,
                Some(Ok(r)) if self.object_pictures.is_none() => {
                    let (w, h) = (
                        self.image.as_ref().map_or(0, |(i, _)| i.width),
                        self.image.as_ref().map_or(0, |(i, _)| i.height),
                    );
                    let k = r.pose.keypoints2d.len();
                    self.object_pictures = Some(ObjectPictures {
                        mask: Picture::overlay(&self.ctx, "object mask", overlay::mask_image(&r.maps.mask, w, h)),
                        heat: Picture::overlay(&self.ctx, "inlier heat", overlay::heat_image(&r.heat, k, w, h)),
                    });
                    // MERGE(view3d): the object's pose as a 3-D box and axes in the 3-D view
                    // (`object_pose()` gives the pose and the object file's corners).
                }
                Some(_) => {}
            }
        }
        busy |= self.job.as_mut().is_some_and(|j| j.poll().is_none());
        busy
    }

    /// Blocks until BlazePose (if started) has finished, at most `timeout`; its result.
    pub fn wait_for_keypoints(&mut self, timeout: Duration) -> Option<Result<Outcome, String>> {
        self.job.as_mut()?.wait(timeout).cloned()
    }

    /// Blocks (polling, at most `timeout`) until every model run has finished: for tests and
    /// the screenshot mode. The state afterwards.
    pub fn wait_for_models(&mut self, timeout: Duration) -> RunState {
        let start = Instant::now();
        while self.tick() && start.elapsed() < timeout {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.run_state()
    }

    /// BlazePose's result once it is there (never blocks).
    pub fn keypoints(&mut self) -> Option<Result<Outcome, String>> {
        self.job.as_mut()?.poll().cloned()
    }

    /// The state of all runs together: running while any is, failed if any failed, done when
    /// all are, idle when none was asked for.
    pub fn run_state(&mut self) -> RunState {
        let mut states = Vec::new();
        if let Some(j) = &mut self.job {
            states.push(RunState::of_job(j, "BlazePose"));
        }
        if let Some(l) = &mut self.lifnet {
            states.push(match l.status() {
                crate::runs::lifnet::PoseStatus::Running(what, t) => RunState::Running(format!("LIF-Net {what}"), t),
                crate::runs::lifnet::PoseStatus::Done(Ok(_)) => RunState::Done,
                crate::runs::lifnet::PoseStatus::Done(Err(e)) => RunState::Failed(format!("LIF-Net: {e}")),
            });
        }
        if let Some(j) = &mut self.rgbd {
            states.push(RunState::of_job(j, "VoxelPoseNet-SE"));
        }
        if let Some(j) = &mut self.object {
            states.push(RunState::of_job(j, "object pose"));
        }
        let running = states.iter().find(|s| matches!(s, RunState::Running(..))).cloned();
        let failed = states.iter().find(|s| matches!(s, RunState::Failed(_))).cloned();
        running.or(failed).unwrap_or(if states.is_empty() {
            RunState::Idle
        } else {
            RunState::Done
        })
    }

    /// LIF-Net's runs (with a `pose` model).
    pub fn lifnet(&mut self) -> Option<&mut LifnetRuns> {
        self.lifnet.as_mut()
    }

    /// Shows LIF-Net's modality `m` and re-runs it (the toggle's action).
    pub fn select_modality(&mut self, m: Modality) {
        let ctx = self.ctx.clone();
        if let Some(l) = &mut self.lifnet {
            l.select(m, Arc::new(move || ctx.request_repaint()));
        }
    }

    /// The active LIF-Net modality's body on the GPU and its translation into the camera (for
    /// the 3-D view's mesh); `None` before a result or without an SMPL model file.
    pub fn lifnet_mesh(&self) -> Option<(MeshBuffers<'_>, Vec3)> {
        self.lifnet.as_ref()?.mesh()
    }

    /// VoxelPoseNet-SE's result once it is there.
    pub fn rgbd_result(&mut self) -> Option<&Result<RgbdResult, String>> {
        self.rgbd.as_mut()?.poll()
    }

    /// The object estimator's result once it is there (the pose, maps, heat map, object file:
    /// what the 3-D view's object boxes need).
    pub fn object_result(&mut self) -> Option<&Result<ObjectResult, String>> {
        self.object.as_mut()?.poll()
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

    /// The side panel's contents: adapter, the runs' state, timings and memory, the toggles,
    /// the frame time.
    pub fn info_ui(&mut self, ui: &mut egui::Ui) {
        self.tick();
        crate::panel::info_ui(self, ui);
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

    /// The frame with the models' overlays, fitted in `max`.
    pub fn image_ui(&mut self, ui: &mut egui::Ui, max: Vec2) {
        self.tick();
        let Some((img, pic)) = &self.image else {
            ui.label("no image");
            return;
        };
        let rect = pic.show(ui, max);
        // Clipped to the picture: the rotated ROI and projected points may reach past the frame.
        let painter = ui.painter().with_clip_rect(rect);
        let at = Placement {
            rect,
            frame_size: [img.width, img.height],
        };
        let t = self.toggles;
        if let (Some(p), Some(Ok(r))) = (&self.object_pictures, self.object.as_mut().and_then(Job::poll)) {
            if t.mask {
                p.mask.paint(&painter, rect);
            }
            if t.heat {
                p.heat.paint(&painter, rect);
            }
            overlay::draw_object(&painter, &at, r, &t);
        }
        if let Some(Ok(o)) = self.job.as_mut().and_then(|j| j.poll()) {
            draw_keypoints(&painter, rect, at.frame_size, &o.estimate, &t);
        }
        if let Some(l) = &self.lifnet {
            if let Some(Ok(r)) = l.result(l.active()) {
                overlay::draw_lifnet(&painter, &at, r, &t);
            }
        }
        if let Some(Ok(r)) = self.rgbd.as_mut().and_then(Job::poll) {
            overlay::draw_rgbd(&painter, &at, r, &t);
        }
    }

    /// The depth as a jet colour map with its range, fitted in `max`.
    pub fn depth_ui(&mut self, ui: &mut egui::Ui, max: Vec2) {
        self.tick();
        let Some((d, pic)) = &self.depth else {
            ui.label("no depth (--depth)");
            return;
        };
        let rgbd = self.rgbd.as_mut().and_then(Job::poll);
        let t = self.toggles;
        ui.vertical(|ui| {
            let rect = pic.show(ui, max - Vec2::new(0.0, 20.0));
            // VoxelPoseNet-SE's keypoints are in the depth's pixels (the colour frame, when
            // there is one, is registered to it): drawn over the depth too.
            if let Some(Ok(r)) = rgbd {
                let at = Placement {
                    rect,
                    frame_size: [d.width, d.height],
                };
                overlay::draw_rgbd(&ui.painter().with_clip_rect(rect), &at, r, &t);
            }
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
        if self.tick() {
            // LIF-Net is polled per frame (its run lands without a callback) and the spinner
            // animates; the workers' repaint requests show their results at once.
            ui.ctx().request_repaint_after(Duration::from_millis(30));
        }
    }
}

impl eframe::App for Viewer {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        Viewer::ui(self, ui);
    }
}
