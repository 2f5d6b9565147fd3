//! `posefuse pose-object --model densefusion | dttdnet`: the colour frame, the registered
//! depth and the object's mask (or box) through [`posefuse::object_dense`] to the object's
//! pose (the PVNet path's JSON fields where they mean the same), with an optional overlay:
//! the crop, the selected point, the posed box of `--object` (or the object's axes).

use posefuse::engine::Gpu;
use posefuse::geometry::pnp::Intrinsics;
use posefuse::models::{densefusion, dttdnet};
use posefuse::object_dense::{DenseFrame, DenseNetwork, DensePose, DensePoseEstimator, ObjectRegion};
use posefuse::object_model::ObjectModel;
use serde_json::{json, Value};

use super::draw;
use super::error::{CliError, Result};
use super::io::{self, Inputs};
use super::pose_object::{
    draw_box, intrinsics_flag, read_registered_depth, write_record, ObjectModelKind, PoseObjectArgs,
};
use super::report;

const CMD: &str = "pose-object";
/// DenseFusion's N without `--points` (LINEMOD's `num_points`).
const DENSEFUSION_POINTS: usize = 500;
/// Length of the drawn axes without an object file, metres.
const AXIS: f32 = 0.05;

/// Runs `pose-object` for DenseFusion or DTTDNet.
pub(super) fn run(a: PoseObjectArgs) -> Result<()> {
    let i = intrinsics_flag(&a.intrinsics)?;
    let Some(depth_path) = a.depth.clone() else {
        return Err(CliError::usage(
            CMD,
            "--depth",
            "DenseFusion and DTTDNet need the depth",
        ));
    };
    let bbox = match (&a.mask, &a.bbox) {
        (None, None) => {
            return Err(CliError::usage(CMD, "--mask", "give the object's --mask or its --box"));
        }
        (_, Some(b)) => {
            let b = super::args::exactly::<4, usize>(CMD, "--box", "X0,Y0,X1,Y1", b)?;
            if b[0] >= b[2] || b[1] >= b[3] {
                return Err(CliError::usage(CMD, "--box", "needs x0 < x1 and y0 < y1"));
            }
            Some(b)
        }
        (Some(_), None) => None,
    };
    let Some(object_index) = a.object_index else {
        return Err(CliError::usage(
            CMD,
            "--object-index",
            "DenseFusion and DTTDNet need the object's index",
        ));
    };
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let mut inputs = Inputs::new();
    inputs
        .add("--rgb", &a.rgb)
        .add("--depth", &depth_path)
        .add_opt("--mask", a.mask.as_deref())
        .add_opt("--object", a.object.as_deref())
        .add_opt("--config", a.config.as_deref());
    for w in &a.weights {
        inputs.add("--weights", w);
    }
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref(), a.overlay.as_deref()])?;

    let config = match &a.config {
        Some(p) => io::read_json(p)?,
        None => json!({}),
    };
    if a.points == Some(0) {
        return Err(CliError::usage(CMD, "--points", "needs at least 1 point"));
    }
    let network = match a.model {
        Some(ObjectModelKind::Dttdnet) => DenseNetwork::DttdNet(dttdnet::Config::from_json(&config)?),
        _ => DenseNetwork::DenseFusion {
            config: densefusion::Config::from_json(&config)?,
            num_points: a.points.unwrap_or(DENSEFUSION_POINTS),
        },
    };
    if let Some(n) = a.points.filter(|&n| n != network.num_points()) {
        return Err(CliError::usage(
            CMD,
            "--points",
            format!(
                "{n}: DTTDNet samples its config's num_points = {} (its filter is sized for it)",
                network.num_points()
            ),
        ));
    }
    let num_obj = network.num_obj();
    if object_index >= num_obj {
        return Err(CliError::usage(
            CMD,
            "--object-index",
            format!(
                "{object_index} is not among the network's {num_obj} objects (0 to {})",
                num_obj - 1
            ),
        ));
    }
    let object = a.object.as_deref().map(ObjectModel::from_json_file).transpose()?;
    let rgb = io::open_image(&a.rgb)?.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let depth = read_registered_depth(&depth_path, a.depth_scale, w, h)?;
    let mask = match &a.mask {
        Some(p) => {
            let m = io::open_image(p)?.to_luma16();
            if (m.width() as usize, m.height() as usize) != (w, h) {
                return Err(CliError::bad_input(
                    p.display().to_string(),
                    format!("{} × {} mask; the frame is {w} × {h}", m.width(), m.height()),
                ));
            }
            Some(m.as_raw().iter().map(|&v| v != 0).collect::<Vec<bool>>())
        }
        None => None,
    };
    let region = match (&mask, bbox) {
        (Some(m), _) => ObjectRegion::Mask(m),
        (None, Some(b)) => ObjectRegion::Box(b),
        (None, None) => unreachable!("checked above"),
    };
    let weights = io::open_weights(&a.weights)?;
    let gpu = Gpu::new()?;
    let model = network.name();
    let mut est = DensePoseEstimator::new(&gpu, network, weights, a.seed)?;
    let frame = DenseFrame {
        width: w,
        height: h,
        rgb: rgb.as_raw(),
        depth: &depth,
        intrinsics: i.map(|v| v as f32),
        region,
        object: object_index,
    };
    let pose = est.estimate(&frame).map_err(|e| CliError::from(e).context(model))?;
    let mut record = pose_json(&pose);
    record["schema"] = report::record(CMD)["schema"].clone();
    record["model"] = model.into();
    record["image"] = json!({"path": a.rgb.display().to_string(), "width": w, "height": h});
    record["intrinsics"] = json!(i);
    record["object_index"] = object_index.into();
    record["seed"] = a.seed.into();
    if let Some(name) = object.as_ref().and_then(|o| o.name.clone()) {
        record["object"] = name.into();
    }
    if let Some(path) = &a.overlay {
        let k = Intrinsics {
            fx: i[0],
            fy: i[1],
            cx: i[2],
            cy: i[3],
        };
        outputs.stage(path, &draw::png(overlay(rgb, &pose, object.as_ref(), &k))?)?;
    }
    let text = io::json_text(&record);
    let t = pose.translation;
    let summary = format!(
        "{model}: object at ({:.3}, {:.3}, {:.3}) m, confidence {:.3}; {:.0} ms on the GPU, {:.0} ms refining",
        t.x, t.y, t.z, pose.confidence, pose.timings[1], pose.timings[2]
    );
    write_record(outputs, json_out.as_deref(), &text, &summary)
}

