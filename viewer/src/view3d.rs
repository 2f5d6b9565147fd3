//! The 3-D view: an `egui_wgpu` paint callback with the viewer's own render pipelines
//! (`view3d.wgsl`): the point cloud as screen-space quads (one instance per point, read from a
//! vertex buffer of `[f32; 3]`, stride 12: the layout of the engine's keypoint and vertex
//! buffers, which can be bound the same way without a host copy), a grid on z = 0 and the axes
//! (x red, y green, z blue), seen through an [`OrbitCamera`].
//!
//! The pipelines and buffers live in the renderer's `callback_resources` (made once by
//! [`View3d::install`]); each frame the callback writes one uniform block and draws. The view
//! draws into egui's own render pass, so it has no depth buffer: points are drawn after the
//! grid, in buffer order.

use eframe::egui;
use eframe::egui_wgpu::{self, wgpu};
use glam::{Mat4, Vec3};

/// Uniform block of `view3d.wgsl` (`View`).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct ViewUniform {
    view_proj: [[f32; 4]; 4],
    camera_view_proj: [[f32; 4]; 4],
    viewport: [f32; 4],
    ramp: [f32; 4],
}

/// A vertex of the grid and axes.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct LineVertex {
    position: [f32; 3],
    colour: [f32; 3],
}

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

/// The engine's keypoints3d (buffer, byte offset, byte size, joints) and bones (its index
/// buffer, index count), bound as they are.
type EngineJoints = (wgpu::Buffer, u64, u64, u32, Option<(wgpu::Buffer, u32)>);

/// The 3-D view's GPU resources (in the renderer's `callback_resources`).
struct Resources {
    points_pipeline: wgpu::RenderPipeline,
    lines_pipeline: wgpu::RenderPipeline,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    lines: wgpu::Buffer,
    line_vertices: u32,
    points: Option<(wgpu::Buffer, u32)>,
    /// An engine output bound as it is: buffer, byte offset, byte size, points.
    engine_points: Option<(wgpu::Buffer, u64, u64, u32)>,
    joints_pipeline: wgpu::RenderPipeline,
    bones_pipeline: wgpu::RenderPipeline,
    engine_joints: Option<EngineJoints>,
    ramp: [f32; 2],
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

/// Grid half-size in metres (lines every metre on z = 0) and axis length.
const GRID: i32 = 5;

fn grid_lines() -> Vec<LineVertex> {
    let mut v = Vec::new();
    let grey = [0.35, 0.35, 0.38];
    let g = GRID as f32;
    for i in -GRID..=GRID {
        let t = i as f32;
        v.push(LineVertex {
            position: [t, -g, 0.0],
            colour: grey,
        });
        v.push(LineVertex {
            position: [t, g, 0.0],
            colour: grey,
        });
        v.push(LineVertex {
            position: [-g, t, 0.0],
            colour: grey,
        });
        v.push(LineVertex {
            position: [g, t, 0.0],
            colour: grey,
        });
    }
    for (axis, colour) in [
        ([1.0, 0.0, 0.0], [1.0, 0.2, 0.2]),
        ([0.0, 1.0, 0.0], [0.2, 1.0, 0.2]),
        ([0.0, 0.0, 1.0], [0.3, 0.5, 1.0]),
    ] {
        v.push(LineVertex {
            position: [0.0; 3],
            colour,
        });
        v.push(LineVertex { position: axis, colour });
    }
    v
}

impl View3d {
    /// Makes the pipelines, the grid and (if any) the point buffer on the renderer's device and
    /// puts them in its `callback_resources`. `points` is uploaded once, here.
    pub fn install(render_state: &egui_wgpu::RenderState, points: &[[f32; 3]]) -> View3d {
        use wgpu::util::DeviceExt;
        let device = &render_state.device;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("posefuse-viewer view3d"),
            source: wgpu::ShaderSource::Wgsl(include_str!("view3d.wgsl").into()),
        });
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view3d"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("view3d"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let target = [Some(wgpu::ColorTargetState {
            format: render_state.target_format,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        })];
        let pipeline = |entry_vs: &str, entry_fs: &str, buffers: &[Option<wgpu::VertexBufferLayout>], topology| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry_vs),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(entry_vs),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    ..Default::default()
                },
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(entry_fs),
                    compilation_options: Default::default(),
                    targets: &target,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let points_pipeline = pipeline(
            "vs_points",
            "fs_points",
            &[Some(wgpu::VertexBufferLayout {
                array_stride: 12,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3],
            })],
            wgpu::PrimitiveTopology::TriangleList,
        );
        let lines_pipeline = pipeline(
            "vs_lines",
            "fs_lines",
            &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<LineVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
            })],
            wgpu::PrimitiveTopology::LineList,
        );
        let joints_pipeline = pipeline(
            "vs_joints",
            "fs_points",
            &[Some(wgpu::VertexBufferLayout {
                array_stride: 12,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3],
            })],
            wgpu::PrimitiveTopology::TriangleList,
        );
        let bones_pipeline = pipeline(
            "vs_bones",
            "fs_lines",
            &[Some(wgpu::VertexBufferLayout {
                array_stride: 12,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3],
            })],
            wgpu::PrimitiveTopology::LineList,
        );
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view3d uniform"),
            size: std::mem::size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view3d"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        let grid = grid_lines();
        let lines = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("view3d grid"),
            contents: bytemuck::cast_slice(&grid),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let finite: Vec<[f32; 3]> = points
            .iter()
            .copied()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        let ramp = finite
            .iter()
            .fold([f32::MAX, f32::MIN], |[lo, hi], p| [lo.min(p[2]), hi.max(p[2])]);
        let points_buffer = (!finite.is_empty()).then(|| {
            let b = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("view3d points"),
                contents: bytemuck::cast_slice(&finite),
                usage: wgpu::BufferUsages::VERTEX,
            });
            (b, finite.len() as u32)
        });
        let count = finite.len() as u32;
        render_state.renderer.write().callback_resources.insert(Resources {
            points_pipeline,
            lines_pipeline,
            uniform,
            bind_group,
            lines,
            line_vertices: grid.len() as u32,
            points: points_buffer,
            engine_points: None,
            joints_pipeline,
            bones_pipeline,
            engine_joints: None,
            ramp: if count > 0 { ramp } else { [0.0, 1.0] },
        });
        View3d {
            camera: OrbitCamera::framing(&finite),
            point_size: 2.0,
            points: count,
        }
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
    pub fn set_engine_keypoints(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        buffers: &posefuse::rgbd::KeypointBuffers<'_>,
    ) {
        let kp = &buffers.keypoints;
        let joints = (kp.size() / 12) as u32;
        let bones = buffers.bones.map(|b| (b.clone(), buffers.index_count));
        let mut renderer = render_state.renderer.write();
        if let Some(r) = renderer.callback_resources.get_mut::<Resources>() {
            r.engine_joints = Some((kp.buffer().clone(), kp.offset(), kp.size(), joints, bones));
        }
    }

    /// Draws `points`, an engine tensor `(N, 3)` f32 on the renderer's device (an output of a
    /// compiled graph: `VERTEX` usage), straight from its buffer as the instance vertex buffer:
    /// no copy, no download. `bounds` (the points' box, known to the caller) frames the camera
    /// and sets the colour ramp when the scene has no other points.
    pub fn set_engine_points(
        &mut self,
        render_state: &egui_wgpu::RenderState,
        points: &posefuse::engine::Tensor,
        bounds: [Vec3; 2],
    ) {
        let n = (points.size() / 12) as u32;
        let mut renderer = render_state.renderer.write();
        let Some(r) = renderer.callback_resources.get_mut::<Resources>() else {
            return;
        };
        r.engine_points = Some((points.buffer().clone(), points.offset(), points.size(), n));
        if self.points == 0 {
            r.ramp = [bounds[0].z, bounds[1].z];
            self.camera = OrbitCamera::framing(&[bounds[0].to_array(), bounds[1].to_array()]);
            // From behind the camera that took the depth, a little above.
            self.camera.yaw = -std::f32::consts::FRAC_PI_2 - 0.4;
            self.camera.pitch = 0.35;
        }
        self.points += n;
    }

    /// The view in `size` points of the UI: handles the camera input and adds the paint
    /// callback.
    pub fn show(&mut self, ui: &mut egui::Ui, size: egui::Vec2) -> egui::Response {
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        self.camera.handle(ui, &response);
        let ppp = ui.ctx().pixels_per_point();
        let callback = Paint {
            view_proj: self.camera.view_proj(rect.width() / rect.height().max(1.0)),
            viewport: [rect.width() * ppp, rect.height() * ppp],
            point_size: self.point_size * ppp,
        };
        ui.painter().rect_filled(rect, 0.0, egui::Color32::from_rgb(18, 18, 24));
        ui.painter()
            .add(egui_wgpu::Callback::new_paint_callback(rect, callback));
        response
    }
}

