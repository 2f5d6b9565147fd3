//! Flag types shared by the commands: the closed choices (`ValueEnum`, so `--help` lists
//! them and shells complete them), value parsers that check a flag before anything is
//! read, and the flag groups several commands flatten in.
//!
//! A parser's error becomes clap's usage error (exit 2) naming the flag and the value.

use std::path::PathBuf;
use std::sync::OnceLock;

use clap::builder::PossibleValue;
use clap::ValueEnum;
use posefuse::models;

use super::error::{CliError, Result};

/// A registered model (`posefuse::models::registry`, the one list of models), as a closed
/// choice whose help is the model's summary.
#[derive(Clone, Copy)]
pub struct ModelName(pub &'static models::registry::Registered);

impl std::fmt::Debug for ModelName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0.name)
    }
}

impl ModelName {
    /// The registry name.
    pub fn name(self) -> &'static str {
        self.0.name
    }
}

impl ValueEnum for ModelName {
    fn value_variants<'a>() -> &'a [Self] {
        static ALL: OnceLock<Vec<ModelName>> = OnceLock::new();
        ALL.get_or_init(|| models::registry::REGISTRY.iter().map(ModelName).collect())
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.0.name).help(self.0.summary))
    }
}

/// A ViT size (the timm presets at patch 16).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum VitSize {
    /// ViT-S/16: 384 wide, 12 blocks, 6 heads.
    #[value(alias = "s")]
    Small,
    /// ViT-B/16: 768 wide, 12 blocks, 12 heads.
    #[value(alias = "b")]
    Base,
    /// ViT-L/16: 1024 wide, 24 blocks, 16 heads.
    #[value(alias = "l")]
    Large,
    /// ViT-H/16: 1280 wide, 32 blocks, 16 heads.
    #[value(alias = "h")]
    Huge,
}

impl VitSize {
    /// The preset's name (`models::vit::Config::preset`).
    pub fn name(self) -> &'static str {
        match self {
            VitSize::Small => "small",
            VitSize::Base => "base",
            VitSize::Large => "large",
            VitSize::Huge => "huge",
        }
    }
}

/// LIF-Net's `fusion.modality`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Modality {
    /// Image tokens refined by cross-attention to the LiDAR tokens (LIF-Net).
    Fusion,
    /// The image alone (HMR2.0); no points needed.
    Image,
    /// The projected LiDAR tokens alone; no image needed.
    Lidar,
}

impl Modality {
    /// The config's spelling.
    pub fn name(self) -> &'static str {
        match self {
            Modality::Fusion => "fusion",
            Modality::Image => "image",
            Modality::Lidar => "lidar",
        }
    }

    /// From the parsed config.
    pub fn of(m: models::lifnet::Modality) -> Self {
        match m {
            models::lifnet::Modality::Fusion => Modality::Fusion,
            models::lifnet::Modality::Image => Modality::Image,
            models::lifnet::Modality::Lidar => Modality::Lidar,
        }
    }
}

/// How a report is printed on standard output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ReportFormat {
    /// Lines for people.
    Text,
    /// One JSON record (with a `schema` field).
    Json,
}

/// How a table of numbers is printed on standard output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TableFormat {
    /// Aligned columns for people.
    Table,
    /// One JSON record (with a `schema` field).
    Json,
    /// Comma-separated values with a header line.
    Csv,
}

/// `--format` / `--json` of the commands that print a report.
#[derive(Clone, Debug, clap::Args)]
pub struct ReportArgs {
    /// How to print the report on standard output.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,
    /// Shorthand for --format json: stdout then holds one JSON record and nothing else.
    #[arg(long, conflicts_with = "format")]
    pub json: bool,
}

impl ReportArgs {
    /// Whether the report is JSON.
    pub fn json(&self) -> bool {
        self.json || self.format == ReportFormat::Json
    }
}

/// `--profile` / `--trace` of the commands that can time each node.
#[derive(Clone, Debug, clap::Args)]
pub struct ProfileArgs {
    /// Time every node of a warm run on the GPU (timestamp queries) and report per op, per
    /// stage and the slowest nodes.
    #[arg(long)]
    pub profile: bool,
    /// Write that profile as a Chrome trace (chrome://tracing, Perfetto): one event per node
    /// and per stage. Implies --profile.
    #[arg(long, value_name = "PATH", value_parser = output_file)]
    pub trace: Option<PathBuf>,
}

impl ProfileArgs {
    /// Whether a profiled run is wanted.
    pub fn enabled(&self) -> bool {
        self.profile || self.trace.is_some()
    }
}