/// The pose's JSON fields (`found`, `rotation` rows, `translation`, `timings_ms` as the PVNet
/// path writes them).
pub fn pose_json(p: &DensePose) -> Value {
    let rows: Vec<[f64; 3]> = (0..3).map(|r| p.rotation.row(r).to_array()).collect();
    json!({
        "found": true,
        "rotation": rows,
        "translation": p.translation.to_array(),
        "quaternion": p.quaternion,
        "confidence": p.confidence,
        "point_index": p.index,
        "point": p.point,
        "estimate": {"quaternion": p.estimate.rotation, "translation": p.estimate.translation},
        "refine_iterations": p.refine_iterations,
        "crop": [p.crop.cmin, p.crop.rmin, p.crop.cmax, p.crop.rmax],
        "mask_pixels": p.mask_pixels,
        "timings_ms": {"prepare": p.timings[0], "gpu": p.timings[1], "refine": p.timings[2]},
    })
}

/// The crop (blue), the posed box of the object file or else the object's axes (x red, y
/// green, z blue), the selected point (yellow).
fn overlay(
    mut img: image::RgbImage,
    pose: &DensePose,
    object: Option<&ObjectModel>,
    k: &Intrinsics,
) -> image::RgbImage {
    let c = pose.crop;
    draw::rect(
        &mut img,
        [c.cmin as f64, c.rmin as f64, c.cmax as f64, c.rmax as f64],
        [60, 120, 240],
    );
    let corners: &[posefuse::glam::Vec3] = object.map_or(&[], |o| &o.corners3d[..]);
    let proj = draw_box(&mut img, pose.rotation, pose.translation, corners, k);
    if object.is_none() {
        let axes = [
            (posefuse::glam::Vec3::X, [230, 40, 40]),
            (posefuse::glam::Vec3::Y, [40, 220, 60]),
            (posefuse::glam::Vec3::Z, [60, 120, 240]),
        ];
        if let Some(o) = proj(posefuse::glam::Vec3::ZERO) {
            for (axis, colour) in axes {
                if let Some(e) = proj(axis * AXIS) {
                    draw::line(&mut img, o, e, colour, 2);
                }
            }
        }
    }
    let p = posefuse::glam::DVec3::from_array(pose.point.map(f64::from));
    if p.z > 1e-9 {
        let uv = posefuse::geometry::pnp::project(k, p);
        draw::dot(&mut img, [uv.x as f32, uv.y as f32], 3, [250, 220, 40]);
    }
    img
}
