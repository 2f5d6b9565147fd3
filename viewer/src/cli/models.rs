//! The model subcommands, with the flags of `posefuse pose`, `pose-rgbd`, `keypoints` and
//! `pose-object` (names, defaults and meanings; replicated, as the `posefuse` binary's `cli`
//! module is private), read into the viewer's options.

use std::path::{Path, PathBuf};

use posefuse::engine::Weights;
use posefuse::keypoints::LandmarkModel;
use posefuse::lidar::Preprocess;
use posefuse::models::{lifnet, mm_pvnet, pvnet, voxelposenet};
use posefuse::object::{ObjectNetwork, PnpChoice};
use posefuse::object_model::ObjectModel;
use posefuse::pose::LidarSettings;
use serde_json::{json, Value};

use super::parse;
use super::CliError;
use crate::cloud::Intrinsics;
use crate::runs::lifnet::PoseSpec;
use crate::runs::object::ObjectSpec;
use crate::runs::rgbd::RgbdSpec;
use crate::runs::ModelSpec;
use crate::scene::{self, Depth, Image};
use crate::ViewerOptions;

/// A model subcommand.
#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// LIF-Net (`posefuse pose`): image, person box, LiDAR points → SMPL body; the modality
    /// toggle re-runs it per modality.
    Pose(PoseArgs),
    /// VoxelPoseNet-SE (`posefuse pose-rgbd`): depth + 2-D keypoints → 3-D keypoints.
    PoseRgbd(PoseRgbdArgs),
    /// BlazePose (`posefuse keypoints`): landmarks on a photo.
    Keypoints(KeypointsArgs),
    /// PVNet / mm-PVNet (`posefuse pose-object`): colour (+ depth) frame → the object's pose.
    PoseObject(PoseObjectArgs),
}

/// BlazePose's landmark models, for `--model`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelSize {
    /// pose_landmark_lite (committed).
    Lite,
    /// pose_landmark_full.
    Full,
    /// pose_landmark_heavy.
    Heavy,
}

/// The BlazePose flags `keypoints`, `pose` and `pose-rgbd` share.
#[derive(clap::Args, Clone, Debug)]
pub struct DetectorArgs {
    /// BlazePose landmark model.
    #[arg(long = "model", value_enum, default_value_t = ModelSize::Lite)]
    pub landmarks: ModelSize,
    /// Folder of the converted models; default: the bundled assets/blazepose.
    #[arg(long, value_name = "DIR")]
    pub models_dir: Option<PathBuf>,
}

impl DetectorArgs {
    /// The folder (which must exist) and the landmark model.
    pub fn detector(&self) -> Result<(PathBuf, LandmarkModel), CliError> {
        let dir = self
            .models_dir
            .clone()
            .unwrap_or_else(posefuse::keypoints::default_model_dir);
        if !dir.is_dir() {
            return Err(CliError::missing(format!(
                "{}: no such models directory",
                dir.display()
            )));
        }
        let model = match self.landmarks {
            ModelSize::Lite => LandmarkModel::Lite,
            ModelSize::Full => LandmarkModel::Full,
            ModelSize::Heavy => LandmarkModel::Heavy,
        };
        Ok((dir, model))
    }
}

/// `--modality`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModalityFlag {
    /// Image and LiDAR (LIF-Net).
    Fusion,
    /// The image only (HMR2.0).
    Image,
    /// The LiDAR points only.
    Lidar,
}

impl ModalityFlag {
    fn modality(self) -> lifnet::Modality {
        match self {
            ModalityFlag::Fusion => lifnet::Modality::Fusion,
            ModalityFlag::Image => lifnet::Modality::Image,
            ModalityFlag::Lidar => lifnet::Modality::Lidar,
        }
    }
}

