//! `posefuse run`: a registered model on tensors, safetensors in and out (and the one
//! pipeline, `voxelposenet`, on its tensors).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use posefuse::engine::{CompiledGraph, DType, Gpu, MemoryBudget, Weights};
use posefuse::mesh::MeshFormat;
use posefuse::models;
use posefuse::output::OutputSet;
use serde_json::{json, Value};

use super::args::{self, ModelName, ProfileArgs, ReportArgs};
use super::error::{CliError, Result};
use super::io::{self, HostTensor, Inputs};
use super::report::{self, Profile, Timings};

const CMD: &str = "run";

/// `posefuse run MODEL`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The model (the registry's; the README's runner table lists configs, inputs, outputs).
    #[arg(value_enum)]
    model: ModelName,
    /// JSON config of the model.
    #[arg(long, value_name = "PATH")]
    config: PathBuf,
    /// Weights (.safetensors); repeat to merge several files (none for models without
    /// parameters, such as ransac-voting).
    #[arg(long, value_name = "PATH")]
    weights: Vec<PathBuf>,
    /// A converted SMPL model file (tools/convert_smpl.py): hmr2 and lifnet then also output
    /// the skinned body and 2-D keypoints (the same as adding it with --weights).
    #[arg(long, value_name = "PATH")]
    smpl: Option<PathBuf>,
    /// Input tensors (.safetensors) named as the model expects.
    #[arg(long, value_name = "PATH")]
    input: PathBuf,
    /// Where to write the output tensors (.safetensors).
    #[arg(long, value_name = "PATH", value_parser = args::output_file)]
    output: PathBuf,
    /// Also write the skinned mesh (.obj or .ply) with the model file's faces (smpl, and hmr2
    /// or lifnet with --smpl); with a batch above 1, one file per element (`name_0.obj`, ...).
    #[arg(long, value_name = "PATH", value_parser = args::mesh_file)]
    mesh: Option<PathBuf>,
    #[command(flatten)]
    profile: ProfileArgs,
    /// After one warm-up, time N runs (upload + compute + download): median, minimum and
    /// the memory report.
    #[arg(long, alias = "bench", value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    runs: Option<u32>,
    #[command(flatten)]
    report: ReportArgs,
}

/// What a run of a graph model reports.
struct Ran {
    gpu: Gpu,
    outputs: Vec<HostTensor>,
    meshes: Vec<PathBuf>,
    cold_ms: f64,
    profile: Option<Profile>,
    bench: Option<Timings>,
    /// The memory report as JSON and as a line.
    memory: Value,
    memory_text: String,
}

/// Runs the command.
pub fn run(a: RunArgs) -> Result<()> {
    let entry = a.model.0;
    let pipeline = entry.runs == models::Runs::Pipeline;
    if pipeline {
        for (given, flag) in [
            (a.runs.is_some(), "--runs"),
            (a.profile.enabled(), "--profile/--trace"),
            (a.mesh.is_some(), "--mesh"),
            (a.smpl.is_some(), "--smpl"),
        ] {
            if given {
                return Err(CliError::usage(
                    CMD,
                    flag,
                    format!(
                        "{} is a pipeline, not one graph: it takes --config, --weights, --input and --output",
                        entry.name
                    ),
                ));
            }
        }
    }
    // Every file read, then every file written: checked before anything is read.
    let mut inputs = Inputs::new();
    inputs.add("--config", &a.config).add("--input", &a.input);
    for w in &a.weights {
        inputs.add("--weights", w);
    }
    inputs.add_opt("--smpl", a.smpl.as_deref());
    let mut files = inputs.check()?;
    io::plan_outputs(
        &mut files,
        &[Some(&a.output), a.mesh.as_deref(), a.profile.trace.as_deref()],
    )?;
    let mut weights = a.weights.clone();
    weights.extend(a.smpl.clone());
    if pipeline {
        return match entry.name {
            "pnp" => run_pnp(&a, files),
            "voxelposenet" => run_voxelposenet(&a, &weights, files),
            "mm-pvnet" => run_mm_pvnet(&a, &weights, files),
            other => Err(CliError::Internal {
                what: format!("no driver for the pipeline {other}"),
            }),
        };
    }
    let ran = run_graph(&a, &weights, files)?;
    if a.report.json() {
        let mut r = report::record("run");
        r["model"] = entry.name.into();
        r["adapter"] = report::adapter_json(&ran.gpu);
        r["output"] = a.output.display().to_string().into();
        r["outputs"] = outputs_json(&ran.outputs);
        r["meshes"] = ran
            .meshes
            .iter()
            .map(|m| m.display().to_string())
            .collect::<Vec<_>>()
            .into();
        r["cold_start_ms"] = ran.cold_ms.into();
        a.profile.add_to(&mut r, ran.profile.as_ref());
        r["bench"] = ran.bench.as_ref().map(Timings::to_json).into();
        r["memory"] = ran.memory;
        return io::print_json(&r);
    }
    let mut s = format!("{}\n", report::adapter_line(&ran.gpu));
    for (name, shape, _, _) in &ran.outputs {
        s += &format!("output {name}: {shape:?}\n");
    }
    for m in &ran.meshes {
        s += &format!("mesh: {}\n", m.display());
    }
    s += &format!(
        "cold start (load, build, compile incl. pipelines, first run): {:.1} ms\n",
        ran.cold_ms
    );
    s += &a.profile.text(ran.profile.as_ref());
    if let Some(b) = &ran.bench {
        s += &format!(
            "bench: {} runs, median {:.2} ms, min {:.2} ms (upload + compute + download)\n",
            b.0.len(),
            b.median(),
            b.min()
        );
        s += &format!("memory: {}\n", ran.memory_text);
    }
    io::print(&s)
}

