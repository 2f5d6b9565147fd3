//! `posefuse lidar`: LIF-Net's LiDAR preprocessing from a cloud file to `points (1, N, 3)`.

use std::path::PathBuf;

use clap::ArgAction;
use posefuse::engine::DType;

use super::args::{self, Extrinsics, ReportArgs};
use super::error::Result;
use super::io::{self, Inputs};
use super::report;

const CMD: &str = "lidar";

/// `posefuse lidar CLOUD`.
#[derive(clap::Args)]
pub struct LidarArgs {
    /// The point cloud file (.ply, KITTI .bin, .npy).
    #[arg(value_name = "CLOUD")]
    cloud: PathBuf,
    /// Where to write the points (.safetensors).
    #[arg(long, value_name = "PATH", value_parser = args::output_file)]
    output: PathBuf,
    /// Sensor → camera transform: a JSON file (4 rows of 4 numbers, or 16 numbers) or 16
    /// comma-separated numbers, row-major; must be rigid. Default: identity.
    #[arg(long, alias = "extrinsic", value_name = "JSON|16 NUMBERS", value_parser = args::extrinsics)]
    extrinsics: Option<Extrinsics>,
    /// Root point subtracted after the transform.
    #[arg(long, value_name = "X,Y,Z", value_delimiter = ',', value_parser = args::finite, action = ArgAction::Set)]
    root: Option<Vec<f64>>,
    /// Points out (sampled or padded to this count).
    #[arg(long, alias = "points", value_name = "N", default_value = "512", value_parser = args::num_points)]
    num_points: usize,
    /// Noise sigma of padded points (metres).
    #[arg(long, value_name = "SIGMA", default_value = "0.01", value_parser = args::non_negative)]
    noise: f32,
    /// Seed of the sampling and padding.
    #[arg(long, value_name = "N", default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    report: ReportArgs,
}

/// Runs the command.
pub fn run(a: LidarArgs) -> Result<()> {
    let mut settings = posefuse::lidar::Preprocess {
        num_points: a.num_points,
        noise_sigma: a.noise,
        seed: a.seed,
        ..Default::default()
    };
    if let Some(r) = &a.root {
        settings.root = args::exactly::<3, f64>(CMD, "--root", "X,Y,Z", r)?.map(|x| x as f32);
    }
    let mut inputs = Inputs::new();
    inputs.add("the input cloud", &a.cloud);
    if let Some(Extrinsics::File(p)) = &a.extrinsics {
        inputs.add("--extrinsics", p);
    }
    let mut outputs = inputs.check()?;
    outputs.plan(&a.output)?;
    if let Some(e) = &a.extrinsics {
        settings.extrinsic = io::extrinsics(e)?;
    }
    let pc = posefuse::lidar::read_point_cloud(&a.cloud)?;
    let out = posefuse::lidar::preprocess(&pc.points, &settings)?;
    let flat: Vec<f32> = out.points.iter().flatten().copied().collect();
    let n = a.num_points;
    let file = io::safetensors_bytes(&[("points".into(), vec![1, n, 3], DType::F32, io::f32_bytes(&flat))])?;
    outputs.stage(&a.output, &file)?;
    outputs.commit()?;
    if a.report.json() {
        let mut r = report::record(CMD);
        r["cloud"] = a.cloud.display().to_string().into();
        r["output"] = a.output.display().to_string().into();
        r["read"] = pc.points.len().into();
        r["dropped_non_finite"] = out.dropped_non_finite.into();
        r["padded"] = out.padded.into();
        r["points"] = n.into();
        return io::print_json(&r);
    }
    io::print(&format!(
        "{}: {} points read, {} non-finite dropped, {} padded -> {n} points in {}\n",
        a.cloud.display(),
        pc.points.len(),
        out.dropped_non_finite,
        out.padded,
        a.output.display()
    ))
}
