//! Compiling and running graphs.
//!
//! Compiling schedules the nodes (builder order is topological; nodes no output depends on
//! are dropped), plans buffers by liveness (an intermediate buffer freed after its last reader
//! is reused by a later value of the same or smaller size; a node's output is allocated before
//! its inputs are released, so no dispatch binds one buffer both read-only and read-write),
//! uploads weights, creates pipelines once through the [`Gpu`]'s cache, and writes every
//! dispatch's parameters into one uniform buffer and its bind group, once.
//!
//! Running copies inputs in, records every dispatch into one command encoder and submits it
//! once. Running the same [`CompiledGraph`] again allocates nothing.

use std::collections::HashMap;
use std::sync::Arc;

use crate::bounds::{self, ceil_div, looped, EPILOGUE_TRIPS, MAX_LOOP_TRIPS};
use crate::device::{DeviceError, Gpu, PipelineEntry};
use crate::graph::{Graph, MaskLayout, Op, ReduceOp, RgbdStage, Rot6dLayout, RotationKind, Value, ValueKind};
use crate::kernels::{BindingKind, KernelId, KernelKey, Params};
use crate::tensor::{storage_usages, DType, PendingDownload, Shape, Tensor, TensorError};

/// Errors from compiling or running a graph.
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    /// Pipeline creation failed or a kernel does not fit the device.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A tensor is too large to bind on this device.
    #[error("tensor {tensor} needs {bytes} bytes; this device binds at most {limit} bytes per storage buffer ({limit_name})")]
    TooLarge {
        /// The tensor (value or weight name).
        tensor: String,
        /// Its size.
        bytes: u64,
        /// The device limit.
        limit: u64,
        /// Which limit.
        limit_name: &'static str,
    },
    /// A dispatch needs more workgroups than even a folded 2-D grid allows.
    #[error("node {node} needs {groups} workgroups, more than {limit}² (max_compute_workgroups_per_dimension)")]
    TooManyWorkgroups {
        /// The node.
        node: String,
        /// Workgroups needed.
        groups: u64,
        /// Per-dimension limit.
        limit: u32,
    },
    /// One invocation of a dispatch would run more loop iterations than any adapter is trusted
    /// with (llvmpipe silently ends loops past 65 535; see [`crate::bounds`]).
    #[error("node {node} ({kernel}) needs up to {trips} loop iterations per invocation, more than the bound of {limit}; reduce the size that grows it (see the README's kernel bounds)")]
    LoopBound {
        /// The node.
        node: String,
        /// The kernel's entry point.
        kernel: &'static str,
        /// Worst-case iterations of one invocation.
        trips: u64,
        /// The bound ([`MAX_LOOP_TRIPS`]).
        limit: u64,
    },
    /// A size or offset of a dispatch does not fit the kernel's 32-bit parameter.
    #[error("node {node} ({kernel}): the value {value} does not fit a 32-bit kernel parameter")]
    ParameterOverflow {
        /// The node.
        node: String,
        /// The kernel's entry point.
        kernel: &'static str,
        /// The value that does not fit.
        value: usize,
    },
    /// The graph still holds placeholders for weights that failed to load.
    #[error("graph has {} weights that were not loaded: {}", .0.len(), .0.join(", "))]
    MissingWeights(Vec<String>),
    /// The graph has no outputs.
    #[error("graph has no outputs: mark at least one value with Graph::output")]
    NoOutputs,
    /// No input of that name.
    #[error("unknown input {name:?}; the graph's inputs are {known:?}")]
    UnknownInput {
        /// The name given.
        name: String,
        /// Declared inputs.
        known: Vec<String>,
    },
    /// No output of that name.
    #[error("unknown output {name:?}; the graph's outputs are {known:?}")]
    UnknownOutput {
        /// The name given.
        name: String,
        /// Declared outputs.
        known: Vec<String>,
    },
    /// An input was never given data.
    #[error("input {name:?} was not set before running")]
    InputNotSet {
        /// The input.
        name: String,
    },
    /// Input data of the wrong size or type.
    #[error("input {name:?}: expected {expected}, found {found}")]
    InputMismatch {
        /// The input.
        name: String,
        /// Expected shape/type.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A non-blocking run of this graph is still pending; wait for or drop its [`PendingRun`].
    #[error("a submitted run of this graph is still pending; wait for it or drop it first")]
    Busy,
    /// The GPU did not finish.
    #[error("waiting for the GPU failed: {0}")]
    Poll(String),
    /// Reading back failed.
    #[error(transparent)]
    Download(#[from] TensorError),
}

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

/// GPU time of one node, from timestamp queries.
#[derive(Clone, Debug)]
pub struct NodeTiming {
    /// Node name (scope path and op).
    pub name: String,
    /// Op kind.
    pub op: &'static str,
    /// GPU time in microseconds.
    pub micros: f64,
}

/// GPU time per stage: timings summed by the first component of the node's scope path
/// (`backbone`, `lidar_encoder`, `head`, ...), as (stage, microseconds, nodes) in order of
/// first appearance.
pub fn stage_times(timings: &[NodeTiming]) -> Vec<(String, f64, usize)> {
    let mut stages: Vec<(String, f64, usize)> = Vec::new();
    for n in timings {
        let stage = n.name.split('.').next().unwrap_or("");
        match stages.iter_mut().find(|(s, _, _)| s == stage) {
            Some(e) => {
                e.1 += n.micros;
                e.2 += 1;
            }
            None => stages.push((stage.to_string(), n.micros, 1)),
        }
    }
    stages
}

/// Options for [`CompiledGraph::compile_with`].
#[derive(Clone, Copy, Debug, Default)]
pub struct CompileOptions {
    /// Record GPU timestamps around every node (ignored if the device lacks timestamp queries).
    pub profile: bool,
    /// Use only kernels that need no optional device feature (no subgroup variants), e.g.
    /// to compare against or test the portable kernels on a device that has subgroups.
    pub portable_kernels: bool,
}

#[derive(Clone, Copy)]
enum Bind {
    Value(Value),
    Dummy,
}

struct DispatchSpec {
    key: KernelKey,
    params: Params,
    binds: Vec<Bind>,
    groups: u64,
    /// Worst-case loop iterations of one invocation (bounds.rs), checked against
    /// [`MAX_LOOP_TRIPS`] before anything is allocated.
    trips: u64,
}

struct Dispatch {
    pipeline: Arc<PipelineEntry>,
    bind_group: wgpu::BindGroup,
    grid: (u32, u32),
    node: usize,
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

struct Profiler {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    /// Nodes with dispatches, in order (query pair i belongs to nodes[i]).
    nodes: Vec<usize>,
    recorded: bool,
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
}

/// The tiles of convolution_subgroups.wgsl (tools/shadergen/convolution.py): output positions
/// per workgroup (8 subgroups × 8 lanes × the positions each lane gathers) and output channels
/// per subgroup (8 lanes × the channels each lane owns), for `convolution_shared` and
/// `conv_transpose_shared`.
const CONV_SHARED_POSITIONS: usize = 256;
const CONV_SHARED_CHANNELS: usize = 32;
const CONV_TRANSPOSE_SHARED_POSITIONS: usize = 256;
const CONV_TRANSPOSE_SHARED_CHANNELS: usize = 32;

fn groups_for(count: usize, kernel: KernelId) -> u64 {
    count.div_ceil(kernel.workgroup_size() as usize) as u64
}

fn elementwise_key(kernel: KernelId, op: u32) -> KernelKey {
    KernelKey::new(kernel).with("OP", op)
}

/// Translates one node into kernel dispatches (offsets in elements, relative to each value's
/// storage root).
/// Device facts that choose between kernel variants.
#[derive(Clone, Copy, Debug)]
struct Caps {
    /// Subgroups of exactly 8 lanes (the subgroup matmul's layout).
    subgroups_of_8: bool,
}

fn lower(graph: &Graph, node_index: usize, caps: Caps) -> Vec<DispatchSpec> {
    let node = &graph.nodes[node_index];
    let out = node.output;
    let off = |v: Value| graph.storage_of(v).1;
    let numel = |v: Value| graph.values[v.0].shape.numel();
    match &node.op {
        Op::Unary { act } => {
            let (code, param) = act.code();
            let x = node.inputs[0];
            let params = Params::default()
                .dims8(&[])
                .dims8(&[])
                .dims8(&[])
                .u(0)
                .u(numel(out))
                .u(off(x))
                .u(0)
                .u(off(out))
                .f(param)
                .u(1)
                .u(0);
            vec![DispatchSpec {
                key: elementwise_key(KernelId::Unary, code),
                params,
                binds: vec![Bind::Value(x), Bind::Dummy, Bind::Value(out)],
                groups: groups_for(numel(out), KernelId::Unary),
                trips: looped(8, 0),
            }]
        }
        Op::Binary {
            op,
            shape,
            a_strides,
            b_strides,
            contiguous,
        } => {
            let (a, b) = (node.inputs[0], node.inputs[1]);
            let params = Params::default()
                .dims8(shape)
                .dims8(a_strides)
                .dims8(b_strides)
                .u(shape.len())
                .u(numel(out))
                .u(off(a))
                .u(off(b))
                .u(off(out))
                .f(0.0)
                .u(0)
                .u(0);
            vec![DispatchSpec {
                key: elementwise_key(KernelId::Binary, *op as u32).with("CONTIGUOUS", *contiguous as u32),
                params,
                binds: vec![Bind::Value(a), Bind::Value(b), Bind::Value(out)],
                groups: groups_for(numel(out), KernelId::Binary),
                trips: looped(shape.len() as u64, 0),
            }]
        }
        Op::Matmul {
            m,
            n,
            k,
            batch0,
            batch1,
            a,
            b,
            c_ld,
            c_stride0,
            c_stride1,
            trans_b,
            alpha,
            act,
            bias,
        } => {
            let (code, act_param) = act.code();
            let tiles_n = n.div_ceil(MATMUL_COLS);
            let batch = batch0 * batch1;
            let key = KernelKey::new(KernelId::Matmul)
                .with("TRANS_B", *trans_b as u32)
                .with("HAS_BIAS", bias.is_some() as u32)
                .with("ACT", code)
                .with(
                    "VEC_A",
                    (a.ld % 4 == 0 && a.offset % 4 == 0 && a.stride0 % 4 == 0 && a.stride1 % 4 == 0) as u32,
                )
                .with(
                    "VEC_B",
                    (b.ld % 4 == 0
                        && b.offset % 4 == 0
                        && b.stride0 % 4 == 0
                        && b.stride1 % 4 == 0
                        && (*trans_b || n % 4 == 0)) as u32,
                );
            // Rows [first, first + rows) with the given kernel and tile height.
            let spec = |kernel: KernelId, first: usize, rows: usize, tile_rows: usize| {
                let tiles_m = rows.div_ceil(tile_rows);
                let params = Params::default()
                    .u(rows)
                    .u(*n)
                    .u(*k)
                    .u(*batch1)
                    .u(a.offset + first * a.ld)
                    .u(a.ld)
                    .u(a.stride0)
                    .u(a.stride1)
                    .u(b.offset)
                    .u(b.ld)
                    .u(b.stride0)
                    .u(b.stride1)
                    .u(off(out) + first * c_ld)
                    .u(*c_ld)
                    .u(*c_stride0)
                    .u(*c_stride1)
                    .u(bias.map(off).unwrap_or(0))
                    .u(tiles_n)
                    .u(tiles_m)
                    .u(batch)
                    .f(*alpha)
                    .f(act_param)
                    .u(0)
                    .u(0);
                let bias_bind = bias.map(Bind::Value).unwrap_or(Bind::Dummy);
                DispatchSpec {
                    key: KernelKey {
                        kernel,
                        spec: key.spec.clone(),
                    },
                    params,
                    binds: vec![
                        Bind::Value(a.value),
                        Bind::Value(b.value),
                        bias_bind,
                        Bind::Value(out),
                        Bind::Value(a.value),
                        Bind::Value(b.value),
                    ],
                    groups: (tiles_n * tiles_m * batch) as u64,
                    trips: looped((*k / 4) as u64, 0) + looped(3, 0) + EPILOGUE_TRIPS,
                }
            };
            // A short remainder of rows (M = 193: one row past three full tiles) goes to the
            // short-tile kernel instead of costing a whole extra tile.
            let tail = m % MATMUL_ROWS;
            let full = if caps.subgroups_of_8 {
                KernelId::MatmulSharedB
            } else {
                KernelId::Matmul
            };
            if *trans_b && batch == 1 && *m <= FEW_ROWS {
                let mut s = spec(KernelId::MatmulFewRows, 0, *m, FEW_ROWS);
                s.key = s.key.with("ROWS", *m as u32);
                s.groups = n.div_ceil(64) as u64;
                vec![s]
            } else if tail == 0 || tail > MATMUL_ROWS / 2 {
                vec![spec(full, 0, *m, MATMUL_ROWS)]
            } else if *m < MATMUL_ROWS {
                vec![spec(KernelId::MatmulTailRows, 0, *m, MATMUL_TAIL_ROWS)]
            } else {
                let main = m - tail;
                vec![
                    spec(full, 0, main, MATMUL_ROWS),
                    spec(KernelId::MatmulTailRows, main, tail, MATMUL_TAIL_ROWS),
                ]
            }
        }
        Op::Softmax { rows, len, scale, mask } => {
            let x = node.inputs[0];
            let params = Params::default().u(*rows).u(*len).u(off(x)).u(off(out)).f(*scale);
            let (params, mask_bind) = mask_fields(params, mask, off);
            let binds = vec![Bind::Value(x), mask_bind, Bind::Value(out)];
            // Many rows: one invocation per row (no barriers); few or long rows: a workgroup
            // each (its lanes share the row's three passes).
            let (kernel, groups, trips) =
                if *rows >= SOFTMAX_ROWS_PER_INVOCATION_FROM && *len <= bounds::SOFTMAX_ROW_MAX_LEN {
                    let trips = 3 * looped(*len as u64, 0);
                    (KernelId::SoftmaxRows, groups_for(*rows, KernelId::SoftmaxRows), trips)
                } else {
                    let trips = 3 * looped(ceil_div(*len, 64), 0) + 2 * looped(6, 0);
                    (KernelId::Softmax, *rows as u64, trips)
                };
            vec![DispatchSpec {
                key: KernelKey::new(kernel),
                params: params.u(0).u(0).u(0),
                binds,
                groups,
                trips,
            }]
        }
        Op::LayerNorm { rows, len, eps, affine } => {
            let x = node.inputs[0];
            let (wb, bb, wo, bo) = match affine {
                Some((w, b)) => (Bind::Value(*w), Bind::Value(*b), off(*w), off(*b)),
                None => (Bind::Dummy, Bind::Dummy, 0, 0),
            };
            let params = Params::default()
                .u(*rows)
                .u(*len)
                .u(off(x))
                .u(off(out))
                .u(wo)
                .u(bo)
                .f(*eps)
                .u(affine.is_some() as usize);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::LayerNorm),
                params,
                binds: vec![Bind::Value(x), wb, bb, Bind::Value(out)],
                groups: *rows as u64,
                trips: 3 * looped(ceil_div(*len, 64), 0) + 2 * looped(6, 0),
            }]
        }
        Op::Copy { pieces } => pieces
            .iter()
            .map(|p| {
                let src = node.inputs[p.input];
                let count: usize = p.shape.iter().product();
                let run = p.shape.last().copied().unwrap_or(1).max(1);
                let parts = run.div_ceil(bounds::COPY_RUN);
                let part_len = run.div_ceil(parts);
                let invocations = count / run * parts;
                let params = Params::default()
                    .dims8(&p.shape)
                    .dims8(&p.src_strides)
                    .dims8(&p.dst_strides)
                    .u(p.shape.len())
                    .u(invocations)
                    .u(off(src) + p.src_offset)
                    .u(off(out) + p.dst_offset)
                    .u(part_len)
                    .u(parts)
                    .u(0)
                    .u(0);
                DispatchSpec {
                    key: KernelKey::new(KernelId::StridedCopy),
                    params,
                    binds: vec![Bind::Value(src), Bind::Value(out)],
                    groups: groups_for(invocations, KernelId::StridedCopy),
                    trips: looped(p.shape.len() as u64, 0) + looped(part_len as u64, 0),
                }
            })
            .collect(),
        Op::Gather {
            outer,
            src_len,
            index_count,
            inner,
        } => {
            let (x, idx) = (node.inputs[0], node.inputs[1]);
            let count = numel(out);
            let params = Params::default()
                .u(*outer)
                .u(*src_len)
                .u(*index_count)
                .u(*inner)
                .u(off(x))
                .u(off(idx))
                .u(off(out))
                .u(count);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::Gather),
                params,
                binds: vec![Bind::Value(x), Bind::Value(idx), Bind::Value(out)],
                groups: groups_for(count, KernelId::Gather),
                trips: 0,
            }]
        }
        Op::Reduce { op, outer, len, inner } => reduce_specs(graph, node_index, Some(*op), *outer, *len, *inner),
        Op::Argmax { outer, len, inner } => reduce_specs(graph, node_index, None, *outer, *len, *inner),
        Op::FlashAttention {
            rows,
            nq,
            nk,
            head_dim,
            value_dim,
            scale,
            mask,
        } => {
            let (q, k, v) = (node.inputs[0], node.inputs[1], node.inputs[2]);
            let state = node.inputs.get(3 + mask.is_some() as usize).copied();
            let params = Params::default()
                .u(*rows)
                .u(*nq)
                .u(*nk)
                .u(*head_dim)
                .u(*value_dim)
                .u(off(q))
                .u(off(k))
                .u(off(v))
                .u(off(out))
                .f(*scale);
            let (params, mask_bind) = mask_fields(params, mask, off);
            let groups = (rows / nq) * nq.div_ceil(64);
            // Without a state scratch (short sequences) one dispatch takes every key.
            let per_dispatch = if state.is_some() {
                bounds::flash_keys_per_dispatch(*head_dim, *value_dim).max(4)
            } else {
                (*nk).max(1)
            };
            let passes = nk.div_ceil(per_dispatch).max(1);
            (0..passes)
                .map(|p| {
                    let (begin, end) = (p * per_dispatch, ((p + 1) * per_dispatch).min(*nk));
                    let flags = (p == 0) as usize | (((p + 1 == passes) as usize) << 1);
                    DispatchSpec {
                        key: KernelKey::new(KernelId::FlashAttention),
                        params: params.clone().u(begin).u(end).u(flags).u(state.map_or(0, off)),
                        binds: vec![
                            Bind::Value(q),
                            Bind::Value(k),
                            Bind::Value(v),
                            mask_bind,
                            Bind::Value(out),
                            state.map_or(Bind::Dummy, Bind::Value),
                        ],
                        groups: groups as u64,
                        trips: bounds::flash_trips(*head_dim, *value_dim, end - begin),
                    }
                })
                .collect()
        }
        Op::Scratch => Vec::new(),
        Op::FarthestPointSample {
            batch,
            n,
            npoint,
            resident,
        } => {
            let points = node.inputs[0];
            let scratch = node.inputs.get(1).copied();
            // Resident distances live in workgroup memory, so that variant is one dispatch (the
            // builder chose it only where every step fits); the scratch variant resumes.
            let steps = npoint.saturating_sub(1);
            let per_dispatch = if *resident {
                steps.max(1)
            } else {
                bounds::fps_steps_per_dispatch(*n).max(1)
            };
            let passes = steps.div_ceil(per_dispatch).max(1);
            (0..passes)
                .map(|p| {
                    let begin = 1 + p * per_dispatch;
                    let end = (begin + per_dispatch).min(*npoint);
                    let params = Params::default()
                        .u(*batch)
                        .u(*n)
                        .u(*npoint)
                        .u(*resident as usize)
                        .u(off(points))
                        .u(off(out))
                        .u(scratch.map_or(0, off))
                        .u(begin)
                        .u(end.max(begin))
                        .u(0)
                        .u(0)
                        .u(0);
                    DispatchSpec {
                        key: KernelKey::new(KernelId::FarthestPointSample).with("WG", bounds::fps_workgroup(*n)),
                        params,
                        binds: vec![
                            Bind::Value(points),
                            scratch.map_or(Bind::Dummy, Bind::Value),
                            Bind::Value(out),
                        ],
                        groups: *batch as u64,
                        trips: bounds::fps_trips(*n, end.saturating_sub(begin)),
                    }
                })
                .collect()
        }
        Op::BallQuery {
            n,
            npoint,
            nsample,
            radius_squared,
        } => {
            let (points, centroids) = (node.inputs[0], node.inputs[1]);
            let found = node.inputs.get(2).copied();
            let count = numel(centroids) / 3;
            let chunk = if found.is_some() {
                bounds::BALL_QUERY_CHUNK
            } else {
                (*n).max(1)
            };
            let passes = n.div_ceil(chunk).max(1);
            (0..passes)
                .map(|p| {
                    let (begin, end) = (p * chunk, ((p + 1) * chunk).min(*n));
                    let finish = p + 1 == passes;
                    let params = Params::default()
                        .u(*n)
                        .u(*npoint)
                        .u(*nsample)
                        .u(count)
                        .u(off(points))
                        .u(off(centroids))
                        .u(off(out))
                        .f(*radius_squared)
                        .u(begin)
                        .u(end)
                        .u(finish as usize)
                        .u(found.map_or(0, off));
                    DispatchSpec {
                        key: KernelKey::new(KernelId::BallQuery),
                        params,
                        binds: vec![
                            Bind::Value(points),
                            Bind::Value(centroids),
                            Bind::Value(out),
                            found.map_or(Bind::Dummy, Bind::Value),
                        ],
                        groups: groups_for(count, KernelId::BallQuery),
                        trips: looped((end - begin) as u64, 0) + if finish { looped(*nsample as u64, 0) } else { 0 },
                    }
                })
                .collect()
        }
        Op::GroupPoints {
            n,
            npoint,
            nsample,
            feature_channels,
            xyz_first,
        } => {
            let (points, centroids, index) = (node.inputs[0], node.inputs[1], node.inputs[2]);
            let features = node.inputs.get(3).copied();
            let count = numel(out);
            let params = Params::default()
                .u(*n)
                .u(*npoint)
                .u(*nsample)
                .u(*feature_channels)
                .u(*xyz_first as usize)
                .u(count)
                .u(off(points))
                .u(off(centroids))
                .u(off(index))
                .u(features.map_or(0, off))
                .u(off(out))
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::GroupPoints),
                params,
                binds: vec![
                    Bind::Value(points),
                    Bind::Value(centroids),
                    Bind::Value(index),
                    features.map_or(Bind::Dummy, Bind::Value),
                    Bind::Value(out),
                ],
                groups: groups_for(count, KernelId::GroupPoints),
                trips: 0,
            }]
        }
        Op::GroupProjected {
            n,
            npoint,
            nsample,
            channels,
            relu,
        } => {
            let (points, centroids, index, bias) = (node.inputs[0], node.inputs[1], node.inputs[2], node.inputs[3]);
            // One workgroup per centroid.
            let count = numel(out) / (nsample * channels);
            let params = Params::default()
                .u(*n)
                .u(*npoint)
                .u(*nsample)
                .u(*channels)
                .u(count)
                .u(off(points))
                .u(off(centroids))
                .u(off(index))
                .u(off(bias))
                .u(off(out))
                .u(*relu as usize)
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::GroupProjected),
                params,
                binds: vec![
                    Bind::Value(points),
                    Bind::Value(centroids),
                    Bind::Value(index),
                    Bind::Value(bias),
                    Bind::Value(out),
                ],
                groups: count as u64,
                trips: looped(*nsample as u64, looped(ceil_div(*channels, 64), 0)),
            }]
        }
        Op::GatherRows { n, rows, channels } => {
            let (x, index) = (node.inputs[0], node.inputs[1]);
            let count = numel(out);
            let params = Params::default()
                .u(*n)
                .u(*rows)
                .u(*channels)
                .u(count)
                .u(off(x))
                .u(off(index))
                .u(off(out))
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::GatherRows),
                params,
                binds: vec![Bind::Value(x), Bind::Value(index), Bind::Value(out)],
                groups: groups_for(count, KernelId::GatherRows),
                trips: 0,
            }]
        }
        Op::Rotation { kind, count } => {
            let x = node.inputs[0];
            let key = match kind {
                RotationKind::AxisAngle => KernelKey::new(KernelId::AxisAngleToMatrix),
                RotationKind::Rot6d(layout) => {
                    KernelKey::new(KernelId::Rot6dToMatrix).with("LAYOUT", (*layout == Rot6dLayout::Spin) as u32)
                }
            };
            let params = Params::default().u(*count).u(off(x)).u(off(out)).u(0);
            vec![DispatchSpec {
                key,
                params,
                binds: vec![Bind::Value(x), Bind::Value(out)],
                groups: groups_for(*count, KernelId::AxisAngleToMatrix),
                trips: looped(3, looped(3, 0)),
            }]
        }
        Op::RigidTransform { batch, joints, mode } => {
            let (rotations, rest, parents) = (node.inputs[0], node.inputs[1], node.inputs[2]);
            let params = Params::default()
                .u(*batch)
                .u(*joints)
                .u(off(rotations))
                .u(off(rest))
                .u(off(parents))
                .u(off(out))
                .u(0)
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::RigidTransform).with("MODE", *mode),
                params,
                binds: vec![
                    Bind::Value(rotations),
                    Bind::Value(rest),
                    Bind::Value(parents),
                    Bind::Value(out),
                ],
                groups: groups_for(batch * joints, KernelId::RigidTransform),
                trips: looped(*joints as u64, 0) + looped(*joints as u64, looped(*joints as u64, 0) + EPILOGUE_TRIPS),
            }]
        }
        Op::WarpAffine {
            height,
            width,
            channels,
            out_h,
            out_w,
            x_shift,
        } => {
            let (image, transform, norm) = (node.inputs[0], node.inputs[1], node.inputs[2]);
            let count = numel(out);
            let params = Params::default()
                .u(*height)
                .u(*width)
                .u(*channels)
                .u(*out_h)
                .u(*out_w)
                .u(*x_shift)
                .u(off(image))
                .u(off(transform))
                .u(off(norm))
                .u(off(out))
                .u(count)
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::WarpAffine),
                params,
                binds: vec![
                    Bind::Value(image),
                    Bind::Value(transform),
                    Bind::Value(norm),
                    Bind::Value(out),
                ],
                groups: groups_for(count, KernelId::WarpAffine),
                trips: 0,
            }]
        }
        Op::Convolution {
            geometry: geo,
            transpose,
            relu,
        } => {
            let (x, w) = (node.inputs[0], node.inputs[1]);
            let bias = node.inputs.get(2).copied();
            let out_group = geo.out_channels / geo.groups;
            // The subgroup tiles: channels of one group per subgroup, positions per workgroup.
            let (tile_channels, tile_positions) = if *transpose {
                (CONV_TRANSPOSE_SHARED_CHANNELS, CONV_TRANSPOSE_SHARED_POSITIONS)
            } else {
                (CONV_SHARED_CHANNELS, CONV_SHARED_POSITIONS)
            };
            let shared = caps.subgroups_of_8 && (geo.groups == 1 || out_group.is_multiple_of(tile_channels));
            let co_block = if shared {
                tile_channels
            } else if geo.groups == 1 {
                match geo.out_channels {
                    16.. => 16,
                    8..=15 => 8,
                    4..=7 => 4,
                    _ => 1,
                }
            } else {
                [16, 8, 4, 1].into_iter().find(|b| out_group % b == 0).unwrap_or(1)
            };
            let folded = shared && !*transpose;
            let flat_positions = geo.out_size.iter().product::<usize>() * geo.batch;
            // Subgroups along channels: the layout that pads the (positions × channels) tile least.
            let sg_channels = if folded {
                [1usize, 2, 4, 8]
                    .into_iter()
                    .min_by_key(|&c| {
                        let p = flat_positions.div_ceil(tile_positions / c) * (tile_positions / c);
                        let o = geo.out_channels.div_ceil(tile_channels * c) * tile_channels * c;
                        (p * o, c)
                    })
                    .unwrap_or(1)
            } else {
                1
            };
            let co_blocks = geo.out_channels.div_ceil(co_block * sg_channels);
            let (phases, phase_size) = if *transpose {
                let ps: Vec<usize> = (0..3).map(|a| geo.out_size[a].div_ceil(geo.stride[a])).collect();
                (geo.stride.iter().product::<usize>(), [ps[0], ps[1], ps[2]])
            } else {
                (1, geo.out_size)
            };
            let positions: usize = phase_size.iter().product();
            // The subgroup convolution folds the batch into its position axis.
            let pos_blocks = if folded {
                (positions * geo.batch).div_ceil(tile_positions / sg_channels)
            } else {
                positions.div_ceil(if shared { tile_positions } else { 64 })
            };
            let vec4 = |p: Params, v: [usize; 3]| p.u(v[0]).u(v[1]).u(v[2]).u(0);
            let mut params = Params::default()
                .u(geo.batch)
                .u(geo.in_channels)
                .u(geo.out_channels)
                .u(geo.groups);
            for v in [
                geo.in_size,
                geo.out_size,
                geo.kernel,
                geo.stride,
                geo.padding,
                geo.dilation,
            ] {
                params = vec4(params, v);
            }
            params = params
                .u(off(x))
                .u(off(w))
                .u(bias.map_or(0, off))
                .u(off(out))
                .u(bias.is_some() as usize)
                .u(co_blocks)
                .u(pos_blocks)
                .u(phases);
            params = vec4(params, phase_size);
            // Per input channel of the group, the taps: a transposed convolution's phase visits
            // every stride-th tap only.
            let taps = |a: usize| if *transpose { geo.kernel[a].div_ceil(geo.stride[a]) } else { geo.kernel[a] } as u64;
            let trips = looped(
                (geo.in_channels / geo.groups.max(1)) as u64,
                looped(taps(0), looped(taps(1), looped(taps(2), 0))),
            ) + EPILOGUE_TRIPS;
            let kernel = match (*transpose, shared) {
                (false, false) => KernelId::Convolution,
                (true, false) => KernelId::ConvTranspose,
                (false, true) => KernelId::ConvolutionShared,
                (true, true) => KernelId::ConvTransposeShared,
            };
            let key = KernelKey::new(kernel).with("ACT", *relu as u32);
            let key = match (shared, folded) {
                (false, _) => key.with("CO_BLOCK", co_block as u32),
                (true, true) => key.with("SG_CHANNELS", sg_channels as u32),
                (true, false) => key,
            };
            vec![DispatchSpec {
                key,
                params,
                binds: vec![
                    Bind::Value(x),
                    Bind::Value(w),
                    bias.map(Bind::Value).unwrap_or(Bind::Dummy),
                    Bind::Value(out),
                ],
                groups: (pos_blocks * phases * co_blocks * if folded { 1 } else { geo.batch }) as u64,
                trips,
            }]
        }
        Op::Pool { geometry: geo, average } => {
            let x = node.inputs[0];
            let planes = geo.batch * geo.in_channels;
            let count: usize = geo.out_size.iter().product();
            let vec4 = |p: Params, v: [usize; 3]| p.u(v[0]).u(v[1]).u(v[2]).u(0);
            let mut params = Params::default().u(planes).u(count).u(off(x)).u(off(out));
            for v in [geo.in_size, geo.out_size, geo.kernel, geo.stride, geo.padding] {
                params = vec4(params, v);
            }
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::Pool).with("MODE", *average as u32),
                params,
                binds: vec![Bind::Value(x), Bind::Value(out)],
                groups: groups_for(planes * count, KernelId::Pool),
                trips: looped(
                    geo.kernel[0] as u64,
                    looped(geo.kernel[1] as u64, looped(geo.kernel[2] as u64, 0)),
                ),
            }]
        }
        Op::UpsampleBilinear {
            planes,
            in_size,
            out_size,
            align_corners,
        } => {
            let x = node.inputs[0];
            let params = Params::default()
                .u(*planes)
                .u(in_size[0])
                .u(in_size[1])
                .u(out_size[0])
                .u(out_size[1])
                .u(*align_corners as usize)
                .u(off(x))
                .u(off(out));
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::UpsampleBilinear),
                params,
                binds: vec![Bind::Value(x), Bind::Value(out)],
                groups: groups_for(planes * out_size[0] * out_size[1], KernelId::UpsampleBilinear),
                trips: 0,
            }]
        }
        Op::Rgbd { spec } => {
            let i = &node.inputs;
            let roots = i.get(3).copied();
            let params = |count: usize| {
                Params::default()
                    .u(spec.height)
                    .u(spec.width)
                    .u(spec.people)
                    .u(spec.keypoints)
                    .u(spec.grid)
                    .u(spec.radius)
                    .u(off(i[0]))
                    .u(off(i[1]))
                    .u(off(i[2]))
                    .u(roots.map_or(0, off))
                    .u(off(out))
                    .u(count)
                    .f(spec.voxel)
                    .f(spec.sigma)
                    .f(spec.root_threshold)
                    .u(0)
                    .u(spec.root_joints[0])
                    .u(spec.root_joints[1])
                    .u(spec.root_joints[2])
                    .u(spec.root_count)
            };
            let binds = || {
                vec![
                    Bind::Value(i[0]),
                    Bind::Value(i[1]),
                    Bind::Value(i[2]),
                    roots.map(Bind::Value).unwrap_or(Bind::Dummy),
                    Bind::Value(out),
                ]
            };
            let spec_for = |kernel: KernelId, count: usize, groups: u64, trips: u64| DispatchSpec {
                key: KernelKey::new(kernel),
                params: params(count),
                binds: binds(),
                groups,
                trips,
            };
            let volume = spec.grid.pow(3);
            match spec.stage {
                RgbdStage::RootDepth => {
                    // The search window, clamped to the image, shared by a workgroup's 256 lanes.
                    let side = 2 * spec.radius + 1;
                    let area = side.min(spec.width) * side.min(spec.height);
                    let trips = looped(3, 0) + looped(ceil_div(area, 256), 0) + looped(8, 0) + 2 * looped(5, 0);
                    vec![spec_for(KernelId::RootDepth, spec.people, spec.people as u64, trips)]
                }
                RgbdStage::Voxelize => {
                    let clear = spec.people * volume;
                    let scatter = spec.people * spec.height * spec.width;
                    let maps = spec.people * spec.keypoints * volume;
                    vec![
                        spec_for(
                            KernelId::OccupancyClear,
                            clear,
                            groups_for(clear, KernelId::OccupancyClear),
                            0,
                        ),
                        spec_for(
                            KernelId::OccupancyScatter,
                            scatter,
                            groups_for(scatter, KernelId::OccupancyScatter),
                            0,
                        ),
                        spec_for(
                            KernelId::KeypointScoremaps,
                            maps,
                            groups_for(maps, KernelId::KeypointScoremaps),
                            0,
                        ),
                    ]
                }
                RgbdStage::Decode => {
                    let rows = spec.people * spec.keypoints;
                    let trips = looped(ceil_div(volume, 256), 0) + looped(8, 0);
                    vec![spec_for(KernelId::DecodeKeypoints, rows, rows as u64, trips)]
                }
            }
        }
        Op::ChannelMean { planes, plane_len } => {
            let x = node.inputs[0];
            let mut params = Params::default().u(*planes).u(1).u(off(x)).u(off(out));
            params = params.u(1).u(1).u(*plane_len).u(0);
            for _ in 0..4 {
                params = params.u(1).u(1).u(1).u(0);
            }
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::ChannelMean),
                params,
                binds: vec![Bind::Value(x), Bind::Value(out)],
                groups: *planes as u64,
                trips: looped(ceil_div(*plane_len, 256), 0) + looped(8, 0),
            }]
        }
        Op::ExciteScale {
            batch,
            channels,
            hidden,
            plane_len,
        } => {
            let i = &node.inputs;
            let params = Params::default()
                .u(*channels)
                .u(*hidden)
                .u(*plane_len)
                .u(batch * channels)
                .u(off(i[0]))
                .u(off(i[1]))
                .u(off(out))
                .u(off(i[2]))
                .u(off(i[3]))
                .u(off(i[4]))
                .u(off(i[5]))
                .u(0);
            let mut binds: Vec<Bind> = i.iter().map(|v| Bind::Value(*v)).collect();
            binds.push(Bind::Value(out));
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::ExciteScale),
                params,
                binds,
                groups: (batch * channels) as u64,
                trips: looped(ceil_div(*hidden, 256), looped(*channels as u64, 0))
                    + looped((*hidden).min(256) as u64, 0)
                    + looped(ceil_div(*plane_len, 256), 0)
                    + EPILOGUE_TRIPS,
            }]
        }
        Op::BlurAxis {
            height,
            width,
            channels,
            radius,
            axis,
        } => {
            let (image, taps) = (node.inputs[0], node.inputs[1]);
            let count = numel(out);
            let params = Params::default()
                .u(*height)
                .u(*width)
                .u(*channels)
                .u(*radius)
                .u(off(image))
                .u(off(taps))
                .u(off(out))
                .u(count);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::BlurAxis).with("AXIS", *axis),
                params,
                binds: vec![Bind::Value(image), Bind::Value(taps), Bind::Value(out)],
                groups: groups_for(count, KernelId::BlurAxis),
                trips: looped(2 * *radius as u64 + 1, 0),
            }]
        }
        Op::BlendShapeInput {
            batch,
            betas,
            joints,
            width,
        } => {
            let (bv, rv) = (node.inputs[0], node.inputs[1]);
            let params = Params::default()
                .u(*batch)
                .u(*betas)
                .u(*joints)
                .u(*width)
                .u(off(bv))
                .u(off(rv))
                .u(off(out))
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::BlendShapeInput),
                params,
                binds: vec![Bind::Value(bv), Bind::Value(rv), Bind::Value(out)],
                groups: groups_for(batch * width, KernelId::BlendShapeInput),
                trips: 0,
            }]
        }
        Op::ApplyBlendedTransforms {
            batch,
            vertices,
            translation,
        } => {
            let (posed, blended) = (node.inputs[0], node.inputs[1]);
            let transl = translation.then(|| node.inputs[2]);
            let groups_per_batch = vertices.div_ceil(256);
            let params = Params::default()
                .u(*batch)
                .u(*vertices)
                .u(*translation as usize)
                .u(groups_per_batch)
                .u(off(posed))
                .u(off(blended))
                .u(transl.map_or(0, off))
                .u(off(out));
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::ApplyBlendedTransforms),
                params,
                binds: vec![
                    Bind::Value(posed),
                    Bind::Value(blended),
                    transl.map_or(Bind::Dummy, Bind::Value),
                    Bind::Value(out),
                ],
                groups: (batch * groups_per_batch) as u64,
                trips: looped(3, 0),
            }]
        }
        Op::Im2col {
            channels,
            height,
            width,
            kernel,
            stride,
            padding,
            out_hw,
        } => {
            let x = node.inputs[0];
            let count = numel(out);
            let params = Params::default()
                .u(*channels)
                .u(*height)
                .u(*width)
                .u(kernel[0])
                .u(kernel[1])
                .u(stride[0])
                .u(stride[1])
                .u(padding[0])
                .u(padding[1])
                .u(out_hw[0])
                .u(out_hw[1])
                .u(count)
                .u(off(x))
                .u(off(out))
                .u(0)
                .u(0);
            vec![DispatchSpec {
                key: KernelKey::new(KernelId::Im2col),
                params,
                binds: vec![Bind::Value(x), Bind::Value(out)],
                groups: groups_for(count, KernelId::Im2col),
                trips: 0,
            }]
        }
    }
}

