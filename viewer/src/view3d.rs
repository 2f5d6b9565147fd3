//! The 3-D view: an `egui_wgpu` paint callback with the viewer's own render pipelines
//! (`view3d.wgsl`), seen through an [`OrbitCamera`]:
//!
//! - a grid on z = 0 and the axes (x red, y green, z blue);
//! - point clouds as screen-space quads (one instance per point, read from a vertex buffer of
//!   `[f32; 3]`, stride 12): the application's, uploaded once, or the engine's output bound as
//!   it is ([`View3d::set_engine_points`]);
//! - the engine's results drawn from its own buffers, no host copy: VoxelPoseNet-SE's
//!   keypoints and bones ([`View3d::set_engine_keypoints`]), LIF-Net's skinned SMPL mesh,
//!   flat-shaded ([`View3d::set_engine_mesh`]), and the body's joints and skeleton
//!   ([`View3d::set_engine_joints`]);
//! - small host data, uploaded when set: object poses as boxes with axes
//!   ([`View3d::set_objects`]) and the camera frustum ([`View3d::set_frustum`]).
//!
//! The engine's results are in the camera frame (x right, y down, z forward); the view turns it
//! z-up ((x, z, −y)), the frame of the depth's back-projected cloud. The scene is drawn with a
//! depth buffer into an offscreen target and copied into egui's pass (see `gpu.rs`): points,
//! mesh, boxes and grid occlude each other correctly; the body's skeleton is drawn over its mesh.
//!
//! The pipelines and buffers live in the renderer's `callback_resources` (made once by
//! [`View3d::install`]); each frame the callback writes one uniform block, draws the scene on
//! egui's encoder and blits it. Nothing on the frame path reads back from the GPU.

mod geometry;
mod gpu;

use eframe::egui;
use eframe::egui_wgpu::{self, wgpu};
use glam::{Mat4, Vec3};

pub use geometry::{ObjectBox, SceneError};
use gpu::{BodyJoints, Bound, EngineMesh, Resources, Skeleton, ViewUniform};

/// An orbit camera about a target: drag to orbit, right- or middle-drag to pan, scroll to zoom.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// The point the camera looks at and orbits.
    pub target: Vec3,
    /// Distance from the target in metres.
    pub distance: f32,
    /// Angle about z in radians.
    pub yaw: f32,
    /// Elevation above the xy plane in radians.
    pub pitch: f32,
    /// Vertical field of view in radians.
    pub fov_y: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        OrbitCamera {
            target: Vec3::ZERO,
            distance: 6.0,
            yaw: -0.9,
            pitch: 0.5,
            fov_y: 50f32.to_radians(),
        }
    }
}

impl OrbitCamera {
    /// A camera framing the points' bounding box.
    pub fn framing(points: &[[f32; 3]]) -> Self {
        let mut cam = OrbitCamera::default();
        let finite = points.iter().map(|p| Vec3::from_array(*p)).filter(|p| p.is_finite());
        let (lo, hi) = finite.fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), p| {
            (lo.min(p), hi.max(p))
        });
        if lo.x <= hi.x {
            cam.target = (lo + hi) / 2.0;
            cam.distance = ((hi - lo).length() * 1.2).max(0.5);
        }
        cam
    }

    /// The camera position.
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * Vec3::new(cp * cy, cp * sy, sp)
    }

    /// Projection × view for a viewport of `aspect` (width / height).
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let view = Mat4::look_at_rh(self.eye(), self.target, Vec3::Z);
        let near = (self.distance * 0.01).max(1e-3);
        let proj = Mat4::perspective_rh(self.fov_y, aspect.max(1e-3), near, self.distance * 100.0);
        proj * view
    }

    /// Applies a response's drags and the scroll wheel while hovered.
    pub fn handle(&mut self, ui: &egui::Ui, response: &egui::Response) {
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.yaw -= d.x * 0.01;
            self.pitch = (self.pitch + d.y * 0.01).clamp(-1.55, 1.55);
        }
        if response.dragged_by(egui::PointerButton::Secondary) || response.dragged_by(egui::PointerButton::Middle) {
            let d = response.drag_delta();
            let forward = (self.target - self.eye()).normalize_or_zero();
            let right = forward.cross(Vec3::Z).normalize_or_zero();
            let up = right.cross(forward);
            let scale = self.distance * 0.002;
            self.target += (-d.x * right + d.y * up) * scale;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.distance = (self.distance * (-scroll * 0.002).exp()).clamp(0.05, 1.0e4);
            }
        }
    }
}

/// The 3-D view's state on the UI side: the camera and what the scene holds.
#[derive(Debug)]
pub struct View3d {
    /// The camera.
    pub camera: OrbitCamera,
    /// Point size in pixels.
    pub point_size: f32,
    points: u32,
}

