//! Compiling and running graphs.
//!
//! Compiling plans buffers without a device (`plan.rs`: dead nodes dropped, intermediates
//! pooled by liveness), lowers every node into checked dispatches (`kernels::lower`: 32-bit
//! parameters, loop bounds), then creates what the plan asks for: output, input, weight and
//! pooled buffers, pipelines through the [`Gpu`]'s cache, one uniform buffer with every
//! dispatch's parameters and every bind group, once.
//!
//! Running (`run.rs`) copies inputs in, records every dispatch into one command encoder and
//! submits it once. Running the same [`CompiledGraph`] again allocates nothing.

use std::sync::Arc;

use crate::device::{Gpu, PipelineEntry};
use crate::graph::{Graph, Value, ValueKind};
use crate::kernels::{self, Bind, BindingKind, Caps, LowerError};
use crate::tensor::{storage_usages, DType, Shape};

mod error;
mod plan;
mod profile;
mod run;
mod texture;

pub use error::ExecError;
pub use profile::{stage_times, NodeTiming};
pub use run::{PendingRun, RunOutputs};
pub use texture::PixelLayout;

use profile::Profiler;

/// Memory and work accounting of a compiled graph.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MemoryReport {
    /// Op nodes scheduled.
    pub nodes: usize,
    /// Compute dispatches per run.
    pub dispatches: usize,
    /// Bytes all intermediate values would take with a buffer each.
    pub intermediate_bytes_without_reuse: u64,
    /// Bytes of intermediate buffers actually allocated (the peak, since buffers are reused).
    pub peak_intermediate_bytes: u64,
    /// Number of intermediate buffers allocated.
    pub intermediate_buffers: usize,
    /// Bytes of weights and constants.
    pub weight_bytes: u64,
    /// Bytes of input buffers.
    pub input_bytes: u64,
    /// Bytes of output buffers.
    pub output_bytes: u64,
}

impl std::fmt::Display for MemoryReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
        write!(
            f,
            "{} nodes, {} dispatches; intermediates {:.2} MiB without reuse, {:.2} MiB peak with reuse ({} buffers); weights {:.2} MiB; inputs {:.2} MiB; outputs {:.2} MiB",
            self.nodes,
            self.dispatches,
            mib(self.intermediate_bytes_without_reuse),
            mib(self.peak_intermediate_bytes),
            self.intermediate_buffers,
            mib(self.weight_bytes),
            mib(self.input_bytes),
            mib(self.output_bytes)
        )
    }
}

/// Options for [`CompiledGraph::compile_with`].
#[derive(Clone, Copy, Debug)]
pub struct CompileOptions {
    /// Record GPU timestamps around every node (ignored if the device lacks timestamp queries).
    pub profile: bool,
    /// Use only kernels that need no optional device feature (no subgroup variants), e.g.
    /// to compare against or test the portable kernels on a device that has subgroups.
    pub portable_kernels: bool,
    /// The longest any blocking call of this graph ([`CompiledGraph::run`], the reads, a
    /// [`PendingRun::wait`]) waits for the GPU before giving up with [`ExecError::Timeout`]
    /// (default 10 minutes): a hung or lost device, or one an application keeps busy, never
    /// blocks the caller forever. `None` waits as long as it takes.
    pub wait_timeout: Option<std::time::Duration>,
}

impl Default for CompileOptions {
    fn default() -> Self {
        CompileOptions {
            profile: false,
            portable_kernels: false,
            wait_timeout: Some(DEFAULT_WAIT_TIMEOUT),
        }
    }
}

/// [`CompileOptions::wait_timeout`]'s default.
pub const DEFAULT_WAIT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(600);

pub(crate) struct Dispatch {
    pipeline: Arc<PipelineEntry>,
    bind_group: wgpu::BindGroup,
    grid: (u32, u32),
    /// The node it belongs to (profiling groups dispatches by node).
    pub node: usize,
}

struct Slot {
    name: String,
    buffer: wgpu::Buffer,
    byte_offset: u64,
    shape: Shape,
    dtype: DType,
}

struct OutputSlot {
    slot: Slot,
    staging: wgpu::Buffer,
}