/// `[{"name", "shape", "dtype"}]` of the tensors written.
fn outputs_json(tensors: &[HostTensor]) -> Value {
    let dtype = |d: &DType| match d {
        DType::F32 => "f32",
        DType::I32 => "i32",
    };
    tensors
        .iter()
        .map(|(n, s, d, _)| json!({"name": n, "shape": s, "dtype": dtype(d)}))
        .collect::<Vec<_>>()
        .into()
}

/// Build, compile, run; the outputs (and meshes, trace) replace their files together.
fn run_graph(a: &RunArgs, weight_files: &[PathBuf], mut files: OutputSet) -> Result<Ran> {
    let entry = a.model.0;
    let t_cold = Instant::now();
    let config = io::read_json(&a.config)?;
    let input = io::open_tensors("--input", &a.input)?;
    let shapes: HashMap<String, Vec<usize>> = input
        .keys()
        .filter_map(|k| input.shape(k).map(|s| (k.to_string(), s.to_vec())))
        .collect();
    let weights = io::open_weights(weight_files)?;
    // A mesh needs the model file's faces: known from the weights, before anything compiles.
    let faces = match &a.mesh {
        Some(_) => Some(
            weights
                .i32("faces")
                .map_err(|e| CliError::from(e).context("--mesh needs the SMPL model file's faces (--smpl)"))?
                .1,
        ),
        None => None,
    };
    let gpu = Gpu::new()?;
    let options = a.profile.compile_options(&gpu)?;
    // Chunked to what this device binds (the graph is built for it).
    let graph = entry.build(&config, &weights, &shapes, MemoryBudget::of(&gpu))?;
    let mut c = CompiledGraph::compile_with(&gpu, &graph, options)?;
    drop(graph);
    super::run_object::check_indices(entry.name, &config, &input)?;
    set_inputs(&mut c, entry.name, &input)?;
    c.run()?;
    let mut outputs = read_outputs(&mut c)?;
    super::run_object::refine(&gpu, entry.name, &config, &weights, &input, &mut outputs)?;
    let cold_ms = report::ms_since(t_cold);
    let profile = if a.profile.enabled() {
        // The first run includes the driver's lazy shader compilation (llvmpipe compiles at
        // first dispatch): profile a second, warm run.
        set_inputs(&mut c, entry.name, &input)?;
        c.run()?;
        Profile::read(&mut c)?
    } else {
        None
    };
    files.stage(&a.output, &io::safetensors_bytes(&outputs)?)?;
    let meshes = match (&a.mesh, &faces) {
        (Some(path), Some(faces)) => stage_meshes(&mut files, path, faces, &outputs)?,
        _ => Vec::new(),
    };
    a.profile
        .stage_trace(&mut files, profile.as_ref(), &format!("run {}", entry.name), &gpu)?;
    files.commit()?;
    let bench = match a.runs {
        Some(n) => {
            set_inputs(&mut c, entry.name, &input)?;
            c.run()?;
            let mut times = Vec::with_capacity(n as usize);
            for _ in 0..n {
                let t = Instant::now();
                set_inputs(&mut c, entry.name, &input)?;
                c.run()?;
                read_outputs(&mut c)?;
                times.push(report::ms_since(t));
            }
            Some(Timings(times))
        }
        None => None,
    };
    Ok(Ran {
        memory: report::memory_json(c.report()),
        memory_text: c.report().to_string(),
        gpu,
        outputs,
        meshes,
        cold_ms,
        profile,
        bench,
    })
}

