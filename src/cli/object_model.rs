//! `posefuse object-keypoints`: a mesh to PVNet's object model file (clean-pvnet's
//! farthest-point keypoints and centre, box corners, diameter; `posefuse::object_model`).

use std::path::PathBuf;

use posefuse::engine::Gpu;
use posefuse::object_model::{self, ObjectModel, ObjectModelOptions};

use super::args;
use super::error::Result;
use super::io::{self, Inputs};

/// `posefuse object-keypoints`.
#[derive(clap::Args)]
pub struct ObjectKeypointsArgs {
    /// The object's mesh: PLY (ASCII or binary little-endian; LINEMOD's models) or OBJ; its
    /// vertices are used.
    #[arg(long, value_name = "PATH", value_parser = args::mesh_file)]
    mesh: PathBuf,
    /// Farthest-point keypoints (the bounding-box centre is added last).
    #[arg(long, value_name = "K", default_value_t = object_model::DEFAULT_NUM_KEYPOINTS, value_parser = args::num_keypoints)]
    num_keypoints: usize,
    /// Multiplies every coordinate into metres: 0.001 for a mesh in millimetres (LINEMOD).
    #[arg(long, value_name = "S", default_value = "1", value_parser = args::positive)]
    scale: f64,
    /// The object's diameter in metres (e.g. the dataset's); default: the largest distance
    /// between two vertices, computed exactly.
    #[arg(long, value_name = "METRES", value_parser = args::positive)]
    diameter: Option<f64>,
    /// The object's name, written to the file.
    #[arg(long, value_name = "NAME")]
    name: Option<String>,
    /// Write the JSON here; `-` or none: standard output.
    #[arg(long, alias = "out", value_name = "PATH|-", value_parser = args::json_file)]
    output: Option<PathBuf>,
}

/// Runs the command.
pub fn run(a: ObjectKeypointsArgs) -> Result<()> {
    let options = ObjectModelOptions {
        num_keypoints: a.num_keypoints,
        scale: a.scale,
        diameter: a.diameter.map(|d| d as f32),
        name: a.name.clone(),
    };
    options.validate()?;
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let mut inputs = Inputs::new();
    inputs.add("--mesh", &a.mesh);
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[json_out.as_deref()])?;
    let points = object_model::read_mesh_points(&a.mesh)?;
    object_model::check_points(&points, &options)?;
    let gpu = Gpu::new()?;
    let model = ObjectModel::from_points(&gpu, &points, &options)?;
    let text = model.to_json_string();
    let summary = format!(
        "{}: {} vertices -> {} keypoints (centre last), diameter {} m",
        a.mesh.display(),
        points.len(),
        model.keypoints3d.len(),
        model.diameter
    );
    match &json_out {
        Some(p) => {
            outputs.stage(p, text.as_bytes())?;
            outputs.commit()?;
            io::note(&format!("{summary}; json: {}", p.display()));
        }
        None => {
            io::print(&text)?;
            io::note(&summary);
        }
    }
    Ok(())
}
