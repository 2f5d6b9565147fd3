//! `posefuse info` (the adapter) and `posefuse keys` (the weight keys a model loads).

use std::collections::HashMap;
use std::path::PathBuf;

use posefuse::engine::{Gpu, Weights};
use serde_json::{json, Value};

use super::args::{self, ModelName, ReportArgs};
use super::error::Result;
use super::io::{self, Inputs};
use super::report;

/// `posefuse info`.
#[derive(clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    report: ReportArgs,
}

/// Prints the adapter, driver, backend, features and limits.
pub fn info(a: InfoArgs) -> Result<()> {
    let gpu = Gpu::new()?;
    let ad = gpu.adapter();
    let features: Vec<&str> = gpu.features().iter_names().map(|(name, _)| name).collect();
    if a.report.json() {
        let mut r = report::record("info");
        r["adapter"] = report::adapter_json(&gpu);
        r["features"] = features.into();
        r["limits"] = report::limits_json(&gpu.limits());
        return io::print_json(&r);
    }
    let mut s = format!("adapter: {}\n", ad.name);
    s += &format!("driver: {}\n", ad.driver);
    s += &format!("backend: {}\n", ad.backend);
    s += &format!("device type: {}\n", ad.device_type);
    s += &match ad.subgroup_size {
        Some((lo, hi)) => format!("subgroup size: {lo}..{hi}\n"),
        None => "subgroup size: unknown\n".into(),
    };
    s += &format!("timestamps: {}\n", if gpu.supports_timestamps() { "yes" } else { "no" });
    s += &format!("features: {}\n", features.join(" | "));
    s += &format!("limits: {:#?}\n", gpu.limits());
    io::print(&s)
}

/// `posefuse keys MODEL`.
#[derive(clap::Args)]
pub struct KeysArgs {
    /// The model.
    #[arg(value_enum)]
    model: ModelName,
    /// JSON config of the model.
    #[arg(long, value_name = "PATH")]
    config: PathBuf,
    /// An input shape (repeat for several inputs).
    #[arg(long = "input-shape", value_name = "NAME=D0,D1,..", value_parser = args::input_shape)]
    input_shapes: Vec<(String, Vec<usize>)>,
    /// The model file, for models whose sizes come from it (smpl).
    #[arg(long, value_name = "PATH")]
    weights: Option<PathBuf>,
    #[command(flatten)]
    report: ReportArgs,
}

/// Lists every weight key and shape the model loads for the config.
pub fn keys(a: KeysArgs) -> Result<()> {
    Inputs::new()
        .add("--config", &a.config)
        .add_opt("--weights", a.weights.as_deref())
        .check()?;
    let config = io::read_json(&a.config)?;
    let inputs: HashMap<String, Vec<usize>> = a.input_shapes.iter().cloned().collect();
    let file = a.weights.as_deref().map(Weights::open).transpose()?;
    let list = a.model.0.weights(&config, &inputs, file.as_ref())?;
    if a.report.json() {
        let mut r = report::record("keys");
        r["model"] = a.model.name().into();
        r["weights"] = list
            .iter()
            .map(|(k, s)| json!({"key": k, "shape": s}))
            .collect::<Vec<Value>>()
            .into();
        return io::print_json(&r);
    }
    let text: String = list.iter().map(|(k, shape)| format!("{k} {shape:?}\n")).collect();
    io::print(&text)
}
