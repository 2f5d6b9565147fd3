//! `posefuse`: the command-line runner (tensor-level model runner, adapter info, demo).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use posefuse::engine::{CompileOptions, CompiledGraph, DType, Gpu, MemoryBudget, Weights};
use posefuse::mesh::MeshFormat;
use posefuse::models;
use posefuse::output::{FilesRead, OutputSet};

#[derive(Parser)]
#[command(
    name = "posefuse",
    version,
    about = "GPU (wgpu) engine for multimodal pose-estimation models"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a model on tensors: safetensors in, safetensors out.
    Run {
        /// Model name (the registry's: see the README's runner table).
        #[arg(value_parser = clap::builder::PossibleValuesParser::new(models::registry::names()))]
        model: String,
        /// JSON config of the model.
        #[arg(long)]
        config: PathBuf,
        /// Weights (.safetensors); repeat to merge several files.
        #[arg(long, required = true)]
        weights: Vec<PathBuf>,
        /// Input tensors (.safetensors) named as the model expects.
        #[arg(long)]
        input: PathBuf,
        /// Where to write the output tensors (.safetensors).
        #[arg(long)]
        output: PathBuf,
        /// Print GPU time per node (timestamp queries).
        #[arg(long)]
        profile: bool,
        /// After one warm-up, time N more runs (upload + compute + download).
        #[arg(long, value_name = "N")]
        bench: Option<usize>,
        /// A converted SMPL model file (tools/convert_smpl.py): hmr2 and lifnet then also output
        /// the skinned body and 2-D keypoints (the same as adding it with --weights).
        #[arg(long, value_name = "PATH")]
        smpl: Option<PathBuf>,
        /// smpl, hmr2, lifnet: also write the mesh (.obj or .ply) with the model file's faces; with a
        /// batch above 1, one file per element (`name_0.obj`, `name_1.obj`, ...).
        #[arg(long, value_name = "PATH")]
        mesh: Option<PathBuf>,
    },
    /// LIF-Net from files: a frame, a person box and the person's LiDAR points to an SMPL
    /// mesh (.obj/.ply, in the frame's camera) and a JSON of parameters and joints.
    Pose(PoseArgs),
    /// VoxelPoseNet-SE from files: a 16-bit depth PNG (millimetres) and 2-D keypoints of each
    /// person to 3-D keypoints in the camera frame (JSON).
    PoseRgbd(PoseRgbdArgs),
    /// MPJPE and PA-MPJPE (similarity Procrustes) of predicted joints against ground truth,
    /// both (B, J, 3) tensors in safetensors files; printed in millimetres.
    Eval {
        /// Predictions (.safetensors).
        #[arg(long)]
        pred: PathBuf,
        /// Ground truth (.safetensors).
        #[arg(long)]
        gt: PathBuf,
        /// Tensor name in both files.
        #[arg(long, default_value = "joints")]
        key: String,
        /// Millimetres per input unit (1000 for metres).
        #[arg(long, default_value_t = 1000.0)]
        mm_per_unit: f64,
    },
    /// Read a LiDAR cloud (.ply, KITTI .bin, .npy), transform, centre and sample or pad it to
    /// N points (LIF-Net's preprocessing); writes `points (1, N, 3)` for `run pointnet2`.
    Lidar {
        /// The point cloud file.
        cloud: PathBuf,
        /// Where to write the points (.safetensors).
        #[arg(long)]
        output: PathBuf,
        /// Row-major 4x4 extrinsic (16 comma-separated numbers); default identity.
        #[arg(long, value_name = "M00,M01,..,M33")]
        extrinsic: Option<String>,
        /// Root point subtracted after the transform.
        #[arg(long, value_name = "X,Y,Z")]
        root: Option<String>,
        /// Points out.
        #[arg(long, default_value_t = 512)]
        points: usize,
        /// Noise sigma of padded points (metres).
        #[arg(long, default_value_t = 0.01)]
        noise: f32,
        /// Seed of the sampling and padding.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Print the adapter, driver, backend, limits and features the engine sees.
    Info,
    /// Run the ViT encoder on the bundled sample image with SEEDED RANDOM weights (a smoke
    /// run of the whole stack with timings; the tokens mean nothing).
    Demo {
        /// Image to encode (resized to 256x192); default: assets/sample_256x192.png.
        #[arg(long)]
        image: Option<PathBuf>,
        /// ViT size: small or base.
        #[arg(long, default_value = "small")]
        size: String,
        /// Timed runs after the first.
        #[arg(long, default_value_t = 3)]
        runs: usize,
        /// Print GPU time per node.
        #[arg(long)]
        profile: bool,
    },
    /// List the weight keys and shapes a model expects for a config (for converters).
    Keys {
        /// Model name.
        #[arg(value_parser = clap::builder::PossibleValuesParser::new(models::registry::names()))]
        model: String,
        /// JSON config.
        #[arg(long)]
        config: PathBuf,
        /// Input shapes, e.g. `image=1,3,256,192` (repeatable).
        #[arg(long = "input-shape", value_name = "NAME=D0,D1,..")]
        input_shapes: Vec<String>,
        /// The model file, for models whose sizes come from it (smpl).
        #[arg(long)]
        weights: Option<PathBuf>,
    },
}

type Result<T> = std::result::Result<T, String>;

/// Reads a JSON file strictly: a duplicate key is an error (`posefuse::json`).
fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    posefuse::json::from_str(&text).map_err(|e| format!("{}: invalid JSON: {e}", path.display()))
}

/// A short description of a JSON value for errors.
fn describe(v: &serde_json::Value) -> String {
    let text = v.to_string();
    if text.chars().count() > 40 {
        format!("{}…", text.chars().take(40).collect::<String>())
    } else {
        text
    }
}

