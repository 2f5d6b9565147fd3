//! `posefuse pose`: LIF-Net from files (a frame, a person box, the person's LiDAR points)
//! to a JSON of parameters and joints, and optionally the SMPL mesh and an overlay image.

use std::path::PathBuf;
use std::time::Instant;

use clap::ArgAction;
use posefuse::engine::Gpu;
use posefuse::models;
use posefuse::pose::{Frame, LidarSettings, PoseEstimator};
use serde_json::json;

use super::args::{self, Extrinsics, Modality};
use super::draw;
use super::error::{CliError, Result};
use super::io::{self, Inputs};
use super::keypoints::ModelArgs;
use super::report;

const CMD: &str = "pose";

/// `posefuse pose`.
#[derive(clap::Args)]
pub struct PoseArgs {
    /// The camera frame (PNG or JPEG, any size; the person is cropped on the GPU).
    #[arg(long, value_name = "PATH")]
    image: Option<PathBuf>,
    /// The person's box in frame pixels; default: BlazePose finds the person (the box of its
    /// 33 body landmarks).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_delimiter = ',', value_parser = args::finite, action = ArgAction::Set)]
    bbox: Option<Vec<f64>>,
    #[command(flatten)]
    detector: ModelArgs,
    /// The person's LiDAR points (.ply, KITTI .bin, .npy).
    #[arg(long, value_name = "PATH")]
    points: Option<PathBuf>,
    /// Sensor → camera transform: a JSON file (4 rows of 4 numbers, or 16 numbers) or 16
    /// comma-separated numbers, row-major; must be rigid. Default: identity.
    #[arg(long, value_name = "JSON|16 NUMBERS", value_parser = args::extrinsics)]
    extrinsics: Option<Extrinsics>,
    /// The root subtracted from the points (camera frame); default: their centroid.
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',', value_parser = args::finite, action = ArgAction::Set)]
    root: Option<Vec<f64>>,
    /// The lifnet JSON config; default `{"vit": "huge"}` (LIF-Net as published).
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
    /// Override the config's fusion.modality.
    #[arg(long, value_enum)]
    modality: Option<Modality>,
    /// Weights (.safetensors); repeat to merge several files.
    #[arg(long, value_name = "PATH", required = true)]
    weights: Vec<PathBuf>,
    /// A converted SMPL model file: adds the body, joints, 2-D joints and the mesh.
    #[arg(long, value_name = "PATH")]
    smpl: Option<PathBuf>,
    /// Write the SMPL mesh in the frame's camera (.obj or .ply; needs --smpl).
    #[arg(long, value_name = "PATH", value_parser = args::mesh_file)]
    mesh: Option<PathBuf>,
    /// Write the frame with the box and the 2-D joints drawn on it (.png).
    #[arg(long, value_name = "PATH", value_parser = args::png_file)]
    overlay: Option<PathBuf>,
    /// Write the JSON here; `-` or none: standard output.
    #[arg(long, alias = "json", value_name = "PATH|-", value_parser = args::json_file)]
    output: Option<PathBuf>,
    /// Deprecated spelling of `--mesh PATH --output PATH.json` (removed in the next release).
    #[arg(long, hide = true, value_name = "PATH", value_parser = args::mesh_file, conflicts_with = "mesh")]
    out: Option<PathBuf>,
    /// LiDAR points the model takes (sampled or padded to this count).
    #[arg(long, value_name = "N", default_value = "512", value_parser = args::num_points)]
    num_points: usize,
    /// Seed of the point sampling and padding.
    #[arg(long, value_name = "N", default_value_t = 0)]
    seed: u64,
}

/// The inputs `modality` needs, as usage errors.
fn check_modality(a: &PoseArgs, m: Modality) -> Result<()> {
    let need = |flag: &str, given: bool| {
        if given {
            Ok(())
        } else {
            Err(CliError::usage(
                CMD,
                flag,
                format!("required for modality {}", m.name()),
            ))
        }
    };
    if m != Modality::Lidar {
        need("--image", a.image.is_some())?;
    }
    if m != Modality::Image {
        need("--points", a.points.is_some())?;
    }
    if m == Modality::Lidar && a.overlay.is_some() {
        return Err(CliError::usage(
            CMD,
            "--overlay",
            "draws on the frame: modality lidar reads no --image",
        ));
    }
    Ok(())
}

