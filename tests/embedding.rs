//! The embedding API a real-time application uses: choosing the adapter and device
//! (`GpuOptions`), recording a run into the application's own encoder, finishing a
//! non-blocking run by polling, awaiting or a bounded wait, bounded blocking calls, and
//! inputs straight from the application's textures and buffers.

mod common;

use std::future::Future;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll, Wake, Waker};
use std::time::Duration;

use posefuse::engine::{
    wgpu, AdapterChoice, CompileOptions, CompiledGraph, DType, DeviceError, ExecError, Gpu, GpuOptions, Graph,
    PixelLayout, Tensor, TensorError, UnaryOp,
};

/// `y = relu(x Wᵀ)` for an (n, n) x and W: heavy enough at n = 1024 to still be running
/// right after the submit on lavapipe.
fn product(gpu: &Gpu, n: usize, options: CompileOptions) -> (CompiledGraph, Vec<f32>) {
    let mut g = Graph::new();
    let x = g.input("x", &[n, n]).unwrap();
    let w: Vec<f32> = (0..n * n).map(|i| ((i * 7919) % 13) as f32 * 0.01 - 0.06).collect();
    let w = g.weight("w", &[n, n], w).unwrap();
    let y = g.linear(x, w, None, UnaryOp::Relu).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile_with(gpu, &g, options).unwrap();
    let x: Vec<f32> = (0..n * n).map(|i| ((i * 104729) % 17) as f32 * 0.01 - 0.08).collect();
    c.set_input("x", &x).unwrap();
    c.run().unwrap();
    let want = c.read_output("y").unwrap();
    (c, want)
}

/// A device no other test polls, for the tests that watch a run's progress.
fn private_gpu() -> Gpu {
    Gpu::new().unwrap_or_else(|e| panic!("no GPU adapter: the GPU tests cannot run ({e})"))
}

#[test]
fn gpu_options_choose_the_adapter_and_refuse_what_it_cannot_grant() {
    let named = GpuOptions::new().adapter(AdapterChoice::Name("no adapter is called this".into()));
    match Gpu::new_with(named) {
        Err(DeviceError::NoAdapter { choice, .. }) => assert!(choice.contains("no adapter is called this"), "{choice}"),
        other => panic!("{other:?}"),
    }
    match Gpu::new_with(GpuOptions::new().adapter(AdapterChoice::Index(999))) {
        Err(DeviceError::NoAdapter { choice, .. }) => assert!(choice.starts_with("index 999 of "), "{choice}"),
        other => panic!("{other:?}"),
    }
    // Win32 external memory is never offered on Linux.
    let features = GpuOptions::new().required_features(wgpu::Features::VULKAN_EXTERNAL_MEMORY_WIN32);
    match Gpu::new_with(features) {
        Err(DeviceError::MissingFeatures { missing, .. }) => assert!(missing.contains("WIN32"), "{missing}"),
        other => panic!("{other:?}"),
    }
    let limits = wgpu::Limits {
        max_compute_workgroups_per_dimension: u32::MAX,
        ..wgpu::Limits::downlevel_defaults()
    };
    match Gpu::new_with(GpuOptions::new().required_limits(limits)) {
        Err(DeviceError::LimitTooHigh { limit, requested, .. }) => assert_eq!(
            (limit, requested),
            ("max_compute_workgroups_per_dimension", u32::MAX as u64)
        ),
        other => panic!("{other:?}"),
    }
    // Adapter 0 by index, with WebGPU's default limits and a label: a working device.
    let gpu = Gpu::new_with(
        GpuOptions::new()
            .adapter(AdapterChoice::Index(0))
            .required_limits(wgpu::Limits::default())
            .label("embedding test"),
    )
    .unwrap();
    assert_eq!(gpu.limits().max_storage_buffer_binding_size, 128 << 20);
    let (_, y) = product(&gpu, 64, CompileOptions::default());
    assert!(y.iter().any(|&v| v > 0.0));
    // A downlevel device (4 storage buffers per stage) is refused by kernel, before wgpu sees
    // the pipeline.
    let small = Gpu::new_with(GpuOptions::new().required_limits(wgpu::Limits::downlevel_defaults())).unwrap();
    let mut g = Graph::new();
    let x = g.input("x", &[8, 8]).unwrap();
    let w = g.weight("w", &[8, 8], vec![1.0; 64]).unwrap();
    let y = g.linear(x, w, None, UnaryOp::None).unwrap();
    g.output("y", y).unwrap();
    match CompiledGraph::compile(&small, &g) {
        Err(ExecError::Device(DeviceError::StorageBindings { needed, limit, .. })) => {
            assert_eq!((needed, limit), (6, 4))
        }
        other => panic!("{:?}", other.err()),
    }
}