/// Appends the mask fields shared by softmax.wgsl and attention.wgsl (has_mask, offset,
/// broadcast dims and strides) and returns the mask's binding.
fn mask_fields(params: Params, mask: &Option<MaskLayout>, off: impl Fn(Value) -> usize) -> (Params, Bind) {
    match mask {
        Some(m) => (
            params
                .u(1)
                .u(off(m.value))
                .u(m.dim1)
                .u(m.dim2)
                .u(m.strides[0])
                .u(m.strides[1])
                .u(m.strides[2])
                .u(m.col_stride),
            Bind::Value(m.value),
        ),
        None => (params.u(0).u(0).u(1).u(1).u(0).u(0).u(0).u(0), Bind::Dummy),
    }
}

/// A reduction (`op`, or argmax for `None`) along `len`: one dispatch, or, where the builder
/// added chunk scratch, a dispatch over chunks of [`bounds::REDUCE_CHUNK`] and one over them.
fn reduce_specs(
    graph: &Graph,
    node_index: usize,
    op: Option<ReduceOp>,
    outer: usize,
    len: usize,
    inner: usize,
) -> Vec<DispatchSpec> {
    let node = &graph.nodes[node_index];
    let (x, out) = (node.inputs[0], node.output);
    let off = |v: Value| graph.storage_of(v).1;
    let key = |op: Option<ReduceOp>, stage: u32| match op {
        Some(op) => elementwise_key(KernelId::Reduce, op as u32),
        None => KernelKey::new(KernelId::Argmax).with("STAGE", stage),
    };
    // One pass over `span` elements of `src` in chunks of `chunk`; a mean always divides by the
    // node's whole length (its chunk pass sums).
    let pass =
        |key: KernelKey, src: Value, span: usize, chunk: usize, dst_offset: usize, index_offset: usize, binds| {
            let chunks = span.div_ceil(chunk).max(1);
            let count = outer * chunks * inner;
            let params = Params::default()
                .u(outer)
                .u(span)
                .u(inner)
                .u(count)
                .u(off(src))
                .u(dst_offset)
                .u(chunk)
                .u(chunks)
                .f(len as f32)
                .u(index_offset)
                .u(0)
                .u(0);
            DispatchSpec {
                key,
                params,
                binds,
                groups: groups_for(count, KernelId::Reduce),
                trips: looped(chunk.min(span) as u64, 0),
            }
        };
    let Some(&partial) = node.inputs.get(1) else {
        let binds = match op {
            Some(_) => vec![Bind::Value(x), Bind::Value(out)],
            None => vec![Bind::Value(x), Bind::Dummy, Bind::Value(out), Bind::Dummy],
        };
        return vec![pass(key(op, 0), x, len, len.max(1), off(out), off(out), binds)];
    };
    let chunk = bounds::REDUCE_CHUNK;
    let chunks = len.div_ceil(chunk);
    match op {
        Some(op) => {
            // The mean's chunks are sums; the second pass divides by the whole length.
            let first = if op == ReduceOp::Mean { ReduceOp::Sum } else { op };
            let second = pass(
                key(Some(op), 0),
                partial,
                chunks,
                chunks,
                off(out),
                0,
                vec![Bind::Value(partial), Bind::Value(out)],
            );
            vec![
                pass(
                    key(Some(first), 0),
                    x,
                    len,
                    chunk,
                    off(partial),
                    0,
                    vec![Bind::Value(x), Bind::Value(partial)],
                ),
                second,
            ]
        }
        None => {
            let indices = node.inputs[2];
            vec![
                pass(
                    key(None, 1),
                    x,
                    len,
                    chunk,
                    off(partial),
                    off(indices),
                    vec![Bind::Value(x), Bind::Value(partial), Bind::Value(indices), Bind::Dummy],
                ),
                pass(
                    key(None, 2),
                    partial,
                    chunks,
                    chunks,
                    off(out),
                    off(indices),
                    vec![
                        Bind::Value(partial),
                        Bind::Dummy,
                        Bind::Value(out),
                        Bind::Value(indices),
                    ],
                ),
            ]
        }
    }
}

