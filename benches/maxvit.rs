//! MaxViT-T (torchvision's `maxvit_t`) at 224 × 224, batch 1 and 8, and VIFPE (two MaxViT-T
//! encoders, the fusion, three regressors) at batch 1, on seeded weights, against
//! `tools/bench/torch_maxvit.py` (PyTorch on the CPU, 2 threads; run first by
//! `$POSEFUSE_BENCH_PYTHON`, default `python3`, skipped with a note without torch). A run is
//! what a caller sees: inputs written, the graph run, the outputs read back; medians of 5 runs
//! after one warm-up (3 for batch 8). `-- --profile` adds MaxViT batch 1's GPU time per stage
//! and per op kind (timestamp queries), where the window and grid attention of 49-token
//! partitions show up. Ratios against the FMA ceiling measured in the same run.
//!
//! `cargo bench --bench maxvit` (a few minutes on lavapipe with 2 cores); `-- b1`, `-- b8` or
//! `-- vifpe` (any of them) runs only those cases, PyTorch included (`-- --profile b1` to iterate
//! on MaxViT batch 1; `-- --profile b8` profiles batch 8 too). `--profile` also lists the 12
//! slowest nodes.

use std::collections::HashMap;
use std::time::Instant;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompileOptions, CompiledGraph, Gpu, Weights};
use posefuse::models;

mod support;
use support::{python_reference, ratio, time_runs as time, FmaKernel};

/// Seeded floats for every key; the relative_position_index buffers as torchvision's.
fn weights(model: &str, config: &serde_json::Value) -> Weights {
    let specs = models::expected_weights(model, config, &HashMap::new(), None).unwrap();
    models::maxvit::seeded_weights(&specs, 1).unwrap()
}

/// GPU time of MaxViT (batch 1, or as built) per stage (`stem`, `blocks.S` split into MBConv, window and grid
/// attention) and per op kind, from timestamp queries on the second run (llvmpipe compiles a
/// shader at its first dispatch).
fn profile_stages(gpu: &Gpu, g: &posefuse::engine::Graph, image: &[f32]) {
    let options = CompileOptions {
        profile: true,
        ..Default::default()
    };
    let mut c = CompiledGraph::compile_with(gpu, g, options).unwrap();
    for _ in 0..2 {
        c.set_input("image", image).unwrap();
        c.run().unwrap();
    }
    let Some(nodes) = c.timings().unwrap() else {
        println!("maxvit_t/profile: no timestamp queries on this adapter");
        return;
    };
    let total: f64 = nodes.iter().map(|n| n.micros).sum();
    let mut by_stage: Vec<(String, f64)> = Vec::new();
    let mut by_op: Vec<(&str, f64)> = Vec::new();
    for n in &nodes {
        let mut stage = n.name.split('.').take(2).collect::<Vec<_>>().join(".");
        for part in ["MBconv", "window_attention", "grid_attention", "classifier"] {
            if n.name.contains(part) {
                stage = format!("{stage} {part}");
            }
        }
        match by_stage.iter_mut().find(|(s, _)| *s == stage) {
            Some(e) => e.1 += n.micros,
            None => by_stage.push((stage, n.micros)),
        }
        match by_op.iter_mut().find(|(o, _)| *o == n.op) {
            Some(e) => e.1 += n.micros,
            None => by_op.push((n.op, n.micros)),
        }
    }
    println!(
        "maxvit_t/profile: {} nodes, {:.1} ms GPU summed",
        nodes.len(),
        total / 1e3
    );
    for (s, us) in &by_stage {
        println!("  {s:<36} {:8.1} ms {:5.1}%", us / 1e3, 100.0 * us / total);
    }
    by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (op, us) in by_op.iter().take(10) {
        println!("  op {op:<33} {:8.1} ms {:5.1}%", us / 1e3, 100.0 * us / total);
    }
    let mut slowest: Vec<_> = nodes.iter().collect();
    slowest.sort_by(|a, b| b.micros.total_cmp(&a.micros));
    for n in slowest.iter().take(12) {
        println!("  node {:<70} {:<12} {:7.2} ms", n.name, n.op, n.micros / 1e3);
    }
    // POSEFUSE_BENCH_NODES=PREFIX: every node under PREFIX in order (one layer's breakdown).
    if let Ok(prefix) = std::env::var("POSEFUSE_BENCH_NODES") {
        for n in nodes.iter().filter(|n| n.name.starts_with(&prefix)) {
            println!("  {:<70} {:<12} {:7.2} ms", n.name, n.op, n.micros / 1e3);
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--test");
    let profile = args.iter().any(|a| a == "--profile");
    let cases = ["b1", "b8", "vifpe"];
    let chosen: Vec<&str> = cases.into_iter().filter(|c| args.iter().any(|a| a == c)).collect();
    let wanted = |case: &str| chosen.is_empty() || chosen.contains(&case);
    let torch = if quick {
        None
    } else {
        python_reference("tools/bench/torch_maxvit.py", &["--runs", "5"])
    };
    if let Some(t) = &torch {
        println!("pytorch: {t}");
    }
    let gpu = Gpu::new().expect("no GPU adapter: the benchmark cannot run");
    println!("adapter: {}", gpu.adapter().name);
    let ceiling = FmaKernel::new(&gpu).quick_gflops(if quick { 1 } else { 5 });
    println!("fma ceiling: {ceiling:.1} GFLOPS");

    let config = serde_json::json!({});
    let w = weights("maxvit", &config);
    for (batch, runs) in [(1usize, 5usize), (8, 3)] {
        if !wanted(&format!("b{batch}")) {
            continue;
        }
        let shape = vec![batch, 3, 224, 224];
        let shapes = HashMap::from([("image".to_string(), shape.clone())]);
        let g = models::build("maxvit", &config, &w, &shapes).unwrap();
        let t = Instant::now();
        let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
        let compile = t.elapsed().as_secs_f64();
        let image = seeded_tensor("image", &shape, 2);
        let secs = time(quick, runs, || {
            c.set_input("image", &image).unwrap();
            c.run_and_read(&["logits"]).unwrap();
        });
        let key = format!("maxvit_b{batch}_ms");
        println!(
            "maxvit_t/224_b{batch}: median {:.1} ms{} (compile {compile:.1} s)",
            secs * 1e3,
            ratio(&torch, &key, secs)
        );
        if profile && (batch == 1 || chosen.contains(&"b8")) {
            profile_stages(&gpu, &g, &image);
        }
    }

    if !wanted("vifpe") {
        return;
    }
    let w = weights("vifpe", &config);
    let shape = vec![1, 3, 224, 224];
    let shapes = HashMap::from([("ir".to_string(), shape.clone()), ("rgb".to_string(), shape.clone())]);
    let g = models::build("vifpe", &config, &w, &shapes).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    let (ir, rgb) = (seeded_tensor("ir", &shape, 2), seeded_tensor("rgb", &shape, 2));
    let secs = time(quick, 5, || {
        c.set_input("ir", &ir).unwrap();
        c.set_input("rgb", &rgb).unwrap();
        c.run_and_read(&["position", "log_quaternion"]).unwrap();
    });
    println!(
        "vifpe/224_b1: median {:.1} ms{} (two encoders, fusion, three regressors)",
        secs * 1e3,
        ratio(&torch, "vifpe_b1_ms", secs)
    );
}
