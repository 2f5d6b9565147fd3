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
use crate::files::Opened;
use crate::frames::LoadedFrame;
use crate::inputs::{Inputs, Show};
use crate::overlay::{self, Placement, Toggles};
use crate::runs::lifnet::LifnetRuns;
use crate::runs::object::ObjectResult;
use crate::runs::rgbd::RgbdResult;
use crate::runs::{ModelSpec, RunState};
use crate::scene::{Depth, Image};
use crate::view3d::{ObjectBox, View3d};
use crate::worker::{Job, Outcome};

pub use crate::overlay::{draw_keypoints, visibility_colour};

/// A picture's width and height in pixels.
pub type Size = (usize, usize);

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
    /// A sequence to play (its frames replace the image, depth and points above once decoded).
    pub sequence: Option<crate::frames::Sequence>,
    /// Depth units per metre of depth PNGs opened later (sequence frames, drops; `None`:
    /// millimetres).
    pub depth_scale: Option<f32>,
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
    /// The shown point cloud (the 3-D view holds its copy on the GPU).
    points: Option<Vec<[f32; 3]>>,
    /// The LIF-Net body the 3-D view draws (modality and translation), to re-bind on a change.
    body_shown: Option<(Modality, Vec3)>,
    /// The 3-D view refused something the models gave it.
    scene_error: Option<String>,
    /// Which overlays are drawn.
    pub toggles: Toggles,
    /// What runs on each frame (kept for the next frame of a sequence or a file opened).
    keypoints: Option<(PathBuf, LandmarkModel)>,
    model: Option<ModelSpec>,
    intrinsics: Option<Intrinsics>,
    pub(crate) inputs: Inputs,
    frames: u64,
    last_frame: Option<Instant>,
    frame_time: Duration,
}

impl Viewer {
    /// The viewer on the renderer's device: textures for the frame and the depth map, the 3-D
    /// view's pipelines and points, BlazePose (with `options.keypoints`) and the model (with
    /// `options.model`) started without blocking; with `options.sequence`, its first frame is
    /// decoded on the loader thread and shown when it lands.
    pub fn new(ctx: &egui::Context, render_state: &egui_wgpu::RenderState, options: ViewerOptions) -> Viewer {
        let gpu = crate::engine_gpu(render_state);
        let mut viewer = Viewer {
            view3d: View3d::install(render_state, &[]),
            gpu,
            render_state: render_state.clone(),
            ctx: ctx.clone(),
            image: None,
            depth: None,
            points: None,
            cloud: None,
            job: None,
            lifnet: None,
            rgbd: None,
            object: None,
            object_pictures: None,
            rgbd_drawn: false,
            body_shown: None,
            scene_error: None,
            toggles: Toggles::default(),
            keypoints: options
                .keypoints
                .map(|dir| (dir, options.landmarks.unwrap_or(LandmarkModel::Lite))),
            model: options.model,
            intrinsics: options.intrinsics,
            inputs: Inputs::new(options.depth_scale),
            frames: 0,
            last_frame: None,
            frame_time: Duration::ZERO,
        };
        let frame = LoadedFrame {
            image: options.image,
            depth: options.depth,
            points: (!options.points.is_empty()).then_some(options.points),
        };
        viewer.set_frame(frame, false);
        if let Some(seq) = options.sequence {
            viewer.inputs.play(seq, ctx);
        }
        viewer
    }