const UNIFORM_SLOT: u64 = 256;
/// Softmax rows from which one invocation per row beats a workgroup per row.
const SOFTMAX_ROWS_PER_INVOCATION_FROM: usize = 512;
/// Tile of C one matmul workgroup owns (`TILE_M`, `TILE_N` in matmul.wgsl).
const MATMUL_ROWS: usize = 64;
const MATMUL_COLS: usize = 96;
/// Rows up to which a (non-batched, transposed-B) product runs one invocation per column.
const FEW_ROWS: usize = 4;
/// Rows per workgroup of `matmul_tail_rows`.
const MATMUL_TAIL_ROWS: usize = 8;

impl CompiledGraph {
    /// Compiles `graph` for `gpu`.
    pub fn compile(gpu: &Gpu, graph: &Graph) -> Result<Self, ExecError> {
        Self::compile_with(gpu, graph, CompileOptions::default())
    }

    /// Compiles with options (profiling).
    pub fn compile_with(gpu: &Gpu, graph: &Graph, options: CompileOptions) -> Result<Self, ExecError> {
        if graph.outputs.is_empty() {
            return Err(ExecError::NoOutputs);
        }
        let nv = graph.values.len();
        let root = |v: Value| graph.storage_of(v).0;

        // Schedule: nodes some output depends on, in builder (topological) order.
        let mut needed_node = vec![false; graph.nodes.len()];
        let mut stack: Vec<Value> = graph.outputs.iter().map(|(_, v)| *v).collect();
        let mut seen = vec![false; nv];
        while let Some(v) = stack.pop() {
            let r = root(v);
            if std::mem::replace(&mut seen[r.0], true) {
                continue;
            }
            if let ValueKind::Node(id) = graph.values[r.0].kind {
                needed_node[id] = true;
                stack.extend(graph.nodes[id].inputs.iter().copied());
            }
        }
        let schedule: Vec<usize> = (0..graph.nodes.len()).filter(|&i| needed_node[i]).collect();

        let missing: Vec<String> = (0..nv)
            .filter(|&i| seen[i])
            .filter_map(|i| match &graph.values[i].kind {
                ValueKind::MissingWeight(n) => Some(n.clone()),
                _ => None,
            })
            .collect();
        if !missing.is_empty() {
            return Err(ExecError::MissingWeights(missing));
        }

        // Lowered before anything is allocated, so a dispatch over the loop bound is refused
        // with nothing created.
        let caps = Caps {
            subgroups_of_8: gpu.has_subgroup_size(8) && !options.portable_kernels,
        };
        let mut specs: Vec<(usize, DispatchSpec)> = Vec::new();
        for &n in &schedule {
            for s in lower(graph, n, caps) {
                if let Some(value) = s.params.overflow {
                    return Err(ExecError::ParameterOverflow {
                        node: graph.nodes[n].name.clone(),
                        kernel: s.key.kernel.info().entry,
                        value,
                    });
                }
                if s.trips > MAX_LOOP_TRIPS {
                    return Err(ExecError::LoopBound {
                        node: graph.nodes[n].name.clone(),
                        kernel: s.key.kernel.info().entry,
                        trips: s.trips,
                        limit: MAX_LOOP_TRIPS,
                    });
                }
                specs.push((n, s));
            }
        }

        let limits = gpu.limits();
        let bind_limit = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        let bytes_of = |v: Value| (graph.values[v.0].shape.numel() * graph.values[v.0].dtype.size()) as u64;
        let check_size = |v: Value| -> Result<u64, ExecError> {
            let bytes = bytes_of(v);
            if bytes > bind_limit {
                let limit_name = if limits.max_storage_buffer_binding_size <= limits.max_buffer_size {
                    "max_storage_buffer_binding_size"
                } else {
                    "max_buffer_size"
                };
                return Err(ExecError::TooLarge {
                    tensor: graph.values[v.0].name.clone(),
                    bytes,
                    limit: bind_limit,
                    limit_name,
                });
            }
            Ok(bytes)
        };
        let device = gpu.device();
        let new_buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16).next_multiple_of(4),
                usage,
                mapped_at_creation: false,
            })
        };

        let mut report = MemoryReport {
            nodes: schedule.len(),
            ..Default::default()
        };
        let mut buffer_of: Vec<Option<wgpu::Buffer>> = vec![None; nv];

        // Outputs: dedicated buffers an application may bind (vertex/index usage too).
        let out_usage = storage_usages() | wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::INDEX;
        let mut outputs = Vec::new();
        for (name, v) in &graph.outputs {
            let r = root(*v);
            let bytes = check_size(r)?;
            if buffer_of[r.0].is_none() {
                // An output that is an input or a weight is that same buffer, given output usage.
                if matches!(graph.values[r.0].kind, ValueKind::Node(_)) {
                    report.output_bytes += bytes;
                }
                buffer_of[r.0] = Some(new_buffer(name, bytes, out_usage));
            }
            let vb = bytes_of(*v);
            let staging = new_buffer(
                &format!("{name} readback"),
                vb,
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
        for i in 0..nv {
            if !seen[i] {
                continue;
            }
            let v = Value(i);
            match &graph.values[i].kind {
                ValueKind::Input(name) => {
                    let bytes = check_size(v)?;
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
                    let bytes = check_size(v)?;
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

        // Liveness of intermediate roots.
        let mut last_use = vec![0usize; nv];
        for (pos, &n) in schedule.iter().enumerate() {
            for &inp in &graph.nodes[n].inputs {
                let r = root(inp);
                last_use[r.0] = last_use[r.0].max(pos);
            }
        }
        // Pool: (size, buffer), free list by index.
        let mut pool: Vec<(u64, wgpu::Buffer)> = Vec::new();
        let mut free: Vec<usize> = Vec::new();
        let mut holder: HashMap<usize, usize> = HashMap::new(); // value -> pool index
        let mut release_at: Vec<Vec<usize>> = vec![Vec::new(); schedule.len()];
        for (pos, &n) in schedule.iter().enumerate() {
            let out = graph.nodes[n].output;
            if buffer_of[out.0].is_none() {
                let bytes = check_size(out)?;
                report.intermediate_bytes_without_reuse += bytes;
                // Best fit among free buffers at least this large.
                let pick = free
                    .iter()
                    .enumerate()
                    .filter(|(_, &p)| pool[p].0 >= bytes)
                    .min_by_key(|(_, &p)| pool[p].0)
                    .map(|(i, _)| i);
                let p = match pick {
                    Some(i) => free.swap_remove(i),
                    None => {
                        pool.push((bytes, new_buffer("intermediate", bytes, storage_usages())));
                        pool.len() - 1
                    }
                };
                buffer_of[out.0] = Some(pool[p].1.clone());
                holder.insert(out.0, p);
                // A value nobody reads (kept only for its views' sake) dies right after its node.
                let last = if last_use[out.0] > pos { last_use[out.0] } else { pos };
                release_at[last].push(out.0);
            }
            for &v in &release_at[pos] {
                if let Some(p) = holder.remove(&v) {
                    free.push(p);
                }
            }
        }
        report.intermediate_buffers = pool.len();
        report.peak_intermediate_bytes = pool.iter().map(|(s, _)| *s).sum();

        // Dispatches: pipelines, uniform slots, bind groups.
        report.dispatches = specs.len();
        let align = (limits.min_uniform_buffer_offset_alignment as u64).max(UNIFORM_SLOT);
        let uniform = new_buffer(
            "dispatch parameters",
            align * specs.len().max(1) as u64,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let mut uniform_data = vec![0u8; (align * specs.len().max(1) as u64) as usize];
        let max_dim = limits.max_compute_workgroups_per_dimension;
        let mut dispatches = Vec::with_capacity(specs.len());
        for (i, (n, spec)) in specs.iter().enumerate() {
            let bytes: &[u8] = bytemuck::cast_slice(&spec.params.words);
            let at = i * align as usize;
            uniform_data[at..at + bytes.len()].copy_from_slice(bytes);
            let entry = gpu.pipeline(&spec.key)?;
            let groups = spec.groups.max(1);
            let x = groups.min(max_dim as u64);
            let y = groups.div_ceil(x);
            if y > max_dim as u64 {
                return Err(ExecError::TooManyWorkgroups {
                    node: graph.nodes[*n].name.clone(),
                    groups,
                    limit: max_dim,
                });
            }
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
                grid: (x as u32, y as u32),
                node: *n,
            });
        }
        gpu.queue().write_buffer(&uniform, 0, &uniform_data);

        let profiler = if options.profile && gpu.supports_timestamps() {
            let mut nodes: Vec<usize> = dispatches.iter().map(|d| d.node).collect();
            nodes.dedup();
            let count = (nodes.len() * 2) as u32;
            let queries = device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("node timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let bytes = count as u64 * 8;
            let resolve = new_buffer(
                "timestamps",
                bytes,
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            );
            let staging = new_buffer(
                "timestamps readback",
                bytes,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            Some(Profiler {
                queries,
                resolve,
                staging,
                nodes,
                recorded: false,
            })
        } else {
            None
        };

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

    fn write_input_words(&mut self, name: &str, words: &[u8], len: usize, dtype: DType) -> Result<(), ExecError> {
        let i = self.input_index(name)?;
        let slot = &self.inputs[i];
        if slot.dtype != dtype || slot.shape.numel() != len {
            return Err(ExecError::InputMismatch {
                name: name.into(),
                expected: format!("{:?} {} ({} elements)", slot.dtype, slot.shape, slot.shape.numel()),
                found: format!("{dtype:?} data of {len} elements"),
            });
        }
        self.gpu.queue().write_buffer(&slot.buffer, 0, words);
        self.inputs_set[i] = true;
        Ok(())
    }

    /// Writes f32 data into an input (takes effect at the next run).
    pub fn set_input(&mut self, name: &str, data: &[f32]) -> Result<(), ExecError> {
        self.write_input_words(name, bytemuck::cast_slice(data), data.len(), DType::F32)
    }

    /// Writes i32 data into an input.
    pub fn set_input_i32(&mut self, name: &str, data: &[i32]) -> Result<(), ExecError> {
        self.write_input_words(name, bytemuck::cast_slice(data), data.len(), DType::I32)
    }

    /// Copies a GPU tensor into an input, on the GPU (no host round trip).
    pub fn set_input_tensor(&mut self, name: &str, tensor: &Tensor) -> Result<(), ExecError> {
        let i = self.input_index(name)?;
        let slot = &self.inputs[i];
        if slot.dtype != tensor.dtype() || slot.shape != *tensor.shape() {
            return Err(ExecError::InputMismatch {
                name: name.into(),
                expected: format!("{:?} {}", slot.dtype, slot.shape),
                found: format!("{:?} {}", tensor.dtype(), tensor.shape()),
            });
        }
        let mut enc = self
            .gpu
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("input copy"),
            });
        enc.copy_buffer_to_buffer(tensor.buffer(), tensor.offset(), &slot.buffer, 0, tensor.size());
        self.gpu.queue().submit([enc.finish()]);
        self.inputs_set[i] = true;
        Ok(())
    }

    fn encode(&mut self, read: &[usize]) -> Result<wgpu::CommandBuffer, ExecError> {
        if Arc::strong_count(&self.in_flight) > 1 {
            return Err(ExecError::Busy);
        }
        if let Some(i) = self.inputs_set.iter().position(|s| !s) {
            return Err(ExecError::InputNotSet {
                name: self.inputs[i].name.clone(),
            });
        }
        let device = self.gpu.device();
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("posefuse run"),
        });
        match &mut self.profiler {
            None => {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("graph"),
                    timestamp_writes: None,
                });
                for d in &self.dispatches {
                    pass.set_pipeline(&d.pipeline.pipeline);
                    pass.set_bind_group(0, &d.bind_group, &[]);
                    pass.dispatch_workgroups(d.grid.0, d.grid.1, 1);
                }
            }
            Some(p) => {
                let mut at = 0;
                for (qi, &node) in p.nodes.iter().enumerate() {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some(&self.node_names[node].0),
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: &p.queries,
                            beginning_of_pass_write_index: Some(2 * qi as u32),
                            end_of_pass_write_index: Some(2 * qi as u32 + 1),
                        }),
                    });
                    while at < self.dispatches.len() && self.dispatches[at].node == node {
                        let d = &self.dispatches[at];
                        pass.set_pipeline(&d.pipeline.pipeline);
                        pass.set_bind_group(0, &d.bind_group, &[]);
                        pass.dispatch_workgroups(d.grid.0, d.grid.1, 1);
                        at += 1;
                    }
                }
                enc.resolve_query_set(&p.queries, 0..(p.nodes.len() * 2) as u32, &p.resolve, 0);
                enc.copy_buffer_to_buffer(&p.resolve, 0, &p.staging, 0, p.resolve.size());
                p.recorded = true;
            }
        }
        for &o in read {
            let s = &self.outputs[o];
            enc.copy_buffer_to_buffer(
                &s.slot.buffer,
                s.slot.byte_offset,
                &s.staging,
                0,
                (s.slot.shape.numel() * 4) as u64,
            );
        }
        Ok(enc.finish())
    }

    fn wait(&self) -> Result<(), ExecError> {
        self.gpu
            .device()
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| ExecError::Poll(e.to_string()))
    }

    /// Runs the graph once and waits for the GPU. Outputs stay on the GPU until read.
    pub fn run(&mut self) -> Result<(), ExecError> {
        let cmd = self.encode(&[])?;
        self.gpu.queue().submit([cmd]);
        self.wait()
    }

    /// Sets the given f32 inputs, then [`CompiledGraph::run`]s.
    pub fn run_with(&mut self, inputs: &[(&str, &[f32])]) -> Result<(), ExecError> {
        for (name, data) in inputs {
            self.set_input(name, data)?;
        }
        self.run()
    }

    /// Runs and reads back the named outputs in the same submission (blocking).
    pub fn run_and_read(&mut self, names: &[&str]) -> Result<RunOutputs, ExecError> {
        self.submit(names)?.wait()
    }

    /// Non-blocking run: submits the work plus read-backs of `read` and returns at once. Poll
    /// the [`PendingRun`] from a render loop; until it is finished or dropped this graph
    /// refuses to run again ([`ExecError::Busy`]).
    pub fn submit(&mut self, read: &[&str]) -> Result<PendingRun, ExecError> {
        let idx = read
            .iter()
            .map(|name| self.output_index(name))
            .collect::<Result<Vec<_>, _>>()?;
        let cmd = self.encode(&idx)?;
        self.gpu.queue().submit([cmd]);
        let downloads = idx
            .iter()
            .map(|&i| {
                let o = &self.outputs[i];
                let len = (o.slot.shape.numel() * 4) as u64;
                (
                    o.slot.name.clone(),
                    o.slot.dtype,
                    PendingDownload::with_len(self.gpu.clone(), o.staging.clone(), len, o.slot.name.clone()),
                )
            })
            .collect();
        Ok(PendingRun {
            downloads,
            _token: self.in_flight.clone(),
        })
    }

    /// An output as a GPU tensor (its buffer, byte offset and size), for use without download.
    pub fn output(&self, name: &str) -> Result<Tensor, ExecError> {
        let s = &self.output_slot(name)?.slot;
        Ok(Tensor::from_parts(
            s.buffer.clone(),
            s.byte_offset,
            s.shape.clone(),
            s.dtype,
        ))
    }

    /// Reads an f32 output back (blocking), through the output's preallocated staging buffer.
    pub fn read_output(&mut self, name: &str) -> Result<Vec<f32>, ExecError> {
        Ok(bytemuck::cast_vec(self.read_words(name, DType::F32)?))
    }

    /// Reads an i32 output back (blocking).
    pub fn read_output_i32(&mut self, name: &str) -> Result<Vec<i32>, ExecError> {
        Ok(bytemuck::cast_vec(self.read_words(name, DType::I32)?))
    }

    fn read_words(&mut self, name: &str, dtype: DType) -> Result<Vec<u32>, ExecError> {
        if Arc::strong_count(&self.in_flight) > 1 {
            return Err(ExecError::Busy);
        }
        let o = self.output_slot(name)?;
        if o.slot.dtype != dtype {
            return Err(ExecError::InputMismatch {
                name: name.into(),
                expected: format!("{:?}", o.slot.dtype),
                found: format!("a read as {dtype:?}"),
            });
        }
        let len = (o.slot.shape.numel() * 4) as u64;
        let mut enc = self
            .gpu
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("read output"),
            });
        enc.copy_buffer_to_buffer(&o.slot.buffer, o.slot.byte_offset, &o.staging, 0, len);
        self.gpu.queue().submit([enc.finish()]);
        Ok(PendingDownload::with_len(self.gpu.clone(), o.staging.clone(), len, name.into()).wait()?)
    }

    /// Per-node GPU times of the last run, if compiled with profiling on a device with
    /// timestamp queries; `None` otherwise.
    pub fn timings(&mut self) -> Result<Option<Vec<NodeTiming>>, ExecError> {
        let Some(p) = &self.profiler else {
            return Ok(None);
        };
        if !p.recorded {
            return Ok(None);
        }
        let words = PendingDownload::new(self.gpu.clone(), p.staging.clone(), "timestamps".into()).wait()?;
        let ticks: &[u64] = bytemuck::cast_slice(&words);
        let period = self.gpu.queue().get_timestamp_period() as f64;
        Ok(Some(
            p.nodes
                .iter()
                .enumerate()
                .map(|(i, &n)| NodeTiming {
                    name: self.node_names[n].0.clone(),
                    op: self.node_names[n].1,
                    micros: ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * period / 1000.0,
                })
                .collect(),
        ))
    }
}

