//! Engine benchmarks: FMA ceiling, matmul, attention, ViT encoders, the PointNet++ encoder and
//! SMPL skinning.
//!
//! `cargo bench --bench engine` runs everything (about 5 minutes on lavapipe with 2 cores);
//! `cargo bench --bench engine -- matmul` runs one group. Criterion prints its usual
//! statistics; after each group the bench prints one `name: median X ms` line per config (the
//! median of the samples criterion took, or of the manual runs for configs too slow for a
//! criterion loop) so RESULTS.md can be filled from the output, and
//! `tools/bench/torch_vit.py` prints the same names for PyTorch on the CPU.
//!
//! Wall-clock times: every measured run waits for the GPU (`device.poll`), so a time is what a
//! caller of `CompiledGraph::run` sees. Throughputs are FLOPs per second (criterion shows them
//! as `Gelem/s` = GFLOPS), counting a multiply-add as 2.
//!
//! The filter is criterion's (a regex on `group/config`). Configs are set up only when the
//! filter, read as a substring, selects them (the ViT batch-8 configs, timed outside
//! criterion, use the same test).

use std::collections::HashMap;
use std::time::{Duration, Instant};

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, Criterion, SamplingMode, Throughput};
use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompiledGraph, Gpu, Graph, Weights};
use posefuse::models;

mod support;
use support::{median, time_once, FmaKernel};

/// Criterion's sample count in every group (its minimum).
const SAMPLES: usize = 10;
/// Runs timed by hand for the configs too slow for a criterion loop (ViT batch 8).
const MANUAL_RUNS: usize = 3;

// ---------------------------------------------------------------------------------------------
// Command line: the same arguments criterion parses, read here only for the filter and mode.

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Mode {
    /// `cargo bench`: measure.
    Bench,
    /// `cargo test --benches` or `-- --test`: run each config once.
    Test,
    /// `-- --list`: print the ids.
    List,
}

/// Which configs to set up: criterion's filter read as substrings separated by `|` (criterion
/// itself still applies it as a regex to what is registered).
enum Filter {
    All,
    None,
    Exact(String),
    Substring(String),
}

impl Filter {
    fn new(pattern: Option<String>, exact: bool, ignored: bool) -> Self {
        match pattern {
            _ if ignored => Filter::None,
            None => Filter::All,
            Some(p) if exact => Filter::Exact(p),
            Some(p) => Filter::Substring(p.trim_start_matches('^').trim_end_matches('$').to_string()),
        }
    }

    fn matches(&self, id: &str) -> bool {
        match self {
            Filter::All => true,
            Filter::None => false,
            Filter::Exact(e) => id == e,
            // `a|b` selects either (criterion reads the same pattern as a regex).
            Filter::Substring(s) => s.split('|').any(|part| id.contains(part)),
        }
    }
}

struct Cli {
    filter: Filter,
    mode: Mode,
}

impl Cli {
    fn parse() -> Self {
        // Criterion's options that take a value (the value is not the filter).
        const VALUED: &[&str] = &[
            "-c",
            "--color",
            "--colour",
            "-s",
            "--save-baseline",
            "-b",
            "--baseline",
            "--baseline-lenient",
            "--format",
            "--profile-time",
            "--load-baseline",
            "--sample-size",
            "--warm-up-time",
            "--measurement-time",
            "--nresamples",
            "--noise-threshold",
            "--confidence-level",
            "--significance-level",
            "--plotting-backend",
            "--output-format",
        ];
        let args: Vec<String> = std::env::args().skip(1).collect();
        let mut pattern = None;
        let (mut bench, mut test, mut list, mut exact, mut ignored) = (false, false, false, false, false);
        let mut i = 0;
        while i < args.len() {
            let a = args[i].as_str();
            match a {
                "--bench" => bench = true,
                "--test" => test = true,
                "--list" => list = true,
                "--exact" => exact = true,
                "--ignored" => ignored = true,
                _ if VALUED.contains(&a) => i += 1,
                _ if a.starts_with('-') => {}
                _ if pattern.is_none() => pattern = Some(a.to_string()),
                _ => {}
            }
            i += 1;
        }
        let mode = if list {
            Mode::List
        } else if test || !bench {
            Mode::Test
        } else {
            Mode::Bench
        };
        Self {
            filter: Filter::new(pattern, exact, ignored),
            mode,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Timing helpers.

/// Registers one criterion benchmark of `f` and returns the per-iteration seconds of every
/// routine call criterion made (warm-up calls first, then one per sample).
fn bench_recorded(group: &mut BenchmarkGroup<'_, WallTime>, id: &str, mut f: impl FnMut()) -> Vec<f64> {
    let mut record = Vec::new();
    group.bench_function(id, |b| {
        b.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                f();
            }
            let e = t.elapsed();
            record.push(e.as_secs_f64() / iters.max(1) as f64);
            e
        })
    });
    record
}

