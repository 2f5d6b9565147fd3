//! PVNet end to end at 480 × 640, batch 1, K = 9 (clean-pvnet's ResNet-18 stride-8 network on
//! seeded weights and the golden test's seeded image): the network alone (`network`); the
//! RANSAC voting alone on its outputs, plain and with the voting distribution (`voting`: 128
//! hypotheses, the mask the argmax of `seg`); the network with the in-graph voting in one graph
//! (`network_voting`, `decode: true`); and the network with the in-graph uncertainty voting
//! (`voting.uncertainty`) plus the host's uncertainty PnP
//! (`posefuse::geometry::pnp::uncertainty_pnp`) against a fixed 3-D keypoint set (`end_to_end`). Then the voting alone on `tools/bench/torch_ransac.py`'s synthetic field (a disk
//! of radius 80, about 20 000 foreground pixels: a realistic object mask, where the seeded
//! network's mask is a noise pattern) and the PnP on its keypoints (`synthetic`).
//!
//! `tools/bench/torch_pvnet.py` (PyTorch on the CPU, 2 threads: the same network, its voting
//! vectorised, on the network's own outputs and on the synthetic field) is run first, by
//! `$POSEFUSE_BENCH_PYTHON` (default `python3`; skipped with a note where it has no torch),
//! and every ratio is taken against its numbers from the same session (benches/RESULTS.md).
//!
//! `cargo bench --bench pvnet` (10 to 15 minutes on lavapipe with 2 cores: the network takes
//! 10 to 27 s a run, the voting distribution 5 to 30 s); `-- network voting` runs only the cases
//! named (`network`, `voting`, `network_voting`, `end_to_end`, `synthetic`); `-- --profile`
//! also prints the network's GPU time per node and per op kind (timestamp queries, one warm
//! run). Each time is the median of 5 runs after one warm-up (3 where the warm-up took over
//! 5 s; PyTorch 3), a run being what a caller sees: the
//! image written, the graph run, the outputs read back (and the PnP solved, end to end).
//! GFLOPS count the network's convolutions' multiply-adds as 2 against the FMA ceiling
//! measured in the same run.
//!
//! A model is one call of [`bench_model`] (its runner name, config and convolution list; the
//! weights are seeded from its key list). mm-PVNet (`mm_pvnet`, [`bench_mm_pvnet`]) takes a
//! depth map too and ends in the facade's PnP: its graph (both encoders, the colourisation,
//! the fusion decoder, plain voting) against `tools/bench/torch_mm_pvnet.py` (the PyTorch
//! reference with its NumPy + OpenCV colourisation, then the vectorised voting), and end to
//! end through `posefuse::object::ObjectPoseEstimator` (uncertainty voting + uncertainty PnP).

use std::collections::HashMap;
use std::time::Instant;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompileOptions, CompiledGraph, Gpu, Graph, RansacOptions, Weights};
use posefuse::geometry::pnp::{uncertainty_pnp, Intrinsics};
use posefuse::glam::{DVec2, DVec3, Vec3};
use posefuse::models;
use posefuse::object::{ObjectNetwork, ObjectPoseEstimator, PnpChoice};

mod support;
use support::{median, python_reference, FmaKernel};

const RUNS: usize = 5;
/// Timed runs of a config whose warm-up took more than [`SLOW`] seconds.
const SLOW_RUNS: usize = 3;
const SLOW: f64 = 5.0;
/// The cases, selectable by name on the command line (`-- end_to_end synthetic`; all by default).
const CASES: [&str; 6] = [
    "network",
    "voting",
    "network_voting",
    "end_to_end",
    "synthetic",
    "mm_pvnet",
];
const SHAPE: [usize; 4] = [1, 3, 480, 640];
/// tools/ref/gen_pvnet.py's weight seed and image (`large_image`).
const SEED: u64 = 29;
const HYPOTHESES: usize = 128;
/// LINEMOD's camera.
const CAMERA: Intrinsics = Intrinsics {
    fx: 572.4114,
    fy: 573.5704,
    cx: 325.2611,
    cy: 242.0490,
};

