//! The GPU handle: an adapter picked headlessly, or a device handed to us by an application.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::kernels::{Kernel, KernelKey};

mod options;

pub use options::{AdapterChoice, GpuOptions};

/// Errors from creating or querying a [`Gpu`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DeviceError {
    /// No adapter matched the request (none at all, or none for the backends, name or index
    /// asked for in [`GpuOptions`] or `WGPU_BACKEND` / `WGPU_ADAPTER_NAME`).
    #[error("no GPU adapter found (backends {backends}, adapter {choice}); on a machine without a GPU install Mesa lavapipe: apt-get install -y mesa-vulkan-drivers libvulkan1")]
    NoAdapter {
        /// Backends that were searched.
        backends: String,
        /// The adapter asked for: `any`, a name filter or an index.
        choice: String,
    },
    /// The adapter lacks features [`GpuOptions::required_features`] asked for.
    #[error("adapter {adapter:?} lacks the required features {missing}")]
    MissingFeatures {
        /// The adapter's name.
        adapter: String,
        /// The missing features.
        missing: String,
    },
    /// A limit [`GpuOptions::required_limits`] asked for is beyond the adapter's.
    #[error("adapter {adapter:?} grants {limit} = {allowed}, {requested} was required")]
    LimitTooHigh {
        /// The adapter's name.
        adapter: String,
        /// The first limit out of range.
        limit: &'static str,
        /// What was required.
        requested: u64,
        /// What the adapter grants.
        allowed: u64,
    },
    /// The adapter refused to create a device.
    #[error("adapter {adapter:?} refused to create a device: {source}")]
    RequestDevice {
        /// The adapter's name.
        adapter: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// A shader failed to compile into a pipeline.
    #[error("kernel {kernel} ({file}) failed to build a pipeline: {message}")]
    Pipeline {
        /// Kernel entry point.
        kernel: &'static str,
        /// Shader file.
        file: &'static str,
        /// wgpu's validation message.
        message: String,
    },
    /// A kernel binds more storage buffers than the device allows per shader stage (a device
    /// created with downlevel limits: the engine's matmuls bind 6).
    #[error("kernel {kernel} binds {needed} storage buffers, the device allows {limit} per stage (max_storage_buffers_per_shader_stage; WebGPU's default is 8)")]
    StorageBindings {
        /// Kernel entry point.
        kernel: &'static str,
        /// Storage buffers it binds.
        needed: u32,
        /// `max_storage_buffers_per_shader_stage`.
        limit: u32,
    },
    /// A kernel needs more workgroup memory than the device grants.
    #[error("kernel {kernel} needs {needed} bytes of workgroup memory, the device allows {limit}")]
    WorkgroupMemory {
        /// Kernel entry point.
        kernel: &'static str,
        /// Bytes the kernel declares.
        needed: u32,
        /// `max_compute_workgroup_storage_size`.
        limit: u32,
    },
}

/// Facts about the adapter that the engine plans with.
#[derive(Debug, Clone)]
pub struct AdapterSummary {
    /// Adapter name (e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`), or `"embedded device"` when the
    /// device was handed in without its adapter.
    pub name: String,
    /// Driver name and version info.
    pub driver: String,
    /// Backend (Vulkan, Metal, ...).
    pub backend: String,
    /// Device type (CPU, discrete GPU, ...).
    pub device_type: String,
    /// Smallest and largest subgroup size the adapter reports (8 and 8 on lavapipe); `None` when unknown.
    pub subgroup_size: Option<(u32, u32)>,
}

impl AdapterSummary {
    fn from_info(info: &wgpu::AdapterInfo) -> Self {
        Self {
            name: info.name.clone(),
            driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            subgroup_size: (info.subgroup_max_size > 0).then_some((info.subgroup_min_size, info.subgroup_max_size)),
        }
    }
}