/// Median seconds of criterion's samples: the last `SAMPLES` routine calls (earlier calls are
/// warm-up). In test mode criterion calls once and that call is used.
fn sample_median(record: &[f64]) -> f64 {
    median(&record[record.len().saturating_sub(SAMPLES)..])
}

fn ms(seconds: f64) -> f64 {
    seconds * 1e3
}

fn configure(group: &mut BenchmarkGroup<'_, WallTime>, measurement: Duration) {
    group
        .sample_size(SAMPLES)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(measurement);
}

/// Measurement time for a config whose one run took `run_s`: at least `floor`, and no more
/// than the 10 single-iteration samples need (criterion then warns it cannot fit 10 samples
/// and runs exactly 10 iterations, which is what we want for slow configs).
fn measurement_for(run_s: f64, floor: Duration) -> Duration {
    floor.max(Duration::from_secs_f64(run_s * SAMPLES as f64 * 0.9))
}

fn bench_fma(c: &mut Criterion, cli: &Cli, gpu: &Gpu) -> Option<f64> {
    let id = "fma_ceiling/vec4x8";
    if !cli.filter.matches(id) {
        return None;
    }
    let mut k = FmaKernel::new(gpu);
    k.calibrate();
    let mut group = c.benchmark_group("fma_ceiling");
    configure(&mut group, Duration::from_secs(2));
    group.throughput(Throughput::Elements(k.flops() as u64));
    let record = bench_recorded(&mut group, "vec4x8", || k.dispatch());
    group.finish();
    k.check_sums();
    let t = sample_median(&record);
    let gflops = k.flops() / t / 1e9;
    println!(
        "fma ceiling: {gflops:.1} GFLOPS ({} workgroups x 64 invocations x {} iterations x 4 rounds x 8 vec4 FMAs)",
        k.groups, k.iterations
    );
    println!("{id}: median {:.3} ms", ms(t));
    Some(gflops)
}

// ---------------------------------------------------------------------------------------------
// Matmul: (n, n) input x (n, n) weight.