/// One frame's draw of the 3-D view.
struct Paint {
    view_proj: Mat4,
    viewport: [f32; 2],
    point_size: f32,
}

impl egui_wgpu::CallbackTrait for Paint {
    fn prepare(
        &self,
        _device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get::<Resources>() {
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
            };
            queue.write_buffer(&r.uniform, 0, bytemuck::bytes_of(&u));
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(r) = resources.get::<Resources>() else {
            return;
        };
        pass.set_bind_group(0, &r.bind_group, &[]);
        pass.set_pipeline(&r.lines_pipeline);
        pass.set_vertex_buffer(0, r.lines.slice(..));
        pass.draw(0..r.line_vertices, 0..1);
        if let Some((buffer, n)) = &r.points {
            pass.set_pipeline(&r.points_pipeline);
            pass.set_vertex_buffer(0, buffer.slice(..));
            pass.draw(0..6, 0..*n);
        }
        if let Some((buffer, offset, size, n)) = &r.engine_points {
            pass.set_pipeline(&r.points_pipeline);
            pass.set_vertex_buffer(0, buffer.slice(*offset..*offset + *size));
            pass.draw(0..6, 0..*n);
        }
        if let Some((buffer, offset, size, joints, bones)) = &r.engine_joints {
            let slice = buffer.slice(*offset..*offset + *size);
            if let Some((index, count)) = bones {
                pass.set_pipeline(&r.bones_pipeline);
                pass.set_vertex_buffer(0, slice);
                pass.set_index_buffer(index.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..*count, 0, 0..1);
            }
            pass.set_pipeline(&r.joints_pipeline);
            pass.set_vertex_buffer(0, slice);
            pass.draw(0..6, 0..*joints);
        }
    }
}
