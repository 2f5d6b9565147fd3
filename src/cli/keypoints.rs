//! `posefuse keypoints` (BlazePose on a photo: landmarks as JSON, an overlay, the mask) and
//! `posefuse demo` (the same on the bundled photo, with timings).

use std::path::{Path, PathBuf};
use std::time::Instant;

use posefuse::engine::Gpu;
use posefuse::keypoints::{default_model_dir, BlazePose, KeypointEstimate, LandmarkModel};
use posefuse::models::blazepose::Options;
use posefuse::pose::Frame;

use super::args::{self, ReportArgs};
use super::draw;
use super::error::Result;
use super::io::{self, Inputs};
use super::report::{self, Timings};

/// BlazePose's landmark models, for `--model`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelSize {
    /// pose_landmark_lite (committed).
    Lite,
    /// pose_landmark_full (tools/fetch_blazepose.py, then tools/convert_tflite.py).
    Full,
    /// pose_landmark_heavy (likewise).
    Heavy,
}

impl ModelSize {
    pub fn model(self) -> LandmarkModel {
        match self {
            ModelSize::Lite => LandmarkModel::Lite,
            ModelSize::Full => LandmarkModel::Full,
            ModelSize::Heavy => LandmarkModel::Heavy,
        }
    }
}

/// The model flags `keypoints`, `demo`, `pose` and `pose-rgbd` share.
#[derive(clap::Args, Clone)]
pub struct ModelArgs {
    /// BlazePose landmark model.
    #[arg(long = "model", value_enum, default_value_t = ModelSize::Lite)]
    pub size: ModelSize,
    /// Folder of the converted models (`pose_detection.*`, `pose_landmark_*.*`); default: the
    /// bundled assets/blazepose.
    #[arg(long, value_name = "DIR")]
    pub models_dir: Option<PathBuf>,
}

impl ModelArgs {
    /// The model folder.
    pub fn dir(&self) -> PathBuf {
        self.models_dir.clone().unwrap_or_else(default_model_dir)
    }

    /// Adds the two models' files to the inputs that must exist.
    pub fn inputs(&self, inputs: &mut Inputs) {
        let dir = self.dir();
        for stem in ["pose_detection", self.size.model().stem()] {
            for ext in ["json", "safetensors"] {
                inputs.add("--model", &dir.join(format!("{stem}.{ext}")));
            }
        }
    }

    /// The pipeline on `gpu`.
    pub fn open(&self, gpu: &Gpu, segmentation: bool) -> Result<BlazePose> {
        let mut options = Options::default();
        options.segmentation = segmentation;
        Ok(BlazePose::open(gpu, &self.dir(), self.size.model(), options)?)
    }
}

/// `posefuse keypoints`.
#[derive(clap::Args)]
pub struct KeypointsArgs {
    /// The photo (PNG or JPEG).
    #[arg(long, value_name = "PATH")]
    image: PathBuf,
    /// Write the JSON here; `-` or none: standard output.
    #[arg(long, value_name = "PATH|-", value_parser = args::json_file)]
    output: Option<PathBuf>,
    /// Write the photo with the detections, the ROI, the skeleton and the joints (.png).
    #[arg(long, value_name = "PATH", value_parser = args::png_file)]
    overlay: Option<PathBuf>,
    /// Write the segmentation mask as an 8-bit grey image of the photo's size (.png).
    #[arg(long, value_name = "PATH", value_parser = args::png_file)]
    mask: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
}

/// The photo as an 8-bit RGB frame and the decoded image.
pub fn read_frame(path: &Path) -> Result<(Frame, image::RgbImage)> {
    let rgb = io::open_image(path)?.to_rgb8();
    let (w, h) = rgb.dimensions();
    Ok((Frame::from_rgb8(w as usize, h as usize, rgb.as_raw())?, rgb))
}

/// The JSON record of an estimate.
fn record(kind: &str, image: &Path, model: LandmarkModel, est: &KeypointEstimate, frame: &Frame) -> serde_json::Value {
    let mut r = report::record(kind);
    r["image"] = image.display().to_string().into();
    r["model"] = model.stem().into();
    let body = est.to_json([frame.width, frame.height]);
    for (k, v) in body.as_object().expect("an object") {
        r[k] = v.clone();
    }
    r
}

