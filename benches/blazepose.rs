//! BlazePose on the engine: the person detector (224 × 224) and the landmark models (lite,
//! full, heavy at 256 × 256), batch 1, each as one graph on a seeded input, then the whole
//! pipeline (`posefuse::keypoints::BlazePose::estimate`) on the bundled photo.
//! `tools/ref/gen_tflite.py --bench-only` times LiteRT's CPU interpreter on the same files:
//! run both back to back and compare within one session (benches/RESULTS.md).
//!
//! `cargo bench --bench blazepose` (full and heavy are timed when their converted files are
//! in assets/blazepose or in `POSEFUSE_BLAZEPOSE_DIR`; see assets/blazepose/README.md).
//! Each time is the median of 10 runs after 2 warm-ups, a run being what a caller of
//! `CompiledGraph::run_and_read` sees: the input written, the graph run, every output read
//! back. GFLOPS count a multiply-add as 2 (convolutions only: they are all but a fraction of a
//! percent of the work) against the FMA ceiling measured in the same run.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompiledGraph, Gpu, MemoryBudget};
use posefuse::keypoints::{default_model_dir, load_model, BlazePose, LandmarkModel};
use posefuse::models::blazepose::Options;
use posefuse::models::tflite::{self, Config};
use posefuse::pose::Frame;

mod support;
use support::{median, FmaKernel};

const RUNS: usize = 10;
const WARMUP: usize = 2;

/// Multiply-adds of the graph's convolutions.
fn conv_macs(cfg: &Config) -> f64 {
    let mut macs = 0.0;
    for op in &cfg.operators {
        let depthwise = op.op == "DEPTHWISE_CONV_2D";
        if op.op != "CONV_2D" && !depthwise {
            continue;
        }
        let out: f64 = cfg.tensors[op.outputs[0]].shape.iter().product::<usize>() as f64;
        let f = &cfg.tensors[op.inputs[1] as usize].shape;
        // Per output: KH·KW taps, times the input channels for a full convolution.
        let per = (f[1] * f[2]) as f64 * if depthwise { 1.0 } else { f[3] as f64 };
        macs += out * per;
    }
    macs
}

fn time(mut f: impl FnMut()) -> f64 {
    for _ in 0..WARMUP {
        f();
    }
    let t: Vec<f64> = (0..RUNS)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    median(&t)
}

fn main() {
    // `cargo test --benches` passes --test (or nothing with --bench): one quick pass then.
    let quick = std::env::args().any(|a| a == "--test");
    let gpu = Gpu::new().expect("no GPU adapter: the benchmark cannot run");
    println!("adapter: {}", gpu.adapter().name);
    let ceiling = FmaKernel::new(&gpu).quick_gflops(if quick { 1 } else { 5 });
    println!("fma ceiling: {ceiling:.1} GFLOPS");
    let dirs: Vec<PathBuf> = std::env::var_os("POSEFUSE_BLAZEPOSE_DIR")
        .map(PathBuf::from)
        .into_iter()
        .chain([default_model_dir()])
        .collect();
    for stem in [
        "pose_detection",
        "pose_landmark_lite",
        "pose_landmark_full",
        "pose_landmark_heavy",
    ] {
        let Some(dir) = dirs.iter().find(|d| d.join(format!("{stem}.json")).exists()) else {
            println!("blazepose/{stem}: not converted, skipped (assets/blazepose/README.md)");
            continue;
        };
        let m = load_model(dir, stem).expect("the converted model loads");
        let input = m.config.tensors[m.config.inputs[0]].clone();
        let shapes = HashMap::from([(input.name.clone(), input.shape.clone())]);
        let g = tflite::build_graph(&m.config, &m.weights, &shapes, MemoryBudget::of(&gpu)).expect("builds");
        let mut c = CompiledGraph::compile(&gpu, &g).expect("compiles");
        let x: Vec<f32> = seeded_tensor("bench", &input.shape, 1)
            .iter()
            .map(|v| v * 2.0 + 0.5)
            .collect();
        let names: Vec<String> = m
            .config
            .outputs
            .iter()
            .map(|&i| m.config.tensors[i].name.clone())
            .collect();
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        let t = if quick {
            c.set_input(&input.name, &x).unwrap();
            c.run_and_read(&names).unwrap();
            f64::NAN
        } else {
            time(|| {
                c.set_input(&input.name, &x).unwrap();
                c.run_and_read(&names).unwrap();
            })
        };
        let gflop = 2.0 * conv_macs(&m.config) / 1e9;
        println!(
            "blazepose/{stem}: median {:.1} ms, {gflop:.3} GFLOP, {:.2} GFLOPS = {:.1}% of the fma ceiling",
            t * 1e3,
            gflop / t,
            100.0 * gflop / t / ceiling
        );
    }
    let img = image::open(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/astronaut.png"))
        .unwrap()
        .to_rgb8();
    let frame = Frame::from_rgb8(img.width() as usize, img.height() as usize, img.as_raw()).unwrap();
    let mut bp = BlazePose::open(&gpu, &default_model_dir(), LandmarkModel::Lite, Options::default()).unwrap();
    let t = if quick {
        bp.estimate(&frame).unwrap();
        f64::NAN
    } else {
        time(|| {
            bp.estimate(&frame).unwrap();
        })
    };
    println!(
        "blazepose/pipeline_lite_512x512: median {:.1} ms (upload, detector, landmarks, host steps)",
        t * 1e3
    );
}