fn bench_matmul(c: &mut Criterion, cli: &Cli, gpu: &Gpu, ceiling: Option<f64>) {
    let sizes = [512usize, 1024, 2048];
    let selected: Vec<usize> = sizes
        .into_iter()
        .filter(|n| cli.filter.matches(&format!("matmul/{n}")))
        .collect();
    if selected.is_empty() {
        return;
    }
    let ceiling = ceiling.unwrap_or_else(|| {
        let g = FmaKernel::new(gpu).quick_gflops(if cli.mode == Mode::Bench { 5 } else { 1 });
        println!("fma ceiling (quick, for the ratios below): {g:.1} GFLOPS");
        g
    });
    let mut group = c.benchmark_group("matmul");
    let mut summary = Vec::new();
    for n in selected {
        let mut g = Graph::new();
        let a = g.input("a", &[n, n]).unwrap();
        let b = g.weight("b", &[n, n], seeded_tensor("b", &[n, n], 7)).unwrap();
        let y = g.matmul(a, b).unwrap();
        g.output("y", y).unwrap();
        let mut cg = CompiledGraph::compile(gpu, &g).unwrap();
        drop(g);
        cg.set_input("a", &seeded_tensor("a", &[n, n], 7)).unwrap();
        let first = time_once(&mut || cg.run().unwrap());
        let flops = 2.0 * (n as f64).powi(3);
        configure(&mut group, measurement_for(first, Duration::from_secs(2)));
        group.throughput(Throughput::Elements(flops as u64));
        let record = bench_recorded(&mut group, &n.to_string(), || cg.run().unwrap());
        let t = sample_median(&record);
        let gflops = flops / t / 1e9;
        summary.push(format!("matmul/{n}: median {:.3} ms", ms(t)));
        summary.push(format!(
            "matmul {n}: {gflops:.1} GFLOPS = {:.1}% of fma ceiling",
            100.0 * gflops / ceiling
        ));
    }
    group.finish();
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------
// Attention: softmax(q k^T / sqrt(d)) v on (B, H, N, d).

struct AttentionCase {
    name: &'static str,
    heads: usize,
    nq: usize,
    nk: usize,
    d: usize,
}

const ATTENTION: &[AttentionCase] = &[
    AttentionCase {
        name: "self_b1_h8_n192_d64",
        heads: 8,
        nq: 192,
        nk: 192,
        d: 64,
    },
    AttentionCase {
        name: "self_b1_h8_n192_d160",
        heads: 8,
        nq: 192,
        nk: 192,
        d: 160,
    },
    AttentionCase {
        name: "cross_b1_h8_nq192_nk1_d64",
        heads: 8,
        nq: 192,
        nk: 1,
        d: 64,
    },
];

fn bench_attention(c: &mut Criterion, cli: &Cli, gpu: &Gpu) {
    let selected: Vec<&AttentionCase> = ATTENTION
        .iter()
        .filter(|a| cli.filter.matches(&format!("attention/{}", a.name)))
        .collect();
    if selected.is_empty() {
        return;
    }
    let mut group = c.benchmark_group("attention");
    let mut summary = Vec::new();
    for case in selected {
        let (qs, ks) = ([1, case.heads, case.nq, case.d], [1, case.heads, case.nk, case.d]);
        let mut g = Graph::new();
        let q = g.input("q", &qs).unwrap();
        let k = g.input("k", &ks).unwrap();
        let v = g.input("v", &ks).unwrap();
        let y = g.scaled_dot_product_attention(q, k, v, None, None).unwrap();
        g.output("y", y).unwrap();
        let mut cg = CompiledGraph::compile(gpu, &g).unwrap();
        cg.set_input("q", &seeded_tensor("q", &qs, 7)).unwrap();
        cg.set_input("k", &seeded_tensor("k", &ks, 7)).unwrap();
        cg.set_input("v", &seeded_tensor("v", &ks, 7)).unwrap();
        let first = time_once(&mut || cg.run().unwrap());
        // q k^T and p v: 2 multiply-adds per (query, key, channel).
        let flops = 4.0 * (case.heads * case.nq * case.nk * case.d) as f64;
        configure(&mut group, measurement_for(first, Duration::from_secs(1)));
        group.throughput(Throughput::Elements(flops as u64));
        let record = bench_recorded(&mut group, case.name, || cg.run().unwrap());
        let t = sample_median(&record);
        summary.push(format!(
            "attention/{}: median {:.3} ms ({:.2} GFLOPS)",
            case.name,
            ms(t),
            flops / t / 1e9
        ));
    }
    group.finish();
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------
// ViT encoders (timm VisionTransformer.forward_features) at 256x192, seeded weights.

const VIT_IMG: [usize; 2] = [256, 192];
const VIT_PATCH: usize = 16;

struct VitCase {
    id: String,
    size: &'static str,
    batch: usize,
}

/// One ViT config compiled on a fresh device, with its cold-start breakdown.
struct VitRun {
    c: CompiledGraph,
    image: Vec<f32>,
    cold: [f64; 3],
    flops: f64,
}

impl VitRun {
    /// Full run as an application sees it: upload, run, download.
    fn run(&mut self) {
        self.c.set_input("image", &self.image).unwrap();
        self.c.run().unwrap();
        std::hint::black_box(self.c.read_output("tokens").unwrap());
    }

    fn cold_line(&self, id: &str) -> String {
        let [build, compile, first] = self.cold;
        format!(
            "{id} cold start: {:.0} ms (graph build {:.0} ms, compile {:.0} ms, first run {:.0} ms)",
            ms(build + compile + first),
            ms(build),
            ms(compile),
            ms(first)
        )
    }
}

/// Model FLOPs of `forward_features` for one image (multiply-add = 2).
fn vit_flops(cfg: &models::vit::Config) -> f64 {
    let (gh, gw) = cfg.grid();
    let patches = (gh * gw) as f64;
    let t = cfg.tokens() as f64;
    let d = cfg.embed_dim as f64;
    let hidden = d * cfg.mlp_ratio as f64;
    let patch_embed = 2.0 * patches * (3 * cfg.patch_size * cfg.patch_size) as f64 * d;
    // qkv (3 D^2), proj (D^2), fc1 and fc2 (D * hidden each) per token; q k^T and p v.
    let block = 2.0 * t * (4.0 * d * d + 2.0 * d * hidden) + 4.0 * t * t * d;
    patch_embed + cfg.depth as f64 * block
}

fn vit_prepare(case: &VitCase) -> VitRun {
    let cfg = models::vit::Config::preset(case.size, VIT_IMG, VIT_PATCH).unwrap();
    let config = serde_json::json!({
        "img_size": cfg.img_size,
        "patch_size": cfg.patch_size,
        "embed_dim": cfg.embed_dim,
        "depth": cfg.depth,
        "num_heads": cfg.num_heads,
        "mlp_ratio": cfg.mlp_ratio,
        "qkv_bias": cfg.qkv_bias,
        "class_token": cfg.class_token,
    });
    let shape = vec![case.batch, 3, VIT_IMG[0], VIT_IMG[1]];
    let inputs = HashMap::from([("image".to_string(), shape.clone())]);
    let specs = models::expected_weights("vit", &config, &inputs, None).unwrap();
    let weights = Weights::seeded(&specs, 7).unwrap();
    let image = seeded_tensor("image", &shape, 7);
    // A fresh device per config: its pipeline cache is empty, as in a new process.
    let gpu = Gpu::new().expect("no GPU adapter");

    let t0 = Instant::now();
    let graph = models::build("vit", &config, &weights, &inputs).unwrap();
    let t1 = Instant::now();
    let c = CompiledGraph::compile(&gpu, &graph).unwrap();
    let t2 = Instant::now();
    drop((graph, weights));
    let mut run = VitRun {
        c,
        image,
        cold: [0.0; 3],
        flops: vit_flops(&cfg) * case.batch as f64,
    };
    let t3 = Instant::now();
    run.run();
    let first = t3.elapsed().as_secs_f64();
    run.cold = [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), first];
    println!("{} plan: {}", case.id, run.c.report());
    run
}

fn bench_vit(c: &mut Criterion, cli: &Cli) {
    let cases: Vec<VitCase> = [("s16", "small"), ("b16", "base")]
        .into_iter()
        .flat_map(|(tag, size)| {
            [1usize, 8].into_iter().map(move |batch| VitCase {
                id: format!("vit/{tag}_b{batch}"),
                size,
                batch,
            })
        })
        .filter(|case| cli.filter.matches(&case.id))
        .collect();
    if cases.is_empty() {
        return;
    }
    let mut summary = Vec::new();
    let mut group = c.benchmark_group("vit");
    for case in cases.iter().filter(|c| c.batch == 1) {
        let mut run = vit_prepare(case);
        configure(&mut group, measurement_for(run.cold[2], Duration::from_secs(1)));
        group.warm_up_time(Duration::from_millis(1));
        group.throughput(Throughput::Elements(run.flops as u64));
        let name = case.id.trim_start_matches("vit/");
        let record = bench_recorded(&mut group, name, || run.run());
        let t = sample_median(&record);
        summary.push(format!(
            "{}: median {:.1} ms ({:.2} GFLOPS)",
            case.id,
            ms(t),
            run.flops / t / 1e9
        ));
        summary.push(run.cold_line(&case.id));
    }
    group.finish();
    // Batch 8 takes tens of seconds per run: a criterion loop (10 samples at least) would not
    // fit the time budget, so these are a few runs timed by hand.
    for case in cases.iter().filter(|c| c.batch != 1) {
        if cli.mode == Mode::Test {
            println!("{}: skipped in test mode (timed outside criterion)", case.id);
            continue;
        }
        let mut run = vit_prepare(case);
        let times: Vec<f64> = (0..MANUAL_RUNS).map(|_| time_once(&mut || run.run())).collect();
        let t = median(&times);
        let list: Vec<String> = times.iter().map(|&s| format!("{:.0}", ms(s))).collect();
        summary.push(format!(
            "{}: median {:.1} ms ({:.2} GFLOPS; {MANUAL_RUNS} manual runs: {} ms)",
            case.id,
            ms(t),
            run.flops / t / 1e9,
            list.join(", ")
        ));
        summary.push(run.cold_line(&case.id));
    }
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------
// PointNet++ encoder and SMPL forward: whole models as an application runs them.

/// A compiled model with its inputs: one run uploads every input, runs, downloads `read`.
struct ModelRun {
    c: CompiledGraph,
    inputs: Vec<(String, Vec<f32>)>,
    read: &'static str,
    flops: f64,
}

impl ModelRun {
    fn run(&mut self) {
        for (n, d) in &self.inputs {
            self.c.set_input(n, d).unwrap();
        }
        self.c.run().unwrap();
        std::hint::black_box(self.c.read_output(self.read).unwrap());
    }
}

struct PointCase {
    id: &'static str,
    batch: usize,
    points: usize,
}

const POINT_CASES: &[PointCase] = &[
    PointCase {
        id: "pointnet2/ssg_b1_n512",
        batch: 1,
        points: 512,
    },
    PointCase {
        id: "pointnet2/ssg_b32_n512",
        batch: 32,
        points: 512,
    },
    PointCase {
        id: "pointnet2/ssg_b1_n16384",
        batch: 1,
        points: 16384,
    },
];

/// Shared-MLP FLOPs of an SSG encoder (multiply-add = 2; sampling and grouping not counted).
fn pointnet2_flops(cfg: &models::pointnet2::Config, batch: usize, points: usize) -> f64 {
    use models::pointnet2::Level;
    let mut c = cfg.in_channels;
    let mut n = points;
    let mut total = 0.0;
    for level in &cfg.sa {
        let (rows, mlp, next_n) = match level {
            Level::SingleScale {
                npoint, nsample, mlp, ..
            } => (npoint * nsample, mlp.clone(), *npoint),
            Level::GroupAll { mlp } => (n, mlp.clone(), 1),
            Level::MultiScale { .. } => unreachable!("the benchmark encoder is single-scale"),
        };
        let mut cin = c + 3;
        for &w in &mlp {
            total += 2.0 * (batch * rows) as f64 * (cin * w) as f64;
            cin = w;
        }
        c = *mlp.last().unwrap();
        n = next_n;
    }
    total
}

fn pointnet2_prepare(gpu: &Gpu, case: &PointCase) -> ModelRun {
    let cfg = models::pointnet2::Config::lifnet();
    let config = serde_json::json!({"sa": [
        {"npoint": 512, "radius": 0.2, "nsample": 32, "mlp": [64, 64, 128]},
        {"npoint": 128, "radius": 0.4, "nsample": 64, "mlp": [128, 128, 256]},
        {"group_all": true, "mlp": [256, 512, 1024]}]});
    let shape = vec![case.batch, case.points, 3];
    let inputs = HashMap::from([("points".to_string(), shape.clone())]);
    let specs = models::expected_weights("pointnet2", &config, &inputs, None).unwrap();
    let weights = Weights::seeded(&specs, 11).unwrap();
    // Points of a person-sized cloud (about ±0.5 m), as the preprocessing produces.
    let points: Vec<f32> = seeded_tensor("points", &[1, shape.iter().product()], 11)
        .iter()
        .map(|x| x * 5.0)
        .collect();
    let graph = models::build("pointnet2", &config, &weights, &inputs).unwrap();
    let c = CompiledGraph::compile(gpu, &graph).unwrap();
    println!("{} plan: {}", case.id, c.report());
    ModelRun {
        c,
        inputs: vec![("points".into(), points)],
        read: "global_feature",
        flops: pointnet2_flops(&cfg, case.batch, case.points),
    }
}

const SMPL_BATCHES: &[usize] = &[1, 64, 1024];

/// SMPL forward FLOPs (blend shapes, joint regression, skinning; multiply-add = 2).
fn smpl_flops(batch: usize) -> f64 {
    let (v, j, nb) = (6890.0, 24.0, 10.0);
    let per = 2.0 * v * 3.0 * nb + 2.0 * v * 3.0 * 207.0 + 2.0 * j * v * 3.0 + 2.0 * v * (j * 12.0 + 9.0);
    per * batch as f64
}

fn smpl_prepare(gpu: &Gpu, batch: usize) -> ModelRun {
    let model = models::smpl::synthetic_model(6890, 3, 10, 0).unwrap();
    let inputs = HashMap::from([
        ("betas".to_string(), vec![batch, 10]),
        ("global_orient".to_string(), vec![batch, 3]),
        ("body_pose".to_string(), vec![batch, 69]),
        ("transl".to_string(), vec![batch, 3]),
    ]);
    let graph = models::build("smpl", &serde_json::json!({}), &model, &inputs).unwrap();
    let c = CompiledGraph::compile(gpu, &graph).unwrap();
    let data = |key: &str, n: usize, scale: f32| -> (String, Vec<f32>) {
        let v = seeded_tensor(key, &[1, batch * n], 3)
            .iter()
            .map(|x| x * scale)
            .collect();
        (key.to_string(), v)
    };
    println!("smpl/b{batch} plan: {}", c.report());
    ModelRun {
        c,
        inputs: vec![
            data("betas", 10, 1.0),
            data("global_orient", 3, 0.6),
            data("body_pose", 69, 0.6),
            data("transl", 3, 1.0),
        ],
        read: "vertices",
        flops: smpl_flops(batch),
    }
}

fn bench_models(c: &mut Criterion, cli: &Cli, gpu: &Gpu, ceiling: Option<f64>) {
    let mut prepared: Vec<(String, ModelRun)> = Vec::new();
    for case in POINT_CASES.iter().filter(|p| cli.filter.matches(p.id)) {
        prepared.push((case.id.to_string(), pointnet2_prepare(gpu, case)));
    }
    for &b in SMPL_BATCHES {
        let id = format!("smpl/b{b}");
        if cli.filter.matches(&id) {
            prepared.push((id, smpl_prepare(gpu, b)));
        }
    }
    let mut summary = Vec::new();
    for (id, mut run) in prepared {
        let (group_name, name) = id.split_once('/').unwrap();
        let first = time_once(&mut || run.run());
        let mut group = c.benchmark_group(group_name);
        configure(&mut group, measurement_for(first, Duration::from_secs(1)));
        group.throughput(Throughput::Elements(run.flops as u64));
        let record = bench_recorded(&mut group, name, || run.run());
        group.finish();
        let t = sample_median(&record);
        let gflops = run.flops / t / 1e9;
        let share = ceiling.map_or(String::new(), |c| {
            format!(", {:.1}% of the FMA ceiling", 100.0 * gflops / c)
        });
        summary.push(format!("{id}: median {:.2} ms ({gflops:.2} GFLOPS{share})", ms(t)));
    }
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------
// LIF-Net end to end (ViTPose + PointNet++ + fusion + HMR2 head), fusion modality.

const LIFNET_SIZES: &[(&str, &str)] = &[("s16", "small"), ("b16", "base"), ("h16", "huge")];
const LIFNET_BATCHES: &[usize] = &[1, 8];

fn lifnet_prepare(gpu: &Gpu, size: &str, batch: usize) -> ModelRun {
    let config = serde_json::json!({"vit": size});
    let inputs = HashMap::from([
        ("image".to_string(), vec![batch, 3, 256, 192]),
        ("points".to_string(), vec![batch, 512, 3]),
    ]);
    let specs = models::expected_weights("lifnet", &config, &inputs, None).unwrap();
    let weights = Weights::seeded(&specs, 5).unwrap();
    let graph = models::build("lifnet", &config, &weights, &inputs).unwrap();
    drop(weights);
    // Timestamps on, for the per-stage breakdown printed after the timing.
    let options = posefuse::engine::CompileOptions {
        profile: true,
        ..Default::default()
    };
    let c = CompiledGraph::compile_with(gpu, &graph, options).unwrap();
    drop(graph);
    let cfg = models::lifnet::Config::from_json(&config).unwrap();
    let flops = (vit_flops(&cfg.hmr2.vit) + pointnet2_flops(&cfg.pointnet2, 1, 512)) * batch as f64;
    println!("lifnet/{size} b{batch} plan: {}", c.report());
    ModelRun {
        c,
        inputs: vec![
            ("image".into(), seeded_tensor("image", &[batch, 3, 256, 192], 5)),
            (
                "points".into(),
                seeded_tensor("points", &[1, batch * 512 * 3], 5)
                    .iter()
                    .map(|x| x * 5.0)
                    .collect(),
            ),
        ],
        read: "pred_pose_6d",
        flops,
    }
}

/// The median wall time of a model run as one summary line (GFLOPS, share of the FMA ceiling):
/// criterion's samples for runs under 5 s, MANUAL_RUNS timed by hand above (one run with
/// `--test`). `id` is `group/config`.
fn time_model(c: &mut Criterion, cli: &Cli, id: &str, run: &mut ModelRun, ceiling: Option<f64>) -> String {
    let first = time_once(&mut || run.run());
    let t = if first < 5.0 {
        let (group_name, tag) = id.split_once('/').unwrap_or((id, id));
        let mut group = c.benchmark_group(group_name);
        configure(&mut group, measurement_for(first, Duration::from_secs(1)));
        group.throughput(Throughput::Elements(run.flops as u64));
        let record = bench_recorded(&mut group, tag, || run.run());
        group.finish();
        sample_median(&record)
    } else if cli.mode == Mode::Test {
        first
    } else {
        median(
            &(0..MANUAL_RUNS)
                .map(|_| time_once(&mut || run.run()))
                .collect::<Vec<_>>(),
        )
    };
    let gflops = run.flops / t / 1e9;
    let share = ceiling.map_or(String::new(), |c| {
        format!(", {:.1}% of the FMA ceiling", 100.0 * gflops / c)
    });
    format!("{id}: median {:.1} ms ({gflops:.2} GFLOPS{share})", ms(t))
}

fn bench_lifnet(c: &mut Criterion, cli: &Cli, gpu: &Gpu, ceiling: Option<f64>) {
    let mut summary = Vec::new();
    for &(tag, size) in LIFNET_SIZES {
        for &batch in LIFNET_BATCHES {
            let id = format!("lifnet/{tag}_b{batch}");
            if !cli.filter.matches(&id) {
                continue;
            }
            let mut run = lifnet_prepare(gpu, size, batch);
            summary.push(time_model(c, cli, &id, &mut run, ceiling));
            // GPU time per stage (first scope component) of the last run.
            let timings = run.c.timings();
            if let Err(e) = &timings {
                summary.push(format!("{id}: no per-stage times ({e})"));
            }
            if let Ok(Some(timings)) = timings {
                let parts: Vec<String> = posefuse::engine::stage_times(&timings)
                    .iter()
                    .map(|(s, us, _)| format!("{s} {:.1} ms", us / 1e3))
                    .collect();
                summary.push(format!("{id} GPU time by stage: {}", parts.join(", ")));
            }
        }
    }
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------
// Convolutions: one VoxelPoseNet layer, VoxelPoseNet-SE (network only) and resnet18.

/// (id, model, config, input shape).
const CONV_CASES: &[(&str, &str, &str, &[usize])] = &[
    (
        "voxelposenet/s32_b1",
        "voxelposenet-net",
        r#"{"grid_size": 32}"#,
        &[1, 19, 32, 32, 32],
    ),
    (
        "voxelposenet/s64_b1",
        "voxelposenet-net",
        r#"{"grid_size": 64}"#,
        &[1, 19, 64, 64, 64],
    ),
    (
        "voxelposenet/s64_b2",
        "voxelposenet-net",
        r#"{"grid_size": 64}"#,
        &[2, 19, 64, 64, 64],
    ),
    ("resnet18/224_b1", "resnet18", "{}", &[1, 3, 224, 224]),
    ("resnet18/224_b8", "resnet18", "{}", &[8, 3, 224, 224]),
];

/// Multiply-adds × 2 of a 3-D convolution (cin → cout, k³, output side n) or a k³ stride-2
/// transposed one (k³ / 8 taps per output).
fn conv3d_flops(cin: usize, cout: usize, taps: usize, n: usize) -> f64 {
    2.0 * (cin * cout * taps) as f64 * (n * n * n) as f64
}

/// VoxelPoseNet-SE's convolution FLOPs at grid S (K = 18, widths 64/128/256).
fn voxelposenet_flops(s: usize) -> f64 {
    let k = 18;
    let (c1, c2, c3) = (64, 128, 256);
    let enc = |cin: usize, c: usize, n: usize| conv3d_flops(cin, c, 27, n) + conv3d_flops(cin + c, c, 27, n);
    enc(1 + k, c1, s)
        + enc(c1, c2, s / 2)
        + enc(c2, c3, s / 4)
        + conv3d_flops(c3, c3, 8, s / 4)
        + conv3d_flops(c3 + c2, c2, 27, s / 4)
        + conv3d_flops(c2, c2, 8, s / 2)
        + conv3d_flops(c2 + c1, c1, 27, s / 2)
        + conv3d_flops(c1, c1, 8, s)
        + conv3d_flops(c1, k, 1, s)
        + conv3d_flops(c3, k, 1, s / 8)
        + conv3d_flops(k, k, 8, s)
        + conv3d_flops(c2, k, 1, s / 4)
        + conv3d_flops(k, k, 8, s)
}

/// The convolution layers of VoxelPoseNet-SE (Table 1 + the side outputs): graph node name
/// and FLOPs per volume at grid S.
fn voxelposenet_layers(s: usize) -> Vec<(&'static str, f64)> {
    let k = 18;
    vec![
        ("enc1.conv1.convolution", conv3d_flops(1 + k, 64, 27, s)),
        ("enc1.conv2.convolution", conv3d_flops(1 + k + 64, 64, 27, s)),
        ("enc2.conv1.convolution", conv3d_flops(64, 128, 27, s / 2)),
        ("enc2.conv2.convolution", conv3d_flops(192, 128, 27, s / 2)),
        ("enc3.conv1.convolution", conv3d_flops(128, 256, 27, s / 4)),
        ("enc3.conv2.convolution", conv3d_flops(384, 256, 27, s / 4)),
        ("dec1.up1.conv_transpose", conv3d_flops(256, 256, 8, s / 4)),
        ("dec1.conv4.convolution", conv3d_flops(384, 128, 27, s / 4)),
        ("dec2.up2.conv_transpose", conv3d_flops(128, 128, 8, s / 2)),
        ("dec2.conv5.convolution", conv3d_flops(192, 64, 27, s / 2)),
        ("final.up_fin.conv_transpose", conv3d_flops(64, 64, 8, s)),
        ("final.conv_fin.convolution", conv3d_flops(64, k, 1, s)),
        ("side1.up.conv_transpose", conv3d_flops(k, k, 8, s)),
        ("side2.up.conv_transpose", conv3d_flops(k, k, 8, s)),
    ]
}

/// resnet18's FLOPs (2 × 1.814 G multiply-adds at 224 × 224, scaled by the pixel count).
fn resnet18_flops(h: usize, w: usize) -> f64 {
    2.0 * 1.814e9 * (h * w) as f64 / (224.0 * 224.0)
}

fn bench_convolutions(c: &mut Criterion, cli: &Cli, gpu: &Gpu, ceiling: Option<f64>) {
    let mut summary = Vec::new();
    for &(id, model, config, shape) in CONV_CASES {
        if !cli.filter.matches(id) {
            continue;
        }
        let config: serde_json::Value = serde_json::from_str(config).unwrap();
        let name = if model == "resnet18" { "image" } else { "volume" };
        let inputs = HashMap::from([(name.to_string(), shape.to_vec())]);
        let specs = models::expected_weights(model, &config, &inputs, None).unwrap();
        let weights = Weights::seeded(&specs, 5).unwrap();
        let graph = models::build(model, &config, &weights, &inputs).unwrap();
        drop(weights);
        let options = posefuse::engine::CompileOptions {
            profile: true,
            ..Default::default()
        };
        let compiled = CompiledGraph::compile_with(gpu, &graph, options).unwrap();
        drop(graph);
        let flops = if model == "resnet18" {
            resnet18_flops(shape[2], shape[3]) * shape[0] as f64
        } else {
            voxelposenet_flops(shape[2]) * shape[0] as f64
        };
        let data = seeded_tensor(name, shape, 5).iter().map(|v| v.abs()).collect();
        let mut run = ModelRun {
            c: compiled,
            inputs: vec![(name.to_string(), data)],
            read: if model == "resnet18" { "logits" } else { "scoremaps" },
            flops,
        };
        summary.push(time_model(c, cli, id, &mut run, ceiling));
        summary.push(format!("{id} memory: {}", run.c.report()));
        if let Ok(Some(timings)) = run.c.timings() {
            if model == "voxelposenet-net" {
                let mut layers = Vec::new();
                for (name, per_volume) in voxelposenet_layers(shape[2]) {
                    let us: f64 = timings.iter().filter(|n| n.name == name).map(|n| n.micros).sum();
                    let gflops = per_volume * shape[0] as f64 / (us * 1e-6) / 1e9;
                    layers.push(format!("{name} {:.1} ms {gflops:.1} GFLOPS", us / 1e3));
                }
                summary.push(format!("{id} layers: {}", layers.join("; ")));
            }
            let mut by_op: Vec<(&str, f64)> = Vec::new();
            for n in &timings {
                match by_op.iter_mut().find(|(op, _)| *op == n.op) {
                    Some(e) => e.1 += n.micros,
                    None => by_op.push((n.op, n.micros)),
                }
            }
            by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
            let parts: Vec<String> = by_op
                .iter()
                .take(5)
                .map(|(op, us)| format!("{op} {:.1} ms", us / 1e3))
                .collect();
            summary.push(format!("{id} GPU time by op: {}", parts.join(", ")));
        }
    }
    for line in summary {
        println!("{line}");
    }
}

// ---------------------------------------------------------------------------------------------

fn all_ids() -> Vec<String> {
    let mut ids = vec!["fma_ceiling/vec4x8".to_string()];
    ids.extend([512, 1024, 2048].map(|n| format!("matmul/{n}")));
    ids.extend(ATTENTION.iter().map(|a| format!("attention/{}", a.name)));
    ids.extend(["s16_b1", "b16_b1", "s16_b8", "b16_b8"].map(|s| format!("vit/{s}")));
    ids.extend(POINT_CASES.iter().map(|p| p.id.to_string()));
    ids.extend(SMPL_BATCHES.iter().map(|b| format!("smpl/b{b}")));
    for (tag, _) in LIFNET_SIZES {
        ids.extend(LIFNET_BATCHES.iter().map(|b| format!("lifnet/{tag}_b{b}")));
    }
    ids.extend(CONV_CASES.iter().map(|c| c.0.to_string()));
    ids
}

fn main() {
    let cli = Cli::parse();
    if cli.mode == Mode::List {
        for id in all_ids().iter().filter(|id| cli.filter.matches(id)) {
            println!("{id}: benchmark");
        }
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    let wants = |prefix: &str| {
        all_ids()
            .iter()
            .any(|id| id.starts_with(prefix) && cli.filter.matches(id))
    };
    if wants("fma_ceiling")
        || wants("matmul")
        || wants("attention")
        || wants("pointnet2")
        || wants("smpl")
        || wants("lifnet")
        || wants("voxelposenet")
        || wants("resnet18")
    {
        let gpu = Gpu::new().expect("no GPU adapter");
        let a = gpu.adapter();
        println!(
            "adapter: {} ({}, {}), driver {}",
            a.name, a.backend, a.device_type, a.driver
        );
        let ceiling = bench_fma(&mut c, &cli, &gpu);
        bench_matmul(&mut c, &cli, &gpu, ceiling);
        bench_attention(&mut c, &cli, &gpu);
        bench_models(&mut c, &cli, &gpu, ceiling);
        bench_lifnet(&mut c, &cli, &gpu, ceiling);
        bench_convolutions(&mut c, &cli, &gpu, ceiling);
    }
    bench_vit(&mut c, &cli);
    c.final_summary();
}
