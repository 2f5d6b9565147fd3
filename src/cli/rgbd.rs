//! `posefuse pose-rgbd`: VoxelPoseNet-SE from a 16-bit depth PNG and OpenPose keypoints
//! to 3-D keypoints (JSON).

use std::path::{Path, PathBuf};

use clap::ArgAction;
use posefuse::engine::Gpu;
use posefuse::models;
use serde_json::{json, Value};

use super::args;
use super::error::{CliError, Result};
use super::io::{self, Inputs};
use super::keypoints::{read_frame, ModelArgs};
use super::report;

const CMD: &str = "pose-rgbd";

/// `posefuse pose-rgbd`.
#[derive(clap::Args)]
pub struct PoseRgbdArgs {
    /// Depth image: 16-bit single-channel PNG in millimetres (0 = no depth).
    #[arg(long, value_name = "PATH")]
    depth: PathBuf,
    /// 2-D keypoints: OpenPose JSON (`{"people": [{"pose_keypoints_2d": [u, v, c, ...]}]}`) or
    /// `{"people": [{"keypoints": [[u, v, c], ...]}]}`, K = the config's num_keypoints each.
    #[arg(long, value_name = "PATH", required_unless_present = "rgb", conflicts_with = "rgb")]
    keypoints: Option<PathBuf>,
    /// The colour frame registered to the depth (same size): BlazePose finds the person and
    /// its COCO-18 keypoints (neck = the shoulders' midpoint, confidence = visibility).
    #[arg(long, value_name = "PATH")]
    rgb: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    /// Camera intrinsics in pixels: fx, fy normal positive, cx, cy finite.
    #[arg(long, required = true, value_name = "FX,FY,CX,CY", value_delimiter = ',', value_parser = args::finite, action = ArgAction::Set)]
    intrinsics: Vec<f64>,
    /// Network weights (.safetensors); repeat to merge several files.
    #[arg(long, value_name = "PATH", required = true)]
    weights: Vec<PathBuf>,
    /// The voxelposenet JSON config (default: the paper's S = 64, K = 18).
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
    /// Write the JSON here; `-` or none: standard output.
    #[arg(long, alias = "out", value_name = "PATH|-", value_parser = args::json_file)]
    output: Option<PathBuf>,
}

/// Runs the command.
pub fn run(a: PoseRgbdArgs) -> Result<()> {
    let i = args::exactly::<4, f64>(CMD, "--intrinsics", "FX,FY,CX,CY", &a.intrinsics)?.map(|x| x as f32);
    models::voxelposenet::check_intrinsics(&i).map_err(|e| CliError::flag_value(CMD, "--intrinsics", e))?;
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let mut inputs = Inputs::new();
    inputs
        .add("--depth", &a.depth)
        .add_opt("--keypoints", a.keypoints.as_deref())
        .add_opt("--rgb", a.rgb.as_deref())
        .add_opt("--config", a.config.as_deref());
    if a.rgb.is_some() {
        a.model.inputs(&mut inputs);
    }
    for w in &a.weights {
        inputs.add("--weights", w);
    }
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref()])?;
    let config = match &a.config {
        Some(p) => io::read_json(p)?,
        None => json!({}),
    };
    let cfg = models::voxelposenet::Config::from_json(&config)?;
    let k = cfg.num_keypoints;
    let depth = read_depth_png(&a.depth, 1000.0)?;
    let people = match &a.keypoints {
        Some(path) => Some(read_people(path, k)?),
        None => None,
    };
    let frame = match &a.rgb {
        Some(path) => {
            if k != 18 {
                return Err(CliError::bad_input(
                    path.display().to_string(),
                    format!("BlazePose gives COCO-18 keypoints; the config's num_keypoints is {k}"),
                ));
            }
            let (frame, _) = read_frame(path)?;
            if (frame.width, frame.height) != (depth.width, depth.height) {
                return Err(CliError::bad_input(
                    path.display().to_string(),
                    format!(
                        "{} × {} frame; the depth is {} × {} (register the colour frame to the depth first)",
                        frame.width, frame.height, depth.width, depth.height
                    ),
                ));
            }
            Some(frame)
        }
        None => None,
    };
    let weights = io::open_weights(&a.weights)?;
    let gpu = Gpu::new()?;
    let people = match (people, frame) {
        (Some(p), _) => p,
        (None, Some(frame)) => {
            let est = a.model.open(&gpu, false)?.estimate(&frame)?;
            est.pose.iter().map(|p| p.coco18()).collect()
        }
        (None, None) => unreachable!("clap requires --keypoints or --rgb"),
    };
    let mut est = posefuse::rgbd::VoxelPoseEstimator::new(&gpu, &cfg, weights)?;
    let out = est.estimate(&depth, &people, i)?;
    let mut record = people_json(&out);
    record["schema"] = report::record(CMD)["schema"].clone();
    let text = io::json_text(&record);
    let found = out.iter().filter(|p| p.found).count();
    match &json_out {
        Some(p) => {
            outputs.stage(p, text.as_bytes())?;
            outputs.commit()?;
            io::note(&format!("{found} of {} people found; json: {}", out.len(), p.display()));
        }
        None => {
            io::print(&text)?;
            io::note(&format!("{found} of {} people found", out.len()));
        }
    }
    Ok(())
}

