//! The executor's error.

use crate::device::DeviceError;
use crate::tensor::TensorError;

/// Errors from compiling or running a graph.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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
    #[error("node {node} ({kernel}) needs up to {trips} loop iterations per invocation, more than the bound of {limit}; reduce the size that grows it (the README's Kernel bounds lists each kernel's bound)")]
    LoopBound {
        /// The node.
        node: String,
        /// The kernel's entry point.
        kernel: &'static str,
        /// Worst-case iterations of one invocation.
        trips: u64,
        /// The bound ([`MAX_LOOP_TRIPS`](crate::bounds::MAX_LOOP_TRIPS)).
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
    /// A texture that cannot fill the input (`CompiledGraph::set_input_texture`).
    #[error("input {name:?} from a texture: {what}: expected {expected}, found {found}")]
    TextureInput {
        /// The input.
        name: String,
        /// What does not fit (format, usage, dimension, size, scale).
        what: String,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A non-blocking run of this graph is still pending; wait for or drop its [`PendingRun`](super::PendingRun).
    #[error("a submitted run of this graph is still pending; wait for it or drop it first")]
    Busy,
    /// The GPU did not finish.
    #[error("waiting for the GPU failed: {0}")]
    Poll(String),
    /// The GPU did not finish within [`CompileOptions::wait_timeout`](super::CompileOptions)
    /// (a hung or lost device, or one kept busy by other work); the run may still complete.
    #[error("the GPU did not finish the run within {seconds} s (CompileOptions::wait_timeout)")]
    Timeout {
        /// The bound, in seconds.
        seconds: f64,
    },
    /// Reading back failed.
    #[error(transparent)]
    Download(#[from] TensorError),
}
