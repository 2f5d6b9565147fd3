//! `posefuse-viewer`: an interactive viewer for posefuse on eframe / egui-wgpu.
//!
//! The engine runs on eframe's own `wgpu::Device` ([`posefuse::engine::Gpu::from_adapter_device`]
//! on the [`egui_wgpu::RenderState`] of the creation context): one device for the UI and the
//! models, nothing uploaded twice. The layers:
//!
//! - [`scene`]: the inputs (frame, depth, point cloud) read from files, and the depth's colour
//!   map (OpenCV's jet, [`posefuse::engine::jet_colormap`]).
//! - [`worker`]: blocking work (BlazePose, VoxelPoseNet-SE, PVNet, compiling LIF-Net) on
//!   worker threads with a clone of the shared [`posefuse::engine::Gpu`], polled by the UI.
//! - [`runs`]: the models of `posefuse pose`, `pose-rgbd` and `pose-object` with the CLI's
//!   inputs; LIF-Net is submitted from the frame loop and polled
//!   ([`posefuse::pose::PoseEstimator::submit`]), one estimator per modality.
//! - [`overlay`]: the 2-D overlays over the frame (boxes, skeletons, projected keypoints,
//!   object boxes and axes, masks, the RANSAC inlier heat map); [`panel`]: the side panel's
//!   run states, timings, GPU stages and memory.
//! - [`cli`]: the binary's flags and subcommands (the CLI commands' names and meanings), read
//!   into [`ViewerOptions`].
//! - [`cloud`]: the depth map back-projected to 3-D points by an engine graph on the shared
//!   device; the 3-D view draws them from the engine's output buffer (no host copy).
//! - [`frames`], [`player`], [`files`], [`inputs`]: sequences (a folder or a manifest) decoded
//!   on a loader thread and played (play / pause / step / scrub), files dropped, picked in the
//!   system dialog or typed, opened as what they are.
//! - [`view3d`]: the 3-D view, an `egui_wgpu` paint callback drawing into its own colour +
//!   depth target (points as screen-space quads, the engine's skinned mesh and skeleton from
//!   its buffers, object boxes, the camera frustum, a grid and axes) and an orbit camera.
//! - [`app`]: the panels and the [`eframe::App`].

use std::sync::Arc;

use eframe::egui_wgpu::{self, wgpu};

pub mod app;
pub mod cli;
pub mod cloud;
pub mod files;
pub mod frames;
pub mod inputs;
pub mod overlay;
pub mod panel;
pub mod player;
pub mod runs;
pub mod scene;
pub mod view3d;
pub mod worker;

pub use app::{Viewer, ViewerOptions};

/// eframe's wgpu setup for the viewer: a device with the adapter's full limits and, where the
/// adapter has them, timestamp queries and subgroups (what `posefuse::engine::Gpu::new` asks
/// for), so the engine plans on the same device as it would on its own.
pub fn wgpu_setup() -> egui_wgpu::WgpuSetup {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    setup.device_descriptor = Arc::new(device_descriptor);
    egui_wgpu::WgpuSetup::CreateNew(setup)
}

/// The device the viewer asks `adapter` for (see [`wgpu_setup`]).
pub fn device_descriptor(adapter: &wgpu::Adapter) -> wgpu::DeviceDescriptor<'static> {
    let opportunistic =
        wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS | wgpu::Features::SUBGROUP;
    wgpu::DeviceDescriptor {
        label: Some("posefuse-viewer device"),
        required_features: adapter.features() & opportunistic,
        required_limits: adapter.limits(),
        ..Default::default()
    }
}

/// The engine on the renderer's device: the same `wgpu::Device` and queue, no second device.
pub fn engine_gpu(render_state: &egui_wgpu::RenderState) -> posefuse::engine::Gpu {
    posefuse::engine::Gpu::from_adapter_device(
        &render_state.adapter,
        Arc::new(render_state.device.clone()),
        Arc::new(render_state.queue.clone()),
    )
}
