//! DTTDNet (the released m8p4 with the FFT filter: N = 1000, O = 20) on a 160 × 160 crop, and
//! DenseFusion (YCB-Video's estimator: N = 1000, O = 21) with 2 refiner iterations on the same
//! crop, batch 1, on seeded weights, against `tools/bench/torch_object_fusion.py` (PyTorch on
//! the CPU, 2 threads; run first by `$POSEFUSE_BENCH_PYTHON`, default `python3`, skipped with a
//! note without torch). A run is what a caller sees: inputs written, the graph run, the
//! outputs read back; DenseFusion's refined case adds the host loop of `refine_poses` around
//! the compiled refiner (each iteration: the moved cloud up, one run, the correction down).
//! Medians of 5 runs after one warm-up (3 for DTTDNet); the FMA ceiling measured in the same run.
//!
//! `cargo bench --bench object_fusion` (a few minutes on lavapipe); `-- --profile` adds
//! DTTDNet's GPU time per stage (timestamp queries).

use std::collections::HashMap;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompileOptions, CompiledGraph, Gpu, MemoryBudget, Weights};
use posefuse::models::{self, densefusion};

mod support;
use support::{python_reference, ratio, time_runs as time, FmaKernel};

const N: usize = 1000;
const CROP: usize = 160;

fn shapes() -> HashMap<String, Vec<usize>> {
    HashMap::from([
        ("image_crop".to_string(), vec![1, 3, CROP, CROP]),
        ("points".to_string(), vec![1, N, 3]),
        ("choose".to_string(), vec![1, N]),
        ("object".to_string(), vec![1]),
    ])
}

/// The seeded inputs of one model: a crop, a cloud 0.7 m away, sorted `choose`, an object.
struct Inputs {
    image: Vec<f32>,
    points: Vec<f32>,
    choose: Vec<i32>,
    object: Vec<i32>,
}

fn inputs(num_obj: usize) -> Inputs {
    let mut points = seeded_tensor("points", &[1, N, 3], 2);
    for p in points.chunks_mut(3) {
        p.iter_mut().for_each(|v| *v *= 0.05);
        p[2] += 0.7;
    }
    let mut choose: Vec<i32> = seeded_tensor("choose", &[N], 3)
        .iter()
        .map(|v| ((v.abs() * 1e4) as usize % (CROP * CROP)) as i32)
        .collect();
    choose.sort_unstable();
    Inputs {
        image: seeded_tensor("image_crop", &[1, 3, CROP, CROP], 4),
        points,
        choose,
        object: vec![(num_obj / 2) as i32],
    }
}

