//! `posefuse eval`: MPJPE and PA-MPJPE of predicted joints against ground truth, as a table,
//! JSON or CSV, overall and per joint; with `--metric add,add-s,proj2d,cm-deg` the 6-D
//! object pose metrics of `eval_object`.

use std::path::{Path, PathBuf};

use posefuse::metrics;
use serde_json::{json, Value};

use super::args::{self, TableFormat};
use super::error::{CliError, Result};
use super::eval_object::{self, Metric, ObjectArgs};
use super::io::{self, Inputs};
use super::report;

/// `posefuse eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// Which metrics: mpjpe (joints, the default), object pose metrics (poses files with
    /// rotation (P, 3, 3) and translation (P, 3)), mask-iou (mask (P, H, W)) or ate
    /// (positions (T, 3)).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "mpjpe")]
    metric: Vec<Metric>,
    /// The object's model points (.ply, .npy, KITTI .bin) for add, add-s and proj2d.
    #[arg(long, value_name = "PATH")]
    points: Option<PathBuf>,
    /// Camera intrinsics for proj2d: fx, fy, cx, cy.
    #[arg(long, value_name = "FX,FY,CX,CY", value_delimiter = ',', value_parser = args::finite)]
    intrinsics: Option<Vec<f64>>,
    /// The object's diameter (m) for ADD's 10 % threshold; default: computed from --points.
    #[arg(long, value_name = "M", value_parser = args::positive)]
    diameter: Option<f64>,
    /// ate: align by Kabsch (rotation and translation) instead of Umeyama (with scale).
    #[arg(long)]
    rigid: bool,
    /// Predictions (.safetensors), a (B, J, 3) tensor.
    #[arg(long, value_name = "PATH")]
    pred: PathBuf,
    /// Ground truth (.safetensors), a (B, J, 3) tensor.
    #[arg(long, value_name = "PATH")]
    gt: PathBuf,
    /// Tensor name in both files.
    #[arg(long, value_name = "NAME", default_value = "joints")]
    key: String,
    /// Millimetres per input unit (1000 for metres).
    #[arg(long, value_name = "X", default_value = "1000", value_parser = args::positive)]
    mm_per_unit: f64,
    /// Also report each joint (over the poses).
    #[arg(long)]
    per_joint: bool,
    /// How to print the metrics on standard output.
    #[arg(long, value_enum, default_value_t = TableFormat::Table)]
    format: TableFormat,
    /// Shorthand for --format json.
    #[arg(long, conflicts_with_all = ["format", "csv"])]
    json: bool,
    /// Shorthand for --format csv.
    #[arg(long, conflicts_with = "format")]
    csv: bool,
    /// Also write the JSON record to this file (`-`: standard output, as --json).
    #[arg(long, value_name = "PATH|-", value_parser = args::json_file)]
    output: Option<PathBuf>,
}

/// Mean, median (the upper one of an even count), minimum and maximum, in millimetres.
struct Stats {
    mean: f64,
    median: f64,
    min: f64,
    max: f64,
}

impl Stats {
    fn of(values: &[f64]) -> Stats {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Stats {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            median: v[v.len() / 2],
            min: v[0],
            max: v[v.len() - 1],
        }
    }

    fn to_json(&self) -> Value {
        json!({"mean": self.mean, "median": self.median, "min": self.min, "max": self.max})
    }

    fn csv(&self, joint: &str, metric: &str) -> String {
        format!(
            "{joint},{metric},{},{},{},{}\n",
            self.mean, self.median, self.min, self.max
        )
    }
}

/// The errors of every pose and joint, in millimetres.
struct Errors {
    /// `[pose][joint]`.
    mpjpe: Vec<Vec<f64>>,
    pa_mpjpe: Vec<Vec<f64>>,
}

impl Errors {
    /// Per-pose means, summarised over the poses.
    fn overall(e: &[Vec<f64>]) -> Stats {
        let per_pose: Vec<f64> = e.iter().map(|p| p.iter().sum::<f64>() / p.len() as f64).collect();
        Stats::of(&per_pose)
    }