pub(crate) struct PipelineEntry {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

/// A wgpu device and queue plus the engine's pipeline cache.
///
/// Make one with [`Gpu::new`] (headless: picks an adapter) or [`Gpu::from_device`] (embedding:
/// runs on the device an application already renders with). Cloning is cheap and shares the
/// pipeline cache.
#[derive(Clone)]
pub struct Gpu {
    device: Arc<wgpu::Device>,
    queue: Arc<wgpu::Queue>,
    summary: Arc<AdapterSummary>,
    pipelines: Arc<Mutex<HashMap<KernelKey, Arc<PipelineEntry>>>>,
    dummy: wgpu::Buffer,
    dummy_writable: wgpu::Buffer,
    /// Host read-backs started through this `Gpu` and its clones ([`Gpu::downloads`]).
    downloads: Arc<std::sync::atomic::AtomicU64>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("adapter", &self.summary.name).finish()
    }
}

impl Gpu {
    /// Picks an adapter and creates a device, headless, with the default [`GpuOptions`]
    /// (primary backends, high performance, the adapter's full limits, timestamp queries and
    /// subgroups when available). Honours `WGPU_BACKEND` (e.g. `vulkan`), `WGPU_ADAPTER_NAME`
    /// (a case-insensitive substring of the adapter name) and `WGPU_POWER_PREF`, like wgpu's own
    /// `util` helpers; logs the adapter, driver and limits at `info` level. Blocks until the
    /// device exists.
    pub fn new() -> Result<Self, DeviceError> {
        Self::new_with(GpuOptions::default())
    }

    /// Async form of [`Gpu::new`].
    pub async fn new_async() -> Result<Self, DeviceError> {
        Self::new_with_async(GpuOptions::default()).await
    }

    fn log_limits(&self) {
        let l = self.limits();
        log::info!(
            "adapter {} ({}, {}), driver {}; max storage binding {} B, max buffer {} B, {} workgroups/dim, {} B workgroup memory",
            self.summary.name,
            self.summary.backend,
            self.summary.device_type,
            self.summary.driver,
            l.max_storage_buffer_binding_size,
            l.max_buffer_size,
            l.max_compute_workgroups_per_dimension,
            l.max_compute_workgroup_storage_size
        );
    }

    /// Wraps a device an application already owns (for example the one its renderer uses).
    ///
    /// The engine plans with `device.limits()` and `device.features()`; timestamps are used
    /// only if the device was created with `TIMESTAMP_QUERY` and `TIMESTAMP_QUERY_INSIDE_ENCODERS`.
    /// Without the adapter the subgroup size is unknown, so only portable kernels run; use
    /// [`Gpu::from_adapter_device`] to give it.
    pub fn from_device(device: Arc<wgpu::Device>, queue: Arc<wgpu::Queue>) -> Self {
        let summary = AdapterSummary {
            name: "embedded device".to_string(),
            driver: String::new(),
            backend: String::new(),
            device_type: String::new(),
            subgroup_size: None,
        };
        Self::build(device, queue, summary)
    }

    /// Like [`Gpu::from_device`], with the adapter the device came from, so the engine also
    /// knows the adapter's name, driver and subgroup size (which enables the subgroup
    /// kernels where the size fits and the device has `SUBGROUP`).
    pub fn from_adapter_device(adapter: &wgpu::Adapter, device: Arc<wgpu::Device>, queue: Arc<wgpu::Queue>) -> Self {
        Self::build(device, queue, AdapterSummary::from_info(&adapter.get_info()))
    }