/// A graph planned for one device: buffers, pipelines, bind groups and parameters are all
/// created once; [`CompiledGraph::run`] only writes inputs and submits. `Send`, so it can be
/// compiled on one thread and run on another.
pub struct CompiledGraph {
    gpu: Gpu,
    dispatches: Vec<Dispatch>,
    node_names: Vec<(String, &'static str)>,
    inputs: Vec<Slot>,
    inputs_set: Vec<bool>,
    outputs: Vec<OutputSlot>,
    _uniform: wgpu::Buffer,
    report: MemoryReport,
    profiler: Option<Profiler>,
    in_flight: Arc<()>,
    wait_timeout: Option<std::time::Duration>,
    /// The parameter block of `set_input_texture`, made at its first call and rewritten after
    /// (a frame loop sets a texture every frame).
    texture_params: Option<wgpu::Buffer>,
}

/// `groups` workgroups as a grid within `max_dim` per dimension: along x, folded into y past
/// it (the shaders' `workgroup_index`); `None` when even `max_dim²` is too few.
pub(crate) fn fold_grid(groups: u64, max_dim: u32) -> Option<(u32, u32)> {
    let groups = groups.max(1);
    let x = groups.min(max_dim as u64);
    let y = groups.div_ceil(x);
    (y <= max_dim as u64).then_some((x as u32, y as u32))
}

/// Bytes per dispatch in the uniform buffer (at least the device's offset alignment).
const UNIFORM_SLOT: u64 = 256;

impl CompiledGraph {
    /// Compiles `graph` for `gpu`.
    pub fn compile(gpu: &Gpu, graph: &Graph) -> Result<Self, ExecError> {
        Self::compile_with(gpu, graph, CompileOptions::default())
    }

