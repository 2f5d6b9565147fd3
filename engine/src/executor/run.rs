//! Running a compiled graph: inputs in, every dispatch recorded into one encoder and submitted
//! once, outputs read back through their staging buffers (blocking or polled).

use std::collections::HashMap;
use std::sync::Arc;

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
