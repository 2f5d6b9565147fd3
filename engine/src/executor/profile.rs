//! GPU time per node from timestamp queries: one compute pass per node, its begin and end
//! written to a query set, resolved into a buffer read back on request.

use crate::tensor::PendingDownload;

use super::{CompiledGraph, Dispatch, ExecError};

/// GPU time of one node, from timestamp queries.
#[derive(Clone, Debug)]
pub struct NodeTiming {
    /// Node name (scope path and op).
    pub name: String,
    /// Op kind.
    pub op: &'static str,
    /// GPU time in microseconds.
    pub micros: f64,
    /// When the node began, microseconds after the first node of the run began (the GPU's
    /// clock: gaps between dispatches show).
    pub start_micros: f64,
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

pub(super) struct Profiler {
    pub queries: wgpu::QuerySet,
    pub resolve: wgpu::Buffer,
    pub staging: wgpu::Buffer,
    /// Nodes with dispatches, in order (query pair i belongs to nodes[i]).
    pub nodes: Vec<usize>,
    pub recorded: bool,
}

impl Profiler {
    /// Timestamps for the nodes of `dispatches` (in order, each node once).
    pub(super) fn new(device: &wgpu::Device, dispatches: &[Dispatch]) -> Self {
        let mut nodes: Vec<usize> = dispatches.iter().map(|d| d.node).collect();
        nodes.dedup();
        let count = (nodes.len() * 2) as u32;
        let queries = device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("node timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let bytes = (count as u64 * 8).max(16);
        let buffer = |label, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes,
                usage,
                mapped_at_creation: false,
            })
        };
        Profiler {
            queries,
            resolve: buffer(
                "timestamps",
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            ),
            staging: buffer(
                "timestamps readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            nodes,
            recorded: false,
        }
    }
}

impl CompiledGraph {
    /// Per-node GPU times of the last run, if compiled with profiling on a device with
    /// timestamp queries; `None` otherwise.
    pub fn timings(&mut self) -> Result<Option<Vec<NodeTiming>>, ExecError> {
        let Some(p) = &self.profiler else {
            return Ok(None);
        };
        if !p.recorded {
            return Ok(None);
        }
        let words = PendingDownload::new(self.gpu.clone(), p.staging.clone(), "timestamps".into())
            .wait_for(self.wait_timeout)?;
        let ticks: &[u64] = bytemuck::cast_slice(&words);
        let period = self.gpu.queue().get_timestamp_period() as f64;
        let first = ticks.first().copied().unwrap_or(0);
        Ok(Some(
            p.nodes
                .iter()
                .enumerate()
                .map(|(i, &n)| NodeTiming {
                    name: self.node_names[n].0.clone(),
                    op: self.node_names[n].1,
                    micros: ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * period / 1000.0,
                    start_micros: ticks[2 * i].saturating_sub(first) as f64 * period / 1000.0,
                })
                .collect(),
        ))
    }
}