/// `posefuse-viewer pose`: `posefuse pose`'s inputs.
#[derive(clap::Args, Debug)]
pub struct PoseArgs {
    /// The camera frame (PNG or JPEG, any size; the person is cropped on the GPU).
    #[arg(long, value_name = "PATH")]
    pub image: Option<PathBuf>,
    /// The person's box in frame pixels; default: BlazePose finds the person.
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse::exactly::<4>, allow_hyphen_values = true)]
    pub bbox: Option<[f64; 4]>,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// The person's LiDAR points (.ply, KITTI .bin, .npy).
    #[arg(long, value_name = "PATH")]
    pub points: Option<PathBuf>,
    /// Sensor → camera transform: a JSON file (4 rows of 4 numbers, or 16 numbers) or 16
    /// comma-separated numbers, row-major; must be rigid. Default: identity.
    #[arg(long, value_name = "JSON|16 NUMBERS", allow_hyphen_values = true)]
    pub extrinsics: Option<String>,
    /// The root subtracted from the points (camera frame); default: their centroid.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse::exactly::<3>, allow_hyphen_values = true)]
    pub root: Option<[f64; 3]>,
    /// The lifnet JSON config; default `{"vit": "huge"}` (LIF-Net as published).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// Override the config's fusion.modality (the modality first shown; the toggle runs the others).
    #[arg(long, value_enum)]
    pub modality: Option<ModalityFlag>,
    /// Weights (.safetensors); repeat to merge several files.
    #[arg(long, value_name = "PATH", required = true)]
    pub weights: Vec<PathBuf>,
    /// A converted SMPL model file: adds the body, joints, 2-D joints and the mesh.
    #[arg(long, value_name = "PATH")]
    pub smpl: Option<PathBuf>,
    /// LiDAR points the model takes (sampled or padded to this count).
    #[arg(long, value_name = "N", default_value = "512", value_parser = parse::num_points)]
    pub num_points: usize,
    /// Seed of the point sampling and padding.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
}

/// `posefuse-viewer pose-rgbd`: `posefuse pose-rgbd`'s inputs.
#[derive(clap::Args, Debug)]
pub struct PoseRgbdArgs {
    /// Depth image: 16-bit single-channel PNG in millimetres (0 = no depth).
    #[arg(long, value_name = "PATH")]
    pub depth: PathBuf,
    /// 2-D keypoints: OpenPose JSON, K = the config's num_keypoints per person.
    #[arg(long, value_name = "PATH", required_unless_present = "rgb", conflicts_with = "rgb")]
    pub keypoints: Option<PathBuf>,
    /// The colour frame registered to the depth (same size): BlazePose's COCO-18 keypoints.
    #[arg(long, value_name = "PATH")]
    pub rgb: Option<PathBuf>,
    #[command(flatten)]
    pub detector: DetectorArgs,
    /// Camera intrinsics in pixels: fx, fy positive, cx, cy finite.
    #[arg(long, required = true, value_name = "FX,FY,CX,CY", value_parser = parse::intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Intrinsics,
    /// Network weights (.safetensors); repeat to merge several files.
    #[arg(long, value_name = "PATH", required = true)]
    pub weights: Vec<PathBuf>,
    /// The voxelposenet JSON config (default: the paper's S = 64, K = 18).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
}

/// `posefuse-viewer keypoints`: `posefuse keypoints`'s inputs.
#[derive(clap::Args, Debug)]
pub struct KeypointsArgs {
    /// The photo (PNG or JPEG); with --sequence, the sequence's frames instead.
    #[arg(long, value_name = "PATH")]
    pub image: Option<PathBuf>,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// `--model` of `pose-object`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectModelKind {
    /// PVNet on the colour frame.
    Rgb,
    /// mm-PVNet on the colour frame and the registered depth.
    Rgbd,
}

/// `--pnp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PnpFlag {
    /// Uncertainty PnP when the voting estimates covariances.
    Auto,
    /// EPnP then Levenberg–Marquardt on the plain reprojection error.
    Iterative,
    /// clean-pvnet's uncertainty-driven PnP.
    Uncertainty,
}

