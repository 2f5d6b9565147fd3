//! `posefuse pose-object`: PVNet (RGB) or mm-PVNet (RGB-D) from image files to the object's
//! 6-D pose (JSON), with an optional overlay of the projected box and keypoints; DenseFusion
//! and DTTDNet (RGB-D and the object's mask or box) in [`super::pose_object_dense`].

use std::path::{Path, PathBuf};

use clap::ArgAction;
use posefuse::engine::{Gpu, Weights};
use posefuse::geometry::pnp::{project, Intrinsics};
use posefuse::models::{mm_pvnet, pvnet};
use posefuse::object::{ObjectFrame, ObjectNetwork, ObjectPose, ObjectPoseEstimator, PnpChoice};
use posefuse::object_model::ObjectModel;
use serde_json::{json, Value};

use super::args;
use super::draw;
use super::error::{CliError, Result};
use super::io::{self, Inputs};
use super::report;

const CMD: &str = "pose-object";

/// Which network `--model` picks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectModelKind {
    /// PVNet on the colour frame (clean-pvnet checkpoints).
    Rgb,
    /// mm-PVNet on the colour frame and the registered depth.
    Rgbd,
    /// DenseFusion (+ its refiner) on the colour frame, the depth and the object's mask.
    Densefusion,
    /// DTTDNet on the colour frame, the depth and the object's mask.
    Dttdnet,
}

/// `--pnp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PnpFlag {
    /// Uncertainty PnP when the voting estimates covariances (the default config does).
    Auto,
    /// EPnP then Levenberg–Marquardt on the plain reprojection error.
    Iterative,
    /// clean-pvnet's uncertainty-driven PnP.
    Uncertainty,
}

/// `posefuse pose-object`.
#[derive(clap::Args)]
pub struct PoseObjectArgs {
    /// The colour frame (PNG / JPEG; width and height multiples of 8).
    #[arg(long, value_name = "PATH")]
    pub(super) rgb: PathBuf,
    /// The registered depth: a 16-bit single-channel PNG (millimetres unless --depth-scale).
    #[arg(long, value_name = "PATH")]
    pub(super) depth: Option<PathBuf>,
    /// Depth PNG units per metre (1000: millimetres).
    #[arg(long, value_name = "UNITS", default_value_t = 1000.0, value_parser = args::positive)]
    pub(super) depth_scale: f64,
    /// Camera intrinsics in pixels: fx, fy positive, cx, cy finite.
    #[arg(long, required = true, value_name = "FX,FY,CX,CY", value_delimiter = ',', value_parser = args::finite, action = ArgAction::Set)]
    pub(super) intrinsics: Vec<f64>,
    /// The object file (`posefuse object-keypoints`): 3-D keypoints, corners, diameter
    /// (PVNet, mm-PVNet; DenseFusion, DTTDNet: optional, the overlay's box).
    #[arg(long, value_name = "PATH")]
    pub(super) object: Option<PathBuf>,
    /// Network weights (.safetensors, `tools/convert_pvnet.py`); repeat to merge files.
    #[arg(long, value_name = "PATH", required = true)]
    pub(super) weights: Vec<PathBuf>,
    /// The network: `rgb` (PVNet), `rgbd` (mm-PVNet), `densefusion` or `dttdnet`; default
    /// `rgbd` with --depth, else `rgb`.
    #[arg(long, value_enum, value_name = "rgb|rgbd|densefusion|dttdnet")]
    pub(super) model: Option<ObjectModelKind>,
    /// The network's JSON config (the `pvnet`, `mm-pvnet`, `densefusion` or `dttdnet` runner's
    /// keys; PVNet's K and the diameter come from the weights and the object file when absent).
    #[arg(long, value_name = "PATH")]
    pub(super) config: Option<PathBuf>,
    /// How the pose is solved from the voted keypoints.
    #[arg(long, value_enum, default_value_t = PnpFlag::Auto)]
    pub(super) pnp: PnpFlag,
    /// Write the JSON here; `-` or none: standard output.
    #[arg(long, alias = "out", value_name = "PATH|-", value_parser = args::json_file)]
    pub(super) output: Option<PathBuf>,
    /// Draw the projected 3-D box, the voted keypoints (filled) and the projected 3-D
    /// keypoints (rings) over the frame (PNG).
    #[arg(long, value_name = "PATH", value_parser = args::png_file)]
    pub(super) overlay: Option<PathBuf>,
    /// DenseFusion / DTTDNet: the object's mask, a PNG of the frame's size (nonzero = object).
    #[arg(long, value_name = "PATH", conflicts_with = "bbox")]
    pub(super) mask: Option<PathBuf>,
    /// DenseFusion / DTTDNet: the object's box in pixels, far edges exclusive (the mask is
    /// the box).
    #[arg(long = "box", value_name = "X0,Y0,X1,Y1", value_delimiter = ',', action = ArgAction::Set)]
    pub(super) bbox: Option<Vec<usize>>,
    /// DenseFusion / DTTDNet: the object's index among the network's objects (0 to O − 1).
    #[arg(long, value_name = "N")]
    pub(super) object_index: Option<usize>,
    /// Points sampled from the mask: DenseFusion's N (default 500, LINEMOD's; YCB-Video 1000);
    /// DTTDNet's is its config's `num_points` (a different value here is refused).
    #[arg(long, value_name = "N")]
    pub(super) points: Option<usize>,
    /// DenseFusion / DTTDNet: the seed of the mask pixels' subsampling (a hash of the pixel
    /// index; the repos use np.random).
    #[arg(long, value_name = "SEED", default_value_t = 0)]
    pub(super) seed: u32,
}

