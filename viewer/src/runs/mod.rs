//! The model runs the viewer shows, with the inputs of the CLI commands they mirror:
//! `posefuse pose` (LIF-Net, [`lifnet`]: submitted from the frame loop, never blocking it),
//! `posefuse pose-rgbd` (VoxelPoseNet-SE, [`rgbd`]) and `posefuse pose-object` (PVNet /
//! mm-PVNet, [`object`]) on worker threads ([`crate::worker::Job`]), and what the side panel
//! reports of a finished run ([`RunReport`]).

use std::time::Duration;

use posefuse::engine::MemoryReport;

pub mod lifnet;
pub mod object;
pub mod rgbd;

/// Per-stage GPU times of a run.
#[derive(Clone, Debug, PartialEq)]
pub enum Stages {
    /// The engine's profiler: (stage, microseconds, nodes), as
    /// [`posefuse::engine::stage_times`] sums them.
    Measured(Vec<(String, f64, usize)>),
    /// The device has no timestamp queries (nothing measured, nothing shown as measured).
    Unsupported,
    /// The estimator does not expose its compiled graphs' profiler.
    NotExposed,
    /// Reading the timestamps back failed.
    Failed(String),
}

/// What the side panel shows of a finished run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunReport {
    /// Wall-clock times, in order.
    pub wall: Vec<(String, Duration)>,
    /// Per-stage GPU times.
    pub stages: Stages,
    /// The engine's memory report of each compiled graph, named.
    pub memory: Vec<(String, MemoryReport)>,
}

/// What a model needs besides the viewer's frame and depth (the files of its CLI command,
/// already read).
#[derive(Clone)]
pub enum ModelSpec {
    /// `pose`: LIF-Net.
    Pose(Box<lifnet::PoseSpec>),
    /// `pose-rgbd`: VoxelPoseNet-SE.
    Rgbd(Box<rgbd::RgbdSpec>),
    /// `pose-object`: PVNet or mm-PVNet.
    Object(Box<object::ObjectSpec>),
}

/// A run's state for the panel and the screenshot mode.
#[derive(Clone, Debug, PartialEq)]
pub enum RunState {
    /// Nothing was asked for.
    Idle,
    /// In flight: what it is doing and for how long.
    Running(String, Duration),
    /// Finished.
    Done,
    /// Failed, with the message.
    Failed(String),
}

impl RunState {
    /// The state of a worker job's result.
    pub fn of_job<T>(job: &mut crate::worker::Job<T>, what: &str) -> RunState {
        let elapsed = job.elapsed();
        match job.poll() {
            None => RunState::Running(what.into(), elapsed),
            Some(Ok(_)) => RunState::Done,
            Some(Err(e)) => RunState::Failed(e.clone()),
        }
    }
}