/// Sets every graph input from the input file (f32 inputs must be finite).
fn set_inputs(c: &mut CompiledGraph, model: &'static str, file: &Weights) -> Result<()> {
    let names: Vec<(String, DType)> = c.inputs().map(|(n, _, d)| (n.to_string(), d)).collect();
    for (name, dtype) in names {
        let ctx = |e: CliError| e.context("--input");
        match dtype {
            DType::F32 => {
                // An integer tensor (a u8 mask) is read as its values.
                let data = match file.f32(&name) {
                    Ok((_, d)) => Ok(d),
                    Err(e) => match file.i32(&name) {
                        Ok((_, d)) => Ok(d.iter().map(|&v| v as f32).collect()),
                        Err(_) => Err(e),
                    },
                };
                let data = data.map_err(|e| ctx(e.into()))?;
                models::check_finite(model, &name, &data)?;
                c.set_input(&name, &data)?;
            }
            DType::I32 => {
                let (_, data) = file.i32(&name).map_err(|e| ctx(e.into()))?;
                c.set_input_i32(&name, &data)?;
            }
        }
    }
    Ok(())
}

/// Every output, read back; a non-finite f32 is an error (never written as a result).
fn read_outputs(c: &mut CompiledGraph) -> Result<Vec<HostTensor>> {
    let outs: Vec<(String, Vec<usize>, DType)> = c.outputs().map(|(n, s, d)| (n.to_string(), s.to_vec(), d)).collect();
    let mut result = Vec::new();
    for (name, shape, dtype) in outs {
        let bytes = match dtype {
            DType::F32 => {
                let data = c.read_output(&name)?;
                if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                    return Err(CliError::bad_input(
                        format!("output {name}"),
                        format!(
                            "element {i} is {}: the computation left the range of f32 (inputs of an unusual magnitude?)",
                            data[i]
                        ),
                    ));
                }
                io::f32_bytes(&data)
            }
            DType::I32 => c.read_output_i32(&name)?.iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        result.push((name, shape, dtype, bytes));
    }
    Ok(result)
}

/// Stages the `--mesh` file(s): `path` for batch 1, else `stem_{b}.ext` per element.
fn stage_meshes(set: &mut OutputSet, path: &Path, faces: &[i32], outputs: &[HostTensor]) -> Result<Vec<PathBuf>> {
    let format = MeshFormat::from_path(path)?;
    let (_, shape, _, bytes) = outputs
        .iter()
        .find(|(n, ..)| n == "vertices")
        .ok_or_else(|| CliError::bad_input("--mesh", "this model has no vertices output"))?;
    let per = shape[1] * shape[2];
    let all: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut staged = Vec::new();
    for b in 0..shape[0] {
        let target = if shape[0] == 1 {
            path.to_path_buf()
        } else {
            let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("mesh");
            let ext = path.extension().and_then(|s| s.to_str()).unwrap_or("obj");
            path.with_file_name(format!("{stem}_{b}.{ext}"))
        };
        set.stage(&target, &format.encode(&all[b * per..(b + 1) * per], faces)?)?;
        staged.push(target);
    }
    Ok(staged)
}

