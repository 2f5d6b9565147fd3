//! `posefuse eval --metric add,add-s,...`: 6-D object pose metrics of predicted poses against
//! ground truth (`posefuse::metrics::object`), as a table or JSON.

use std::path::{Path, PathBuf};

use posefuse::glam::{DMat3, DVec3};
use posefuse::metrics::object::{self, ObjectPose};
use serde_json::{json, Value};

use super::error::{CliError, Result};
use super::io;
use super::report;

/// The metrics `--metric` names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// MPJPE and PA-MPJPE of (B, J, 3) joints (the default).
    Mpjpe,
    /// ADD: mean model-point distance (m); its AUC up to 0.1 m and accuracy below 10 % of
    /// the diameter.
    Add,
    /// ADD-S: the symmetric (nearest-neighbour) form; AUC and accuracy below 2 cm.
    AddS,
    /// 2-D projection error (px, needs --intrinsics); accuracy below 5 px.
    Proj2d,
    /// Rotation (°) and translation (m) errors, and 5 cm 5°.
    CmDeg,
    /// Mask IoU and AP (files with `mask` (P, H, W), object > 0.5).
    MaskIou,
    /// The absolute trajectory error after Umeyama alignment (files with `positions` (T, 3);
    /// `--rigid` for Kabsch, without scale).
    Ate,
}

/// The object-metric inputs `eval` reads.
pub struct ObjectArgs<'a> {
    pub pred: &'a Path,
    pub gt: &'a Path,
    pub points: Option<&'a Path>,
    pub intrinsics: Option<[f64; 4]>,
    pub diameter: Option<f64>,
    pub metrics: &'a [Metric],
    pub rigid: bool,
}

/// A float tensor of a file, with its shape.
fn tensor(role: &str, path: &Path, key: &str) -> Result<(Vec<usize>, Vec<f32>)> {
    let file = io::open_tensors(role, path)?;
    file.f32(key)
        .map_err(|e| CliError::from(e).context(path.display().to_string()))
}

/// One pose of a JSON record: `rotation` (3 rows of 3) and `translation` (3), as
/// `posefuse pose-object` writes them.
fn json_pose(path: &Path, index: usize, v: &Value) -> Result<ObjectPose> {
    let bad = |what: String| CliError::bad_input(path.display().to_string(), format!("pose {index}: {what}"));
    if v.get("found") == Some(&Value::Bool(false)) {
        return Err(bad("not found (\"found\": false): every frame needs a pose".into()));
    }
    let numbers = |key: &str, n: usize| -> Result<Vec<f64>> {
        let flat: Vec<&Value> = match v.get(key) {
            Some(Value::Array(a)) if a.iter().all(Value::is_array) => {
                a.iter().flat_map(|r| r.as_array().into_iter().flatten()).collect()
            }
            Some(Value::Array(a)) => a.iter().collect(),
            _ => return Err(bad(format!("expected `{key}`: {n} numbers"))),
        };
        let out: Option<Vec<f64>> = flat.iter().map(|x| x.as_f64().filter(|f| f.is_finite())).collect();
        match out {
            Some(o) if o.len() == n => Ok(o),
            _ => Err(bad(format!("expected `{key}`: {n} finite numbers"))),
        }
    };
    let m = numbers("rotation", 9)?;
    let t = numbers("translation", 3)?;
    Ok(ObjectPose {
        rotation: DMat3::from_cols_array(&[m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]),
        translation: DVec3::new(t[0], t[1], t[2]),
    })
}

/// Poses of a JSON file: one `pose-object` record, `{"poses": [records]}` or an array of
/// records; `.jsonl`: one record per line.
fn json_poses(path: &Path) -> Result<Vec<ObjectPose>> {
    let records: Vec<Value> = if path.extension().is_some_and(|e| e == "jsonl") {
        let text = std::fs::read_to_string(path).map_err(|source| CliError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        text.lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                posefuse::json::from_str(l).map_err(|e| CliError::bad_input(path.display().to_string(), e.to_string()))
            })
            .collect::<Result<_>>()?
    } else {
        match io::read_json(path)? {
            Value::Array(a) => a,
            Value::Object(o) if o.contains_key("poses") => match o.get("poses") {
                Some(Value::Array(a)) => a.clone(),
                _ => {
                    return Err(CliError::bad_input(
                        path.display().to_string(),
                        "`poses`: expected an array",
                    ))
                }
            },
            one => vec![one],
        }
    };
    if records.is_empty() {
        return Err(CliError::bad_input(path.display().to_string(), "no poses"));
    }
    records.iter().enumerate().map(|(i, r)| json_pose(path, i, r)).collect()
}