/// Outputs read back by [`CompiledGraph::run_and_read`] or a [`PendingRun`].
#[derive(Debug, Default, Clone)]
pub struct RunOutputs {
    values: HashMap<String, (DType, Vec<u32>)>,
}

impl RunOutputs {
    /// An f32 output.
    pub fn f32(&self, name: &str) -> Option<Vec<f32>> {
        self.values
            .get(name)
            .filter(|(d, _)| *d == DType::F32)
            .map(|(_, w)| bytemuck::cast_slice(w).to_vec())
    }

    /// An i32 output.
    pub fn i32(&self, name: &str) -> Option<Vec<i32>> {
        self.values
            .get(name)
            .filter(|(d, _)| *d == DType::I32)
            .map(|(_, w)| bytemuck::cast_slice(w).to_vec())
    }
}

/// A submitted run whose outputs are read when ready ([`CompiledGraph::submit`]).
pub struct PendingRun {
    downloads: Vec<(String, DType, PendingDownload)>,
    _token: Arc<()>,
}

impl PendingRun {
    /// Polls the device once (never blocks) and reports whether every requested output has landed.
    pub fn is_ready(&self) -> bool {
        self.downloads.iter().all(|(_, _, d)| d.is_ready())
    }

    /// Blocks until done and returns the outputs.
    pub fn wait(self) -> Result<RunOutputs, ExecError> {
        let mut values = HashMap::new();
        for (name, dtype, d) in self.downloads {
            values.insert(name, (dtype, d.wait()?));
        }
        Ok(RunOutputs { values })
    }

    /// Returns the outputs if ready, without blocking; otherwise gives the run back.
    pub fn try_take(self) -> Result<Result<RunOutputs, ExecError>, PendingRun> {
        if self.is_ready() {
            Ok(self.wait())
        } else {
            Err(self)
        }
    }
}