/// Runs `keypoints`.
pub fn keypoints(a: KeypointsArgs) -> Result<()> {
    let json_out = a.output.clone().filter(|p| !io::is_stdout(p));
    let mut inputs = Inputs::new();
    inputs.add("--image", &a.image);
    a.model.inputs(&mut inputs);
    let mut outputs = inputs.check()?;
    io::plan_outputs(
        &mut outputs,
        &[json_out.as_deref(), a.overlay.as_deref(), a.mask.as_deref()],
    )?;
    let (frame, rgb) = read_frame(&a.image)?;
    let gpu = Gpu::new()?;
    let t = Instant::now();
    let mut bp = a.model.open(&gpu, a.mask.is_some())?;
    let est = bp.estimate(&frame)?;
    let ms = report::ms_since(t);
    let text = io::json_text(&record("keypoints", &a.image, a.model.size.model(), &est, &frame));
    if let Some(p) = &json_out {
        outputs.stage(p, text.as_bytes())?;
    }
    if let Some(p) = &a.overlay {
        outputs.stage(p, &draw::png(draw::keypoints(rgb, &est))?)?;
    }
    if let Some(p) = &a.mask {
        let mask = est
            .pose
            .as_ref()
            .and_then(|p| p.mask.clone())
            .unwrap_or_else(|| vec![0.0; frame.width * frame.height]);
        outputs.stage(p, &draw::mask_png(&mask, frame.width as u32, frame.height as u32)?)?;
    }
    outputs.commit()?;
    if json_out.is_none() {
        io::print(&text)?;
    }
    io::note(&report::adapter_line(&gpu));
    io::note(&format!(
        "{} detection(s), pose {}: load, compile and first estimate {ms:.0} ms",
        est.detections.len(),
        if est.pose.is_some() { "found" } else { "not found" }
    ));
    Ok(())
}

/// `posefuse demo`.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// The photo; default: the bundled assets/astronaut.png (NASA, public domain).
    #[arg(long, value_name = "PATH")]
    image: Option<PathBuf>,
    /// The keypoints JSON.
    #[arg(long, value_name = "PATH", default_value = "demo_keypoints.json", value_parser = args::json_file)]
    output: PathBuf,
    /// The overlay image.
    #[arg(long, value_name = "PATH", default_value = "demo_overlay.png", value_parser = args::png_file)]
    overlay: PathBuf,
    /// Timed estimates after the first.
    #[arg(long, value_name = "N", default_value_t = 3)]
    runs: u32,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    report: ReportArgs,
}

/// Runs `demo`.
pub fn demo(a: DemoArgs) -> Result<()> {
    let image = a.image.clone().unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join("astronaut.png")
    });
    let mut inputs = Inputs::new();
    inputs.add("--image", &image);
    a.model.inputs(&mut inputs);
    let mut outputs = inputs.check()?;
    io::plan_outputs(&mut outputs, &[Some(a.output.as_path()), Some(a.overlay.as_path())])?;
    let (frame, rgb) = read_frame(&image)?;
    let gpu = Gpu::new()?;
    let t = Instant::now();
    let mut bp = a.model.open(&gpu, false)?;
    let est = bp.estimate(&frame)?;
    let cold_ms = report::ms_since(t);
    let mut times = Vec::new();
    for _ in 0..a.runs {
        let t = Instant::now();
        bp.estimate(&frame)?;
        times.push(report::ms_since(t));
    }
    let warm = Timings(times);
    let model = a.model.size.model();
    let data = record("keypoints", &image, model, &est, &frame);
    outputs.stage(&a.output, io::json_text(&data).as_bytes())?;
    outputs.stage(&a.overlay, &draw::png(draw::keypoints(rgb, &est))?)?;
    outputs.commit()?;
    let found = est.pose.is_some();
    if a.report.json() {
        let mut r = report::record("demo");
        r["image"] = image.display().to_string().into();
        r["model"] = model.stem().into();
        r["adapter"] = report::adapter_json(&gpu);
        r["detections"] = est.detections.len().into();
        r["pose_found"] = found.into();
        r["cold_start_ms"] = cold_ms.into();
        r["warm"] = warm.to_json();
        r["keypoints"] = a.output.display().to_string().into();
        r["overlay"] = a.overlay.display().to_string().into();
        return io::print_json(&r);
    }
    let mut s = format!(
        "posefuse demo: BlazePose ({}) on {} ({} × {})\n",
        model.stem(),
        image.display(),
        frame.width,
        frame.height
    );
    s += &format!("{}\n", report::adapter_line(&gpu));
    s += &format!(
        "{} detection(s); pose {}\n",
        est.detections.len(),
        if found { "found" } else { "not found" }
    );
    s += &format!("cold start (load, compile, first estimate): {cold_ms:.1} ms\n");
    if a.runs > 0 {
        s += &format!(
            "warm: {} estimates, median {:.1} ms, min {:.1} ms (upload, detector, landmarks, read-back)\n",
            a.runs,
            warm.median(),
            warm.min()
        );
    }
    s += &format!("wrote {} and {}\n", a.output.display(), a.overlay.display());
    io::print(&s)
}