    /// Joint `j` over the poses.
    fn joint(e: &[Vec<f64>], j: usize) -> Stats {
        Stats::of(&e.iter().map(|p| p[j]).collect::<Vec<_>>())
    }
}

/// Joint sets: one list of (x, y, z) per pose.
type Poses = Vec<Vec<[f32; 3]>>;

fn joint_sets(role: &str, path: &Path, key: &str) -> Result<(Vec<usize>, Poses)> {
    let file = io::open_tensors(role, path)?;
    let (shape, data) = file
        .f32(key)
        .map_err(|e| CliError::from(e).context(path.display().to_string()))?;
    let what = format!("{}: {key}", path.display());
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(CliError::bad_input(
            what,
            format!("expected (B, J, 3), found {shape:?}"),
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        let per = shape[1] * 3;
        return Err(CliError::bad_input(
            what,
            format!(
                "expected finite joints, found {} at pose {}, joint {}, coordinate {}",
                data[i],
                i / per,
                i % per / 3,
                i % 3
            ),
        ));
    }
    let poses = data
        .chunks(shape[1] * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    Ok((shape, poses))
}

/// Runs the command.
pub fn run(a: EvalArgs) -> Result<()> {
    let format = match (a.json, a.csv) {
        (true, _) => TableFormat::Json,
        (_, true) => TableFormat::Csv,
        _ => a.format,
    };
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let format = match &a.output {
        Some(p) if io::is_stdout(p) => TableFormat::Json,
        _ => format,
    };
    if a.metric.iter().any(|m| *m != Metric::Mpjpe) {
        return run_object(&a, format, json_out);
    }
    let mut inputs = Inputs::new();
    inputs.add("--pred", &a.pred).add("--gt", &a.gt);
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref()])?;
    let (ps, pred) = joint_sets("--pred", &a.pred, &a.key)?;
    let (gs, gt) = joint_sets("--gt", &a.gt, &a.key)?;
    if ps != gs {
        return Err(CliError::bad_input(
            &a.key,
            format!("predictions {ps:?} and ground truth {gs:?} differ in shape"),
        ));
    }
    let scale = |v: Vec<f64>| -> Vec<f64> { v.into_iter().map(|x| x * a.mm_per_unit).collect() };
    let mut errors = Errors {
        mpjpe: Vec::new(),
        pa_mpjpe: Vec::new(),
    };
    for (p, g) in pred.iter().zip(&gt) {
        errors.mpjpe.push(scale(metrics::joint_errors(p, g)?));
        errors.pa_mpjpe.push(scale(metrics::pa_joint_errors(p, g)?));
    }
    let (m, pa) = (Errors::overall(&errors.mpjpe), Errors::overall(&errors.pa_mpjpe));
    if !(m.max.is_finite() && pa.max.is_finite()) {
        return Err(CliError::bad_input(
            &a.key,
            format!(
                "MPJPE {} mm, PA-MPJPE {} mm: not finite (coordinates too large for --mm-per-unit {})",
                m.max, pa.max, a.mm_per_unit
            ),
        ));
    }
    let joints = ps[1];
    let per_joint: Vec<(Stats, Stats)> = if a.per_joint {
        (0..joints)
            .map(|j| (Errors::joint(&errors.mpjpe, j), Errors::joint(&errors.pa_mpjpe, j)))
            .collect()
    } else {
        Vec::new()
    };
    let mut record = report::record("eval");
    record["pred"] = a.pred.display().to_string().into();
    record["gt"] = a.gt.display().to_string().into();
    record["key"] = a.key.clone().into();
    record["unit"] = "mm".into();
    record["mm_per_unit"] = a.mm_per_unit.into();
    record["poses"] = ps[0].into();
    record["joints"] = joints.into();
    record["mpjpe"] = m.to_json();
    record["pa_mpjpe"] = pa.to_json();
    record["per_joint"] = if a.per_joint {
        per_joint
            .iter()
            .enumerate()
            .map(|(j, (m, pa))| json!({"joint": j, "mpjpe": m.to_json(), "pa_mpjpe": pa.to_json()}))
            .collect::<Vec<_>>()
            .into()
    } else {
        Value::Null
    };
    if let Some(p) = &json_out {
        outputs.stage(p, io::json_text(&record).as_bytes())?;
        outputs.commit()?;
    }
    match format {
        TableFormat::Json => io::print_json(&record),
        TableFormat::Csv => {
            let mut s = String::from("joint,metric,mean_mm,median_mm,min_mm,max_mm\n");
            s += &m.csv("all", "mpjpe");
            s += &pa.csv("all", "pa_mpjpe");
            for (j, (m, pa)) in per_joint.iter().enumerate() {
                s += &m.csv(&j.to_string(), "mpjpe");
                s += &pa.csv(&j.to_string(), "pa_mpjpe");
            }
            io::print(&s)
        }
        TableFormat::Table => {
            let mut s = format!(
                "{} poses x {joints} joints: MPJPE {:.2} mm, PA-MPJPE {:.2} mm\n\n",
                ps[0], m.mean, pa.mean
            );
            s += &format!(
                "{:<11} {:>10} {:>10} {:>10} {:>10}\n",
                "metric (mm)", "mean", "median", "min", "max"
            );
            for (name, st) in [("MPJPE", &m), ("PA-MPJPE", &pa)] {
                s += &format!(
                    "{name:<11} {:>10.2} {:>10.2} {:>10.2} {:>10.2}\n",
                    st.mean, st.median, st.min, st.max
                );
            }
            if a.per_joint {
                s += &format!(
                    "\n{:<6} {:>10} {:>10} {:>10}\n",
                    "joint", "MPJPE", "PA-MPJPE", "MPJPE max"
                );
                for (j, (m, pa)) in per_joint.iter().enumerate() {
                    s += &format!("{j:<6} {:>10.2} {:>10.2} {:>10.2}\n", m.mean, pa.mean, m.max);
                }
                s += "(millimetres; mean over the poses)\n";
            }
            io::print(&s)
        }
    }
}

