//! A real-time application embedding posefuse: a winit window and a wgpu renderer whose device
//! the engine shares. Every frame it animates an SMPL pose, records the model's run into the
//! frame's own encoder (`CompiledGraph::encode`: no submit, no wait), and draws the resulting
//! mesh straight from the engine's output buffer (vertex usage) with the model file's faces as
//! the index buffer, in the same submission. Nothing blocks on the GPU.
//!
//! ```text
//! cargo run --release --example embed                       # a synthetic body model
//! cargo run --release --example embed -- --smpl smpl.safetensors --frames 600
//! xvfb-run -a cargo run --release --example embed -- --frames 5 --check
//! ```
//!
//! `--frames N` exits after N frames; `--check` then reads the last frame back (the only wait in
//! the program) and prints how many pixels the mesh covered, for tests. X11 only (winit's
//! `x11` feature; Wayland sessions run it through XWayland).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use posefuse::engine::{wgpu, CompiledGraph, Gpu, Weights};
use posefuse::models;
use winit::application::ApplicationHandler;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, EventLoop};
use winit::window::{Window, WindowId};

/// Clear colour of the frame (a mid grey, so drawn pixels stand out in `--check`).
const BACKGROUND: wgpu::Color = wgpu::Color {
    r: 0.2,
    g: 0.2,
    b: 0.2,
    a: 1.0,
};

const SHADER: &str = r#"
struct View { scale: vec2<f32>, offset: vec2<f32> }
@group(0) @binding(0) var<uniform> view: View;

@vertex
fn vs(@location(0) p: vec3<f32>) -> @builtin(position) vec4<f32> {
    // Orthographic: x right, y up, depth from z (the body fits in a 2 m cube).
    return vec4<f32>(p.xy * view.scale + view.offset, 0.5 + 0.2 * p.z, 1.0);
}

@fragment
fn fs() -> @location(0) vec4<f32> {
    return vec4<f32>(0.9, 0.6, 0.3, 1.0);
}
"#;

struct Args {
    smpl: Option<String>,
    frames: Option<usize>,
    check: bool,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        smpl: None,
        frames: None,
        check: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        match flag.as_str() {
            "--smpl" => a.smpl = Some(it.next().ok_or("--smpl needs a path")?),
            "--frames" => {
                let n = it.next().ok_or("--frames needs a count")?;
                a.frames = Some(n.parse().map_err(|_| format!("--frames {n}: not a count"))?);
            }
            "--check" => a.check = true,
            other => {
                return Err(format!(
                    "unknown flag {other} (flags: --smpl PATH, --frames N, --check)"
                ))
            }
        }
    }
    Ok(a)
}

/// Everything that lives while the window does.
struct Scene {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    model: CompiledGraph,
    pipeline: wgpu::RenderPipeline,
    view: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    indices: wgpu::Buffer,
    index_count: u32,
    started: Instant,
}