/// Runs the command.
pub fn run(a: PoseObjectArgs) -> Result<()> {
    let i = intrinsics_flag(&a.intrinsics)?;
    let intrinsics = Intrinsics {
        fx: i[0],
        fy: i[1],
        cx: i[2],
        cy: i[3],
    };
    if matches!(a.model, Some(ObjectModelKind::Densefusion | ObjectModelKind::Dttdnet)) {
        return super::pose_object_dense::run(a);
    }
    for (flag, given) in [
        ("--mask", a.mask.is_some()),
        ("--box", a.bbox.is_some()),
        ("--object-index", a.object_index.is_some()),
    ] {
        if given {
            return Err(CliError::usage(CMD, flag, "only with --model densefusion or dttdnet"));
        }
    }
    let Some(object_path) = a.object.clone() else {
        return Err(CliError::usage(
            CMD,
            "--object",
            "PVNet and mm-PVNet need the object file",
        ));
    };
    let kind = a.model.unwrap_or(if a.depth.is_some() {
        ObjectModelKind::Rgbd
    } else {
        ObjectModelKind::Rgb
    });
    if kind == ObjectModelKind::Rgbd && a.depth.is_none() {
        return Err(CliError::usage(CMD, "--model", "rgbd (mm-PVNet) needs --depth"));
    }
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let mut inputs = Inputs::new();
    inputs
        .add("--rgb", &a.rgb)
        .add_opt("--depth", a.depth.as_deref())
        .add("--object", &object_path)
        .add_opt("--config", a.config.as_deref());
    for w in &a.weights {
        inputs.add("--weights", w);
    }
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref(), a.overlay.as_deref()])?;

    let object = ObjectModel::from_json_file(&object_path)?;
    let mut config = match &a.config {
        Some(p) => io::read_json(p)?,
        None => json!({}),
    };
    let rgb = io::open_image(&a.rgb)?.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    if w % 8 != 0 || h % 8 != 0 {
        return Err(CliError::bad_input(
            a.rgb.display().to_string(),
            format!("{w} × {h}: PVNet needs width and height multiples of 8 (crop or pad the frame)"),
        ));
    }
    let depth = match (&a.depth, kind) {
        (Some(p), ObjectModelKind::Rgbd) => Some(read_registered_depth(p, a.depth_scale, w, h)?),
        _ => None,
    };
    let weights = io::open_weights(&a.weights)?;
    let prefix = if kind == ObjectModelKind::Rgbd { "fusion." } else { "" };
    check_keypoint_count(&weights, prefix, &mut config, object.keypoints3d.len(), &object_path)?;
    let network = match kind {
        ObjectModelKind::Rgbd => {
            if config.get("diameter").is_none() {
                config["diameter"] = (object.diameter as f64).into();
            }
            ObjectNetwork::MmPvnet(mm_pvnet::Config::from_json(&config)?)
        }
        // `rgb` (densefusion and dttdnet went to pose_object_dense above).
        _ => ObjectNetwork::Pvnet(with_uncertainty(pvnet::Config::from_json(&config)?, &config)),
    };
    let pnp = match a.pnp {
        PnpFlag::Auto => PnpChoice::Auto,
        PnpFlag::Iterative => PnpChoice::Iterative,
        PnpFlag::Uncertainty => PnpChoice::Uncertainty,
    };
    let gpu = Gpu::new()?;
    let mut est = ObjectPoseEstimator::new(&gpu, network, weights, &object.keypoints3d, pnp)?;
    let frame = ObjectFrame {
        width: w,
        height: h,
        rgb: rgb.as_raw(),
        depth: depth.as_ref(),
        intrinsics,
    };
    let pose = est.estimate(&frame)?;
    let mut record = pose_json(&pose);
    record["schema"] = report::record(CMD)["schema"].clone();
    record["model"] = (if kind == ObjectModelKind::Rgbd {
        "mm-pvnet"
    } else {
        "pvnet"
    })
    .into();
    record["image"] = json!({"path": a.rgb.display().to_string(), "width": w, "height": h});
    record["intrinsics"] = json!([i[0], i[1], i[2], i[3]]);
    if let Some(name) = &object.name {
        record["object"] = name.clone().into();
    }
    if let Some(path) = &a.overlay {
        let img = overlay(rgb, &pose, &object, &intrinsics);
        outputs.stage(path, &draw::png(img)?)?;
    }
    let text = io::json_text(&record);
    let summary = if pose.found {
        let t = pose.translation.unwrap_or_default();
        format!(
            "object found at ({:.3}, {:.3}, {:.3}); {:.0} ms on the GPU, {:.1} ms PnP ({})",
            t.x, t.y, t.z, pose.timings[0], pose.timings[1], pose.pnp
        )
    } else {
        format!("no object found; {:.0} ms on the GPU", pose.timings[0])
    };
    write_record(outputs, json_out.as_deref(), &text, &summary)
}