/// `rotation (P, 3, 3)` and `translation (P, 3)` of a poses file (safetensors), or the poses
/// of a JSON / JSON Lines file ([`json_poses`]).
fn poses(role: &str, path: &Path) -> Result<Vec<ObjectPose>> {
    if path.extension().is_some_and(|e| e == "json" || e == "jsonl") {
        return json_poses(path);
    }
    let file = io::open_tensors(role, path)?;
    let get = |k: &str| {
        file.f32(k)
            .map_err(|e| CliError::from(e).context(path.display().to_string()))
    };
    let (rs, r) = get("rotation")?;
    let (ts, t) = get("translation")?;
    if rs.len() != 3 || rs[1..] != [3, 3] || ts.len() != 2 || ts[1] != 3 || rs[0] != ts[0] || rs[0] == 0 {
        return Err(CliError::bad_input(
            path.display().to_string(),
            format!("expected rotation (P, 3, 3) and translation (P, 3), P ≥ 1; found {rs:?} and {ts:?}"),
        ));
    }
    Ok((0..rs[0])
        .map(|i| {
            let m: Vec<f64> = r[9 * i..9 * i + 9].iter().map(|&v| v.into()).collect();
            ObjectPose {
                // Row-major in the file.
                rotation: DMat3::from_cols_array(&[m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]),
                translation: DVec3::new(t[3 * i].into(), t[3 * i + 1].into(), t[3 * i + 2].into()),
            }
        })
        .collect())
}

fn summary(v: &[f64]) -> Value {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    json!({"mean": s.iter().sum::<f64>() / s.len() as f64, "median": s[s.len() / 2]})
}