/// A row-major 4×4 sensor → camera transform: a JSON file, or 16 numbers on the command line.
#[derive(Clone, Debug)]
pub enum Extrinsics {
    /// A JSON file (4 rows of 4 numbers, or 16 numbers), read and checked with the inputs.
    File(PathBuf),
    /// 16 numbers given inline, already checked (finite and rigid).
    Inline([[f32; 4]; 4]),
}

/// `--extrinsics`: a value whose comma-separated fields are all numbers is the matrix itself
/// (exactly 16, finite, rigid); anything else is the path of a JSON file (`./5` for a file
/// called `5`).
pub fn extrinsics(text: &str) -> std::result::Result<Extrinsics, String> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    let numbers: Option<Vec<f32>> = fields.iter().map(|f| f.parse::<f32>().ok()).collect();
    let Some(v) = numbers else {
        return Ok(Extrinsics::File(PathBuf::from(text)));
    };
    if v.len() != 16 {
        return Err(format!(
            "expected 16 comma-separated numbers (a row-major 4x4 matrix) or a JSON file, found {} numbers",
            v.len()
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(format!("entry {i}: expected a finite number, found {}", fields[i]));
    }
    let mut m = [[0f32; 4]; 4];
    for (i, x) in v.iter().enumerate() {
        m[i / 4][i % 4] = *x;
    }
    posefuse::lidar::check_extrinsic(&m).map_err(|e| e.to_string())?;
    Ok(Extrinsics::Inline(m))
}

/// A LiDAR point count: 1 to `posefuse::lidar::MAX_POINTS`.
pub fn num_points(text: &str) -> std::result::Result<usize, String> {
    let n: usize = text.trim().parse().map_err(|e| format!("{e}"))?;
    posefuse::pose::check_num_points(n).map_err(|e| e.to_string())?;
    Ok(n)
}

/// A farthest-point keypoint count for `object-keypoints`: 3 to
/// `posefuse::object_model::MAX_KEYPOINTS` (the centre is added after them).
pub fn num_keypoints(text: &str) -> std::result::Result<usize, String> {
    let n: usize = text.trim().parse().map_err(|e| format!("{e}"))?;
    let lo = posefuse::object_model::MIN_KEYPOINTS - 1;
    let hi = posefuse::object_model::MAX_KEYPOINTS;
    if (lo..=hi).contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "expected {lo} to {hi} (the centre is added, for at least {} keypoints), found {n}",
            lo + 1
        ))
    }
}

/// A finite number greater than zero.
pub fn positive(text: &str) -> std::result::Result<f64, String> {
    let x: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("expected a finite number > 0, found {x}"))
    }
}

/// A finite number, zero or more.
pub fn non_negative(text: &str) -> std::result::Result<f32, String> {
    let x: f32 = text.trim().parse().map_err(|e| format!("{e}"))?;
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("expected a finite number ≥ 0, found {x}"))
    }
}

/// A finite number (an element of a comma list).
pub fn finite(text: &str) -> std::result::Result<f64, String> {
    let x: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    if x.is_finite() && (x as f32).is_finite() {
        Ok(x)
    } else {
        Err(format!("expected a finite number, found {text}"))
    }
}

fn with_extension(text: &str, what: &str, allowed: &[&str]) -> std::result::Result<PathBuf, String> {
    let path = PathBuf::from(text);
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext {
        Some(e) if allowed.contains(&e.as_str()) => Ok(path),
        _ => Err(format!(
            "{text}: extension: expected {} ({what})",
            allowed.iter().map(|e| format!(".{e}")).collect::<Vec<_>>().join(" or ")
        )),
    }
}

/// A mesh file: `.obj` or `.ply` (`posefuse::mesh::MeshFormat`).
pub fn mesh_file(text: &str) -> std::result::Result<PathBuf, String> {
    posefuse::mesh::MeshFormat::from_path(text).map_err(|e| e.to_string())?;
    Ok(PathBuf::from(text))
}

/// An image written by the command: `.png`.
pub fn png_file(text: &str) -> std::result::Result<PathBuf, String> {
    with_extension(text, "a PNG image", &["png"])
}

/// A JSON file written by the command (any name; `-` is standard output where allowed).
pub fn json_file(text: &str) -> std::result::Result<PathBuf, String> {
    if text.is_empty() {
        return Err("expected a path".into());
    }
    Ok(PathBuf::from(text))
}

/// A file written by the command where standard output is not an option (safetensors, a
/// trace beside the report): any name but `-`.
pub fn output_file(text: &str) -> std::result::Result<PathBuf, String> {
    match text {
        "" => Err("expected a path".into()),
        "-" => Err("standard output is not an output here (it carries the report): give a file path".into()),
        _ => Ok(PathBuf::from(text)),
    }
}