    /// Shows `frame` (its image, depth and cloud replace the shown ones; parts it lacks are
    /// cleared) and runs BlazePose and the model on it without blocking. `keep_camera`: the 3-D
    /// view keeps its camera (a sequence's next frame) instead of framing the new scene.
    pub fn set_frame(&mut self, frame: LoadedFrame, keep_camera: bool) {
        let ctx = self.ctx.clone();
        let rs = self.render_state.clone();
        self.image = frame.image.map(|img| {
            let pic = Picture::rgb(&ctx, "frame", img.width, img.height, &img.rgb);
            (img, pic)
        });
        self.depth = frame.depth.map(|d| {
            let pic = Picture::rgb(&ctx, "depth", d.width, d.height, &d.colourise());
            (d, pic)
        });
        let camera = self.view3d.camera;
        self.points = frame.points;
        let points = self.points.clone().unwrap_or_default();
        self.view3d.set_scene(&rs, &points);
        let (gpu, intrinsics) = (self.gpu.clone(), self.intrinsics);
        let view3d = &mut self.view3d;
        let previous = self.cloud.take().and_then(Result::ok);
        self.cloud = self.depth.as_ref().map(|(d, _)| {
            let k = intrinsics.unwrap_or_else(|| Intrinsics::guess(d.width, d.height));
            // A sequence's frames keep their size and camera: the compiled graph is reused.
            let cloud = match previous {
                Some(mut c) if c.fits(d.width, d.height, k) => c.set_depth(&gpu, d).map(|()| c),
                _ => DepthCloud::new(&gpu, d, k),
            }
            .map_err(|e| e.to_string())?;
            let points = cloud.points().map_err(|e| e.to_string())?;
            let (lo, hi) = d.range().unwrap_or((0.0, 1.0));
            let half = |extent: f32, c: f32, f: f32| (extent - c).abs().max(c.abs()) / f * hi;
            let (hx, hz) = (half(d.width as f32, k.cx, k.fx), half(d.height as f32, k.cy, k.fy));
            let bounds = [glam::Vec3::new(-hx, lo, -hz), glam::Vec3::new(hx, hi, hz)];
            view3d.set_engine_points(&rs, &points, bounds);
            Ok(cloud)
        });
        // The camera that took the frame (or the depth), where the 3-D view has its frame.
        let size = self
            .image
            .as_ref()
            .map(|(i, _)| (i.width, i.height))
            .or(self.depth.as_ref().map(|(d, _)| (d.width, d.height)));
        if let Some((w, h)) = size {
            let k = self.intrinsics.unwrap_or_else(|| Intrinsics::guess(w, h));
            self.scene_error = self.view3d.set_frustum(&rs, k, w, h, 0.5).err().map(|e| e.to_string());
        }
        if keep_camera {
            self.view3d.camera = camera;
        }
        self.object_pictures = None;
        self.rgbd_drawn = false;
        self.body_shown = None;
        self.start_runs((!points.is_empty()).then_some(points));
    }

    /// Shows an opened file: an image, depth map or cloud replaces that part of the shown
    /// inputs (the others stay) and the models run again.
    pub fn open(&mut self, opened: Opened) {
        let mut frame = LoadedFrame {
            image: self.image.as_ref().map(|(i, _)| i.clone()),
            depth: self.depth.as_ref().map(|(d, _)| d.clone()),
            points: self.points.clone(),
        };
        match opened {
            Opened::Image(i) => frame.image = Some(i),
            Opened::Depth(d) => frame.depth = Some(d),
            Opened::Points(p) => frame.points = Some(p),
            Opened::Sequence(seq) => {
                let ctx = self.ctx.clone();
                self.inputs.play(seq, &ctx);
                return;
            }
        }
        self.set_frame(frame, false);
    }

    /// BlazePose and the model on the shown inputs (LIF-Net keeps its compiled estimators; the
    /// worker models start again).
    fn start_runs(&mut self, points: Option<Vec<[f32; 3]>>) {
        let repaint = {
            let ctx = self.ctx.clone();
            move || ctx.request_repaint()
        };
        let gpu = self.gpu.clone();
        let image = self.image.as_ref().map(|(i, _)| i);
        self.job = match (image, &self.keypoints) {
            (Some(img), Some((dir, model))) => {
                Some(Job::blazepose(&gpu, dir.clone(), *model, img.frame(), repaint.clone()))
            }
            _ => None,
        };
        let depth_map = self.depth.as_ref().map(|(d, _)| DepthMap {
            width: d.width,
            height: d.height,
            metres: d.metres.clone(),
        });
        match self.model.clone() {
            None => {}
            Some(ModelSpec::Pose(spec)) => match &mut self.lifnet {
                Some(l) => l.set_inputs(image.map(Image::frame), points, Arc::new(repaint)),
                None => {
                    let mut spec = *spec;
                    if points.is_some() {
                        spec.points = points;
                    }
                    self.lifnet = Some(LifnetRuns::new(&gpu, spec, image.map(Image::frame), repaint));
                }
            },
            Some(ModelSpec::Rgbd(spec)) => {
                self.rgbd = Some(match depth_map {
                    Some(d) => crate::runs::rgbd::spawn(&gpu, *spec, d, image.map(Image::frame), repaint),
                    None => Job::finished("voxelposenet", Err("VoxelPoseNet-SE needs the depth".into())),
                });
            }
            Some(ModelSpec::Object(spec)) => {
                self.object = Some(match image {
                    Some(i) => {
                        crate::runs::object::spawn(&gpu, *spec, (i.width, i.height, i.rgb.clone()), depth_map, repaint)
                    }
                    None => Job::finished("pvnet", Err("the object estimator needs the colour frame".into())),
                });
            }
        }
    }