/// A keypoint value: a finite number, or `null` for a missing keypoint (NaN, i.e. confidence 0).
fn keypoint_value(v: &Value) -> Option<f32> {
    if v.is_null() {
        Some(f32::NAN)
    } else {
        io::finite_f32(v)
    }
}

/// The people of an OpenPose-style JSON file, K keypoints (u, v, confidence) each.
fn read_people(path: &Path, k: usize) -> Result<Vec<Vec<[f32; 3]>>> {
    let v = io::read_json(path)?;
    let bad = |what: String| CliError::bad_input(path.display().to_string(), what);
    let people = v
        .get("people")
        .and_then(|p| p.as_array())
        .ok_or_else(|| bad("expected {\"people\": [...]}".into()))?;
    let not_a_number = |i: usize, at: String, x: &Value| {
        bad(format!(
            "person {i}: {at}: expected a finite number (or null for a missing keypoint), found {}",
            io::describe(x)
        ))
    };
    let mut out = Vec::new();
    for (i, person) in people.iter().enumerate() {
        let numbers: Vec<f32> = if let Some(flat) = person.get("pose_keypoints_2d") {
            let flat = flat.as_array().ok_or_else(|| {
                bad(format!(
                    "person {i}: pose_keypoints_2d: expected an array of numbers, found {}",
                    io::describe(flat)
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
                    io::describe(rows)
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
                            io::describe(row)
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

/// A 16-bit single-channel PNG in millimetres as a depth map in metres.
/// A 16-bit single-channel depth PNG of `units_per_metre` units (1000: millimetres).
pub(super) fn read_depth_png(path: &Path, units_per_metre: f64) -> Result<posefuse::rgbd::DepthMap> {
    let img = io::open_image(path)?;
    if img.color() != image::ColorType::L16 {
        return Err(CliError::bad_input(
            path.display().to_string(),
            format!("expected a 16-bit single-channel depth PNG, found {:?}", img.color()),
        ));
    }
    let img = img.to_luma16();
    let (w, h) = img.dimensions();
    posefuse::rgbd::DepthMap::from_u16(w as usize, h as usize, img.as_raw(), units_per_metre as f32)
        .map_err(|e| CliError::from(e).context(path.display().to_string()))
}

fn people_json(people: &[posefuse::rgbd::Person]) -> Value {
    json!({
        "people": people.iter().map(|p| json!({
            "found": p.found,
            "keypoints3d": p.keypoints3d.iter().map(|k| k.to_vec()).collect::<Vec<_>>(),
            "confidence3d": p.confidence3d,
            "root": p.root.map(|r| json!({"depth": r[0], "position": [r[1], r[2], r[3]]})),
        })).collect::<Vec<_>>()
    })
}