/// `run voxelposenet`: the two-stage RGB-D pipeline on tensors.
fn run_voxelposenet(a: &RunArgs, weight_files: &[PathBuf], mut files: OutputSet) -> Result<()> {
    let config = io::read_json(&a.config)?;
    let file = io::open_tensors("--input", &a.input)?;
    let tensor = |name: &str| file.f32(name).map_err(|e| CliError::from(e).context("--input"));
    let (ds, depth) = tensor("depth")?;
    let (ks, kp) = tensor("keypoints2d")?;
    let (is, intr) = tensor("intrinsics")?;
    if ds.len() != 2 || ks.len() != 3 || ks[2] != 3 || is != [4] {
        return Err(CliError::bad_input(
            "--input",
            format!("expected depth (H, W), keypoints2d (P, K, 3), intrinsics (4,); found {ds:?}, {ks:?}, {is:?}"),
        ));
    }
    models::check_finite("voxelposenet", "intrinsics", &intr)?;
    let people = posefuse::rgbd::people_from_tensor(&ks, &kp).map_err(|e| CliError::from(e).context("--input"))?;
    let depth = posefuse::rgbd::DepthMap {
        width: ds[1],
        height: ds[0],
        metres: depth,
    };
    let weights = io::open_weights(weight_files)?;
    let gpu = Gpu::new()?;
    let cfg = models::voxelposenet::Config::from_json(&config)?;
    let mut est = posefuse::rgbd::VoxelPoseEstimator::new(&gpu, &cfg, weights)?;
    let k = est.config().num_keypoints;
    let out = est.estimate(&depth, &people, [intr[0], intr[1], intr[2], intr[3]])?;
    let p = out.len();
    let tensors: Vec<HostTensor> = vec![
        (
            "keypoints3d".into(),
            vec![p, k, 3],
            DType::F32,
            io::f32_bytes(
                &out.iter()
                    .flat_map(|q| q.keypoints3d.iter().flatten().copied())
                    .collect::<Vec<_>>(),
            ),
        ),
        (
            "confidence3d".into(),
            vec![p, k],
            DType::F32,
            io::f32_bytes(
                &out.iter()
                    .flat_map(|q| q.confidence3d.iter().copied())
                    .collect::<Vec<_>>(),
            ),
        ),
        (
            "found".into(),
            vec![p],
            DType::F32,
            io::f32_bytes(&out.iter().map(|q| if q.found { 1.0 } else { 0.0 }).collect::<Vec<_>>()),
        ),
    ];
    files.stage(&a.output, &io::safetensors_bytes(&tensors)?)?;
    files.commit()?;
    let found = out.iter().filter(|q| q.found).count();
    if a.report.json() {
        let mut r = report::record("run");
        r["model"] = "voxelposenet".into();
        r["adapter"] = report::adapter_json(&gpu);
        r["output"] = a.output.display().to_string().into();
        r["outputs"] = outputs_json(&tensors);
        r["people"] = p.into();
        r["found"] = found.into();
        return io::print_json(&r);
    }
    io::print(&format!(
        "{}\nvoxelposenet: {found} of {p} people found; outputs keypoints3d [{p}, {k}, 3], confidence3d [{p}, {k}], found [{p}]\n",
        report::adapter_line(&gpu)
    ))
}