/// Writes the JSON to `json_out` (staged with the overlay, then committed) or, without one,
/// commits the overlay and prints the JSON; the summary goes to standard error.
pub(super) fn write_record(
    mut outputs: posefuse::output::OutputSet,
    json_out: Option<&Path>,
    text: &str,
    summary: &str,
) -> Result<()> {
    match json_out {
        Some(p) => {
            outputs.stage(p, text.as_bytes())?;
            outputs.commit()?;
            io::note(&format!("{summary}; json: {}", p.display()));
        }
        None => {
            outputs.commit()?;
            io::print(text)?;
            io::note(summary);
        }
    }
    Ok(())
}

/// The depth PNG at `path` (`units_per_metre`), refused unless it is `w × h`, the frame's size.
pub(super) fn read_registered_depth(
    path: &Path,
    units_per_metre: f64,
    w: usize,
    h: usize,
) -> Result<posefuse::rgbd::DepthMap> {
    let d = super::rgbd::read_depth_png(path, units_per_metre)?;
    if (d.width, d.height) != (w, h) {
        return Err(CliError::bad_input(
            path.display().to_string(),
            format!(
                "{} × {} depth; the frame is {w} × {h} (register the depth to the colour frame first)",
                d.width, d.height
            ),
        ));
    }
    Ok(d)
}

/// `--intrinsics`: four values, fx and fy positive.
pub(super) fn intrinsics_flag(values: &[f64]) -> Result<[f64; 4]> {
    let i = args::exactly::<4, f64>(CMD, "--intrinsics", "FX,FY,CX,CY", values)?;
    if i[0] <= 0.0 || i[1] <= 0.0 {
        return Err(CliError::usage(CMD, "--intrinsics", "fx and fy must be positive"));
    }
    Ok(i)
}

/// The runner default for pose-object: the voting's uncertainty on unless the config says.
fn with_uncertainty(mut cfg: pvnet::Config, json: &Value) -> pvnet::Config {
    if json.pointer("/voting/uncertainty").is_none() {
        cfg.voting.uncertainty = true;
    }
    cfg
}