struct Bench {
    gpu: Gpu,
    quick: bool,
    profile: bool,
    ceiling: f64,
    torch: Option<serde_json::Value>,
    /// tools/bench/torch_mm_pvnet.py's numbers.
    torch_mm: Option<serde_json::Value>,
    /// Cases named on the command line (empty: all).
    cases: Vec<String>,
}

impl Bench {
    /// Median seconds of `f` after one warm-up: [`RUNS`] runs, or [`SLOW_RUNS`] where the
    /// warm-up took over [`SLOW`] s (one untimed call in quick mode: NaN).
    fn time(&self, mut f: impl FnMut()) -> f64 {
        let t = Instant::now();
        f();
        if self.quick {
            return f64::NAN;
        }
        let runs = if t.elapsed().as_secs_f64() > SLOW {
            SLOW_RUNS
        } else {
            RUNS
        };
        let t: Vec<f64> = (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect();
        median(&t)
    }

    fn wants(&self, case: &str) -> bool {
        self.cases.is_empty() || self.cases.iter().any(|c| c == case)
    }

    /// PyTorch's number `key` in milliseconds, if the reference ran.
    fn torch_ms(&self, key: &str) -> Option<f64> {
        self.torch.as_ref()?.get(key)?.as_f64()
    }

    /// One result line: `name: median X ms` and, where PyTorch measured the same thing, the
    /// ratio (engine time / PyTorch time: above 1 is slower).
    fn report(&self, name: &str, secs: f64, torch_key: Option<&str>, extra: &str) {
        let ratio = match torch_key.and_then(|k| self.torch_ms(k).map(|t| (k, t))) {
            Some((k, t)) => format!(", PyTorch {t:.1} ms ({k}), {:.2}× PyTorch", secs * 1e3 / t),
            None => String::new(),
        };
        let digits = if secs < 0.01 { 3 } else { 1 };
        println!("{name}: median {:.*} ms{ratio}{extra}", digits, secs * 1e3);
    }
}

/// PVNet's convolutions at `h × w` (batch 1) in the order the graph runs them, from
/// clean-pvnet's `Resnet18`: (multiply-adds, what it is).
fn pvnet_convs(h: usize, w: usize, head: usize) -> Vec<(f64, String)> {
    // (cin, cout, kernel taps, output stride, dilation)
    let mut layers: Vec<(usize, usize, usize, usize, usize)> = vec![(3, 64, 49, 2, 1)];
    let block = |cin, c, s, d, down: bool| {
        let mut v = vec![(cin, c, 9, s, d), (c, c, 9, s, d)];
        if down {
            v.push((cin, c, 1, s, 1));
        }
        v.extend([(c, c, 9, s, d), (c, c, 9, s, d)]);
        v
    };
    layers.extend(block(64, 64, 4, 1, false));
    layers.extend(block(64, 128, 8, 1, true));
    layers.extend(block(128, 256, 8, 2, true));
    layers.extend(block(256, 512, 8, 4, true));
    layers.extend([
        (512, 256, 9, 8, 1),
        (384, 128, 9, 8, 1),
        (192, 64, 9, 4, 1),
        (128, 32, 9, 2, 1),
    ]);
    layers.extend([(35, 32, 9, 1, 1), (32, head, 1, 1, 1)]);
    layers
        .iter()
        .map(|&(cin, cout, taps, s, d)| {
            let kernel = if taps == 49 {
                7
            } else if taps == 9 {
                3
            } else {
                1
            };
            (
                (cin * cout * taps * (h / s) * (w / s)) as f64,
                format!("{kernel}x{kernel} {cin}->{cout} at 1/{s}, dilation {d}"),
            )
        })
        .collect()
}

/// The image `tools/ref/gen_pvnet.py` feeds the 480 × 640 case.
fn image() -> Vec<f32> {
    seeded_tensor("image", &SHAPE, SEED + 1)
        .iter()
        .map(|v| v * 20.0)
        .collect()
}

/// A 3-D keypoint set (metres, an object about 10 cm across: 8 corners-ish and the centre)
/// for the PnP.
fn object_keypoints(k: usize) -> Vec<DVec3> {
    (0..k)
        .map(|i| {
            if i + 1 == k {
                return DVec3::ZERO;
            }
            let a = i as f64 * 0.785 + 0.3;
            DVec3::new(0.05 * a.cos(), 0.05 * a.sin(), if i % 2 == 0 { 0.03 } else { -0.03 })
        })
        .collect()
}

/// 3-D points that project onto `kp` (pixels) at about 0.7 m in front of the camera (pose:
/// identity rotation, t = (0, 0, 0.7)): the synthetic field's keypoints as a real object's.
fn lift(kp: &[DVec2]) -> Vec<DVec3> {
    kp.iter()
        .enumerate()
        .map(|(i, p)| {
            let dz = 0.02 * ((i as f64) * 1.3).sin();
            let z = 0.7 + dz;
            DVec3::new((p.x - CAMERA.cx) * z / CAMERA.fx, (p.y - CAMERA.cy) * z / CAMERA.fy, dz)
        })
        .collect()
}

/// Keypoints `(1, K, 2)` and covariances `(1, K, 2, 2)` as the PnP's inputs.
fn pnp_inputs(kp: &[f32], cov: &[f32]) -> (Vec<DVec2>, Vec<[[f64; 2]; 2]>) {
    let points = kp.chunks(2).map(|p| DVec2::new(p[0] as f64, p[1] as f64)).collect();
    let c = cov
        .chunks(4)
        .map(|c| [[c[0] as f64, c[1] as f64], [c[2] as f64, c[3] as f64]])
        .collect();
    (points, c)
}

/// The cases of runner `model` with `config` (its network keys, `num_keypoints` and `seg_dim`
/// included; `decode` and `voting` are set here) on the 480 × 640 image: the network, the voting
/// alone on its outputs (plain and with the distribution), network + voting in one graph, and
/// end to end. `convs` lists the network's convolutions in graph order (multiply-adds, a
/// label), for the GFLOPS and the profile.
fn bench_model(b: &Bench, model: &str, config: serde_json::Value, convs: &[(f64, String)]) {
    let shapes = HashMap::from([("image".to_string(), SHAPE.to_vec())]);
    let image = image();
    let build = |decode: bool, uncertainty: bool| {
        let mut cfg = config.clone();
        cfg["decode"] = decode.into();
        if decode {
            cfg["voting"] = serde_json::json!({"num_hypotheses": HYPOTHESES, "uncertainty": uncertainty});
        }
        let specs = models::expected_weights(model, &cfg, &shapes, None).unwrap();
        let weights = Weights::seeded(&specs, SEED).unwrap();
        models::build(model, &cfg, &weights, &shapes).unwrap()
    };
    let k = config["num_keypoints"].as_u64().unwrap() as usize;
    let gflop = 2.0 * convs.iter().map(|c| c.0).sum::<f64>() / 1e9;

    // The network alone.
    let graph = build(false, false);
    let t = Instant::now();
    let mut c = CompiledGraph::compile(&b.gpu, &graph).unwrap();
    let compile = t.elapsed().as_secs_f64();
    let mut run = || {
        c.set_input("image", &image).unwrap();
        c.run_and_read(&["seg", "vertex"]).unwrap();
    };
    let net = if b.wants("network") {
        b.time(run)
    } else {
        run();
        f64::NAN
    };
    let seg = c.read_output("seg").unwrap();
    let vertex = c.read_output("vertex").unwrap();
    let plane = SHAPE[2] * SHAPE[3];
    let fg = (0..plane).filter(|&p| seg[plane + p] > seg[p]).count();
    drop(c);
    if b.wants("network") {
        b.report(
            &format!("{model}/network_480x640"),
            net,
            Some("network_ms"),
            &format!(
                ", {gflop:.1} GFLOP, {:.2} GFLOPS = {:.1}% of the fma ceiling (compile {compile:.1} s)",
                gflop / net,
                100.0 * gflop / net / b.ceiling
            ),
        );
    }
    if b.profile {
        profile(b, model, &graph, &image, convs);
    }

    // The voting alone on the network's outputs (the `ransac-voting` runner on `seg`, the same
    // mask as `decode`), against PyTorch's voting on its own network's outputs.
    let vshapes = HashMap::from([
        ("seg".to_string(), vec![1, 2, SHAPE[2], SHAPE[3]]),
        ("vertex".to_string(), vec![1, 2 * k, SHAPE[2], SHAPE[3]]),
    ]);
    let none = Weights::from_f32(Vec::new()).unwrap();
    for uncertainty in [false, true] {
        if !b.wants("voting") {
            break;
        }
        let cfg = serde_json::json!({"num_hypotheses": HYPOTHESES, "uncertainty": uncertainty});
        let g = models::build("ransac-voting", &cfg, &none, &vshapes).unwrap();
        let mut c = CompiledGraph::compile(&b.gpu, &g).unwrap();
        let t = b.time(|| {
            c.set_input("seg", &seg).unwrap();
            c.set_input("vertex", &vertex).unwrap();
            c.run_and_read(&["keypoints", "status"]).unwrap();
        });
        let suffix = if uncertainty { "_uncertainty" } else { "" };
        b.report(
            &format!("{model}/voting{suffix}_on_network_output_480x640_h{HYPOTHESES}"),
            t,
            Some("voting_network_ms"),
            &format!(" ({fg} foreground pixels, argmax of seg; PyTorch: plain voting)"),
        );
    }

    // + the in-graph voting (one graph).
    if b.wants("network_voting") {
        let mut c = CompiledGraph::compile(&b.gpu, &build(true, false)).unwrap();
        let t = b.time(|| {
            c.set_input("image", &image).unwrap();
            c.run_and_read(&["seg", "vertex", "keypoints", "status"]).unwrap();
        });
        b.report(
            &format!("{model}/network_voting_480x640"),
            t,
            Some("network_ms"),
            " (one graph; the PyTorch ratio is against its network alone)",
        );
    }
    if !b.wants("end_to_end") {
        return;
    }

    // End to end: the network with the voting distribution in one graph, then the host's
    // uncertainty PnP on its keypoints against a fixed object.
    let mut c = CompiledGraph::compile(&b.gpu, &build(true, true)).unwrap();
    let names = ["seg", "vertex", "keypoints", "status", "covariance"];
    c.set_input("image", &image).unwrap();
    let out = c.run_and_read(&names).unwrap();
    let object = object_keypoints(k);
    let (points, covariance) = pnp_inputs(&out.f32("keypoints").unwrap(), &out.f32("covariance").unwrap());
    let solved = uncertainty_pnp(&object, &points, &CAMERA, &covariance);
    let t = b.time(|| {
        c.set_input("image", &image).unwrap();
        let out = c.run_and_read(&names).unwrap();
        let (points, covariance) = pnp_inputs(&out.f32("keypoints").unwrap(), &out.f32("covariance").unwrap());
        let _ = std::hint::black_box(uncertainty_pnp(&object, &points, &CAMERA, &covariance));
    });
    let pnp = b.time(|| {
        let _ = std::hint::black_box(uncertainty_pnp(&object, &points, &CAMERA, &covariance));
    });
    b.report(
        &format!("{model}/end_to_end_480x640"),
        t,
        Some("network_ms"),
        &format!(
            " (network + uncertainty voting + uncertainty PnP; the PyTorch ratio is against its network \
             alone; PnP {:.3} ms, {})",
            pnp * 1e3,
            match &solved {
                Ok((_, cost)) => format!("solved, cost {cost:.3e}"),
                Err(e) => format!("on the seeded network's noise keypoints: {e}"),
            }
        ),
    );
}

/// A depth map like tools/ref/gen_mm_pvnet.py's: a tilted plane at about 0.8 m with a bump,
/// millimetre steps, 1 pixel in 11 without depth.
fn depth_map(h: usize, w: usize) -> Vec<f32> {
    let mut d = Vec::with_capacity(h * w);
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64, y as f64);
            let bump = 0.06
                * (-((xf - w as f64 * 0.55).powi(2) + (yf - h as f64 * 0.45).powi(2))
                    / (2.0 * (w as f64 * 0.15).powi(2)))
                .exp();
            let v = ((0.8 + 0.002 * xf - 0.001 * yf + bump) * 1000.0).round() / 1000.0;
            d.push(if (x * 7 + y * 3) % 11 == 0 { 0.0 } else { v as f32 });
        }
    }
    d
}