/// `run mm-pvnet`: inputs `image (B, 3, H, W)` (normalised RGB), `depth (B, H, W)` metres,
/// `intrinsics (4,)` or `(B, 4)`, `keypoints3d (K, 3)`; the network, voting and PnP of
/// `posefuse::object` give `keypoints2d (B, K, 2)`, `covariance (B, K, 2, 2)` (with the
/// voting's uncertainty), `inlier_counts (B, K)` i32, `rotation (B, 3, 3)`, `translation (B, 3)`
/// (zero where not found) and `found (B,)`.
fn run_mm_pvnet(a: &RunArgs, weight_files: &[PathBuf], mut files: OutputSet) -> Result<()> {
    use posefuse::geometry::pnp::Intrinsics;
    use posefuse::object::{ObjectNetwork, ObjectPoseEstimator, PnpChoice};
    let cfg = models::mm_pvnet::Config::from_json(&io::read_json(&a.config)?)?;
    let file = io::open_tensors("--input", &a.input)?;
    let tensor = |name: &str| file.f32(name).map_err(|e| CliError::from(e).context("--input"));
    let (is, image) = tensor("image")?;
    let (ds, depth) = tensor("depth")?;
    let (cs, intr) = tensor("intrinsics")?;
    let (ks, kp3) = tensor("keypoints3d")?;
    let b = is.first().copied().unwrap_or(0);
    let shapes_ok = is.len() == 4
        && is[1] == 3
        && ds.len() == 3
        && ds[0] == b
        && ds[1..] == is[2..]
        && (cs == [4] || cs == [b, 4])
        && ks.len() == 2
        && ks[1] == 3;
    if !shapes_ok {
        return Err(CliError::bad_input(
            "--input",
            format!(
                "expected image (B, 3, H, W), depth (B, H, W), intrinsics (4,) or (B, 4), keypoints3d (K, 3); found {is:?}, {ds:?}, {cs:?}, {ks:?}"
            ),
        ));
    }
    models::check_finite("mm-pvnet", "intrinsics", &intr)?;
    models::check_finite("mm-pvnet", "keypoints3d", &kp3)?;
    let cameras: Vec<Intrinsics> = (0..b)
        .map(|i| {
            let c = if cs.len() == 1 {
                &intr[..4]
            } else {
                &intr[4 * i..4 * i + 4]
            };
            Intrinsics {
                fx: c[0].into(),
                fy: c[1].into(),
                cx: c[2].into(),
                cy: c[3].into(),
            }
        })
        .collect();
    let keypoints3d: Vec<posefuse::glam::Vec3> = kp3
        .chunks_exact(3)
        .map(|p| posefuse::glam::Vec3::new(p[0], p[1], p[2]))
        .collect();
    let weights = io::open_weights(weight_files)?;
    let gpu = Gpu::new()?;
    let k = keypoints3d.len();
    let mut est = ObjectPoseEstimator::new(
        &gpu,
        ObjectNetwork::MmPvnet(cfg),
        weights,
        &keypoints3d,
        PnpChoice::Auto,
    )?;
    let out = est.estimate_batch(b, is[2], is[3], &image, Some(&depth), &cameras)?;
    let flat = |f: &dyn Fn(&posefuse::object::ObjectPose) -> Vec<f32>| -> Vec<u8> {
        io::f32_bytes(&out.iter().flat_map(f).collect::<Vec<_>>())
    };
    let rotation = |p: &posefuse::object::ObjectPose| -> Vec<f32> {
        let m = p.rotation.unwrap_or(posefuse::glam::DMat3::ZERO);
        (0..3).flat_map(|r| m.row(r).to_array()).map(|v| v as f32).collect()
    };
    let mut tensors: Vec<HostTensor> = vec![
        (
            "keypoints2d".into(),
            vec![b, k, 2],
            DType::F32,
            flat(&|p| p.keypoints2d.iter().flatten().copied().collect()),
        ),
        ("rotation".into(), vec![b, 3, 3], DType::F32, flat(&rotation)),
        (
            "translation".into(),
            vec![b, 3],
            DType::F32,
            flat(&|p| p.translation.unwrap_or_default().to_array().map(|v| v as f32).to_vec()),
        ),
        (
            "found".into(),
            vec![b],
            DType::F32,
            flat(&|p| vec![if p.found { 1.0 } else { 0.0 }]),
        ),
        (
            "inlier_counts".into(),
            vec![b, k],
            DType::I32,
            out.iter()
                .flat_map(|p| p.inlier_counts.iter().flat_map(|c| c.to_le_bytes()))
                .collect(),
        ),
    ];
    if out.iter().all(|p| p.covariance.is_some()) {
        tensors.push((
            "covariance".into(),
            vec![b, k, 2, 2],
            DType::F32,
            flat(&|p| p.covariance.iter().flatten().flatten().flatten().copied().collect()),
        ));
    }
    files.stage(&a.output, &io::safetensors_bytes(&tensors)?)?;
    files.commit()?;
    let found = out.iter().filter(|p| p.found).count();
    if a.report.json() {
        let mut r = report::record("run");
        r["model"] = "mm-pvnet".into();
        r["adapter"] = report::adapter_json(&gpu);
        r["output"] = a.output.display().to_string().into();
        r["outputs"] = outputs_json(&tensors);
        r["found"] = found.into();
        return io::print_json(&r);
    }
    io::print(&format!(
        "{}\nmm-pvnet: objects found in {found} of {b} images; outputs keypoints2d [{b}, {k}, 2], rotation [{b}, 3, 3], translation [{b}, 3], found [{b}]\n",
        report::adapter_line(&gpu)
    ))
}