/// `posefuse-viewer pose-object`: `posefuse pose-object`'s inputs.
#[derive(clap::Args, Debug)]
pub struct PoseObjectArgs {
    /// The colour frame (PNG / JPEG; width and height multiples of 8).
    #[arg(long, value_name = "PATH")]
    pub rgb: PathBuf,
    /// The registered depth: a 16-bit single-channel PNG (millimetres unless --depth-scale).
    #[arg(long, value_name = "PATH")]
    pub depth: Option<PathBuf>,
    /// Depth PNG units per metre (1000: millimetres).
    #[arg(long, value_name = "UNITS", default_value_t = 1000.0, value_parser = parse::positive)]
    pub depth_scale: f64,
    /// Camera intrinsics in pixels: fx, fy positive, cx, cy finite.
    #[arg(long, required = true, value_name = "FX,FY,CX,CY", value_parser = parse::intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Intrinsics,
    /// The object file (`posefuse object-keypoints`): 3-D keypoints, corners, diameter.
    #[arg(long, value_name = "PATH")]
    pub object: PathBuf,
    /// Network weights (.safetensors); repeat to merge files.
    #[arg(long, value_name = "PATH", required = true)]
    pub weights: Vec<PathBuf>,
    /// The network: `rgb` (PVNet) or `rgbd` (mm-PVNet); default `rgbd` with --depth, else `rgb`.
    #[arg(long, value_enum, value_name = "rgb|rgbd")]
    pub model: Option<ObjectModelKind>,
    /// The network's JSON config (K and the diameter come from the object file when absent).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// How the pose is solved from the voted keypoints.
    #[arg(long, value_enum, default_value_t = PnpFlag::Auto)]
    pub pnp: PnpFlag,
}

impl Command {
    /// The subcommand's name.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Pose(_) => "pose",
            Command::PoseRgbd(_) => "pose-rgbd",
            Command::Keypoints(_) => "keypoints",
            Command::PoseObject(_) => "pose-object",
        }
    }

    /// The viewer's options: the inputs read, the model's spec built (flags first, then files).
    /// `sequence`: frames come from `--sequence`, so `pose` and `keypoints` need no `--image`.
    pub fn options(&self, sequence: bool) -> Result<ViewerOptions, CliError> {
        match self {
            Command::Pose(a) => pose(a, sequence),
            Command::PoseRgbd(a) => pose_rgbd(a),
            Command::Keypoints(a) => {
                let (dir, model) = a.detector.detector()?;
                if a.image.is_none() && !sequence {
                    return Err(CliError::usage("--image: required (or --sequence)"));
                }
                Ok(ViewerOptions {
                    image: a.image.as_deref().map(Image::read).transpose()?,
                    keypoints: Some(dir),
                    landmarks: Some(model),
                    ..Default::default()
                })
            }
            Command::PoseObject(a) => pose_object(a),
        }
    }
}

fn weights(paths: &[PathBuf]) -> Result<Weights, CliError> {
    for p in paths {
        parse::existing("--weights", p)?;
    }
    Weights::open_many(paths).map_err(|e| CliError::bad_input(format!("--weights: {e}")))
}

fn config(flag: &str, path: Option<&Path>, default: Value) -> Result<Value, CliError> {
    path.map_or(Ok(default), |p| parse::read_json(flag, p))
}