/// Runs `f` on the view's resources in `render_state`'s renderer.
fn with_resources<T>(
    render_state: &egui_wgpu::RenderState,
    f: impl FnOnce(&mut Resources) -> T,
) -> Result<T, SceneError> {
    let mut renderer = render_state.renderer.write();
    let r = renderer
        .callback_resources
        .get_mut::<Resources>()
        .ok_or(SceneError::NotInstalled)?;
    Ok(f(r))
}

/// A buffer of small host data (`usage`: vertices or indices) and its element count; none
/// for no data.
fn upload<T: bytemuck::Pod>(
    render_state: &egui_wgpu::RenderState,
    label: &str,
    data: &[T],
    usage: wgpu::BufferUsages,
) -> Option<(wgpu::Buffer, u32)> {
    use wgpu::util::DeviceExt;
    (!data.is_empty()).then(|| {
        let b = render_state
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(data),
                usage,
            });
        (b, data.len() as u32)
    })
}

impl View3d {
    /// Makes the pipelines, the grid and (if any) the point buffer on the renderer's device and
    /// puts them in its `callback_resources`. `points` is uploaded once, here; non-finite points
    /// are dropped.
    pub fn install(render_state: &egui_wgpu::RenderState, points: &[[f32; 3]]) -> View3d {
        let resources = Resources::new(render_state);
        render_state.renderer.write().callback_resources.insert(resources);
        let mut view = View3d {
            camera: OrbitCamera::default(),
            point_size: 2.0,
            points: 0,
        };
        view.set_scene(render_state, points);
        view
    }

    /// A new scene on the installed pipelines (a sequence's next frame, a file opened): what
    /// was drawn is dropped (points, the engine's buffers, objects, frustum) and `points` is
    /// uploaded; the camera frames them. Nothing is recompiled.
    pub fn set_scene(&mut self, render_state: &egui_wgpu::RenderState, points: &[[f32; 3]]) {
        let finite: Vec<[f32; 3]> = points
            .iter()
            .copied()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        let buffer = upload(render_state, "view3d points", &finite, wgpu::BufferUsages::VERTEX);
        let mut renderer = render_state.renderer.write();
        if let Some(r) = renderer.callback_resources.get_mut::<Resources>() {
            r.clear_scene();
            r.points = buffer;
            if !finite.is_empty() {
                r.ramp = finite
                    .iter()
                    .fold([f32::MAX, f32::MIN], |[lo, hi], p| [lo.min(p[2]), hi.max(p[2])]);
            }
        }
        self.camera = OrbitCamera::framing(&finite);
        self.points = finite.len() as u32;
    }

    /// Points in the scene (the application's and the engine's).
    pub fn point_count(&self) -> u32 {
        self.points
    }

    /// Draws VoxelPoseNet-SE's 3-D keypoints straight from the engine's buffers
    /// ([`posefuse::rgbd::VoxelPoseEstimator::keypoint_buffers`]): `keypoints3d (P, K, 3)` as
    /// the joints' instance vertex buffer and, for K = 18, the engine's COCO-18 bone indices as
    /// the index buffer of a line list over the same buffer. Camera frame (turned z-up by the
    /// shader); people not found are zeros and are not drawn. No copy, no download.
    ///
    /// Buffers the view cannot bind as they are are not drawn, with the reason on stderr (the
    /// application's callers predate [`SceneError`]; [`Self::try_set_engine_keypoints`]
    /// returns it).
    pub fn set_engine_keypoints(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        buffers: &posefuse::rgbd::KeypointBuffers<'_>,
    ) {
        if let Err(e) = self.try_set_engine_keypoints(render_state, buffers) {
            eprintln!("posefuse-viewer: keypoints not drawn: {e}");
        }
    }

    /// [`Self::set_engine_keypoints`], returning why buffers are refused: keypoints that are
    /// not f32 `(…, 3)` in a `VERTEX` buffer, bones that are not pairs of indices inside an
    /// `INDEX` buffer, the view not installed.
    pub fn try_set_engine_keypoints(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        buffers: &posefuse::rgbd::KeypointBuffers<'_>,
    ) -> Result<(), SceneError> {
        let kp = &buffers.keypoints;
        let joints = geometry::vec3_count("keypoints3d", kp, 1)?;
        if let Some(b) = buffers.bones {
            geometry::check_indices("keypoint bones", b, buffers.index_count, 2)?;
        }
        let bones = buffers.bones.map(|b| (b.clone(), buffers.index_count));
        with_resources(render_state, |r| {
            r.engine_joints = Some(Skeleton {
                points: Bound::of(kp),
                joints,
                bones,
            });
        })
    }