    /// The open controls and the sequence being played.
    pub fn inputs(&mut self) -> &mut Inputs {
        &mut self.inputs
    }

    /// The shown image's and depth map's sizes (width, height).
    pub fn shown_sizes(&self) -> (Option<Size>, Option<Size>) {
        (
            self.image.as_ref().map(|(i, _)| (i.width, i.height)),
            self.depth.as_ref().map(|(d, _)| (d.width, d.height)),
        )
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
        self.show_body();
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
                    let boxes: Vec<ObjectBox> = ObjectBox::from_pose(&r.pose, &r.object).into_iter().collect();
                    if let Err(e) = self.view3d.set_objects(&self.render_state, &boxes) {
                        self.scene_error = Some(e.to_string());
                    }
                }
                Some(_) => {}
            }
        }
        busy |= self.job.as_mut().is_some_and(|j| j.poll().is_none());
        busy
    }

    /// Binds the active LIF-Net modality's body (mesh and skeleton, from the engine's buffers)
    /// in the 3-D view when it first lands or the modality or its translation changed; the
    /// buffers are the estimator's outputs, rewritten in place by later runs.
    fn show_body(&mut self) {
        let Some(l) = &mut self.lifnet else { return };
        let now = l.mesh().map(|(_, t)| (l.active(), t));
        if now == self.body_shown {
            return;
        }
        self.body_shown = now;
        let joints = l.joints();
        let Some((mesh, t)) = l.mesh() else { return };
        let rs = &self.render_state;
        let mut r = self.view3d.set_engine_mesh(rs, &mesh, t);
        if let (Ok(()), Some(j)) = (&r, joints) {
            r = self
                .view3d
                .set_engine_joints(rs, &j, &posefuse::models::smpl::SMPL_PARENTS, t);
        }
        self.scene_error = r.err().map(|e| e.to_string());
    }

    /// The LIF-Net body the 3-D view draws from the engine's buffers: its modality and the
    /// translation into the camera; `None` before one landed (or without an SMPL body).
    pub fn body_in_view(&self) -> Option<(Modality, Vec3)> {
        self.body_shown
    }

    /// Why the 3-D view refused something the models gave it, if it did.
    pub fn scene_error(&self) -> Option<&str> {
        self.scene_error.as_deref()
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
        if self.inputs.playback().is_some_and(|p| p.shown().is_none()) {
            return RunState::Running("reading the sequence's first frame".into(), Duration::ZERO);
        }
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
        if let Some(e) = &self.scene_error {
            ui.colored_label(Color32::from_rgb(255, 90, 90), format!("3-D view: {e}"));
        }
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
        let ctx = ui.ctx().clone();
        let ready = !self.tick();
        for show in self.inputs.update(&ctx, now, ready) {
            match show {
                Show::Frame(frame) => self.set_frame(frame, true),
                Show::Opened(opened) => self.open(opened),
            }
        }
        egui::Panel::top("open").show(ui, |ui| self.inputs.bar_ui(ui));
        if let Some(p) = self.inputs.playback() {
            egui::Panel::bottom("timeline").show(ui, |ui| p.ui(ui));
        }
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
        crate::files::drop_hint(&ctx);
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