/// `NAME=D0,D1,..`: a named input shape.
pub fn input_shape(text: &str) -> std::result::Result<(String, Vec<usize>), String> {
    let (name, dims) = text
        .split_once('=')
        .ok_or_else(|| "expected NAME=D0,D1,.. (e.g. image=1,3,256,192)".to_string())?;
    if name.is_empty() {
        return Err("expected NAME=D0,D1,.. with a name before '='".into());
    }
    let dims: std::result::Result<Vec<usize>, _> = dims.split(',').map(|d| d.trim().parse::<usize>()).collect();
    Ok((name.to_string(), dims.map_err(|e| format!("dimension: {e}"))?))
}

/// Exactly `N` values of a comma list (clap's `value_delimiter` splits it; the count is
/// checked here, before anything is read).
pub fn exactly<const N: usize, T: Copy>(
    command: &'static str,
    flag: &str,
    names: &str,
    values: &[T],
) -> Result<[T; N]> {
    <[T; N]>::try_from(values).map_err(|_| {
        CliError::usage(
            command,
            flag,
            format!("expected {N} comma-separated numbers {names}, found {}", values.len()),
        )
    })
}

/// Flags whose value is a comma list of numbers that may start with a minus sign
/// (`--root -0.1,0,2`): joined to their flag (`--root=-0.1,0,2`) before clap sees them, so
/// the value is not taken for a flag.
const NUMBER_LIST_FLAGS: &[&str] = &["--bbox", "--root", "--intrinsics", "--extrinsics", "--extrinsic"];

/// The command line with negative number lists joined to their flags (see
/// [`NUMBER_LIST_FLAGS`]); everything after `--` is left as it is.
pub fn join_negative_lists(args: Vec<std::ffi::OsString>) -> Vec<std::ffi::OsString> {
    let is_number_list = |s: &str| s.starts_with('-') && s.split(',').all(|f| f.trim().parse::<f64>().is_ok());
    let mut out = Vec::with_capacity(args.len());
    let mut it = args.into_iter().peekable();
    while let Some(a) = it.next() {
        if a == "--" {
            out.push(a);
            out.extend(it);
            break;
        }
        let flag = a.to_str().filter(|s| NUMBER_LIST_FLAGS.contains(s)).map(str::to_string);
        match (flag, it.peek().and_then(|v| v.to_str()).filter(|v| is_number_list(v))) {
            (Some(flag), Some(value)) => {
                let joined = format!("{flag}={value}");
                it.next();
                out.push(joined.into());
            }
            _ => out.push(a),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn negative_lists_are_joined_to_their_flags_only() {
        let args = |v: &[&str]| v.iter().map(std::ffi::OsString::from).collect::<Vec<_>>();
        assert_eq!(
            join_negative_lists(args(&[
                "pose", "--root", "-1,2,-3", "--bbox", "1,2,3,4", "--seed", "-1"
            ])),
            args(&["pose", "--root=-1,2,-3", "--bbox", "1,2,3,4", "--seed", "-1"])
        );
        assert_eq!(
            join_negative_lists(args(&["pose", "--root", "--weights", "w"])),
            args(&["pose", "--root", "--weights", "w"])
        );
        assert_eq!(
            join_negative_lists(args(&["lidar", "--", "--root", "-1,2,3"])),
            args(&["lidar", "--", "--root", "-1,2,3"])
        );
    }

    #[test]
    fn extrinsics_are_a_file_or_16_rigid_numbers() {
        let identity = "1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1";
        assert!(matches!(extrinsics(identity), Ok(Extrinsics::Inline(m)) if m[3][3] == 1.0));
        assert!(matches!(extrinsics("T.json"), Ok(Extrinsics::File(p)) if p == Path::new("T.json")));
        assert!(extrinsics("1,0,0").unwrap_err().contains("found 3 numbers"));
        assert!(extrinsics("2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1")
            .unwrap_err()
            .contains("rigid"));
        assert!(extrinsics("1,0,0,1e39,0,1,0,0,0,0,1,0,0,0,0,1")
            .unwrap_err()
            .contains("finite"));
    }

    #[test]
    fn counts_and_shapes_are_checked() {
        assert_eq!(num_points("512"), Ok(512));
        assert!(num_points("0").is_err());
        assert!(num_points("1000000000").unwrap_err().contains("11184810"));
        assert_eq!(input_shape("image=1,3,8,8"), Ok(("image".into(), vec![1, 3, 8, 8])));
        assert!(input_shape("image").is_err());
        assert!(positive("0").is_err() && positive("inf").is_err());
        assert!(exactly::<4, f64>("pose", "--bbox", "X0,Y0,X1,Y1", &[1.0, 2.0, 3.0]).is_err());
        assert!(mesh_file("a.stl").unwrap_err().contains("expected .obj or .ply"));
        assert!(png_file("a.PNG").is_ok() && png_file("a.jpg").is_err());
        assert!(output_file("-").is_err());
    }
}
