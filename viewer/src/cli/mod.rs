//! The binary's flags: the viewer's own (`--image`, `--depth`, `--points`, `--keypoints`,
//! `--screenshot`, ...) and one subcommand per model with the flags of the `posefuse` command
//! it mirrors, same names and meanings ([`models`]): `pose`, `pose-rgbd`, `keypoints`,
//! `pose-object`. The CLI's output flags (`--output`, `--overlay`, `--mesh`, `--mask`) are not
//! taken: the viewer shows what they would write.

use std::path::PathBuf;

use clap::Parser;

use crate::cloud::Intrinsics;
use crate::frames::Sequence;
use crate::scene::{self, Depth, Image};
use crate::ViewerOptions;

pub mod models;
pub mod parse;

/// A refused command line or input: one line, and the exit code (as `posefuse`'s: 2 usage,
/// 65 an input cannot be decoded or does not fit the model, 66 an input is missing).
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CliError {
    /// The message.
    pub message: String,
    /// The exit code.
    pub code: i32,
}

impl CliError {
    /// A usage error (2).
    pub fn usage(message: impl Into<String>) -> Self {
        CliError {
            message: format!("{} (see 'posefuse-viewer --help')", message.into()),
            code: 2,
        }
    }

    /// An input that cannot be decoded or does not fit (65).
    pub fn bad_input(message: impl Into<String>) -> Self {
        CliError {
            message: message.into(),
            code: 65,
        }
    }

    /// A missing input (66).
    pub fn missing(message: impl Into<String>) -> Self {
        CliError {
            message: message.into(),
            code: 66,
        }
    }
}

impl From<scene::InputError> for CliError {
    fn from(e: scene::InputError) -> Self {
        CliError {
            message: e.message,
            code: e.code,
        }
    }
}

/// The command line.
#[derive(Parser, Debug)]
#[command(
    name = "posefuse-viewer",
    version,
    about = "Interactive viewer for posefuse: the frame with the models' overlays, the depth colour map, the 3-D view, GPU timings",
    after_help = "Examples:\n  posefuse-viewer --image assets/astronaut.png --points cloud.ply\n  posefuse-viewer pose --image frame.png --points person.ply --weights lifnet.safetensors --smpl smpl.safetensors\n  posefuse-viewer pose-object --rgb frame.png --object obj.json --intrinsics 572,573,325,242 --weights pvnet.safetensors"
)]
pub struct Cli {
    /// The frame (PNG or JPEG).
    #[arg(long, value_name = "PNG")]
    pub image: Option<PathBuf>,
    /// A 16-bit single-channel depth PNG, shown with OpenCV's jet colour map.
    #[arg(long, value_name = "PNG")]
    pub depth: Option<PathBuf>,
    /// Depth units per metre (1000: millimetres).
    #[arg(long, default_value_t = 1000.0, value_name = "UNITS")]
    pub depth_scale: f32,
    /// The depth camera's intrinsics in pixels, FX,FY,CX,CY, for the depth's 3-D cloud
    /// (default: fx = fy = the longer side, the principal point at the centre).
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse::intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Option<Intrinsics>,
    /// A point cloud for the 3-D view (.ply, KITTI .bin, .npy).
    #[arg(long, value_name = "FILE")]
    pub points: Option<PathBuf>,
    /// Run BlazePose on the frame (the default when only --image is given).
    #[arg(long)]
    pub keypoints: bool,
    /// Do not run BlazePose.
    #[arg(long, conflicts_with = "keypoints")]
    pub no_keypoints: bool,
    /// The BlazePose models' directory (default: the bundled assets/blazepose).
    #[arg(long, value_name = "DIR")]
    pub models_dir: Option<PathBuf>,
    /// Frames to play: a folder (rgb/, depth/, points/ subfolders paired by name order, or its
    /// images) or a posefuse.frames/1 manifest; the models run on each frame.
    #[arg(long, value_name = "DIR|JSON", global = true)]
    pub sequence: Option<PathBuf>,
    /// Playback rate of --sequence (default: the manifest's, else 10).
    #[arg(long, value_name = "FPS", value_parser = parse::fps, global = true)]
    pub fps: Option<f32>,
    /// Render, write the window's last frame to this PNG and exit (with --frames).
    #[arg(long, value_name = "PNG", global = true)]
    pub screenshot: Option<PathBuf>,
    /// Frames to render after the models finished, before the screenshot.
    #[arg(long, default_value_t = 5, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), global = true)]
    pub frames: u64,
    /// Window size in points, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x800", value_parser = parse::window_size, global = true)]
    pub size: parse::WindowSize,
    /// A model to run (the `posefuse` command of the same name and flags).
    #[command(subcommand)]
    pub command: Option<models::Command>,
}