/// mm-PVNet at 480 × 640 (seeded weights, D = 0.15 m): the graph with plain voting against
/// PyTorch's network (colourisation included) + its voting; end to end through the facade
/// (uncertainty voting in the graph, uncertainty PnP on the host).
fn bench_mm_pvnet(b: &Bench) {
    let (h, w) = (SHAPE[2], SHAPE[3]);
    let image = image();
    let depth = depth_map(h, w);
    let shapes = HashMap::from([
        ("image".to_string(), SHAPE.to_vec()),
        ("depth".to_string(), vec![1, h, w]),
    ]);
    let config = |uncertainty: bool| serde_json::json!({"diameter": 0.15, "voting": {"num_hypotheses": HYPOTHESES, "uncertainty": uncertainty}});
    let specs = models::expected_weights("mm-pvnet", &config(false), &shapes, None).unwrap();
    let weights = Weights::seeded(&specs, SEED).unwrap();
    let cfg = models::mm_pvnet::Config::from_json(&config(false)).unwrap();
    let graph =
        models::mm_pvnet::build_graph(&cfg, &weights, &shapes, posefuse::engine::MemoryBudget::of(&b.gpu)).unwrap();
    let t = Instant::now();
    let mut c = CompiledGraph::compile(&b.gpu, &graph).unwrap();
    let compile = t.elapsed().as_secs_f64();
    let mut run = || {
        c.set_input("image", &image).unwrap();
        c.set_input("depth", &depth).unwrap();
        c.run_and_read(&["seg", "vertex", "keypoints", "status", "found"])
            .unwrap()
    };
    let out = run();
    let found = out.f32("found").unwrap()[0];
    let t = b.time(|| {
        run();
    });
    drop(c);
    let torch = b.torch_mm.as_ref().and_then(|t| {
        Some((
            t.get("network_ms")?.as_f64()?,
            t.get("voting_ms")?.as_f64()?,
            t.get("colorize_ms")?.as_f64()?,
        ))
    });
    let ratio = match torch {
        Some((n, v, col)) => format!(
            ", PyTorch network {n:.1} ms (colourisation {col:.1} ms) + voting {v:.1} ms, {:.2}× PyTorch",
            t * 1e3 / (n + v)
        ),
        None => String::new(),
    };
    println!(
        "mm-pvnet/network_voting_480x640: median {:.1} ms{ratio} (one graph: RGB PVNet, colourisation, depth encoder, fusion decoder, voting; found {found}; compile {compile:.1} s)",
        t * 1e3
    );

    let keypoints3d: Vec<Vec3> = object_keypoints(9).iter().map(|p| p.as_vec3()).collect();
    let cfg = models::mm_pvnet::Config::from_json(&config(true)).unwrap();
    let mut est = ObjectPoseEstimator::new(
        &b.gpu,
        ObjectNetwork::MmPvnet(cfg),
        weights,
        &keypoints3d,
        PnpChoice::Auto,
    )
    .unwrap();
    let mut pnp_ms = 0.0;
    let t = b.time(|| {
        let p = est.estimate_batch(1, h, w, &image, Some(&depth), &[CAMERA]).unwrap();
        pnp_ms = p[0].timings[1];
    });
    let ratio = match torch {
        Some((n, v, _)) => format!(", {:.2}× PyTorch's network + plain voting", t * 1e3 / (n + v)),
        None => String::new(),
    };
    println!(
        "mm-pvnet/end_to_end_480x640: median {:.1} ms{ratio} (uncertainty voting + uncertainty PnP through posefuse::object; PnP {pnp_ms:.3} ms)",
        t * 1e3
    );
}