/// A JSON number as a finite f32 (`None` for anything else, or a number beyond f32's range).
fn finite_f32(v: &serde_json::Value) -> Option<f32> {
    let x = v.as_f64()? as f32;
    x.is_finite().then_some(x)
}

fn out_err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    if xs.is_empty() {
        return f64::NAN;
    }
    xs[xs.len() / 2]
}

fn print_profile(c: &mut CompiledGraph) -> Result<()> {
    match c.timings().map_err(|e| e.to_string())? {
        None => println!("profile: this adapter has no timestamp queries"),
        Some(mut t) => {
            let total: f64 = t.iter().map(|n| n.micros).sum();
            let by_stage = posefuse::engine::stage_times(&t);
            t.sort_by(|a, b| b.micros.total_cmp(&a.micros));
            println!("profile: {} nodes, {:.3} ms GPU total", t.len(), total / 1000.0);
            let mut by_op: Vec<(&str, f64, usize)> = Vec::new();
            for n in &t {
                match by_op.iter_mut().find(|(op, _, _)| *op == n.op) {
                    Some(e) => {
                        e.1 += n.micros;
                        e.2 += 1;
                    }
                    None => by_op.push((n.op, n.micros, 1)),
                }
            }
            by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
            for (op, us, count) in &by_op {
                let share = 100.0 * us / total.max(1e-9);
                println!("  {op:<12} {count:>4} nodes {:>10.3} ms  {share:>5.1}%", us / 1000.0);
            }
            println!("  by stage:");
            for (stage, us, count) in &by_stage {
                let share = 100.0 * us / total.max(1e-9);
                println!("  {stage:<20} {count:>4} nodes {:>10.3} ms  {share:>5.1}%", us / 1000.0);
            }
            println!("  slowest nodes:");
            for n in t.iter().take(30) {
                println!(
                    "  {:>10.1} us  {:>5.1}%  {:<12} {}",
                    n.micros,
                    100.0 * n.micros / total.max(1e-9),
                    n.op,
                    n.name
                );
            }
        }
    }
    Ok(())
}

struct Inputs {
    model: &'static str,
    shapes: HashMap<String, Vec<usize>>,
    file: Weights,
}

fn set_inputs(c: &mut CompiledGraph, inputs: &Inputs) -> Result<()> {
    let names: Vec<(String, DType)> = c.inputs().map(|(n, _, d)| (n.to_string(), d)).collect();
    for (name, dtype) in names {
        match dtype {
            DType::F32 => {
                let (_, data) = inputs.file.f32(&name).map_err(|e| e.to_string())?;
                models::check_finite(inputs.model, &name, &data).map_err(|e| e.to_string())?;
                c.set_input(&name, &data).map_err(|e| e.to_string())?;
            }
            DType::I32 => {
                let (_, data) = inputs.file.i32(&name).map_err(|e| e.to_string())?;
                c.set_input_i32(&name, &data).map_err(|e| e.to_string())?;
            }
        }
    }
    Ok(())
}

/// An output read back: name, shape, element type, little-endian bytes.
type HostTensor = (String, Vec<usize>, DType, Vec<u8>);

fn read_outputs(c: &mut CompiledGraph) -> Result<Vec<HostTensor>> {
    let outs: Vec<(String, Vec<usize>, DType)> = c.outputs().map(|(n, s, d)| (n.to_string(), s.to_vec(), d)).collect();
    let mut result = Vec::new();
    for (name, shape, dtype) in outs {
        let bytes = match dtype {
            DType::F32 => {
                let data = c.read_output(&name).map_err(|e| e.to_string())?;
                // Finite inputs and weights can still leave f32's range; never write NaN as a result.
                if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                    return Err(format!(
                        "output {name}: element {i} is {}: the computation left the range of f32 (inputs of an unusual magnitude?)",
                        data[i]
                    ));
                }
                bytemuck_bytes(&data)
            }
            DType::I32 => c
                .read_output_i32(&name)
                .map_err(|e| e.to_string())?
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        };
        result.push((name, shape, dtype, bytes));
    }
    Ok(result)
}

fn bytemuck_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The safetensors file of `tensors`, in memory (staged and renamed into place by the caller).
fn safetensors_bytes(tensors: &[HostTensor]) -> Result<Vec<u8>> {
    let mut views = Vec::new();
    for (name, shape, dtype, bytes) in tensors {
        let dt = match dtype {
            DType::F32 => safetensors::Dtype::F32,
            DType::I32 => safetensors::Dtype::I32,
        };
        views.push((
            name.clone(),
            safetensors::tensor::TensorView::new(dt, shape.clone(), bytes).map_err(|e| e.to_string())?,
        ));
    }
    safetensors::serialize(views, None).map_err(|e| format!("serialising the outputs: {e}"))
}

/// Joint sets: one list of (x, y, z) per pose.
type Poses = Vec<Vec<[f32; 3]>>;