    /// Draws `points`, an engine tensor `(N, 3)` f32 on the renderer's device (an output of a
    /// compiled graph: `VERTEX` usage), straight from its buffer as the instance vertex buffer:
    /// no copy, no download. `bounds` (the points' box, known to the caller) frames the camera
    /// and sets the colour ramp when the scene has no other points.
    ///
    /// A tensor the view cannot bind as it is is not drawn, with the reason on stderr
    /// ([`Self::try_set_engine_points`] returns it).
    pub fn set_engine_points(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        points: &posefuse::engine::Tensor,
        bounds: [Vec3; 2],
    ) {
        if let Err(e) = self.try_set_engine_points(render_state, points, bounds) {
            eprintln!("posefuse-viewer: points not drawn: {e}");
        }
    }

    /// [`Self::set_engine_points`], returning why a tensor is refused: not f32 `(…, 3)` in a
    /// `VERTEX` buffer, or the view not installed.
    pub fn try_set_engine_points(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        points: &posefuse::engine::Tensor,
        bounds: [Vec3; 2],
    ) -> Result<(), SceneError> {
        let n = geometry::vec3_count("points", points, 1)?;
        let first = self.points == 0;
        with_resources(render_state, |r| {
            r.engine_points = Some((Bound::of(points), n));
            if first {
                r.ramp = [bounds[0].z, bounds[1].z];
            }
        })?;
        if first {
            self.camera = OrbitCamera::framing(&[bounds[0].to_array(), bounds[1].to_array()]);
            // From behind the camera that took the depth, a little above.
            self.camera.yaw = -std::f32::consts::FRAC_PI_2 - 0.4;
            self.camera.pitch = 0.35;
        }
        self.points += n;
        Ok(())
    }

    /// Draws LIF-Net's skinned mesh from the engine's buffers
    /// ([`posefuse::pose::PoseEstimator::mesh_buffers`]): `vertices (1, V, 3)` bound as the
    /// vertex buffer and the model file's faces as the index buffer, flat-shaded with a
    /// headlight. The vertices are SMPL's frame; `translation` (the estimate's
    /// `camera_translation`) places the body in the camera frame. No copy, no download: a new
    /// estimate into the same buffers is drawn without calling this again.
    ///
    /// Errors: vertices that are not f32 `(…, V, 3)` in a `VERTEX` buffer, faces that are not a
    /// multiple of 3 indices inside an `INDEX` buffer, a non-finite translation; the view not
    /// installed. The index values are not checked against V here: they are on the GPU, and
    /// reading them back would put a download on this path (`PoseEstimator::new` already
    /// refuses faces past its vertices).
    pub fn set_engine_mesh(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        mesh: &posefuse::pose::MeshBuffers<'_>,
        translation: Vec3,
    ) -> Result<(), SceneError> {
        geometry::vec3_count("mesh vertices", &mesh.vertices, 3)?;
        geometry::check_indices("mesh faces", mesh.indices, mesh.index_count, 3)?;
        check_translation("mesh translation", translation)?;
        with_resources(render_state, |r| {
            r.mesh = Some(EngineMesh {
                vertices: Bound::of(&mesh.vertices),
                indices: mesh.indices.clone(),
                index_count: mesh.index_count,
            });
            r.mesh_translation = translation;
        })
    }

    /// Draws the body's joints and skeleton from the engine's `joints (1, J + E, 3)` output
    /// (SMPL's frame, e.g. `PoseEstimator::model().output("joints")`): the first
    /// `parents.len()` joints (SMPL's kinematic chain; the vertex joints after them are not
    /// drawn) as points and a bone per joint with a parent (`parents`: −1 for the root, else an
    /// earlier joint, as in the model file). The bone index buffer is made once per tree.
    /// `translation` places the body in the camera frame, as for the mesh. The skeleton is
    /// drawn over the mesh, which would hide it.
    ///
    /// Errors: a joints tensor the view cannot bind or with fewer joints than `parents`, a bad
    /// tree, a non-finite translation; the view not installed.
    pub fn set_engine_joints(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        joints: &posefuse::engine::Tensor,
        parents: &[i32],
        translation: Vec3,
    ) -> Result<(), SceneError> {
        let count = u32::try_from(parents.len()).unwrap_or(u32::MAX);
        geometry::vec3_count("body joints", joints, u64::from(count.max(1)))?;
        check_translation("joints translation", translation)?;
        // The last tree's bones, if it is the same tree (left in place: a refused tree below
        // keeps the skeleton drawn so far).
        let kept = with_resources(render_state, |r| {
            r.body_joints
                .as_ref()
                .filter(|j| j.parents == parents)
                .and_then(|j| j.skeleton.bones.clone())
        })?;
        let bones = match kept {
            Some(b) => Some(b),
            None => {
                let indices = geometry::bone_indices(parents)?;
                upload(render_state, "view3d body bones", &indices, wgpu::BufferUsages::INDEX)
            }
        };
        with_resources(render_state, |r| {
            r.body_joints = Some(BodyJoints {
                skeleton: Skeleton {
                    points: Bound::of(joints),
                    joints: count,
                    bones,
                },
                parents: parents.to_vec(),
            });
            r.joints_translation = translation;
        })
    }