/// The voting alone on torch_ransac.py's synthetic field (plain and with the distribution)
/// and the uncertainty PnP on its keypoints.
fn bench_voting_synthetic(b: &Bench) {
    let (h, w, k) = (SHAPE[2], SHAPE[3], 9usize);
    let mut mask = vec![0f32; h * w];
    let mut vertex = vec![0f32; 2 * k * h * w];
    let mut n = 0;
    let mut truth = Vec::new();
    for kk in 0..k {
        let a = kk as f32 * 0.7;
        truth.push(DVec2::new(
            (320.0 + 60.0 * a.cos()) as f64,
            (240.0 + 60.0 * a.sin()) as f64,
        ));
    }
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f32 - 320.0, y as f32 - 240.0);
            if dx * dx + dy * dy <= 80.0 * 80.0 {
                mask[y * w + x] = 1.0;
                n += 1;
            }
            for (kk, t) in truth.iter().enumerate() {
                let (mut vx, mut vy) = (t.x as f32 - x as f32, t.y as f32 - y as f32);
                if (x * 31 + y * 17 + kk) % 7 == 0 {
                    (vx, vy) = ((x as f32 * 0.37).sin(), (y as f32 * 0.53).cos());
                }
                vertex[(2 * kk) * h * w + y * w + x] = vx;
                vertex[(2 * kk + 1) * h * w + y * w + x] = vy;
            }
        }
    }
    let object = lift(&truth);
    for uncertainty in [false, true] {
        let mut g = Graph::new();
        let m = g.input("mask", &[1, h, w]).unwrap();
        let v = g.input("vertex", &[1, 2 * k, h, w]).unwrap();
        let options = RansacOptions {
            hypotheses: HYPOTHESES,
            uncertainty: uncertainty.then_some((16, 256)),
            ..Default::default()
        };
        let r = g.ransac_voting_stages(m, v, options).unwrap();
        g.output("keypoints", r.keypoints).unwrap();
        if let Some(c) = r.covariance {
            g.output("covariance", c).unwrap();
        }
        let mut c = CompiledGraph::compile(&b.gpu, &g).unwrap();
        let names: &[&str] = if uncertainty {
            &["keypoints", "covariance"]
        } else {
            &["keypoints"]
        };
        let mut run = || {
            c.set_input("mask", &mask).unwrap();
            c.set_input("vertex", &vertex).unwrap();
            c.run_and_read(names).unwrap()
        };
        let t = b.time(|| {
            run();
        });
        let out = run();
        let kp: Vec<f32> = out
            .f32("keypoints")
            .unwrap()
            .chunks(4)
            .flat_map(|r| [r[0], r[1]])
            .collect();
        let err = kp
            .chunks(2)
            .zip(&truth)
            .map(|(p, t)| DVec2::new(p[0] as f64, p[1] as f64).distance(*t))
            .fold(0.0, f64::max);
        let suffix = if uncertainty { "_uncertainty" } else { "" };
        let key = (!uncertainty).then_some("voting_synthetic_ms");
        b.report(
            &format!("voting_synthetic{suffix}_480x640_k9_h{HYPOTHESES}"),
            t,
            key,
            &format!(", {n} foreground pixels, worst keypoint {err:.2} px off"),
        );
        if uncertainty {
            let (points, covariance) = pnp_inputs(&kp, &out.f32("covariance").unwrap());
            let pnp = b.time(|| {
                let _ = std::hint::black_box(uncertainty_pnp(&object, &points, &CAMERA, &covariance));
            });
            let solved = uncertainty_pnp(&object, &points, &CAMERA, &covariance);
            let what = match solved {
                Ok((pose, cost)) => format!(
                    "t = ({:.4}, {:.4}, {:.4}) m (truth (0, 0, 0.7)), cost {cost:.3e}",
                    pose.translation.x, pose.translation.y, pose.translation.z
                ),
                Err(e) => e.to_string(),
            };
            b.report("pnp_uncertainty_k9 (host, f64)", pnp, None, &format!(": {what}"));
        }
    }
}