impl Scene {
    fn new(window: Arc<Window>, smpl: Option<&str>) -> Result<Self, String> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let surface = instance.create_surface(window.clone()).map_err(|e| e.to_string())?;
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            compatible_surface: Some(&surface),
            ..Default::default()
        }))
        .map_err(|e| format!("no adapter for this window: {e}"))?;
        // The application's device, created as it likes: the engine runs on it.
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("embed app"),
            required_limits: adapter.limits(),
            required_features: adapter.features() & wgpu::Features::SUBGROUP,
            ..Default::default()
        }))
        .map_err(|e| e.to_string())?;
        let gpu = Gpu::from_adapter_device(&adapter, Arc::new(device), Arc::new(queue));
        let size = window.inner_size();
        let caps = surface.get_capabilities(&adapter);
        let format = caps.formats.first().copied().ok_or("the surface offers no format")?;
        let usage = if caps.usages.contains(wgpu::TextureUsages::COPY_SRC) {
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC
        } else {
            wgpu::TextureUsages::RENDER_ATTACHMENT
        };
        let config = wgpu::SurfaceConfiguration {
            usage,
            format,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: wgpu::PresentMode::Fifo,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes[0],
            view_formats: vec![],
            color_space: wgpu::SurfaceColorSpace::Auto,
        };
        surface.configure(gpu.device(), &config);

        // The model: SMPL for one body, compiled once on the shared device.
        let weights = match smpl {
            Some(path) => Weights::open(path).map_err(|e| e.to_string())?,
            None => models::smpl::synthetic_model(6890, 7, 10, 0).map_err(|e| e.to_string())?,
        };
        let inputs = HashMap::from([
            ("betas".to_string(), vec![1, 10]),
            ("global_orient".to_string(), vec![1, 3]),
            ("body_pose".to_string(), vec![1, 69]),
        ]);
        let budget = posefuse::engine::MemoryBudget::of(&gpu);
        let graph =
            models::build_for("smpl", &serde_json::json!({}), &weights, &inputs, budget).map_err(|e| e.to_string())?;
        let mut model = CompiledGraph::compile(&gpu, &graph).map_err(|e| e.to_string())?;
        model.set_input("betas", &[0.0; 10]).map_err(|e| e.to_string())?;

        let (_, faces) = weights.i32("faces").map_err(|e| e.to_string())?;
        let indices = buffer(&gpu, "faces", bytemuck::cast_slice(&faces), wgpu::BufferUsages::INDEX);
        let view = buffer(
            &gpu,
            "view",
            &[0u8; 16],
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let device = gpu.device();
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("mesh"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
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
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: view.as_entire_binding(),
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mesh"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("mesh"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                // The engine's `vertices` output, (1, V, 3) f32: 12 bytes per vertex.
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 12,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3],
                })],
            },
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(format.into())],
            }),
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            multiview_mask: None,
            cache: None,
        });
        Ok(Scene {
            window,
            surface,
            config,
            gpu,
            model,
            pipeline,
            view,
            bind_group,
            indices,
            index_count: faces.len() as u32,
            started: Instant::now(),
        })
    }

    fn resize(&mut self, width: u32, height: u32) {
        self.config.width = width.max(1);
        self.config.height = height.max(1);
        self.surface.configure(self.gpu.device(), &self.config);
    }

    /// One frame: new pose in, the model's run and the mesh draw in one encoder, one submit.
    /// With `check`, the frame is also copied out and the covered pixels counted.
    fn frame(&mut self, check: bool) -> Result<Option<usize>, String> {
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(self.gpu.device(), &self.config);
                return Ok(None);
            }
            _ => return Ok(None),
        };
        let t = self.started.elapsed().as_secs_f32();
        let mut pose = [0.0f32; 69];
        for (i, p) in pose.iter_mut().enumerate() {
            *p = 0.3 * (t * 1.5 + i as f32 * 0.7).sin();
        }
        self.model
            .set_input("global_orient", &[0.0, t * 0.5, 0.0])
            .map_err(|e| e.to_string())?;
        self.model.set_input("body_pose", &pose).map_err(|e| e.to_string())?;
        let aspect = self.config.height as f32 / self.config.width as f32;
        let view = [0.8 * aspect, 0.8, 0.0, 0.0f32];
        self.gpu
            .queue()
            .write_buffer(&self.view, 0, bytemuck::cast_slice(&view));

        let device = self.gpu.device().clone();
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        self.model.encode(&mut enc).map_err(|e| e.to_string())?;
        let vertices = self.model.output("vertices").map_err(|e| e.to_string())?;
        let target = frame.texture.create_view(&wgpu::TextureViewDescriptor::default());
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("mesh"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(BACKGROUND),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_vertex_buffer(
                0,
                vertices
                    .buffer()
                    .slice(vertices.offset()..vertices.offset() + vertices.size()),
            );
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..self.index_count, 0, 0..1);
        }
        let readback = check.then(|| self.copy_out(&mut enc, &frame.texture)).flatten();
        self.gpu.queue().submit([enc.finish()]);
        self.gpu.queue().present(frame);
        Ok(readback.map(|(buf, row)| count_drawn(&self.gpu, &buf, row, &self.config)))
    }

    /// Copies `texture` into a mappable buffer (when the surface allows copies).
    fn copy_out(&self, enc: &mut wgpu::CommandEncoder, texture: &wgpu::Texture) -> Option<(wgpu::Buffer, u32)> {
        if !self.config.usage.contains(wgpu::TextureUsages::COPY_SRC) {
            return None;
        }
        let row = (4 * self.config.width).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let buf = self.gpu.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame readback"),
            size: (row * self.config.height) as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        enc.copy_texture_to_buffer(
            texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buf,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(self.config.height),
                },
            },
            texture.size(),
        );
        Some((buf, row))
    }
}