fn pose(a: &PoseArgs, sequence: bool) -> Result<ViewerOptions, CliError> {
    if let Some(b) = a.bbox {
        posefuse::models::box_crop::BoxCrop::hmr2(b).map_err(|e| CliError::usage(format!("--bbox: {e}")))?;
    }
    let extrinsic = a.extrinsics.as_deref().map(parse::extrinsics).transpose()?;
    let json = config("--config", a.config.as_deref(), json!({"vit": "huge"}))?;
    let bad_config = |e: String| CliError::bad_input(format!("--config: {e}"));
    let modality = match a.modality {
        Some(m) => m.modality(),
        None => {
            let parsed = lifnet::Config::from_json(&json).map_err(|e| bad_config(e.to_string()))?;
            parsed.fusion.modality
        }
    };
    crate::runs::lifnet::with_modality(&json, modality).map_err(bad_config)?;
    let need = |flag: &str, given: bool| {
        if given {
            Ok(())
        } else {
            let name = crate::runs::lifnet::modality_name(modality);
            Err(CliError::usage(format!("{flag}: required for modality {name}")))
        }
    };
    if modality != lifnet::Modality::Lidar {
        need("--image", a.image.is_some() || sequence)?;
    }
    if modality != lifnet::Modality::Image {
        need("--points", a.points.is_some())?;
    }
    let image = a.image.as_deref().map(Image::read).transpose()?;
    if let (Some(img), Some(b)) = (&image, a.bbox) {
        posefuse::pose::check_box(b, img.width, img.height).map_err(|e| CliError::bad_input(e.to_string()))?;
    }
    let points = a.points.as_deref().map(scene::read_points).transpose()?;
    if let (Some(p), Some(path)) = (&points, &a.points) {
        if p.is_empty() {
            return Err(CliError::bad_input(format!(
                "{}: the point cloud is empty",
                path.display()
            )));
        }
    }
    let mut files = a.weights.clone();
    files.extend(a.smpl.clone());
    let mut lidar = LidarSettings {
        preprocess: Preprocess {
            seed: a.seed,
            ..Default::default()
        },
        root: a
            .root
            .map(|r| posefuse::glam::Vec3::new(r[0] as f32, r[1] as f32, r[2] as f32)),
    };
    if let Some(m) = extrinsic {
        lidar.preprocess.extrinsic = m;
    }
    let spec = PoseSpec {
        config: json,
        modality,
        weights: weights(&files)?,
        bbox: a.bbox,
        detector: match (a.bbox, &a.image) {
            (None, Some(_)) => a.detector.detector()?,
            _ => (PathBuf::new(), LandmarkModel::Lite),
        },
        points: points.clone(),
        lidar,
        num_points: a.num_points,
    };
    Ok(ViewerOptions {
        image,
        points: points.unwrap_or_default(),
        model: Some(ModelSpec::Pose(Box::new(spec))),
        ..Default::default()
    })
}

fn pose_rgbd(a: &PoseRgbdArgs) -> Result<ViewerOptions, CliError> {
    let k = a.intrinsics;
    let intrinsics = [k.fx, k.fy, k.cx, k.cy];
    voxelposenet::check_intrinsics(&intrinsics).map_err(|e| CliError::usage(format!("--intrinsics: {e}")))?;
    let json = config("--config", a.config.as_deref(), json!({}))?;
    let cfg = voxelposenet::Config::from_json(&json).map_err(|e| CliError::bad_input(format!("--config: {e}")))?;
    let depth = Depth::read(&a.depth, 1000.0)?;
    let people = a
        .keypoints
        .as_deref()
        .map(|p| parse::people(p, cfg.num_keypoints))
        .transpose()?;
    let image = match &a.rgb {
        Some(p) => {
            if cfg.num_keypoints != 18 {
                return Err(CliError::bad_input(format!(
                    "{}: BlazePose gives COCO-18 keypoints; the config's num_keypoints is {}",
                    p.display(),
                    cfg.num_keypoints
                )));
            }
            let img = Image::read(p)?;
            if (img.width, img.height) != (depth.width, depth.height) {
                return Err(CliError::bad_input(format!(
                    "{}: {} × {} frame; the depth is {} × {} (register the colour frame to the depth first)",
                    p.display(),
                    img.width,
                    img.height,
                    depth.width,
                    depth.height
                )));
            }
            Some(img)
        }
        None => None,
    };
    let detector = match &a.rgb {
        Some(_) => a.detector.detector()?,
        None => (PathBuf::new(), LandmarkModel::Lite),
    };
    let spec = RgbdSpec {
        config: cfg,
        weights: weights(&a.weights)?,
        people,
        detector,
        intrinsics,
    };
    Ok(ViewerOptions {
        image,
        depth: Some(depth),
        intrinsics: Some(k),
        model: Some(ModelSpec::Rgbd(Box::new(spec))),
        ..Default::default()
    })
}