#[test]
fn a_run_recorded_into_the_applications_encoder_matches_run() {
    let gpu = common::gpu();
    let (mut c, want) = product(&gpu, 96, CompileOptions::default());
    c.set_input("x", &vec![0.0; 96 * 96]).unwrap();
    c.run().unwrap();
    assert!(c.read_output("y").unwrap().iter().all(|&v| v == 0.0));
    // The application's frame: its own encoder, its own submit.
    let x: Vec<f32> = (0..96 * 96).map(|i| ((i * 104729) % 17) as f32 * 0.01 - 0.08).collect();
    c.set_input("x", &x).unwrap();
    let mut enc = gpu.device().create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("app frame"),
    });
    c.encode(&mut enc).unwrap();
    gpu.queue().submit([enc.finish()]);
    assert_eq!(c.read_output("y").unwrap(), want);
}

struct Flag(AtomicBool);

impl Wake for Flag {
    fn wake(self: Arc<Self>) {
        self.0.store(true, Ordering::SeqCst);
    }
}

#[test]
fn a_pending_run_is_a_future_woken_by_its_buffers() {
    // A device of its own: the shared one is polled by the tests running beside this one,
    // and such a poll can finish this run before its first poll.
    let gpu = private_gpu();
    let (mut c, want) = product(&gpu, 1024, CompileOptions::default());
    let mut pending = Box::pin(c.submit(&["y"]).unwrap());
    let flag = Arc::new(Flag(AtomicBool::new(false)));
    let waker = Waker::from(flag.clone());
    let mut cx = Context::from_waker(&waker);
    let mut polls = 0;
    // What a frame loop does: poll the device, poll the future when woken.
    let got = loop {
        polls += 1;
        if let Poll::Ready(out) = pending.as_mut().poll(&mut cx) {
            break out.unwrap();
        }
        flag.0.store(false, Ordering::SeqCst);
        while !flag.0.load(Ordering::SeqCst) {
            gpu.device().poll(wgpu::PollType::Poll).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    assert_eq!(got.f32("y").unwrap(), want);
    assert!(
        polls >= 2,
        "the run was done before its first poll: the wake was not exercised"
    );
    // And through an executor, with the device polled on another thread.
    let done = Arc::new(AtomicUsize::new(0));
    let poller = {
        let (gpu, done) = (gpu.clone(), done.clone());
        std::thread::spawn(move || {
            while done.load(Ordering::SeqCst) == 0 {
                gpu.device().poll(wgpu::PollType::Poll).unwrap();
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    drop(pending);
    let out = pollster::block_on(c.submit(&["y"]).unwrap()).unwrap();
    done.store(1, Ordering::SeqCst);
    poller.join().unwrap();
    assert_eq!(out.f32("y").unwrap(), want);
}

#[test]
fn waits_are_bounded() {
    let gpu = private_gpu();
    let (mut c, want) = product(&gpu, 1024, CompileOptions::default());
    // A zero wait hands the run back; a long one finishes it.
    let pending = c.submit(&["y"]).unwrap();
    let pending = match pending.wait_timeout(Duration::ZERO) {
        Err(p) => p,
        Ok(_) => panic!("a 1024³ product finished within no time at all"),
    };
    let out = match pending.wait_timeout(Duration::from_secs(120)) {
        Ok(out) => out.unwrap(),
        Err(_) => panic!("not done in 120 s"),
    };
    assert_eq!(out.f32("y").unwrap(), want);
    // run() gives up after CompileOptions::wait_timeout instead of blocking on.
    let short = CompileOptions {
        wait_timeout: Some(Duration::from_nanos(1)),
        ..CompileOptions::default()
    };
    let (mut c, _) = product_without_run(&gpu, 2048, short);
    match c.run() {
        Err(ExecError::Timeout { seconds }) => assert!(seconds > 0.0 && seconds < 1e-6, "{seconds}"),
        other => panic!("{other:?}"),
    }
    gpu.device().poll(wgpu::PollType::wait_indefinitely()).unwrap();
}

fn product_without_run(gpu: &Gpu, n: usize, options: CompileOptions) -> (CompiledGraph, ()) {
    let mut g = Graph::new();
    let x = g.input("x", &[n, n]).unwrap();
    let w = g.weight("w", &[n, n], vec![0.5; n * n]).unwrap();
    let y = g.linear(x, w, None, UnaryOp::None).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile_with(gpu, &g, options).unwrap();
    c.set_input("x", &vec![1.0; n * n]).unwrap();
    (c, ())
}

fn texture(
    gpu: &Gpu,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
    w: u32,
    h: u32,
    rgba: &[u8],
) -> wgpu::Texture {
    let t = gpu.device().create_texture(&wgpu::TextureDescriptor {
        label: Some("camera frame"),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: usage | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    gpu.queue().write_texture(
        t.as_image_copy(),
        rgba,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(4 * w),
            rows_per_image: Some(h),
        },
        t.size(),
    );
    t
}

/// An identity graph over `frame` of `dims`: its output is what the input received.
fn passthrough(gpu: &Gpu, dims: &[usize]) -> CompiledGraph {
    let mut g = Graph::new();
    let x = g.input("frame", dims).unwrap();
    let y = g.activation(x, UnaryOp::None).unwrap();
    g.output("y", y).unwrap();
    CompiledGraph::compile(gpu, &g).unwrap()
}

#[test]
fn texture_inputs_fill_frames_on_the_gpu() {
    let gpu = common::gpu();
    let (w, h) = (37u32, 5u32);
    let bytes: Vec<u8> = (0..w * h * 4).map(|i| ((i * 73 + 11) % 256) as u8).collect();
    let sampled = wgpu::TextureUsages::TEXTURE_BINDING;
    for format in [wgpu::TextureFormat::Rgba8Unorm, wgpu::TextureFormat::Bgra8Unorm] {
        let t = texture(&gpu, format, sampled, w, h, &bytes);
        // The frame's RGB in 0..255 as stored (BGRA storage swapped back to RGB).
        let rgb = |p: usize, c: usize| {
            let c = if format == wgpu::TextureFormat::Bgra8Unorm {
                2 - c
            } else {
                c
            };
            bytes[4 * p + c] as f32
        };
        let n = (w * h) as usize;
        let hwc: Vec<f32> = (0..3 * n).map(|i| rgb(i / 3, i % 3)).collect();
        let chw: Vec<f32> = (0..3 * n).map(|i| rgb(i % n, i / n) / 255.0).collect();
        for (layout, dims, scale, want) in [
            (PixelLayout::Hwc, vec![h as usize, w as usize, 3], 255.0, &hwc),
            (PixelLayout::Chw, vec![1, 3, h as usize, w as usize], 1.0, &chw),
        ] {
            let mut c = passthrough(&gpu, &dims);
            c.set_input_texture("frame", &t, layout, scale).unwrap();
            c.run().unwrap();
            let got = c.read_output("y").unwrap();
            let worst = got
                .iter()
                .zip(want.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            // unorm8 → f32 is k / 255 correctly rounded; × 255 is within an ulp of k.
            assert!(worst <= 1e-4 * scale, "{format:?} {layout:?}: worst {worst}");
        }
    }
    // What does not fit is refused with what and why.
    let mut c = passthrough(&gpu, &[h as usize, w as usize, 3]);
    let cases = [
        (
            texture(&gpu, wgpu::TextureFormat::Rgba8UnormSrgb, sampled, w, h, &bytes),
            "format",
        ),
        (
            texture(
                &gpu,
                wgpu::TextureFormat::Rgba8Unorm,
                wgpu::TextureUsages::COPY_SRC,
                w,
                h,
                &bytes,
            ),
            "usage",
        ),
        (
            texture(&gpu, wgpu::TextureFormat::Rgba8Unorm, sampled, h, w, &bytes),
            "size",
        ),
    ];
    for (t, what_expected) in &cases {
        match c.set_input_texture("frame", t, PixelLayout::Hwc, 255.0) {
            Err(ExecError::TextureInput { name, what, .. }) => {
                assert_eq!((name.as_str(), what.as_str()), ("frame", *what_expected))
            }
            other => panic!("{what_expected}: {other:?}"),
        }
    }
    let t = &cases[0].0;
    assert!(matches!(
        c.set_input_texture("nope", t, PixelLayout::Hwc, 1.0),
        Err(ExecError::UnknownInput { .. })
    ));
}

#[test]
fn an_applications_buffer_feeds_an_input_without_the_host() {
    let gpu = common::gpu();
    let data: Vec<f32> = (0..4 + 2 * 5 * 3).map(|i| i as f32 * 0.25 - 3.0).collect();
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    let new_buffer = |usage| {
        let b = gpu.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("app points"),
            size: 4 * data.len() as u64,
            usage,
            mapped_at_creation: false,
        });
        gpu.queue().write_buffer(&b, 0, bytemuck::cast_slice(&data));
        b
    };
    let app = new_buffer(usage);
    // The app's points start 16 bytes (4 floats) in.
    let points = Tensor::from_buffer(app.clone(), 16, &[2, 5, 3], DType::F32).unwrap();
    let mut c = passthrough(&gpu, &[2, 5, 3]);
    c.set_input_tensor("frame", &points).unwrap();
    c.run().unwrap();
    assert_eq!(c.read_output("y").unwrap(), data[4..]);
    let refused = |r: Result<Tensor, TensorError>, needle: &str| match r {
        Err(TensorError::Buffer { expected, .. }) => assert!(expected.contains(needle), "{expected}"),
        other => panic!("{needle}: {:?}", other.map(|t| t.size())),
    };
    refused(
        Tensor::from_buffer(
            new_buffer(wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST),
            0,
            &[2],
            DType::F32,
        ),
        "COPY_SRC",
    );
    refused(Tensor::from_buffer(app.clone(), 2, &[2], DType::F32), "multiple of 4");
    refused(Tensor::from_buffer(app, 32, &[2, 5, 3], DType::F32), "120 bytes");
}