/// What the binary runs: the viewer's options.
pub fn options(cli: &Cli) -> Result<ViewerOptions, CliError> {
    if let Some(cmd) = &cli.command {
        let top = [
            ("--image", cli.image.is_some()),
            ("--depth", cli.depth.is_some()),
            ("--intrinsics", cli.intrinsics.is_some()),
            ("--points", cli.points.is_some()),
            ("--keypoints", cli.keypoints),
            ("--no-keypoints", cli.no_keypoints),
            ("--models-dir", cli.models_dir.is_some()),
        ];
        if let Some((flag, _)) = top.iter().find(|(_, given)| *given) {
            return Err(CliError::usage(format!(
                "{flag} before the subcommand: give the model's inputs after it (posefuse-viewer {} {flag} ...)",
                cmd.name()
            )));
        }
        let sequence = sequence(cli)?;
        let mut opts = cmd.options(sequence.is_some())?;
        opts.sequence = sequence;
        return Ok(opts);
    }
    let sequence = sequence(cli)?;
    if cli.image.is_none() && cli.depth.is_none() && cli.points.is_none() && sequence.is_none() {
        return Err(CliError::usage(
            "nothing to show: give --image, --depth, --points or --sequence, or a model subcommand",
        ));
    }
    if cli.keypoints && cli.image.is_none() && sequence.is_none() {
        return Err(CliError::usage("--keypoints needs --image or --sequence"));
    }
    if !(cli.depth_scale.is_finite() && cli.depth_scale > 0.0) {
        return Err(CliError::usage("--depth-scale must be a positive number"));
    }
    let image = cli.image.as_deref().map(Image::read).transpose()?;
    let depth = cli
        .depth
        .as_deref()
        .map(|p| Depth::read(p, cli.depth_scale))
        .transpose()?;
    let points = cli
        .points
        .as_deref()
        .map(scene::read_points)
        .transpose()?
        .unwrap_or_default();
    let only_image = cli.depth.is_none() && cli.points.is_none();
    let frames = image.is_some() || sequence.is_some();
    let run_keypoints = frames && !cli.no_keypoints && (cli.keypoints || only_image);
    let models = cli
        .models_dir
        .clone()
        .unwrap_or_else(posefuse::keypoints::default_model_dir);
    if run_keypoints && !models.is_dir() {
        return Err(CliError::missing(format!(
            "{}: no such models directory",
            models.display()
        )));
    }
    Ok(ViewerOptions {
        image,
        depth,
        points,
        keypoints: run_keypoints.then_some(models),
        intrinsics: cli.intrinsics,
        sequence,
        depth_scale: Some(cli.depth_scale),
        ..Default::default()
    })
}

/// `--sequence` read (its files are checked, not decoded), with `--fps` applied.
fn sequence(cli: &Cli) -> Result<Option<Sequence>, CliError> {
    let Some(path) = &cli.sequence else {
        if cli.fps.is_some() {
            return Err(CliError::usage("--fps needs --sequence"));
        }
        return Ok(None);
    };
    let mut seq = Sequence::open(path).map_err(|e| CliError {
        message: e.to_string(),
        code: e.code(),
    })?;
    if let Some(fps) = cli.fps {
        seq.fps = fps;
    }
    Ok(Some(seq))
}