/// The object pose metrics: flags checked, inputs, then `eval_object::run`.
fn run_object(a: &EvalArgs, format: TableFormat, json_out: Option<PathBuf>) -> Result<()> {
    const CMD: &str = "eval";
    if a.metric.contains(&Metric::Mpjpe) {
        return Err(CliError::usage(
            CMD,
            "--metric",
            "mpjpe reads joints, the others poses: run them separately",
        ));
    }
    if a.per_joint || format == TableFormat::Csv {
        return Err(CliError::usage(CMD, "--per-joint/--csv", "are for mpjpe"));
    }
    let needs_points = a
        .metric
        .iter()
        .any(|m| matches!(m, Metric::Add | Metric::AddS | Metric::Proj2d));
    if needs_points && a.points.is_none() {
        return Err(CliError::usage(
            CMD,
            "--points",
            "add, add-s and proj2d need the object's model points",
        ));
    }
    let intrinsics = match &a.intrinsics {
        Some(v) => Some(args::exactly::<4, f64>(CMD, "--intrinsics", "FX,FY,CX,CY", v)?),
        None if a.metric.contains(&Metric::Proj2d) => {
            return Err(CliError::usage(CMD, "--intrinsics", "proj2d needs the camera"))
        }
        None => None,
    };
    let oa = ObjectArgs {
        pred: &a.pred,
        gt: &a.gt,
        points: a.points.as_deref(),
        intrinsics,
        diameter: a.diameter,
        metrics: &a.metric,
        rigid: a.rigid,
    };
    let mut inputs = Inputs::new();
    for (role, path) in eval_object::inputs(&oa) {
        inputs.add(role, &path);
    }
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref()])?;
    let record = eval_object::run(&oa, format == TableFormat::Json)?;
    if let Some(p) = &json_out {
        outputs.stage(p, io::json_text(&record).as_bytes())?;
        outputs.commit()?;
    }
    Ok(())
}