    /// Compiles with options (profiling, portable kernels).
    pub fn compile_with(gpu: &Gpu, graph: &Graph, options: CompileOptions) -> Result<Self, ExecError> {
        let limits = gpu.limits();
        let bind_limit = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let limit_name = if limits.max_storage_buffer_binding_size <= limits.max_buffer_size {
            "max_storage_buffer_binding_size"
        } else {
            "max_buffer_size"
        };
        let plan = plan::plan(graph, bind_limit, limit_name)?;

        // Lowered before anything is allocated, so an over-large parameter or a dispatch over
        // the loop bound is refused with nothing created.
        let caps = Caps {
            subgroups_of_8: gpu.has_subgroup_size(8) && !options.portable_kernels,
        };
        let mut specs = Vec::new();
        for &n in &plan.schedule {
            let name = || graph.nodes[n].name.clone();
            let lowered = kernels::lower(graph, n, caps).map_err(|e| match e {
                LowerError::Overflow { kernel, value } => ExecError::ParameterOverflow {
                    node: name(),
                    kernel,
                    value,
                },
                LowerError::Trips { kernel, trips } => ExecError::LoopBound {
                    node: name(),
                    kernel,
                    trips,
                    limit: crate::bounds::MAX_LOOP_TRIPS,
                },
            })?;
            specs.extend(lowered.into_iter().map(|s| (n, s)));
        }
        let max_dim = limits.max_compute_workgroups_per_dimension;
        let mut grids = Vec::with_capacity(specs.len());
        for (n, spec) in &specs {
            let grid = fold_grid(spec.groups, max_dim).ok_or_else(|| ExecError::TooManyWorkgroups {
                node: graph.nodes[*n].name.clone(),
                groups: spec.groups.max(1),
                limit: max_dim,
            })?;
            grids.push(grid);
        }

        let root = |v: Value| graph.storage_of(v).0;
        let device = gpu.device();
        let new_buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16).next_multiple_of(4),
                usage,
                mapped_at_creation: false,
            })
        };
        let bytes_of = |v: Value| plan::bytes_of(graph, v);
        let nv = graph.values.len();
        let mut report = MemoryReport {
            nodes: plan.schedule.len(),
            dispatches: specs.len(),
            intermediate_bytes_without_reuse: plan.bytes_without_reuse,
            peak_intermediate_bytes: plan.pool.iter().sum(),
            intermediate_buffers: plan.pool.len(),
            ..Default::default()
        };
        let mut buffer_of: Vec<Option<wgpu::Buffer>> = vec![None; nv];

        // Outputs: dedicated buffers an application may bind (vertex/index usage too).
        let out_usage = storage_usages() | wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::INDEX;
        let mut outputs = Vec::new();
        for (name, v) in &graph.outputs {
            let r = root(*v);
            if buffer_of[r.0].is_none() {
                // An output that is an input or a weight is that same buffer, given output usage.
                if matches!(graph.values[r.0].kind, ValueKind::Node(_)) {
                    report.output_bytes += bytes_of(r);
                }
                buffer_of[r.0] = Some(new_buffer(name, bytes_of(r), out_usage));
            }
            let staging = new_buffer(
                &format!("{name} readback"),
                bytes_of(*v),
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            let info = &graph.values[v.0];
            outputs.push(OutputSlot {
                slot: Slot {
                    name: name.clone(),
                    buffer: buffer_of[r.0].clone().expect("output buffer just created"),
                    byte_offset: (graph.storage_of(*v).1 * 4) as u64,
                    shape: info.shape.clone(),
                    dtype: info.dtype,
                },
                staging,
            });
        }

        // Inputs and weights.
        let mut inputs = Vec::new();
        for i in (0..nv).filter(|&i| plan.used[i]) {
            let bytes = bytes_of(Value(i));
            match &graph.values[i].kind {
                ValueKind::Input(name) => {
                    report.input_bytes += bytes;
                    let b = buffer_of[i]
                        .get_or_insert_with(|| new_buffer(name, bytes, storage_usages()))
                        .clone();
                    inputs.push(Slot {
                        name: name.clone(),
                        buffer: b,
                        byte_offset: 0,
                        shape: graph.values[i].shape.clone(),
                        dtype: graph.values[i].dtype,
                    });
                }
                ValueKind::Weight(words) => {
                    report.weight_bytes += bytes;
                    let b = buffer_of[i]
                        .get_or_insert_with(|| new_buffer(&graph.values[i].name, bytes, storage_usages()))
                        .clone();
                    gpu.queue().write_buffer(&b, 0, bytemuck::cast_slice(words));
                }
                _ => {}
            }
        }
        inputs.sort_by(|a, b| a.name.cmp(&b.name));

        // Intermediates: the plan's pool.
        let pool: Vec<wgpu::Buffer> = plan
            .pool
            .iter()
            .map(|&bytes| new_buffer("intermediate", bytes, storage_usages()))
            .collect();
        for (v, p) in plan.pool_of.iter().enumerate() {
            if let Some(p) = p {
                buffer_of[v] = Some(pool[*p].clone());
            }
        }

        // Dispatches: pipelines, uniform slots, bind groups.
        let align = (limits.min_uniform_buffer_offset_alignment as u64).max(UNIFORM_SLOT);
        let uniform = new_buffer(
            "dispatch parameters",
            align * specs.len().max(1) as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let mut uniform_data = vec![0u8; (align * specs.len().max(1) as u64) as usize];
        let mut dispatches = Vec::with_capacity(specs.len());
        for (i, ((n, spec), grid)) in specs.iter().zip(grids).enumerate() {
            let bytes: &[u8] = bytemuck::cast_slice(&spec.words);
            let at = i * align as usize;
            uniform_data[at..at + bytes.len()].copy_from_slice(bytes);
            let entry = gpu.pipeline(&spec.key)?;
            let layout = spec.key.kernel.info().bindings;
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniform,
                    offset: at as u64,
                    size: std::num::NonZeroU64::new(UNIFORM_SLOT),
                }),
            }];
            for (bind, &(binding, kind)) in spec.binds.iter().zip(layout.iter().skip(1)) {
                let buffer = match bind {
                    Bind::Value(v) => buffer_of[root(*v).0].as_ref().expect("every bound value has a buffer"),
                    Bind::Dummy => gpu.dummy_buffer(matches!(kind, BindingKind::Write)),
                };
                entries.push(wgpu::BindGroupEntry {
                    binding,
                    resource: buffer.as_entire_binding(),
                });
            }
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&graph.nodes[*n].name),
                layout: &entry.layout,
                entries: &entries,
            });
            dispatches.push(Dispatch {
                pipeline: entry,
                bind_group,
                grid,
                node: *n,
            });
        }
        gpu.queue().write_buffer(&uniform, 0, &uniform_data);

        let profiler = (options.profile && gpu.supports_timestamps()).then(|| Profiler::new(device, &dispatches));
        let node_names = graph.nodes.iter().map(|n| (n.name.clone(), n.op.kind())).collect();
        let inputs_set = vec![false; inputs.len()];
        Ok(Self {
            gpu: gpu.clone(),
            dispatches,
            node_names,
            inputs,
            inputs_set,
            outputs,
            _uniform: uniform,
            report,
            profiler,
            in_flight: Arc::new(()),
            wait_timeout: options.wait_timeout,
            texture_params: None,
        })
    }

    /// Memory and dispatch accounting.
    pub fn report(&self) -> &MemoryReport {
        &self.report
    }

    /// The device this graph runs on.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Input names and shapes.
    pub fn inputs(&self) -> impl Iterator<Item = (&str, &[usize], DType)> {
        self.inputs.iter().map(|s| (s.name.as_str(), s.shape.dims(), s.dtype))
    }

    /// Output names and shapes.
    pub fn outputs(&self) -> impl Iterator<Item = (&str, &[usize], DType)> {
        self.outputs
            .iter()
            .map(|o| (o.slot.name.as_str(), o.slot.shape.dims(), o.slot.dtype))
    }

    fn input_index(&self, name: &str) -> Result<usize, ExecError> {
        self.inputs
            .iter()
            .position(|s| s.name == name)
            .ok_or_else(|| ExecError::UnknownInput {
                name: name.into(),
                known: self.inputs.iter().map(|s| s.name.clone()).collect(),
            })
    }

    fn output_index(&self, name: &str) -> Result<usize, ExecError> {
        self.outputs
            .iter()
            .position(|o| o.slot.name == name)
            .ok_or_else(|| ExecError::UnknownOutput {
                name: name.into(),
                known: self.outputs.iter().map(|o| o.slot.name.clone()).collect(),
            })
    }

    fn output_slot(&self, name: &str) -> Result<&OutputSlot, ExecError> {
        Ok(&self.outputs[self.output_index(name)?])
    }
}
