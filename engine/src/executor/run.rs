//! Running a compiled graph: inputs in, every dispatch recorded into one encoder and submitted
//! once, outputs read back through their staging buffers (blocking or polled).

use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use crate::tensor::{DType, PendingDownload, Tensor};

use super::{CompiledGraph, ExecError};

impl CompiledGraph {
    pub(super) fn write_input_words(
        &mut self,
        name: &str,
        words: &[u8],
        len: usize,
        dtype: DType,
    ) -> Result<(), ExecError> {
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

    /// Records a run into the application's `encoder`: every dispatch of the graph, in order,
    /// in compute passes of its own. Nothing is submitted and nothing waits: the run happens
    /// when the application submits the encoder (with its own frame's work, after any inputs
    /// written since), and its outputs are then in [`CompiledGraph::output`]'s buffers for the
    /// application's later passes in the same or a later submission. Recording twice before a
    /// submit runs the graph twice. Read the outputs back afterwards with
    /// [`CompiledGraph::read_output`] (blocking, bounded) if the host needs them.
    ///
    /// # Errors
    /// [`ExecError::InputNotSet`] before every input was written once; [`ExecError::Busy`]
    /// while a [`PendingRun`] of this graph is pending.
    pub fn encode(&mut self, encoder: &mut wgpu::CommandEncoder) -> Result<(), ExecError> {
        self.record(encoder, &[])
    }

    fn command_buffer(&mut self, read: &[usize]) -> Result<wgpu::CommandBuffer, ExecError> {
        let mut enc = self
            .gpu
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("posefuse run"),
            });
        self.record(&mut enc, read)?;
        Ok(enc.finish())
    }

    fn record(&mut self, enc: &mut wgpu::CommandEncoder, read: &[usize]) -> Result<(), ExecError> {
        if Arc::strong_count(&self.in_flight) > 1 {
            return Err(ExecError::Busy);
        }
        if let Some(i) = self.inputs_set.iter().position(|s| !s) {
            return Err(ExecError::InputNotSet {
                name: self.inputs[i].name.clone(),
            });
        }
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
        Ok(())
    }

    /// Runs the graph once and waits for the GPU, at most [`CompileOptions::wait_timeout`](super::CompileOptions::wait_timeout)
    /// (10 minutes by default). Outputs stay on the GPU until read.
    ///
    /// # Errors
    /// [`ExecError::Timeout`] when the GPU did not finish in time (the run may still complete:
    /// a later call waits for it), [`ExecError::Poll`] when the device was lost.
    pub fn run(&mut self) -> Result<(), ExecError> {
        let cmd = self.command_buffer(&[])?;
        let index = self.gpu.queue().submit([cmd]);
        match self.gpu.device().poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: self.wait_timeout,
        }) {
            Ok(_) => Ok(()),
            Err(wgpu::PollError::Timeout) => Err(ExecError::Timeout {
                seconds: self.wait_timeout.unwrap_or_default().as_secs_f64(),
            }),
            Err(e) => Err(ExecError::Poll(e.to_string())),
        }
    }

    /// Sets the given f32 inputs, then [`CompiledGraph::run`]s.
    pub fn run_with(&mut self, inputs: &[(&str, &[f32])]) -> Result<(), ExecError> {
        for (name, data) in inputs {
            self.set_input(name, data)?;
        }
        self.run()
    }

    /// Runs and reads back the named outputs in the same submission (blocking, at most
    /// [`CompileOptions::wait_timeout`](super::CompileOptions)).
    pub fn run_and_read(&mut self, names: &[&str]) -> Result<RunOutputs, ExecError> {
        self.submit(names)?.wait()
    }

    /// Non-blocking run: submits the work plus read-backs of `read` and returns at once. Poll
    /// the [`PendingRun`] from a render loop ([`PendingRun::try_take`]), `.await` it, or wait
    /// with a bound ([`PendingRun::wait_timeout`]); until it is finished or dropped this graph
    /// refuses to run again ([`ExecError::Busy`]).
    pub fn submit(&mut self, read: &[&str]) -> Result<PendingRun, ExecError> {
        let idx = read
            .iter()
            .map(|name| self.output_index(name))
            .collect::<Result<Vec<_>, _>>()?;
        let cmd = self.command_buffer(&idx)?;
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
            wait_timeout: self.wait_timeout,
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

    /// Reads an f32 output back (blocking, at most [`CompileOptions::wait_timeout`](super::CompileOptions)),
    /// through the output's preallocated staging buffer.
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
        Ok(
            PendingDownload::with_len(self.gpu.clone(), o.staging.clone(), len, name.into())
                .wait_for(self.wait_timeout)?,
        )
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
///
/// Three ways to finish it: poll it from a frame loop ([`is_ready`](Self::is_ready) /
/// [`try_take`](Self::try_take), which never block), block with a bound
/// ([`wait`](Self::wait) at most the graph's `wait_timeout`, [`wait_timeout`](Self::wait_timeout)),
/// or `.await` it: the future is woken from the buffers' map callbacks, which wgpu runs inside
/// `device.poll` (or a later `queue.submit`), so something must keep polling the device while it
/// is awaited (an application's frame loop does; `pollster::block_on` alone would wait forever).
pub struct PendingRun {
    downloads: Vec<(String, DType, PendingDownload)>,
    wait_timeout: Option<Duration>,
    _token: Arc<()>,
}

impl PendingRun {
    /// Polls the device once (never blocks) and reports whether every requested output has landed.
    pub fn is_ready(&self) -> bool {
        self.downloads.iter().all(|(_, _, d)| d.is_ready())
    }

    /// Blocks until done (at most the graph's [`CompileOptions::wait_timeout`](super::CompileOptions))
    /// and returns the outputs.
    pub fn wait(self) -> Result<RunOutputs, ExecError> {
        let bound = self.wait_timeout;
        match self.wait_timeout(bound.unwrap_or(Duration::MAX)) {
            Ok(outputs) => outputs,
            Err(_) => Err(ExecError::Timeout {
                seconds: bound.unwrap_or_default().as_secs_f64(),
            }),
        }
    }

    /// Blocks at most `timeout`: the outputs, or the run back if it has not finished.
    pub fn wait_timeout(mut self, timeout: Duration) -> Result<Result<RunOutputs, ExecError>, PendingRun> {
        let deadline = Instant::now().checked_add(timeout);
        for (_, _, d) in &self.downloads {
            let left = deadline.map(|t| t.saturating_duration_since(Instant::now()));
            match d.wait_ready(left) {
                Ok(true) => {}
                Ok(false) => return Err(self),
                Err(e) => return Ok(Err(e.into())),
            }
        }
        Ok(self.take())
    }

    /// Returns the outputs if ready, without blocking; otherwise gives the run back.
    pub fn try_take(mut self) -> Result<Result<RunOutputs, ExecError>, PendingRun> {
        if self.is_ready() {
            Ok(self.take())
        } else {
            Err(self)
        }
    }

    /// Takes every download (all ready).
    fn take(&mut self) -> Result<RunOutputs, ExecError> {
        let mut values = HashMap::new();
        for (name, dtype, mut d) in self.downloads.drain(..) {
            values.insert(name, (dtype, d.take()?));
        }
        Ok(RunOutputs { values })
    }
}

impl Future for PendingRun {
    type Output = Result<RunOutputs, ExecError>;

    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        // Register first, then check: a callback that runs in between still finds the waker.
        for (_, _, d) in &self.downloads {
            d.set_waker(cx.waker());
        }
        if self.is_ready() {
            Poll::Ready(self.take())
        } else {
            Poll::Pending
        }
    }
}