fn joint_sets(path: &Path, key: &str) -> Result<(Vec<usize>, Poses)> {
    let file = Weights::open(path).map_err(|e| e.to_string())?;
    let (shape, data) = file.f32(key).map_err(|e| format!("{}: {e}", path.display()))?;
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(format!(
            "{}: {key}: expected (B, J, 3), found {shape:?}",
            path.display()
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        let per = shape[1] * 3;
        return Err(format!(
            "{}: {key}: expected finite joints, found {} at pose {}, joint {}, coordinate {}",
            path.display(),
            data[i],
            i / per,
            i % per / 3,
            i % 3
        ));
    }
    let poses = data
        .chunks(shape[1] * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    Ok((shape, poses))
}

fn eval(pred: &Path, gt: &Path, key: &str, mm_per_unit: f64) -> Result<()> {
    if !(mm_per_unit.is_finite() && mm_per_unit > 0.0) {
        return Err(format!("--mm-per-unit {mm_per_unit}: expected a finite number > 0"));
    }
    let (ps, p) = joint_sets(pred, key)?;
    let (gs, g) = joint_sets(gt, key)?;
    if ps != gs {
        return Err(format!(
            "{key}: predictions {ps:?} and ground truth {gs:?} differ in shape"
        ));
    }
    let (m, pa) = posefuse::metrics::evaluate(&p, &g).map_err(|e| e.to_string())?;
    let (m, pa) = (m * mm_per_unit, pa * mm_per_unit);
    if !(m.is_finite() && pa.is_finite()) {
        return Err(format!(
            "{key}: MPJPE {m} mm, PA-MPJPE {pa} mm: not finite (coordinates too large for --mm-per-unit {mm_per_unit})"
        ));
    }
    println!(
        "{} poses x {} joints: MPJPE {:.2} mm, PA-MPJPE {:.2} mm",
        ps[0], ps[1], m, pa
    );
    Ok(())
}

fn numbers(flag: &str, text: &str, count: usize) -> Result<Vec<f32>> {
    let v: std::result::Result<Vec<f32>, _> = text.split(',').map(|s| s.trim().parse::<f32>()).collect();
    match v {
        Ok(v) if v.len() == count => Ok(v),
        Ok(v) => Err(format!(
            "--{flag}: expected {count} comma-separated numbers, found {}",
            v.len()
        )),
        Err(e) => Err(format!("--{flag} {text:?}: {e}")),
    }
}

fn lidar(
    cloud: &Path,
    output: &Path,
    extrinsic: Option<&str>,
    root: Option<&str>,
    points: usize,
    noise: f32,
    seed: u64,
) -> Result<()> {
    use posefuse::lidar::MAX_POINTS;
    if points == 0 || points > MAX_POINTS {
        return Err(format!(
            "--points {points}: expected 1 to {MAX_POINTS} (the (1, N, 3) f32 output within 128 MiB, the storage binding every adapter supports)"
        ));
    }
    let mut reads = FilesRead::new();
    reads.add("the input cloud", cloud);
    let mut outputs = OutputSet::new(reads);
    outputs.plan(output).map_err(out_err)?;
    let mut settings = posefuse::lidar::Preprocess {
        num_points: points,
        noise_sigma: noise,
        seed,
        ..Default::default()
    };
    if let Some(e) = extrinsic {
        let v = numbers("extrinsic", e, 16)?;
        for (i, row) in settings.extrinsic.iter_mut().enumerate() {
            row.copy_from_slice(&v[i * 4..i * 4 + 4]);
        }
        posefuse::lidar::check_extrinsic(&settings.extrinsic).map_err(|e| format!("--extrinsic: {e}"))?;
    }
    if let Some(r) = root {
        settings.root.copy_from_slice(&numbers("root", r, 3)?);
    }
    let pc = posefuse::lidar::read_point_cloud(cloud).map_err(|e| e.to_string())?;
    let out = posefuse::lidar::preprocess(&pc.points, &settings).map_err(|e| e.to_string())?;
    let bytes: Vec<u8> = out.points.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
    let file = safetensors_bytes(&[("points".into(), vec![1, points, 3], DType::F32, bytes)])?;
    outputs.stage(output, &file).map_err(out_err)?;
    outputs.commit().map_err(out_err)?;
    println!(
        "{}: {} points read, {} non-finite dropped, {} padded -> {} points in {}",
        cloud.display(),
        pc.points.len(),
        out.dropped_non_finite,
        out.padded,
        points,
        output.display()
    );
    Ok(())
}

#[derive(clap::Args)]
struct PoseArgs {
    /// The camera frame (PNG or JPEG, any size; the person is cropped on the GPU).
    #[arg(long)]
    image: Option<PathBuf>,
    /// The person's box in frame pixels.
    #[arg(long, value_name = "X0,Y0,X1,Y1")]
    bbox: Option<String>,
    /// The person's LiDAR points (.ply, KITTI .bin, .npy).
    #[arg(long)]
    points: Option<PathBuf>,
    /// JSON 4x4 sensor → camera transform (nested rows or 16 numbers, row-major).
    #[arg(long)]
    extrinsics: Option<PathBuf>,
    /// The root subtracted from the points (camera frame); default: their centroid.
    #[arg(long, value_name = "X,Y,Z")]
    root: Option<String>,
    /// The lifnet JSON config; default `{"vit": "huge"}` (LIF-Net as published).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the config's fusion.modality: fusion, image (HMR2 alone) or lidar.
    #[arg(long)]
    modality: Option<String>,
    /// Weights (.safetensors); repeat to merge several files.
    #[arg(long, required = true)]
    weights: Vec<PathBuf>,
    /// A converted SMPL model file: adds the body, joints and mesh.
    #[arg(long, value_name = "PATH")]
    smpl: Option<PathBuf>,
    /// Write the mesh (.obj or .ply; needs --smpl).
    #[arg(long, value_name = "PATH")]
    out: Option<PathBuf>,
    /// Write the JSON here (default: next to --out with .json, else to stdout).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// LiDAR points the model takes.
    #[arg(long, default_value_t = 512)]
    num_points: usize,
    /// Seed of the point sampling and padding.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args)]
struct PoseRgbdArgs {
    /// Depth image: 16-bit PNG in millimetres (0 = no depth).
    #[arg(long)]
    depth: PathBuf,
    /// 2-D keypoints: OpenPose JSON (`{"people": [{"pose_keypoints_2d": [u, v, c, ...]}]}`) or
    /// `{"people": [{"keypoints": [[u, v, c], ...]}]}`, K = the config's num_keypoints each.
    #[arg(long)]
    keypoints: PathBuf,
    /// Camera intrinsics in pixels.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: String,
    /// Network weights (.safetensors; repeat to merge).
    #[arg(long, required = true)]
    weights: Vec<PathBuf>,
    /// The voxelposenet JSON config (default: the paper's S = 64, K = 18).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the JSON here (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A keypoint value: a finite number, or `null` for a missing keypoint (NaN, i.e. confidence 0).
fn keypoint_value(v: &serde_json::Value) -> Option<f32> {
    if v.is_null() {
        Some(f32::NAN)
    } else {
        finite_f32(v)
    }
}

fn read_people(path: &Path, k: usize) -> Result<Vec<Vec<[f32; 3]>>> {
    let v = read_json(path)?;
    let bad = |what: String| format!("{}: {what}", path.display());
    let people = v
        .get("people")
        .and_then(|p| p.as_array())
        .ok_or_else(|| bad("expected {\"people\": [...]}".into()))?;
    let not_a_number = |i: usize, at: String, x: &serde_json::Value| {
        bad(format!(
            "person {i}: {at}: expected a finite number (or null for a missing keypoint), found {}",
            describe(x)
        ))
    };
    let mut out = Vec::new();
    for (i, person) in people.iter().enumerate() {
        let numbers: Vec<f32> = if let Some(flat) = person.get("pose_keypoints_2d") {
            let flat = flat.as_array().ok_or_else(|| {
                bad(format!(
                    "person {i}: pose_keypoints_2d: expected an array of numbers, found {}",
                    describe(flat)
                ))
            })?;
            flat.iter()
                .enumerate()
                .map(|(j, x)| keypoint_value(x).ok_or_else(|| not_a_number(i, format!("pose_keypoints_2d[{j}]"), x)))
                .collect::<Result<_>>()?
        } else if let Some(rows) = person.get("keypoints") {
            let rows = rows.as_array().ok_or_else(|| {
                bad(format!(
                    "person {i}: keypoints: expected an array of [u, v, confidence] rows, found {}",
                    describe(rows)
                ))
            })?;
            let mut flat = Vec::with_capacity(rows.len().min(1 << 20) * 3);
            for (r, row) in rows.iter().enumerate() {
                match row.as_array() {
                    Some(values) if values.len() == 3 => {
                        for (c, x) in values.iter().enumerate() {
                            flat.push(
                                keypoint_value(x).ok_or_else(|| not_a_number(i, format!("keypoints[{r}][{c}]"), x))?,
                            );
                        }
                    }
                    _ => {
                        return Err(bad(format!(
                            "person {i}: keypoints row {r}: expected [u, v, confidence] (3 numbers), found {}",
                            describe(row)
                        )))
                    }
                }
            }
            flat
        } else {
            return Err(bad(format!("person {i}: expected pose_keypoints_2d or keypoints")));
        };
        if Some(numbers.len()) != k.checked_mul(3) {
            return Err(bad(format!(
                "person {i}: expected {k} keypoints (u, v, confidence), found {} numbers",
                numbers.len()
            )));
        }
        out.push(numbers.chunks(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    Ok(out)
}

fn read_depth_png(path: &Path) -> Result<posefuse::rgbd::DepthMap> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if img.color() != image::ColorType::L16 {
        return Err(format!(
            "{}: expected a 16-bit single-channel depth PNG in millimetres, found {:?}",
            path.display(),
            img.color()
        ));
    }
    let img = img.to_luma16();
    let (w, h) = img.dimensions();
    posefuse::rgbd::DepthMap::from_millimetres(w as usize, h as usize, img.as_raw()).map_err(|e| e.to_string())
}

fn people_json(people: &[posefuse::rgbd::Person]) -> serde_json::Value {
    serde_json::json!({
        "people": people.iter().map(|p| serde_json::json!({
            "found": p.found,
            "keypoints3d": p.keypoints3d.iter().map(|k| k.to_vec()).collect::<Vec<_>>(),
            "confidence3d": p.confidence3d,
            "root": p.root.map(|r| serde_json::json!({"depth": r[0], "position": [r[1], r[2], r[3]]})),
        })).collect::<Vec<_>>()
    })
}

fn pose_rgbd(a: PoseRgbdArgs) -> Result<()> {
    let mut reads = FilesRead::new();
    reads.add("--depth", &a.depth).add("--keypoints", &a.keypoints);
    a.weights.iter().for_each(|w| {
        reads.add("--weights", w);
    });
    if let Some(c) = &a.config {
        reads.add("--config", c);
    }
    let mut outputs = OutputSet::new(reads);
    if let Some(p) = &a.out {
        outputs.plan(p).map_err(out_err)?;
    }
    let config = match &a.config {
        Some(p) => read_json(p)?,
        None => serde_json::json!({}),
    };
    let k = models::voxelposenet::Config::from_json(&config)
        .map_err(|e| e.to_string())?
        .num_keypoints;
    let i = numbers("intrinsics", &a.intrinsics, 4)?;
    let depth = read_depth_png(&a.depth)?;
    let people = read_people(&a.keypoints, k)?;
    let weights = Weights::open_many(&a.weights).map_err(|e| e.to_string())?;
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let mut est = posefuse::rgbd::VoxelPoseEstimator::new(&gpu, &config, weights).map_err(|e| e.to_string())?;
    let out = est
        .estimate(&depth, &people, [i[0], i[1], i[2], i[3]])
        .map_err(|e| e.to_string())?;
    let text = serde_json::to_string_pretty(&people_json(&out)).map_err(|e| e.to_string())?;
    match &a.out {
        Some(p) => {
            outputs.stage(p, (text + "\n").as_bytes()).map_err(out_err)?;
            outputs.commit().map_err(out_err)?;
            println!(
                "{} of {} people found; json: {}",
                out.iter().filter(|p| p.found).count(),
                out.len(),
                p.display()
            );
        }
        None => println!("{text}"),
    }
    Ok(())
}

/// `run voxelposenet`: the two-stage RGB-D pipeline on tensors.
fn run_voxelposenet(
    config: &Path,
    weights: &[PathBuf],
    input: &Path,
    mut outputs: OutputSet,
    output: &Path,
) -> Result<()> {
    let config = read_json(config)?;
    let file = Weights::open(input).map_err(|e| format!("input: {e}"))?;
    let tensor = |name: &str| file.f32(name).map_err(|e| format!("input: {e}"));
    let (ds, depth) = tensor("depth")?;
    let (ks, kp) = tensor("keypoints2d")?;
    let (is, intr) = tensor("intrinsics")?;
    if ds.len() != 2 || ks.len() != 3 || ks[2] != 3 || is != [4] {
        return Err(format!(
            "input: expected depth (H, W), keypoints2d (P, K, 3), intrinsics (4,); found {ds:?}, {ks:?}, {is:?}"
        ));
    }
    models::check_finite("voxelposenet", "intrinsics", &intr).map_err(|e| e.to_string())?;
    let people = posefuse::rgbd::people_from_tensor(&ks, &kp).map_err(|e| format!("input: {e}"))?;
    let depth = posefuse::rgbd::DepthMap {
        width: ds[1],
        height: ds[0],
        metres: depth,
    };
    let weights = Weights::open_many(weights).map_err(|e| e.to_string())?;
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let mut est = posefuse::rgbd::VoxelPoseEstimator::new(&gpu, &config, weights).map_err(|e| e.to_string())?;
    let k = est.config().num_keypoints;
    let out = est
        .estimate(&depth, &people, [intr[0], intr[1], intr[2], intr[3]])
        .map_err(|e| e.to_string())?;
    let p = out.len();
    let floats = |v: Vec<f32>| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let tensors = vec![
        (
            "keypoints3d".to_string(),
            vec![p, k, 3],
            DType::F32,
            floats(
                out.iter()
                    .flat_map(|q| q.keypoints3d.iter().flatten().copied())
                    .collect(),
            ),
        ),
        (
            "confidence3d".to_string(),
            vec![p, k],
            DType::F32,
            floats(out.iter().flat_map(|q| q.confidence3d.iter().copied()).collect()),
        ),
        (
            "found".to_string(),
            vec![p],
            DType::F32,
            floats(out.iter().map(|q| if q.found { 1.0 } else { 0.0 }).collect()),
        ),
    ];
    outputs.stage(output, &safetensors_bytes(&tensors)?).map_err(out_err)?;
    outputs.commit().map_err(out_err)?;
    println!(
        "voxelposenet: {} of {p} people found; outputs keypoints3d [{p}, {k}, 3], confidence3d [{p}, {k}], found [{p}]",
        out.iter().filter(|q| q.found).count()
    );
    Ok(())
}

/// A JSON 4x4 sensor → camera transform: 4 rows of 4 numbers, or 16 numbers, row-major;
/// numbers only, and rigid (`posefuse::lidar::check_extrinsic`).
fn read_extrinsics(path: &Path) -> Result<[[f32; 4]; 4]> {
    let v = read_json(path)?;
    let bad = |found: String| {
        format!(
            "{}: expected a 4x4 matrix (4 rows of 4 numbers, or 16 numbers, row-major), found {found}",
            path.display()
        )
    };
    let items = v.as_array().ok_or_else(|| bad(describe(&v)))?;
    let mut values: Vec<(String, &serde_json::Value)> = Vec::with_capacity(16);
    if items.iter().any(|r| r.is_array()) {
        if items.len() != 4 {
            return Err(bad(format!("{} rows", items.len())));
        }
        for (r, row) in items.iter().enumerate() {
            match row.as_array() {
                Some(row) if row.len() == 4 => {
                    values.extend(row.iter().enumerate().map(|(c, x)| (format!("[{r}][{c}]"), x)))
                }
                Some(row) => return Err(bad(format!("row {r} with {} values", row.len()))),
                None => return Err(bad(format!("row {r} = {}", describe(row)))),
            }
        }
    } else if items.len() == 16 {
        values.extend(items.iter().enumerate().map(|(i, x)| (format!("[{i}]"), x)));
    } else {
        return Err(bad(format!("{} values", items.len())));
    }
    let mut m = [[0f32; 4]; 4];
    for (i, (at, x)) in values.iter().enumerate() {
        m[i / 4][i % 4] = finite_f32(x).ok_or_else(|| {
            format!(
                "{}: {at}: expected a finite number, found {}",
                path.display(),
                describe(x)
            )
        })?;
    }
    posefuse::lidar::check_extrinsic(&m).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(m)
}

fn pose(a: PoseArgs) -> Result<()> {
    use posefuse::pose::{Frame, LidarSettings, PoseEstimator};
    posefuse::pose::check_num_points(a.num_points).map_err(|e| format!("--num-points {}: {e}", a.num_points))?;
    // Every file this command may read, then every file it writes: checked before any work.
    let mut reads = FilesRead::new();
    for (role, path) in [
        ("--image", &a.image),
        ("--points", &a.points),
        ("--extrinsics", &a.extrinsics),
        ("--config", &a.config),
        ("--smpl", &a.smpl),
    ] {
        if let Some(p) = path {
            reads.add(role, p);
        }
    }
    for w in &a.weights {
        reads.add("--weights", w);
    }
    let mut outputs = OutputSet::new(reads);
    let json_path = a
        .json
        .clone()
        .or_else(|| a.out.as_ref().map(|p| p.with_extension("json")));
    let mesh_format = match &a.out {
        Some(p) => {
            let f = MeshFormat::from_path(p).map_err(|e| format!("--out {e}"))?;
            outputs.plan(p).map_err(out_err)?;
            Some(f)
        }
        None => None,
    };
    if let Some(p) = &json_path {
        outputs.plan(p).map_err(out_err)?;
    }
    let mut config = match &a.config {
        Some(p) => read_json(p)?,
        None => serde_json::json!({"vit": "huge"}),
    };
    if let Some(m) = &a.modality {
        if !matches!(m.as_str(), "fusion" | "image" | "lidar") {
            return Err(format!("--modality {m:?}: expected fusion, image or lidar"));
        }
        let fusion = config
            .as_object_mut()
            .ok_or("the config must be a JSON object")?
            .entry("fusion")
            .or_insert_with(|| serde_json::json!({}));
        fusion["modality"] = m.clone().into();
    }
    if a.out.is_some() && a.smpl.is_none() {
        return Err("--out writes the SMPL mesh: give the model file with --smpl".into());
    }
    // The modality decides which files are read: parse (and so check) the config first.
    let parsed = models::lifnet::Config::from_json(&config).map_err(|e| e.to_string())?;
    let modality = format!("{:?}", parsed.fusion.modality).to_lowercase();
    let frame = if modality != "lidar" {
        let path = a
            .image
            .as_ref()
            .ok_or(format!("--image is required for modality {modality}"))?;
        let text = a
            .bbox
            .as_ref()
            .ok_or(format!("--bbox is required for modality {modality}"))?;
        let b = numbers("bbox", text, 4)?;
        let img = image::open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?
            .to_rgb8();
        let (w, h) = img.dimensions();
        let frame = Frame::from_rgb8(w as usize, h as usize, img.as_raw()).map_err(|e| e.to_string())?;
        let bbox = [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64];
        models::box_crop::BoxCrop::hmr2(bbox).map_err(|e| e.to_string())?;
        posefuse::pose::check_box(bbox, frame.width, frame.height).map_err(|e| format!("--{e}"))?;
        Some((frame, bbox))
    } else {
        None
    };
    let cloud = if modality != "image" {
        let path = a
            .points
            .as_ref()
            .ok_or(format!("--points is required for modality {modality}"))?;
        let pc = posefuse::lidar::read_point_cloud(path).map_err(|e| e.to_string())?;
        if pc.points.is_empty() {
            return Err(format!(
                "{}: the point cloud is empty; modality {modality} needs the person's LiDAR points (or use --modality image)",
                path.display()
            ));
        }
        let mut settings = LidarSettings::default();
        settings.preprocess.seed = a.seed;
        if let Some(e) = &a.extrinsics {
            settings.preprocess.extrinsic = read_extrinsics(e)?;
        }
        if let Some(r) = &a.root {
            let v = numbers("root", r, 3)?;
            settings.root = Some([v[0], v[1], v[2]]);
        }
        Some((pc.points, settings))
    } else {
        None
    };
    let mut files = a.weights.clone();
    files.extend(a.smpl.clone());
    let weights = Weights::open_many(&files).map_err(|e| e.to_string())?;
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let t = Instant::now();
    let mut estimator = PoseEstimator::new(&gpu, &config, &weights, a.num_points).map_err(|e| e.to_string())?;
    let estimate = estimator
        .estimate(
            frame.as_ref().map(|(f, b)| (f, *b)),
            cloud.as_ref().map(|(p, s)| (p.as_slice(), s)),
        )
        .map_err(|e| e.to_string())?;
    let elapsed = t.elapsed().as_secs_f64();
    let size = frame.as_ref().map(|(f, _)| [f.width, f.height]);
    let mut json = estimate.to_json(size);
    json["modality"] = modality.clone().into();
    if let Some((_, b)) = &frame {
        json["bbox"] = b.to_vec().into();
    }
    if let Some(path) = &a.out {
        let (_, faces) = weights
            .i32("faces")
            .map_err(|e| format!("--out needs the SMPL model file's faces: {e}"))?;
        let vertices: Vec<f32> = match estimate.in_camera("vertices") {
            Some(v) => v.into_iter().flatten().collect(),
            None => estimate
                .get("vertices")
                .ok_or("--out: the model produced no vertices (is --smpl an SMPL model file?)")?
                .to_vec(),
        };
        let format = mesh_format.expect("checked with --out");
        let bytes = format.encode(&vertices, &faces).map_err(|e| e.to_string())?;
        outputs.stage(path, &bytes).map_err(out_err)?;
        json["mesh"] = path.display().to_string().into();
    }
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    match &json_path {
        // The mesh and the JSON replace their previous files together, or neither does.
        Some(p) => {
            outputs.stage(p, (text + "\n").as_bytes()).map_err(out_err)?;
            outputs.commit().map_err(out_err)?;
        }
        None => println!("{text}"),
    }
    if let Some(json_path) = &json_path {
        println!("adapter: {} ({})", gpu.adapter().name, gpu.adapter().backend);
        println!(
            "modality {modality}: load, compile and first estimate {:.0} ms",
            elapsed * 1e3
        );
        if let Some(p) = &a.out {
            println!("mesh: {}", p.display());
        }
        println!("json: {}", json_path.display());
    }
    Ok(())
}

/// Stages the `--mesh` file(s): `path` for batch 1, else `stem_{b}.ext` per element.
fn stage_meshes(
    set: &mut OutputSet,
    path: &Path,
    format: MeshFormat,
    weights: &Weights,
    outputs: &[HostTensor],
) -> Result<Vec<PathBuf>> {
    let (_, faces) = weights
        .i32("faces")
        .map_err(|e| format!("--mesh needs the model file's faces: {e}"))?;
    let (_, shape, _, bytes) = outputs
        .iter()
        .find(|(n, ..)| n == "vertices")
        .ok_or("--mesh: this model has no vertices output")?;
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
        let bytes = format
            .encode(&all[b * per..(b + 1) * per], &faces)
            .map_err(|e| e.to_string())?;
        set.stage(&target, &bytes).map_err(out_err)?;
        staged.push(target);
    }
    Ok(staged)
}

#[allow(clippy::too_many_arguments)]
fn run_model(
    model: &str,
    config: &Path,
    weights: &[PathBuf],
    smpl: Option<&Path>,
    input: &Path,
    output: &Path,
    profile: bool,
    bench: Option<usize>,
    mesh: Option<&Path>,
) -> Result<()> {
    // Every file read, then every file written: checked before any work.
    let mut reads = FilesRead::new();
    reads.add("--config", config).add("--input", input);
    for w in weights {
        reads.add("--weights", w);
    }
    if let Some(p) = smpl {
        reads.add("--smpl", p);
    }
    let mut files = OutputSet::new(reads);
    files.plan(output).map_err(out_err)?;
    let mesh = match mesh {
        Some(p) => {
            let format = MeshFormat::from_path(p).map_err(|e| format!("--mesh {e}"))?;
            files.plan(p).map_err(out_err)?;
            Some((p, format))
        }
        None => None,
    };
    let mut weights = weights.to_vec();
    weights.extend(smpl.map(Path::to_path_buf));
    let weights = weights.as_slice();
    let entry = models::registry::find(model).map_err(|e| e.to_string())?;
    if entry.runs == models::Runs::Pipeline {
        // The registry's one pipeline so far; another would be dispatched here by name.
        return run_voxelposenet(config, weights, input, files, output);
    }
    let t_cold = Instant::now();
    let config = read_json(config)?;
    let file = Weights::open(input).map_err(|e| format!("input: {e}"))?;
    let shapes: HashMap<String, Vec<usize>> = file
        .keys()
        .filter_map(|k| file.shape(k).map(|s| (k.to_string(), s.to_vec())))
        .collect();
    let model_name = entry.name;
    let inputs = Inputs {
        model: model_name,
        shapes,
        file,
    };
    let weights = Weights::open_many(weights).map_err(|e| e.to_string())?;
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    // Chunked to what this device binds (the graph is built for it).
    let budget = MemoryBudget::of(&gpu);
    let graph = models::build_for(model, &config, &weights, &inputs.shapes, budget).map_err(|e| e.to_string())?;
    let mut c = CompiledGraph::compile_with(
        &gpu,
        &graph,
        CompileOptions {
            profile,
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())?;
    drop(graph);
    set_inputs(&mut c, &inputs)?;
    c.run().map_err(|e| e.to_string())?;
    let outputs = read_outputs(&mut c)?;
    let cold = t_cold.elapsed().as_secs_f64();
    // The outputs and the meshes replace their previous files together, or none does.
    files.stage(output, &safetensors_bytes(&outputs)?).map_err(out_err)?;
    let meshes = match mesh {
        Some((path, format)) => stage_meshes(&mut files, path, format, &weights, &outputs)?,
        None => Vec::new(),
    };
    files.commit().map_err(out_err)?;
    for m in &meshes {
        println!("mesh: {}", m.display());
    }
    println!("adapter: {} ({})", gpu.adapter().name, gpu.adapter().backend);
    for (name, shape, _, _) in &outputs {
        println!("output {name}: {shape:?}");
    }
    println!(
        "cold start (load, build, compile incl. pipelines, first run): {:.1} ms",
        cold * 1e3
    );
    if profile {
        // The first run includes the driver's lazy shader compilation (llvmpipe compiles at
        // first dispatch): profile a second, warm run.
        set_inputs(&mut c, &inputs)?;
        c.run().map_err(|e| e.to_string())?;
        print_profile(&mut c)?;
    }
    if let Some(n) = bench {
        let mut times = Vec::with_capacity(n);
        set_inputs(&mut c, &inputs)?;
        c.run().map_err(|e| e.to_string())?;
        for _ in 0..n {
            let t = Instant::now();
            set_inputs(&mut c, &inputs)?;
            c.run().map_err(|e| e.to_string())?;
            read_outputs(&mut c)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
        println!(
            "bench: {n} runs, median {:.2} ms, min {:.2} ms (upload + compute + download)",
            median(&mut times),
            min
        );
        println!("memory: {}", c.report());
    }
    Ok(())
}

fn info() -> Result<()> {
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    let a = gpu.adapter();
    println!("adapter: {}", a.name);
    println!("driver: {}", a.driver);
    println!("backend: {}", a.backend);
    println!("device type: {}", a.device_type);
    match a.subgroup_size {
        Some((lo, hi)) => println!("subgroup size: {lo}..{hi}"),
        None => println!("subgroup size: unknown"),
    }
    println!("timestamps: {}", if gpu.supports_timestamps() { "yes" } else { "no" });
    println!("features: {:?}", gpu.features());
    println!("limits: {:#?}", gpu.limits());
    Ok(())
}

fn load_image(path: &Path, h: u32, w: u32) -> Result<Vec<f32>> {
    let img = image::open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .to_rgb8();
    let img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
    let (mean, std) = (models::IMAGENET_MEAN, models::IMAGENET_STD);
    let mut out = vec![0f32; (3 * h * w) as usize];
    for (x, y, p) in img.enumerate_pixels() {
        for c in 0..3 {
            // CHW.
            out[(c as u32 * h * w + y * w + x) as usize] = (p[c] as f32 / 255.0 - mean[c]) / std[c];
        }
    }
    Ok(out)
}

fn demo(image: Option<PathBuf>, size: &str, runs: usize, profile: bool) -> Result<()> {
    let path = image.unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join("sample_256x192.png")
    });
    let cfg = models::vit::Config::preset(size, [256, 192], 16)
        .ok_or_else(|| format!("unknown ViT size {size:?}: use small or base"))?;
    let config = serde_json::json!({
        "img_size": cfg.img_size, "patch_size": cfg.patch_size, "embed_dim": cfg.embed_dim, "depth": cfg.depth,
        "num_heads": cfg.num_heads, "mlp_ratio": cfg.mlp_ratio, "qkv_bias": cfg.qkv_bias, "class_token": cfg.class_token,
    });
    println!(
        "posefuse demo: ViT-{}/16 encoder at 256x192 on {}",
        size,
        path.display()
    );
    println!("NOTE: weights are SEEDED RANDOM (no checkpoint is bundled); this times the engine, the tokens are not meaningful.");
    let pixels = load_image(&path, 256, 192)?;
    let t_cold = Instant::now();
    let inputs = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let specs = models::expected_weights("vit", &config, &inputs, None).map_err(|e| e.to_string())?;
    let weights = Weights::seeded(&specs, 7).map_err(|e| e.to_string())?;
    let graph = models::build("vit", &config, &weights, &inputs).map_err(|e| e.to_string())?;
    let gpu = Gpu::new().map_err(|e| e.to_string())?;
    println!(
        "adapter: {} ({}, {})",
        gpu.adapter().name,
        gpu.adapter().backend,
        gpu.adapter().driver
    );
    let mut c = CompiledGraph::compile_with(
        &gpu,
        &graph,
        CompileOptions {
            profile,
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())?;
    c.set_input("image", &pixels).map_err(|e| e.to_string())?;
    c.run().map_err(|e| e.to_string())?;
    let tokens = c.read_output("tokens").map_err(|e| e.to_string())?;
    println!(
        "cold start (seeded weights, build, compile, first run): {:.0} ms",
        t_cold.elapsed().as_secs_f64() * 1e3
    );
    let mut times = Vec::new();
    for _ in 0..runs {
        let t = Instant::now();
        c.set_input("image", &pixels).map_err(|e| e.to_string())?;
        c.run().map_err(|e| e.to_string())?;
        c.read_output("tokens").map_err(|e| e.to_string())?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let norm: f32 = tokens.iter().map(|v| v * v).sum::<f32>().sqrt();
    println!("tokens: (1, {}, {}), L2 norm {norm:.3}", cfg.tokens(), cfg.embed_dim);
    if runs > 0 {
        println!(
            "warm runs: {runs}, median {:.1} ms (upload + compute + download)",
            median(&mut times)
        );
    }
    println!("memory: {}", c.report());
    if profile {
        print_profile(&mut c)?;
    }
    Ok(())
}

fn keys(model: &str, config: &Path, input_shapes: &[String], weights: Option<&Path>) -> Result<()> {
    let config = read_json(config)?;
    let mut inputs = HashMap::new();
    for s in input_shapes {
        let (name, dims) = s
            .split_once('=')
            .ok_or_else(|| format!("--input-shape {s:?}: expected NAME=D0,D1,.."))?;
        let dims: std::result::Result<Vec<usize>, _> = dims.split(',').map(|d| d.trim().parse::<usize>()).collect();
        inputs.insert(name.to_string(), dims.map_err(|e| format!("--input-shape {s:?}: {e}"))?);
    }
    let file = weights.map(Weights::open).transpose().map_err(|e| e.to_string())?;
    for (k, shape) in models::expected_weights(model, &config, &inputs, file.as_ref()).map_err(|e| e.to_string())? {
        println!("{k} {shape:?}");
    }
    Ok(())
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    // A write past `ulimit -f` must fail with EFBIG (a one-line error, the temporary file
    // removed), not kill the process with SIGXFSZ.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    // A bug must still end in one line, not a backtrace.
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        eprintln!(
            "error: internal error: {} ({})",
            msg.lines().next().unwrap_or(""),
            info.location().map(|l| l.to_string()).unwrap_or_default()
        );
    }));
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => match e.kind() {
            clap::error::ErrorKind::DisplayHelp
            | clap::error::ErrorKind::DisplayVersion
            | clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
            _ => {
                let text = e.to_string();
                let line: Vec<&str> = text
                    .lines()
                    .take_while(|l| !l.starts_with("Usage:"))
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .collect();
                let line = line.join(" ");
                let line = line.trim_start_matches("error: ");
                eprintln!("error: {line} (see posefuse --help)");
                return ExitCode::from(2);
            }
        },
    };
    let result = match cli.command {
        Command::Run {
            model,
            config,
            weights,
            input,
            output,
            profile,
            bench,
            smpl,
            mesh,
        } => run_model(
            &model,
            &config,
            &weights,
            smpl.as_deref(),
            &input,
            &output,
            profile,
            bench,
            mesh.as_deref(),
        ),
        Command::Pose(args) => pose(args),
        Command::PoseRgbd(args) => pose_rgbd(args),
        Command::Eval {
            pred,
            gt,
            key,
            mm_per_unit,
        } => eval(&pred, &gt, &key, mm_per_unit),
        Command::Lidar {
            cloud,
            output,
            extrinsic,
            root,
            points,
            noise,
            seed,
        } => lidar(
            &cloud,
            &output,
            extrinsic.as_deref(),
            root.as_deref(),
            points,
            noise,
            seed,
        ),
        Command::Info => info(),
        Command::Demo {
            image,
            size,
            runs,
            profile,
        } => demo(image, &size, runs, profile),
        Command::Keys {
            model,
            config,
            input_shapes,
            weights,
        } => keys(&model, &config, &input_shapes, weights.as_deref()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", e.replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
