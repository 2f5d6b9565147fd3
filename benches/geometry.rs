//! RANSAC voting on the GPU (`Graph::ransac_voting`): 480 × 640 images, 9 keypoints, 512
//! hypotheses, about 20 000 foreground pixels (a disk of radius 80), batch 1, against
//! `tools/bench/torch_ransac.py` (the same algorithm vectorised in PyTorch on the CPU, 2
//! threads): run both back to back and compare within one session (benches/RESULTS.md).
//!
//! `cargo bench --bench geometry`. The median of 10 runs after 2 warm-ups, a run being the
//! inputs written, the graph run and the keypoints read back. Votes per second count one
//! (hypothesis, pixel) test; the FMA ceiling of the same run gives the scale (a vote is about
//! 12 flops).

use std::time::Instant;

use posefuse::engine::{CompiledGraph, Gpu, Graph, RansacOptions};

mod support;
use support::{median, FmaKernel};

fn main() {
    let quick = std::env::args().any(|a| a == "--test");
    let gpu = Gpu::new().expect("no GPU adapter: the benchmark cannot run");
    println!("adapter: {}", gpu.adapter().name);
    let ceiling = FmaKernel::new(&gpu).quick_gflops(if quick { 1 } else { 5 });
    println!("fma ceiling: {ceiling:.1} GFLOPS");
    let (h, w, k, nh) = (480usize, 640usize, 9usize, 512usize);
    let mut mask = vec![0f32; h * w];
    let mut vertex = vec![0f32; 2 * k * h * w];
    let mut n = 0;
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f32 - 320.0, y as f32 - 240.0);
            if dx * dx + dy * dy <= 80.0 * 80.0 {
                mask[y * w + x] = 1.0;
                n += 1;
            }
            for kk in 0..k {
                // Keypoint kk on a circle of radius 60; vectors point at it, every 7th pixel
                // anywhere (an outlier).
                let a = kk as f32 * 0.7;
                let (tx, ty) = (320.0 + 60.0 * a.cos(), 240.0 + 60.0 * a.sin());
                let (mut vx, mut vy) = (tx - x as f32, ty - y as f32);
                if (x * 31 + y * 17 + kk) % 7 == 0 {
                    (vx, vy) = ((x as f32 * 0.37).sin(), (y as f32 * 0.53).cos());
                }
                vertex[(2 * kk) * h * w + y * w + x] = vx;
                vertex[(2 * kk + 1) * h * w + y * w + x] = vy;
            }
        }
    }
    let mut g = Graph::new();
    let m = g.input("mask", &[1, h, w]).unwrap();
    let v = g.input("vertex", &[1, 2 * k, h, w]).unwrap();
    let options = RansacOptions {
        hypotheses: nh,
        ..Default::default()
    };
    let kp = g.ransac_voting(m, v, options).unwrap();
    g.output("keypoints", kp).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    let mut run = || {
        c.set_input("mask", &mask).unwrap();
        c.set_input("vertex", &vertex).unwrap();
        c.run_and_read(&["keypoints"]).unwrap()
    };
    let out = run();
    let kp = out.f32("keypoints").unwrap();
    assert!(kp.chunks(4).all(|r| r[3] > 0.0), "every keypoint voted");
    let runs = if quick { 1 } else { 10 };
    for _ in 0..if quick { 0 } else { 2 } {
        run();
    }
    let t: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64()
        })
        .collect();
    let t = median(&t);
    let votes = (k * nh * n) as f64;
    println!(
        "ransac_voting/480x640_k9_h512: median {:.1} ms, {n} foreground pixels, {:.2} G votes/s (~{:.1}% of the fma ceiling at 12 flops a vote)",
        t * 1e3,
        votes / t / 1e9,
        100.0 * votes * 12.0 / t / 1e9 / ceiling
    );
}