fn pose_object(a: &PoseObjectArgs) -> Result<ViewerOptions, CliError> {
    let kind = a.model.unwrap_or(if a.depth.is_some() {
        ObjectModelKind::Rgbd
    } else {
        ObjectModelKind::Rgb
    });
    if kind == ObjectModelKind::Rgbd && a.depth.is_none() {
        return Err(CliError::usage("--model: rgbd (mm-PVNet) needs --depth"));
    }
    parse::existing("--object", &a.object)?;
    let object = ObjectModel::from_json_file(&a.object)
        .map_err(|e| CliError::bad_input(format!("{}: {e}", a.object.display())))?;
    let mut json = config("--config", a.config.as_deref(), json!({}))?;
    if !json.is_object() {
        return Err(CliError::bad_input("--config: expected a JSON object"));
    }
    let image = Image::read(&a.rgb)?;
    if image.width % 8 != 0 || image.height % 8 != 0 {
        return Err(CliError::bad_input(format!(
            "{}: {} × {}: PVNet needs width and height multiples of 8 (crop or pad the frame)",
            a.rgb.display(),
            image.width,
            image.height
        )));
    }
    let depth = match (&a.depth, kind) {
        (Some(p), ObjectModelKind::Rgbd) => {
            let d = Depth::read(p, a.depth_scale as f32)?;
            if (d.width, d.height) != (image.width, image.height) {
                return Err(CliError::bad_input(format!(
                    "{}: {} × {} depth; the frame is {} × {} (register the depth to the colour frame first)",
                    p.display(),
                    d.width,
                    d.height,
                    image.width,
                    image.height
                )));
            }
            Some(d)
        }
        _ => None,
    };
    // As `posefuse pose-object`: K from the object file, the diameter for mm-PVNet, PVNet's
    // voting with its uncertainty unless the config says.
    let k = object.keypoints3d.len();
    match json.get("num_keypoints").and_then(Value::as_u64) {
        Some(c) if c as usize != k => {
            return Err(CliError::bad_input(format!(
                "{}: {k} keypoints; the config's num_keypoints is {c}",
                a.object.display()
            )))
        }
        Some(_) => {}
        None => json["num_keypoints"] = k.into(),
    }
    let bad_config = |e: posefuse::models::ModelError| CliError::bad_input(format!("--config: {e}"));
    let network = match kind {
        ObjectModelKind::Rgb => {
            let mut c = pvnet::Config::from_json(&json).map_err(bad_config)?;
            if json.pointer("/voting/uncertainty").is_none() {
                c.voting.uncertainty = true;
            }
            ObjectNetwork::Pvnet(c)
        }
        ObjectModelKind::Rgbd => {
            if json.get("diameter").is_none() {
                json["diameter"] = (object.diameter as f64).into();
            }
            ObjectNetwork::MmPvnet(mm_pvnet::Config::from_json(&json).map_err(bad_config)?)
        }
    };
    let pnp = match a.pnp {
        PnpFlag::Auto => PnpChoice::Auto,
        PnpFlag::Iterative => PnpChoice::Iterative,
        PnpFlag::Uncertainty => PnpChoice::Uncertainty,
    };
    let i = a.intrinsics;
    let spec = ObjectSpec {
        network,
        weights: weights(&a.weights)?,
        object,
        intrinsics: posefuse::geometry::pnp::Intrinsics {
            fx: i.fx as f64,
            fy: i.fy as f64,
            cx: i.cx as f64,
            cy: i.cy as f64,
        },
        pnp,
    };
    Ok(ViewerOptions {
        image: Some(image),
        depth,
        intrinsics: Some(i),
        model: Some(ModelSpec::Object(Box::new(spec))),
        ..Default::default()
    })
}