    fn build(device: Arc<wgpu::Device>, queue: Arc<wgpu::Queue>, summary: AdapterSummary) -> Self {
        // Bound in place of absent optional operands (a bias-free matmul, an unmasked softmax).
        // Two of them: one buffer bound both read-only and read-write in one dispatch would be a
        // usage conflict.
        let new_dummy = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            })
        };
        let dummy = new_dummy("posefuse dummy");
        let dummy_writable = new_dummy("posefuse dummy (read-write)");
        Self {
            device,
            queue,
            summary: Arc::new(summary),
            pipelines: Arc::default(),
            dummy,
            dummy_writable,
            downloads: Arc::default(),
        }
    }

    /// How many host read-backs (a staging buffer mapped for reading: an output, a tensor, a
    /// profile's timestamps) this `Gpu` and its clones have started. An application that
    /// draws the engine's buffers directly checks with it that its frame path reads nothing
    /// back (the viewer's tests do).
    pub fn downloads(&self) -> u64 {
        self.downloads.load(std::sync::atomic::Ordering::Relaxed)
    }

    pub(crate) fn count_download(&self) {
        self.downloads.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }

    /// The wgpu device.
    pub fn device(&self) -> &Arc<wgpu::Device> {
        &self.device
    }

    /// The wgpu queue.
    pub fn queue(&self) -> &Arc<wgpu::Queue> {
        &self.queue
    }

    /// The device's limits (what bindings, dispatches and buffers are checked against).
    pub fn limits(&self) -> wgpu::Limits {
        self.device.limits()
    }

    /// The device's enabled features.
    pub fn features(&self) -> wgpu::Features {
        self.device.features()
    }

    /// Adapter facts (name, driver, backend, subgroup size).
    pub fn adapter(&self) -> &AdapterSummary {
        &self.summary
    }

    /// Whether per-node GPU timestamps can be recorded.
    pub fn supports_timestamps(&self) -> bool {
        self.features()
            .contains(wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS)
    }

    /// Whether subgroup operations are enabled and the subgroup size is exactly `size`
    /// (known only for devices the engine created; an embedded device reports no size).
    pub fn has_subgroup_size(&self, size: u32) -> bool {
        self.features().contains(wgpu::Features::SUBGROUP) && self.summary.subgroup_size == Some((size, size))
    }

    /// The buffer bound in place of an absent operand: one for read-only bindings, another for
    /// read-write ones (a scratch a single-dispatch variant does not use).
    pub(crate) fn dummy_buffer(&self, writable: bool) -> &wgpu::Buffer {
        if writable {
            &self.dummy_writable
        } else {
            &self.dummy
        }
    }

    /// Returns the cached pipeline for `key`, creating it on first use.
    pub(crate) fn pipeline(&self, key: &KernelKey) -> Result<Arc<PipelineEntry>, DeviceError> {
        let mut cache = self.pipelines.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(entry) = cache.get(key) {
            return Ok(entry.clone());
        }
        let kernel: &Kernel = key.kernel.info();
        let limit = self.limits().max_compute_workgroup_storage_size;
        let storage = kernel
            .bindings
            .iter()
            .filter(|(_, k)| {
                matches!(
                    k,
                    crate::kernels::BindingKind::Read | crate::kernels::BindingKind::Write
                )
            })
            .count() as u32;
        let storage_limit = self.limits().max_storage_buffers_per_shader_stage;
        if storage > storage_limit {
            return Err(DeviceError::StorageBindings {
                kernel: kernel.entry,
                needed: storage,
                limit: storage_limit,
            });
        }
        let needed = kernel.workgroup_bytes();
        if needed > limit {
            return Err(DeviceError::WorkgroupMemory {
                kernel: kernel.entry,
                needed,
                limit,
            });
        }
        let started = std::time::Instant::now();
        let source = crate::kernels::shader_source(kernel.file);
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(kernel.file),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let entries: Vec<wgpu::BindGroupLayoutEntry> = kernel
            .bindings
            .iter()
            .map(|&(binding, kind)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match kind {
                    crate::kernels::BindingKind::Uniform => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    crate::kernels::BindingKind::Read => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    crate::kernels::BindingKind::Write => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: false },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    crate::kernels::BindingKind::Texture => wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: false },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                },
                count: None,
            })
            .collect();
        let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(kernel.entry),
            entries: &entries,
        });
        let pipeline_layout = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(kernel.entry),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let constants = key.constants();
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(kernel.entry),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(kernel.entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(DeviceError::Pipeline {
                kernel: kernel.entry,
                file: kernel.file,
                message: err.to_string(),
            });
        }
        // Driver shader compilation dominates cold starts: say which kernel cost what.
        log::debug!(
            "pipeline {} {:?}: {:.1} ms",
            kernel.entry,
            key.spec,
            started.elapsed().as_secs_f64() * 1e3
        );
        let entry = Arc::new(PipelineEntry { pipeline, layout });
        cache.insert(key.clone(), entry.clone());
        Ok(entry)
    }

    /// Number of distinct pipelines created so far (for tests of the cache).
    pub fn cached_pipelines(&self) -> usize {
        self.pipelines.lock().map(|c| c.len()).unwrap_or(0)
    }
}