/// GPU time per node of one warm run of `graph`: the sum per op kind, then every node in the
/// order it ran, the convolutions (matched in order with `convs`) with their GFLOPS.
fn profile(b: &Bench, model: &str, graph: &Graph, image: &[f32], convs: &[(f64, String)]) {
    let options = CompileOptions {
        profile: true,
        ..Default::default()
    };
    let mut c = CompiledGraph::compile_with(&b.gpu, graph, options).unwrap();
    // llvmpipe compiles a shader at its first dispatch: time the second run.
    let mut wall = 0.0;
    for _ in 0..2 {
        let t = Instant::now();
        c.set_input("image", image).unwrap();
        c.run().unwrap();
        wall = t.elapsed().as_secs_f64();
    }
    let Some(nodes) = c.timings().unwrap() else {
        println!("{model}/profile: no timestamp queries on this adapter");
        return;
    };
    let total: f64 = nodes.iter().map(|n| n.micros).sum();
    let span = nodes.last().map_or(0.0, |n| n.start_micros + n.micros);
    println!(
        "{model}/profile: {} nodes, {:.1} ms GPU summed over nodes, {:.1} ms first start to last end, run {:.1} ms wall",
        nodes.len(),
        total / 1e3,
        span / 1e3,
        wall * 1e3
    );
    let mut by_op: Vec<(&str, f64, usize)> = Vec::new();
    for n in &nodes {
        match by_op.iter_mut().find(|(op, _, _)| *op == n.op) {
            Some(e) => {
                e.1 += n.micros;
                e.2 += 1;
            }
            None => by_op.push((n.op, n.micros, 1)),
        }
    }
    by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (op, us, count) in by_op {
        println!(
            "  op {op}: {:.1} ms ({:.1}%, {count} nodes)",
            us / 1e3,
            100.0 * us / total
        );
    }
    let mut convs = convs.iter();
    for n in &nodes {
        let what = match n.op {
            "convolution" => match convs.next() {
                Some((macs, what)) => format!(", {what}, {:.1} GFLOPS", 2.0 * macs / n.micros / 1e3),
                None => String::new(),
            },
            _ => String::new(),
        };
        println!(
            "  node {}: {:.1} ms ({:.1}%){what}",
            n.name,
            n.micros / 1e3,
            100.0 * n.micros / total
        );
    }
}