fn buffer(gpu: &Gpu, label: &str, data: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
    let b = gpu.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: (data.len() as u64).next_multiple_of(4).max(16),
        usage: usage | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    gpu.queue().write_buffer(&b, 0, data);
    b
}

/// Pixels of the read-back frame that differ from the background.
fn count_drawn(gpu: &Gpu, buf: &wgpu::Buffer, row: u32, config: &wgpu::SurfaceConfiguration) -> usize {
    buf.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    let _ = gpu.device().poll(wgpu::PollType::wait_indefinitely());
    let Ok(data) = buf.slice(..).get_mapped_range() else {
        return 0;
    };
    // The corner is background (the body stays inside the middle of the frame), in whatever
    // 8-bit order and encoding the surface uses.
    let background: Vec<i32> = data[..3].iter().map(|&c| c as i32).collect();
    let mut drawn = 0;
    for y in 0..config.height as usize {
        let line = &data[y * row as usize..y * row as usize + 4 * config.width as usize];
        drawn += line
            .chunks(4)
            .filter(|px| px[..3].iter().zip(&background).any(|(&c, &b)| (c as i32 - b).abs() > 8))
            .count();
    }
    drawn
}

struct App {
    args: Args,
    scene: Option<Scene>,
    frames: usize,
    error: Option<String>,
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.scene.is_some() {
            return;
        }
        let attrs = Window::default_attributes()
            .with_title("posefuse: SMPL on the renderer's device")
            .with_inner_size(winit::dpi::PhysicalSize::new(480, 480));
        let made = event_loop
            .create_window(attrs)
            .map_err(|e| e.to_string())
            .and_then(|w| Scene::new(Arc::new(w), self.args.smpl.as_deref()));
        match made {
            Ok(scene) => {
                scene.window.request_redraw();
                self.scene = Some(scene);
            }
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let Some(scene) = &mut self.scene else { return };
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => scene.resize(size.width, size.height),
            WindowEvent::RedrawRequested => {
                let last = self.args.frames.is_some_and(|n| self.frames + 1 >= n);
                match scene.frame(last && self.args.check) {
                    Ok(drawn) => {
                        self.frames += 1;
                        if let Some(d) = drawn {
                            println!("drawn pixels: {d}");
                        }
                    }
                    Err(e) => {
                        self.error = Some(e);
                        event_loop.exit();
                        return;
                    }
                }
                if last {
                    println!("rendered {} frames", self.frames);
                    event_loop.exit();
                } else {
                    scene.window.request_redraw();
                }
            }
            _ => {}
        }
    }
}

fn main() -> std::process::ExitCode {
    let args = match args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("embed: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let mut app = App {
        args,
        scene: None,
        frames: 0,
        error: None,
    };
    let run = EventLoop::new()
        .map_err(|e| e.to_string())
        .and_then(|l| l.run_app(&mut app).map_err(|e| e.to_string()));
    match run.err().or(app.error) {
        None => std::process::ExitCode::SUCCESS,
        Some(e) => {
            eprintln!("embed: {e}");
            std::process::ExitCode::from(1)
        }
    }
}