    /// Draws object poses as their boxes' 12 edges (cyan) and their axes (x red, y green, z
    /// blue), in the camera frame; replaces the objects drawn before (none: clears them).
    ///
    /// Errors: a non-finite pose or box, a negative axis length (nothing is drawn then); the
    /// view not installed.
    pub fn set_objects(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        objects: &[ObjectBox],
    ) -> Result<(), SceneError> {
        let lines = geometry::object_lines(objects)?;
        let buffer = upload(render_state, "view3d objects", &lines, wgpu::BufferUsages::VERTEX);
        with_resources(render_state, |r| r.objects = buffer)
    }

    /// Draws the camera's frustum (white): the rays through the four corners of its `width` ×
    /// `height` image, from the camera's origin to the rectangle at `depth_m` metres, and that
    /// rectangle. Camera frame, like the engine's results.
    ///
    /// Errors: non-finite or zero focal lengths, an empty image, a depth that is not finite
    /// and positive; the view not installed.
    pub fn set_frustum(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        intrinsics: crate::cloud::Intrinsics,
        width: usize,
        height: usize,
        depth_m: f32,
    ) -> Result<(), SceneError> {
        let lines = geometry::frustum_lines(intrinsics, width, height, depth_m)?;
        let buffer = upload(render_state, "view3d frustum", &lines, wgpu::BufferUsages::VERTEX);
        with_resources(render_state, |r| r.frustum = buffer)
    }

    /// The view in `size` points of the UI: handles the camera input and adds the paint
    /// callback.
    pub fn show(&mut self, ui: &mut egui::Ui, size: egui::Vec2) -> egui::Response {
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        self.camera.handle(ui, &response);
        let ppp = ui.ctx().pixels_per_point();
        let callback = Paint {
            view_proj: self.camera.view_proj(rect.width() / rect.height().max(1.0)),
            eye: self.camera.eye(),
            origin: [rect.min.x * ppp, rect.min.y * ppp],
            viewport: [rect.width() * ppp, rect.height() * ppp],
            point_size: self.point_size * ppp,
        };
        ui.painter().rect_filled(rect, 0.0, egui::Color32::from_rgb(18, 18, 24));
        ui.painter()
            .add(egui_wgpu::Callback::new_paint_callback(rect, callback));
        response
    }
}

fn check_translation(what: &'static str, t: Vec3) -> Result<(), SceneError> {
    if t.is_finite() {
        return Ok(());
    }
    Err(SceneError::Value {
        what,
        expected: "a finite translation".into(),
        found: format!("{t}"),
    })
}

/// One frame's draw of the 3-D view.
struct Paint {
    view_proj: Mat4,
    eye: Vec3,
    /// The view's top-left corner in framebuffer pixels.
    origin: [f32; 2],
    viewport: [f32; 2],
    point_size: f32,
}

impl egui_wgpu::CallbackTrait for Paint {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let max = device.limits().max_texture_dimension_2d;
        let size = self.viewport.map(|v| (v.round().max(0.0) as u32).min(max));
        let Some(r) = resources.get_mut::<Resources>() else {
            return Vec::new();
        };
        if size.contains(&0) {
            return Vec::new();
        }
        // Camera frame (x right, y down, z forward) → z up: (x, z, −y).
        let camera_to_world = Mat4::from_cols(
            glam::Vec4::new(1.0, 0.0, 0.0, 0.0),
            glam::Vec4::new(0.0, 0.0, -1.0, 0.0),
            glam::Vec4::new(0.0, 1.0, 0.0, 0.0),
            glam::Vec4::W,
        );
        let u = ViewUniform {
            view_proj: self.view_proj.to_cols_array_2d(),
            camera_view_proj: (self.view_proj * camera_to_world).to_cols_array_2d(),
            viewport: [self.viewport[0], self.viewport[1], self.point_size, 0.0],
            ramp: [r.ramp[0], r.ramp[1], -1.0, 0.0],
            eye: self.eye.extend(1.0).to_array(),
            mesh_translation: r.mesh_translation.extend(0.0).to_array(),
            joints_translation: r.joints_translation.extend(0.0).to_array(),
        };
        queue.write_buffer(&r.uniform, 0, bytemuck::bytes_of(&u));
        r.encode(device, queue, encoder, size, self.origin);
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        if let Some(r) = resources.get::<Resources>() {
            r.blit(pass);
        }
    }
}