/// `run pnp`: inputs `points3d (N, 3)`, `points2d (N, 2)`, `intrinsics (4,)` = fx, fy, cx, cy
/// and, for `uncertainty`, `covariance (N, 2, 2)`; outputs `rotation (3, 3)`, `translation
/// (3,)`, `reprojection_error (N,)` (pixels) and, for `ransac`, `inliers (N,)` i32 (1 or 0).
/// Computed in f64 by `posefuse::geometry::pnp`, written as f32.
fn run_pnp(a: &RunArgs, mut files: OutputSet) -> Result<()> {
    use posefuse::geometry::pnp::{self, Intrinsics, Method, RansacOptions};
    use posefuse::glam::{DVec2, DVec3};
    use posefuse::models::pnp::{Config, PnpMethod};
    let cfg = Config::from_json(&io::read_json(&a.config)?)?;
    let file = io::open_tensors("--input", &a.input)?;
    let tensor = |name: &str| file.f32(name).map_err(|e| CliError::from(e).context("--input"));
    let (s3, p3) = tensor("points3d")?;
    let (s2, p2) = tensor("points2d")?;
    let (si, intr) = tensor("intrinsics")?;
    if s3.len() != 2 || s3[1] != 3 || s2.len() != 2 || s2[1] != 2 || si != [4] {
        return Err(CliError::bad_input(
            "--input",
            format!("expected points3d (N, 3), points2d (N, 2), intrinsics (4,); found {s3:?}, {s2:?}, {si:?}"),
        ));
    }
    let points3d: Vec<DVec3> = p3
        .chunks(3)
        .map(|c| DVec3::new(c[0].into(), c[1].into(), c[2].into()))
        .collect();
    let points2d: Vec<DVec2> = p2.chunks(2).map(|c| DVec2::new(c[0].into(), c[1].into())).collect();
    let k = Intrinsics {
        fx: intr[0].into(),
        fy: intr[1].into(),
        cx: intr[2].into(),
        cy: intr[3].into(),
    };
    let covariance: Option<Vec<[[f64; 2]; 2]>> = match file.f32("covariance") {
        Ok((sc, c)) => {
            if sc.len() != 3 || sc[1..] != [2, 2] {
                return Err(CliError::bad_input(
                    "--input",
                    format!("covariance: expected (N, 2, 2), found {sc:?}"),
                ));
            }
            Some(
                c.chunks(4)
                    .map(|m| [[m[0].into(), m[1].into()], [m[2].into(), m[3].into()]])
                    .collect(),
            )
        }
        Err(_) => None,
    };
    let method = match cfg.method {
        PnpMethod::Epnp => Method::Epnp,
        PnpMethod::Iterative => Method::Iterative,
        PnpMethod::Uncertainty => Method::Uncertainty,
        PnpMethod::Ransac => Method::Ransac(RansacOptions {
            threshold_px: cfg.ransac_threshold,
            max_iterations: cfg.ransac_iterations,
            seed: cfg.seed,
            ..Default::default()
        }),
    };
    let r = pnp::solve(&points3d, &points2d, &k, method, covariance.as_deref())
        .map_err(|e| CliError::bad_input("--input", e.to_string()))?;
    let rot = r.pose.rotation.transpose().to_cols_array().map(|v| v as f32);
    let t = r.pose.translation.to_array().map(|v| v as f32);
    let err: Vec<f32> = r.reprojection_error.iter().map(|&v| v as f32).collect();
    let mut tensors: Vec<HostTensor> = vec![
        ("rotation".into(), vec![3, 3], DType::F32, io::f32_bytes(&rot)),
        ("translation".into(), vec![3], DType::F32, io::f32_bytes(&t)),
        (
            "reprojection_error".into(),
            vec![err.len()],
            DType::F32,
            io::f32_bytes(&err),
        ),
    ];
    if let Some(inl) = &r.inliers {
        let mut flags = vec![0i32; points3d.len()];
        for &i in inl {
            flags[i] = 1;
        }
        tensors.push((
            "inliers".into(),
            vec![flags.len()],
            DType::I32,
            bytemuck::cast_slice(&flags).to_vec(),
        ));
    }
    files.stage(&a.output, &io::safetensors_bytes(&tensors)?)?;
    files.commit()?;
    let rms = (err.iter().map(|e| (e * e) as f64).sum::<f64>() / err.len().max(1) as f64).sqrt();
    if a.report.json() {
        let mut rec = report::record("run");
        rec["model"] = "pnp".into();
        rec["output"] = a.output.display().to_string().into();
        rec["reprojection_rms_px"] = rms.into();
        rec["inliers"] = r.inliers.as_ref().map(|v| v.len()).into();
        return io::print_json(&rec);
    }
    io::print(&format!(
        "pnp: {} points, reprojection RMS {rms:.4} px{}; wrote {}\n",
        points3d.len(),
        r.inliers
            .as_ref()
            .map_or(String::new(), |v| format!(", {} inliers", v.len())),
        a.output.display()
    ))
}