/// K from the weights' head (`{prefix}convraw.3.bias`: seg_dim + 2K channels) must be the
/// object file's keypoint count and the config's `num_keypoints` when it gives one; an absent
/// `num_keypoints` is set from them.
fn check_keypoint_count(
    weights: &Weights,
    prefix: &str,
    config: &mut Value,
    object_k: usize,
    object: &Path,
) -> Result<()> {
    let seg_dim = config.get("seg_dim").and_then(Value::as_u64).unwrap_or(2) as usize;
    let key = format!("{prefix}convraw.3.bias");
    let head = weights.shape(&key).and_then(|s| s.first().copied());
    if let Some(c) = head {
        let k = c.saturating_sub(seg_dim) / 2;
        if k != object_k {
            return Err(CliError::bad_input(
                object.display().to_string(),
                format!(
                    "{object_k} keypoints; the weights predict {k} ({key} has {c} channels = seg_dim {seg_dim} + 2K)"
                ),
            ));
        }
    }
    match config.get("num_keypoints").and_then(Value::as_u64) {
        Some(k) if k as usize != object_k => Err(CliError::bad_input(
            object.display().to_string(),
            format!("{object_k} keypoints; the config's num_keypoints is {k}"),
        )),
        Some(_) => Ok(()),
        None => {
            config["num_keypoints"] = object_k.into();
            Ok(())
        }
    }
}

/// The pose's JSON fields.
pub fn pose_json(p: &ObjectPose) -> Value {
    let rows = |m: posefuse::glam::DMat3| -> Vec<[f64; 3]> { (0..3).map(|r| m.row(r).to_array()).collect() };
    json!({
        "found": p.found,
        "rotation": p.rotation.map(rows),
        "translation": p.translation.map(|t| t.to_array()),
        "keypoints2d": p.keypoints2d,
        "covariance": p.covariance,
        "inlier_counts": p.inlier_counts,
        "valid": p.valid,
        "reprojection_error": p.reprojection_error,
        "reference_depth": p.reference_depth,
        "pnp": p.pnp,
        "timings_ms": {"gpu": p.timings[0], "pnp": p.timings[1]},
    })
}

/// The projected 3-D box (green), voted keypoints (filled red) and projected 3-D keypoints
/// (yellow) over the frame; without a pose, only the votes.
fn overlay(mut img: image::RgbImage, pose: &ObjectPose, object: &ObjectModel, k: &Intrinsics) -> image::RgbImage {
    if let (Some(r), Some(t)) = (pose.rotation, pose.translation) {
        let proj = draw_box(&mut img, r, t, &object.corners3d, k);
        for &p in &object.keypoints3d {
            if let Some(q) = proj(p) {
                draw::dot(&mut img, q, 5, [250, 220, 40]);
            }
        }
    }
    for (kp, &ok) in pose.keypoints2d.iter().zip(&pose.valid) {
        if ok {
            draw::dot(&mut img, *kp, 3, [230, 40, 40]);
        }
    }
    img
}

/// Draws the 3-D box `corners` (clean-pvnet's corner order) posed by `r`, `t` (green); returns
/// the projection it used (`None` behind the camera).
pub(super) fn draw_box<'a>(
    img: &mut image::RgbImage,
    r: posefuse::glam::DMat3,
    t: posefuse::glam::DVec3,
    corners3d: &[posefuse::glam::Vec3],
    k: &'a Intrinsics,
) -> impl Fn(posefuse::glam::Vec3) -> Option<[f32; 2]> + 'a {
    let proj = move |p: posefuse::glam::Vec3| -> Option<[f32; 2]> {
        let c = r * p.as_dvec3() + t;
        (c.z > 1e-9).then(|| {
            let uv = project(k, c);
            [uv.x as f32, uv.y as f32]
        })
    };
    let corners: Vec<Option<[f32; 2]>> = corners3d.iter().map(|&c| proj(c)).collect();
    // clean-pvnet's corner order: index bits (x, y, z) = (4, 2, 1); an edge flips one bit.
    for a in 0..corners.len() {
        for b in (a + 1)..corners.len() {
            if (a ^ b).count_ones() == 1 {
                if let (Some(p), Some(q)) = (corners[a], corners[b]) {
                    draw::line(img, p, q, [40, 220, 60], 2);
                }
            }
        }
    }
    proj
}
