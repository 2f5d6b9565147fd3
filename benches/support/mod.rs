//! What the benches share: the adapter's FMA ceiling (raw wgpu on the engine's device, the
//! same number every benchmark's ratio is taken against) and small timing helpers.
#![allow(dead_code)]

use std::time::{Duration, Instant};

use posefuse::engine::{wgpu, Gpu};

/// Wall time one FMA-ceiling dispatch is calibrated to.
pub const FMA_TARGET: Duration = Duration::from_millis(100);

pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

pub fn time_once(f: &mut impl FnMut()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64()
}

/// Median seconds of `runs` calls of `f` after one warm-up (one call in quick mode: NaN).
pub fn time_runs(quick: bool, runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    if quick {
        return f64::NAN;
    }
    let t: Vec<f64> = (0..runs).map(|_| time_once(&mut f)).collect();
    median(&t)
}

/// ", PyTorch X ms, R× PyTorch" for `secs` against the reference JSON's `key` (milliseconds);
/// empty without it.
pub fn ratio(torch: &Option<serde_json::Value>, key: &str, secs: f64) -> String {
    match torch.as_ref().and_then(|t| t.get(key)?.as_f64()) {
        Some(t) => format!(", PyTorch {t:.1} ms, {:.2}× PyTorch", secs * 1e3 / t),
        None => String::new(),
    }
}

pub struct FmaKernel {
    gpu: Gpu,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    sums: wgpu::Buffer,
    pub groups: u32,
    pub iterations: u32,
}

impl FmaKernel {
    pub fn new(gpu: &Gpu) -> Self {
        let device = gpu.device();
        // A CPU adapter gets a few dozen workgroups per core (per-workgroup launch cost stays
        // far below the loop); a GPU gets enough to keep every SM busy with many waves.
        let groups: u32 = if gpu.adapter().device_type == "Cpu" { 256 } else { 8192 };
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fma_ceiling.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/fma_ceiling.wgsl").into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("fma_ceiling"),
            layout: None,
            module: &module,
            entry_point: Some("fma_ceiling"),
            compilation_options: Default::default(),
            cache: None,
        });
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fma params"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let sums = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fma sums"),
            size: groups as u64 * 64 * 16,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("fma"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: params.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: sums.as_entire_binding(),
                },
            ],
        });
        let mut k = Self {
            gpu: gpu.clone(),
            pipeline,
            bind_group,
            params,
            sums,
            groups,
            iterations: 0,
        };
        k.set_iterations(16);
        k
    }

    pub fn set_iterations(&mut self, n: u32) {
        self.iterations = n;
        let mut bytes = Vec::with_capacity(16);
        bytes.extend_from_slice(&n.to_le_bytes());
        bytes.extend_from_slice(&0.9999f32.to_le_bytes());
        bytes.extend_from_slice(&1e-4f32.to_le_bytes());
        bytes.extend_from_slice(&0u32.to_le_bytes());
        self.gpu.queue().write_buffer(&self.params, 0, &bytes);
    }

    /// Records, submits and waits for one dispatch.
    pub fn dispatch(&self) {
        let device = self.gpu.device();
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("fma") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("fma"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.dispatch_workgroups(self.groups, 1, 1);
        }
        self.gpu.queue().submit([enc.finish()]);
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("fma dispatch did not finish");
    }

    pub fn flops(&self) -> f64 {
        // 4 rounds x 8 accumulators x 4 lanes x (multiply + add) per iteration per invocation
        // (fma_ceiling.wgsl's loop body).
        self.groups as f64 * 64.0 * self.iterations as f64 * 4.0 * 8.0 * 4.0 * 2.0
    }

    /// Grows the iteration count until one dispatch takes about `FMA_TARGET`, so launch and
    /// submission overhead are noise.
    pub fn calibrate(&mut self) {
        self.dispatch();
        loop {
            let t = time_once(&mut || self.dispatch());
            if t >= FMA_TARGET.as_secs_f64() * 0.8 || self.iterations >= 1 << 26 {
                break;
            }
            let scale = (FMA_TARGET.as_secs_f64() / t.max(1e-6)).clamp(1.5, 16.0);
            self.set_iterations((self.iterations as f64 * scale) as u32);
        }
    }

    /// Reads the sums back: they must be finite and positive, or the kernel did not run the
    /// arithmetic it was timed for.
    pub fn check_sums(&self) {
        let device = self.gpu.device();
        let size = self.sums.size();
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fma staging"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("fma read"),
        });
        enc.copy_buffer_to_buffer(&self.sums, 0, &staging, 0, size);
        self.gpu.queue().submit([enc.finish()]);
        staging
            .slice(..)
            .map_async(wgpu::MapMode::Read, |r| r.expect("mapping the fma sums failed"));
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("fma read-back did not finish");
        let view = staging.get_mapped_range(..).expect("fma sums not mapped");
        let bad = view
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .filter(|x| !(x.is_finite() && *x > 0.0))
            .count();
        assert_eq!(bad, 0, "fma_ceiling wrote {bad} non-finite or non-positive sums");
    }

    /// Median GFLOPS of a few dispatches, for the matmul ratios when the fma group was not
    /// selected.
    /// GFLOPS of the median of `runs` calibrated dispatches.
    pub fn quick_gflops(&mut self, runs: usize) -> f64 {
        self.calibrate();
        let t: Vec<f64> = (0..runs).map(|_| time_once(&mut || self.dispatch())).collect();
        self.flops() / median(&t) / 1e9
    }
}

/// Runs a PyTorch reference script (a path from the workspace root) with
/// `$POSEFUSE_BENCH_PYTHON` (default `python3`) and returns the JSON object of its last line
/// starting with `{`; `None`, with a note on stdout, when the interpreter or its packages are
/// missing or the script fails (the engine's numbers are still measured, without ratios).
pub fn python_reference(script: &str, args: &[&str]) -> Option<serde_json::Value> {
    let python = std::env::var("POSEFUSE_BENCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = match std::process::Command::new(&python)
        .arg(root.join(script))
        .args(args)
        .current_dir(root)
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            println!("{script}: not run ({python}: {e}); set POSEFUSE_BENCH_PYTHON to a python with torch");
            return None;
        }
    };
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("");
        println!("{script}: not run ({python} exited with {}: {last})", out.status);
        return None;
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().rev().find(|l| l.trim_start().starts_with('{'))?;
    match serde_json::from_str(line) {
        Ok(v) => Some(v),
        Err(e) => {
            println!("{script}: unreadable result line ({e}): {line}");
            None
        }
    }
}