fn main() {
    // `cargo test --benches` passes --test (or nothing with --bench): one quick pass then.
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--test");
    let cases: Vec<String> = args.iter().skip(1).filter(|a| !a.starts_with("--")).cloned().collect();
    if let Some(c) = cases.iter().find(|c| !CASES.contains(&c.as_str())) {
        panic!("unknown case {c}: the cases are {CASES:?}");
    }
    let profile = args.iter().any(|a| a == "--profile");
    // PyTorch first, alone on the CPU (the engine's lavapipe shares the same cores).
    let torch = if quick {
        None
    } else {
        python_reference("tools/bench/torch_pvnet.py", &["--runs", &SLOW_RUNS.to_string()])
    };
    if let Some(t) = &torch {
        println!("pytorch: {t}");
    }
    let mm_wanted = cases.is_empty() || cases.iter().any(|c| c == "mm_pvnet");
    let torch_mm = if quick || !mm_wanted {
        None
    } else {
        python_reference("tools/bench/torch_mm_pvnet.py", &["--runs", &SLOW_RUNS.to_string()])
    };
    if let Some(t) = &torch_mm {
        println!("pytorch: {t}");
    }
    let gpu = Gpu::new().expect("no GPU adapter: the benchmark cannot run");
    println!("adapter: {}", gpu.adapter().name);
    let ceiling = FmaKernel::new(&gpu).quick_gflops(if quick { 1 } else { 5 });
    println!("fma ceiling: {ceiling:.1} GFLOPS");
    let b = Bench {
        gpu,
        quick,
        profile,
        ceiling,
        torch,
        torch_mm,
        cases,
    };
    // clean-pvnet's LINEMOD setting: 9 keypoints, 2 classes (head 2 + 18 channels).
    let pvnet = serde_json::json!({"num_keypoints": 9, "seg_dim": 2});
    bench_model(&b, "pvnet", pvnet, &pvnet_convs(SHAPE[2], SHAPE[3], 2 + 18));
    if b.wants("synthetic") {
        bench_voting_synthetic(&b);
    }
    if b.wants("mm_pvnet") {
        bench_mm_pvnet(&b);
    }
}