fn compile(gpu: &Gpu, model: &str, config: &serde_json::Value, profile: bool) -> (CompiledGraph, Weights) {
    let specs = models::expected_weights(model, config, &shapes(), None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    let graph = models::build(model, config, &weights, &shapes()).unwrap();
    let options = CompileOptions {
        profile,
        ..Default::default()
    };
    (CompiledGraph::compile_with(gpu, &graph, options).unwrap(), weights)
}

fn set(c: &mut CompiledGraph, x: &Inputs) {
    c.set_input("image_crop", &x.image).unwrap();
    c.set_input("points", &x.points).unwrap();
    c.set_input_i32("choose", &x.choose).unwrap();
    c.set_input_i32("object", &x.object).unwrap();
}

/// DTTDNet's GPU time by top-level module (`cnn`, `ptnet`, `filter_enhance`, `fusion`, `posepred`).
fn profile(c: &mut CompiledGraph, x: &Inputs) {
    for _ in 0..2 {
        set(c, x);
        c.run().unwrap();
    }
    let Some(nodes) = c.timings().unwrap() else {
        println!("dttdnet/profile: no timestamp queries on this adapter");
        return;
    };
    let total: f64 = nodes.iter().map(|n| n.micros).sum();
    let mut by: Vec<(String, f64)> = Vec::new();
    for n in &nodes {
        let stage = n.name.split('.').take(2).collect::<Vec<_>>().join(".");
        match by.iter_mut().find(|(s, _)| *s == stage) {
            Some(e) => e.1 += n.micros,
            None => by.push((stage, n.micros)),
        }
    }
    println!(
        "dttdnet/profile: {} nodes, {:.1} ms GPU summed",
        nodes.len(),
        total / 1e3
    );
    by.retain(|(_, us)| *us >= 0.01 * total);
    for (s, us) in &by {
        println!("  {s:<36} {:8.1} ms {:5.1}%", us / 1e3, 100.0 * us / total);
    }
    let mut ops: Vec<(&str, f64)> = Vec::new();
    for n in &nodes {
        match ops.iter_mut().find(|(o, _)| *o == n.op) {
            Some(e) => e.1 += n.micros,
            None => ops.push((n.op, n.micros)),
        }
    }
    ops.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (op, us) in ops.iter().take(6) {
        println!("  op {op:<33} {:8.1} ms {:5.1}%", us / 1e3, 100.0 * us / total);
    }
    let mut slowest: Vec<_> = nodes.iter().collect();
    slowest.sort_by(|a, b| b.micros.total_cmp(&a.micros));
    for n in slowest.iter().take(6) {
        println!("  node {:<70} {:<12} {:7.2} ms", n.name, n.op, n.micros / 1e3);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--test");
    let profiling = args.iter().any(|a| a == "--profile");
    let torch = if quick {
        None
    } else {
        python_reference("tools/bench/torch_object_fusion.py", &["--runs", "5"])
    };
    if let Some(t) = &torch {
        println!("pytorch: {t}");
    }
    let gpu = Gpu::new().expect("no GPU adapter: the benchmark cannot run");
    println!("adapter: {}", gpu.adapter().name);
    let ceiling = FmaKernel::new(&gpu).quick_gflops(if quick { 1 } else { 5 });
    println!("fma ceiling: {ceiling:.1} GFLOPS");

    let config = serde_json::json!({"num_points": N, "num_obj": 20});
    let (mut c, _) = compile(&gpu, "dttdnet", &config, false);
    let x = inputs(20);
    let secs = time(quick, 3, || {
        set(&mut c, &x);
        c.run_and_read(&["rotation", "translation"]).unwrap();
    });
    println!(
        "dttdnet/m8p4_filter_n{N}_{CROP}: median {:.1} ms{}",
        secs * 1e3,
        ratio(&torch, "dttdnet_ms", secs)
    );
    if profiling {
        let (mut p, _) = compile(&gpu, "dttdnet", &config, true);
        profile(&mut p, &x);
    }

    let config = serde_json::json!({"num_obj": 21, "refine_iterations": 2});
    let cfg = densefusion::Config::from_json(&config).unwrap();
    let (mut c, weights) = compile(&gpu, "densefusion", &config, false);
    let refiner = densefusion::build_refiner_graph(&cfg, &weights, 1, N, MemoryBudget::of(&gpu)).unwrap();
    let mut r = CompiledGraph::compile(&gpu, &refiner).unwrap();
    let x = inputs(21);
    let secs = time(quick, 5, || {
        set(&mut c, &x);
        c.run_and_read(&["rotation", "translation"]).unwrap();
    });
    println!(
        "densefusion/ycb_n{N}_{CROP}: median {:.1} ms{} (the estimator alone)",
        secs * 1e3,
        ratio(&torch, "densefusion_ms", secs)
    );
    let secs = time(quick, 5, || {
        set(&mut c, &x);
        let out = c.run_and_read(&["rotation", "translation", "embedding"]).unwrap();
        let (q, t) = (out.f32("rotation").unwrap(), out.f32("translation").unwrap());
        r.set_input("embedding", &out.f32("embedding").unwrap()).unwrap();
        r.set_input_i32("object", &x.object).unwrap();
        let mut poses = vec![densefusion::Pose {
            rotation: std::array::from_fn(|k| q[k] as f64),
            translation: std::array::from_fn(|k| t[k] as f64),
        }];
        densefusion::refine_poses(&x.points, &mut poses, 2, |moved| {
            r.set_input("points", moved)?;
            r.run()?;
            Ok::<_, Box<dyn std::error::Error>>((r.read_output("quaternion")?, r.read_output("translation")?))
        })
        .unwrap();
    });
    println!(
        "densefusion/ycb_n{N}_{CROP}_refine2: median {:.1} ms{} (estimator, selection, 2 refiner iterations)",
        secs * 1e3,
        ratio(&torch, "densefusion_refined_ms", secs)
    );
}