/// Runs the command.
pub fn run(a: PoseArgs) -> Result<()> {
    // 1. Flags, before any file is touched.
    let (mesh_flag, mesh) = match (&a.mesh, &a.out) {
        (Some(m), _) => ("--mesh", Some(m.clone())),
        (None, Some(m)) => ("--out", Some(m.clone())),
        (None, None) => ("--mesh", None),
    };
    if mesh.is_some() && a.smpl.is_none() {
        return Err(CliError::usage(
            CMD,
            mesh_flag,
            "writes the SMPL mesh: give the model file with --smpl",
        ));
    }
    // The deprecated --out also wrote the JSON beside the mesh.
    let json_out = a
        .output
        .clone()
        .or_else(|| a.out.as_ref().map(|p| p.with_extension("json")))
        .filter(|p| !io::is_stdout(p));
    let bbox = match &a.bbox {
        Some(v) => {
            let b = args::exactly::<4, f64>(CMD, "--bbox", "X0,Y0,X1,Y1", v)?;
            models::box_crop::BoxCrop::hmr2(b).map_err(|e| CliError::flag_value(CMD, "--bbox", e))?;
            Some(b)
        }
        None => None,
    };
    let root = match &a.root {
        Some(v) => Some(args::exactly::<3, f64>(CMD, "--root", "X,Y,Z", v)?.map(|x| x as f32)),
        None => None,
    };
    // The modality is known now unless it comes from a config file (the default config is
    // LIF-Net's fusion).
    if let Some(m) = a.modality.or(a.config.is_none().then_some(Modality::Fusion)) {
        check_modality(&a, m)?;
    }
    // 2. Every file read must exist, every file written must be writable.
    let mut inputs = Inputs::new();
    inputs
        .add_opt("--image", a.image.as_deref())
        .add_opt("--points", a.points.as_deref())
        .add_opt("--config", a.config.as_deref())
        .add_opt("--smpl", a.smpl.as_deref());
    if let Some(Extrinsics::File(p)) = &a.extrinsics {
        inputs.add("--extrinsics", p);
    }
    if a.bbox.is_none() && a.image.is_some() {
        a.detector.inputs(&mut inputs);
    }
    for w in &a.weights {
        inputs.add("--weights", w);
    }
    let mut outputs = inputs.check()?;
    io::plan_outputs(
        &mut outputs,
        &[mesh.as_deref(), a.overlay.as_deref(), json_out.as_deref()],
    )?;
    // 3. The config decides the modality, and so which inputs are read.
    let mut config = match &a.config {
        Some(p) => io::read_json(p)?,
        None => json!({"vit": "huge"}),
    };
    if let Some(m) = a.modality {
        let what = a
            .config
            .as_ref()
            .map_or("the config".into(), |p| p.display().to_string());
        let fusion = config
            .as_object_mut()
            .ok_or_else(|| CliError::bad_input(what, "expected a JSON object"))?
            .entry("fusion")
            .or_insert_with(|| json!({}));
        fusion["modality"] = m.name().into();
    }
    let parsed = models::lifnet::Config::from_json(&config)?;
    let modality = Modality::of(parsed.fusion.modality);
    check_modality(&a, modality)?;
    // 4. The frame and the cloud (small files), then the weights.
    let frame = match (modality, &a.image) {
        (Modality::Lidar, _) => None,
        (_, Some(path)) => {
            let rgb = io::open_image(path)?.to_rgb8();
            let (w, h) = rgb.dimensions();
            let frame = Frame::from_rgb8(w as usize, h as usize, rgb.as_raw())?;
            if let Some(bbox) = bbox {
                posefuse::pose::check_box(bbox, frame.width, frame.height)
                    .map_err(|e| CliError::from(e).context(path.display().to_string()))?;
            }
            Some((frame, rgb, path.clone()))
        }
        _ => unreachable!("check_modality requires --image"),
    };
    let cloud = match (modality, &a.points) {
        (Modality::Image, _) => None,
        (_, Some(path)) => {
            let pc = posefuse::lidar::read_point_cloud(path)?;
            if pc.points.is_empty() {
                return Err(CliError::bad_input(
                    path.display().to_string(),
                    format!(
                        "the point cloud is empty; modality {} needs the person's LiDAR points (or use --modality image)",
                        modality.name()
                    ),
                ));
            }
            let mut settings = LidarSettings::default();
            settings.preprocess.seed = a.seed;
            if let Some(e) = &a.extrinsics {
                settings.preprocess.extrinsic = io::extrinsics(e)?;
            }
            settings.root = root.map(posefuse::glam::Vec3::from_array);
            Some((pc.points, settings))
        }
        _ => unreachable!("check_modality requires --points"),
    };
    let mut files = a.weights.clone();
    files.extend(a.smpl.clone());
    let weights = io::open_weights(&files)?;
    let faces = match &mesh {
        Some(_) => Some(
            weights
                .i32("faces")
                .map_err(|e| CliError::from(e).context(format!("{mesh_flag} needs the SMPL model file's faces")))?
                .1,
        ),
        None => None,
    };
    // 5. The device, the person's box (given, or BlazePose's), the model, one estimate.
    let gpu = Gpu::new()?;
    let t = Instant::now();
    let frame = match (frame, bbox) {
        (Some((f, rgb, _)), Some(b)) => Some((f, b, rgb)),
        (Some((f, rgb, path)), None) => {
            let est = a.detector.open(&gpu, false)?.estimate(&f)?;
            let Some(person) = est.pose else {
                return Err(CliError::bad_input(
                    path.display().to_string(),
                    "BlazePose found no person in the frame (give the box with --bbox)",
                ));
            };
            let b = person.body_box();
            posefuse::models::box_crop::BoxCrop::hmr2(b)?;
            io::note(&format!(
                "person box from BlazePose: {:.1},{:.1},{:.1},{:.1}",
                b[0], b[1], b[2], b[3]
            ));
            Some((f, b, rgb))
        }
        (None, _) => None,
    };
    let mut estimator = PoseEstimator::new(
        &gpu,
        &models::lifnet::Config::from_json(&config)?,
        &weights,
        a.num_points,
    )?;
    let estimate = estimator.estimate(
        frame.as_ref().map(|(f, b, _)| (f, *b)),
        cloud.as_ref().map(|(p, s)| (bytemuck::cast_slice(p.as_slice()), s)),
    )?;
    let elapsed_ms = report::ms_since(t);
    // 6. The files, all replaced together.
    let mut json = estimate.to_json();
    json["schema"] = report::record(CMD)["schema"].clone();
    json["modality"] = modality.name().into();
    if let Some((_, b, _)) = &frame {
        json["bbox"] = b.to_vec().into();
    }
    if let (Some(path), Some(faces)) = (&mesh, &faces) {
        let vertices: &[f32] = bytemuck::cast_slice(&estimate.body.vertices);
        if vertices.is_empty() {
            return Err(CliError::bad_input(
                mesh_flag,
                "the model produced no vertices (is --smpl an SMPL model file?)",
            ));
        }
        let format = posefuse::mesh::MeshFormat::from_path(path)?;
        outputs.stage(path, &format.encode(vertices, faces)?)?;
        json["mesh"] = path.display().to_string().into();
    }
    if let (Some(path), Some((_, bbox, rgb))) = (&a.overlay, &frame) {
        let joints: &[[f32; 2]] = bytemuck::cast_slice(&estimate.body.keypoints2d);
        outputs.stage(path, &draw::png(draw::box_and_joints(rgb.clone(), *bbox, joints))?)?;
        json["overlay"] = path.display().to_string().into();
    }
    let text = io::json_text(&json);
    if let Some(p) = &json_out {
        outputs.stage(p, text.as_bytes())?;
    }
    outputs.commit()?;
    if json_out.is_none() {
        io::print(&text)?;
    }
    io::note(&report::adapter_line(&gpu));
    io::note(&format!(
        "modality {}: load, compile and first estimate {elapsed_ms:.0} ms",
        modality.name()
    ));
    for (what, path) in [("mesh", &mesh), ("overlay", &a.overlay), ("json", &json_out)] {
        if let Some(p) = path {
            io::note(&format!("{what}: {}", p.display()));
        }
    }
    Ok(())
}