/// Computes the object metrics and prints them (JSON with `json`).
pub fn run(a: &ObjectArgs, json_out: bool) -> Result<Value> {
    let needs_poses = a
        .metrics
        .iter()
        .any(|m| matches!(m, Metric::Add | Metric::AddS | Metric::Proj2d | Metric::CmDeg));
    let (pred, gt) = if needs_poses {
        (poses("--pred", a.pred)?, poses("--gt", a.gt)?)
    } else {
        (Vec::new(), Vec::new())
    };
    if pred.len() != gt.len() {
        return Err(CliError::bad_input(
            "--pred",
            format!("{} predicted poses, {} ground-truth poses", pred.len(), gt.len()),
        ));
    }
    let needs_model = a
        .metrics
        .iter()
        .any(|m| matches!(m, Metric::Add | Metric::AddS | Metric::Proj2d));
    let model: Vec<DVec3> = match (needs_model, a.points) {
        (false, _) => Vec::new(),
        (true, Some(p)) => posefuse::lidar::read_point_cloud(p)?
            .points
            .iter()
            .map(|q| DVec3::new(q[0].into(), q[1].into(), q[2].into()))
            .collect(),
        (true, None) => unreachable!("checked with the flags"),
    };
    let mut record = report::record("eval");
    record["pred"] = a.pred.display().to_string().into();
    record["gt"] = a.gt.display().to_string().into();
    if needs_poses {
        record["poses"] = pred.len().into();
    }
    let mut lines = if needs_poses {
        vec![format!("{} poses", pred.len())]
    } else {
        Vec::new()
    };
    let each = |f: &dyn Fn(&ObjectPose, &ObjectPose) -> Result<f64>| -> Result<Vec<f64>> {
        pred.iter().zip(&gt).map(|(p, g)| f(p, g)).collect()
    };
    for m in a.metrics {
        match m {
            Metric::Mpjpe => {}
            Metric::Add => {
                let e = each(&|p, g| Ok(object::add(&model, p, g)?))?;
                let diameter = a.diameter.unwrap_or_else(|| object::diameter(&model));
                let (auc, acc) = (object::auc(&e, 0.1), object::accuracy(&e, 0.1 * diameter));
                record["add"] =
                    json!({"m": summary(&e), "auc_0.1m": auc, "below_10pct_diameter": acc, "diameter": diameter});
                lines.push(format!(
                    "ADD      mean {:.4} m, AUC {:.4}, < 10 % of {diameter:.4} m: {:.1} %",
                    summary(&e)["mean"],
                    auc,
                    100.0 * acc
                ));
            }
            Metric::AddS => {
                let e = each(&|p, g| Ok(object::add_s(&model, p, g)?))?;
                let (auc, acc) = (object::auc(&e, 0.1), object::accuracy(&e, 0.02));
                record["add_s"] = json!({"m": summary(&e), "auc_0.1m": auc, "below_2cm": acc});
                lines.push(format!(
                    "ADD-S    mean {:.4} m, AUC {:.4}, < 2 cm: {:.1} %",
                    summary(&e)["mean"],
                    auc,
                    100.0 * acc
                ));
            }
            Metric::Proj2d => {
                let k = a.intrinsics.expect("checked with the flags");
                let e = each(&|p, g| Ok(object::projection_error(&model, p, g, k)?))?;
                let acc = object::accuracy(&e, 5.0);
                record["proj2d"] = json!({"px": summary(&e), "below_5px": acc});
                lines.push(format!(
                    "2-D      mean {:.2} px, < 5 px: {:.1} %",
                    summary(&e)["mean"],
                    100.0 * acc
                ));
            }
            Metric::MaskIou => {
                let (ps, pm) = tensor("--pred", a.pred, "mask")?;
                let (gs, gm) = tensor("--gt", a.gt, "mask")?;
                if ps != gs || ps.len() != 3 || ps[0] == 0 {
                    return Err(CliError::bad_input(
                        "mask",
                        format!("expected two (P, H, W) masks of one shape, found {ps:?} and {gs:?}"),
                    ));
                }
                let plane = ps[1] * ps[2];
                let b = |v: &[f32]| v.iter().map(|&x| x > 0.5).collect::<Vec<_>>();
                let ious: Vec<f64> = (0..ps[0])
                    .map(|i| object::mask_iou(&b(&pm[i * plane..(i + 1) * plane]), &b(&gm[i * plane..(i + 1) * plane])))
                    .collect::<std::result::Result<_, _>>()?;
                let ap = object::mask_ap(&ious);
                record["mask"] = json!({"iou": summary(&ious), "ap": ap});
                lines.push(format!("mask     IoU mean {:.4}, AP {:.4}", summary(&ious)["mean"], ap));
            }
            Metric::Ate => {
                let pts = |v: Vec<f32>| -> Vec<DVec3> {
                    v.chunks(3)
                        .map(|c| DVec3::new(c[0].into(), c[1].into(), c[2].into()))
                        .collect()
                };
                let (ps, p) = tensor("--pred", a.pred, "positions")?;
                let (gs, g) = tensor("--gt", a.gt, "positions")?;
                if ps != gs || ps.len() != 2 || ps[1] != 3 {
                    return Err(CliError::bad_input(
                        "positions",
                        format!("expected two (T, 3) trajectories of one shape, found {ps:?} and {gs:?}"),
                    ));
                }
                let e = object::ate(&pts(p), &pts(g), !a.rigid)?;
                record["ate"] = json!({"m": e, "alignment": if a.rigid { "kabsch" } else { "umeyama" }});
                lines.push(format!(
                    "ATE      {e:.4} m ({})",
                    if a.rigid { "Kabsch" } else { "Umeyama, with scale" }
                ));
            }
            Metric::CmDeg => {
                let rot: Vec<f64> = pred
                    .iter()
                    .zip(&gt)
                    .map(|(p, g)| object::rotation_error_deg(&p.rotation, &g.rotation))
                    .collect();
                let tra: Vec<f64> = pred
                    .iter()
                    .zip(&gt)
                    .map(|(p, g)| object::translation_error(p, g))
                    .collect();
                let hit = pred
                    .iter()
                    .zip(&gt)
                    .filter(|(p, g)| object::within_5cm_5deg(p, g))
                    .count() as f64
                    / pred.len() as f64;
                record["cm_deg"] =
                    json!({"rotation_deg": summary(&rot), "translation_m": summary(&tra), "within_5cm_5deg": hit});
                lines.push(format!(
                    "5cm5deg  {:.1} %; rotation median {:.3} deg, translation median {:.4} m",
                    100.0 * hit,
                    summary(&rot)["median"],
                    summary(&tra)["median"]
                ));
            }
        }
    }
    if json_out {
        io::print_json(&record)?;
    } else {
        io::print(&(lines.join("\n") + "\n"))?;
    }
    Ok(record)
}

/// The files the metrics read, for `Inputs`.
pub fn inputs(a: &ObjectArgs) -> Vec<(&'static str, PathBuf)> {
    let mut v = vec![("--pred", a.pred.to_path_buf()), ("--gt", a.gt.to_path_buf())];
    if let Some(p) = a.points {
        v.push(("--points", p.to_path_buf()));
    }
    v
}
