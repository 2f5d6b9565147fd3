//! `posefuse-viewer`: the frame with BlazePose's overlay, the depth as a colour map, the point
//! cloud in 3-D, the adapter, timings and the engine's memory, in one eframe window whose wgpu
//! device the engine shares.
//!
//! ```text
//! posefuse-viewer --image assets/astronaut.png                      # BlazePose on the frame
//! posefuse-viewer --image frame.png --depth depth.png --points cloud.ply --keypoints
//! xvfb-run -a posefuse-viewer --image assets/astronaut.png --screenshot out.png --frames 10
//! ```
//!
//! Exit codes (as `posefuse`'s): 0 success, 2 usage, 65 an input cannot be decoded, 66 an input
//! is missing, 69 no usable adapter or window (eframe could not start), 70 a wgpu validation
//! error, BlazePose failing or timing out in `--screenshot` mode, 73 the screenshot cannot be
//! written.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use eframe::egui;
use posefuse_viewer::cloud::Intrinsics;
use posefuse_viewer::scene::{self, Depth, Image};
use posefuse_viewer::{Viewer, ViewerOptions};

/// wgpu validation (and other uncaptured) errors seen on the shared device.
static WGPU_ERRORS: AtomicUsize = AtomicUsize::new(0);

/// What `--screenshot` ends with: the report to print, or the exit code and message.
type Outcome = Arc<std::sync::Mutex<Option<Result<String, (i32, String)>>>>;

/// How long `--screenshot` waits for BlazePose before giving up.
const KEYPOINT_TIMEOUT: Duration = Duration::from_secs(300);

#[derive(Parser, Debug)]
#[command(
    name = "posefuse-viewer",
    version,
    about = "Interactive viewer for posefuse: frame + BlazePose overlay, depth colour map, 3-D point cloud",
    after_help = "Example: posefuse-viewer --image assets/astronaut.png --points cloud.ply"
)]
struct Cli {
    /// The frame (PNG or JPEG).
    #[arg(long, value_name = "PNG")]
    image: Option<PathBuf>,
    /// A 16-bit single-channel depth PNG, shown with OpenCV's jet colour map.
    #[arg(long, value_name = "PNG")]
    depth: Option<PathBuf>,
    /// Depth units per metre (1000: millimetres).
    #[arg(long, default_value_t = 1000.0, value_name = "UNITS")]
    depth_scale: f32,
    /// The depth camera's intrinsics in pixels, FX,FY,CX,CY, for the depth's 3-D cloud
    /// (default: fx = fy = the longer side, the principal point at the centre).
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = intrinsics, allow_hyphen_values = true)]
    intrinsics: Option<Intrinsics>,
    /// A point cloud for the 3-D view (.ply, KITTI .bin, .npy).
    #[arg(long, value_name = "FILE")]
    points: Option<PathBuf>,
    /// Run BlazePose on the frame (the default when only --image is given).
    #[arg(long)]
    keypoints: bool,
    /// Do not run BlazePose.
    #[arg(long, conflicts_with = "keypoints")]
    no_keypoints: bool,
    /// The BlazePose models' directory (default: the bundled assets/blazepose).
    #[arg(long, value_name = "DIR")]
    models_dir: Option<PathBuf>,
    /// Render, write the window's last frame to this PNG and exit (with --frames).
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// Frames to render after BlazePose finished, before the screenshot.
    #[arg(long, default_value_t = 5, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    frames: u64,
    /// Window size in points, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x800", value_parser = window_size)]
    size: (f32, f32),
}

fn intrinsics(s: &str) -> Result<Intrinsics, String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or("expected four numbers FX,FY,CX,CY")?;
    match v[..] {
        [fx, fy, cx, cy] if fx > 0.0 && fy > 0.0 => Ok(Intrinsics { fx, fy, cx, cy }),
        [_, _, _, _] => Err("the focal lengths must be positive".into()),
        _ => Err(format!("expected four numbers FX,FY,CX,CY, found {}", v.len())),
    }
}

fn window_size(s: &str) -> Result<(f32, f32), String> {
    let (w, h) = s.split_once('x').ok_or("expected WIDTHxHEIGHT, e.g. 1280x800")?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|v| (64..=16384).contains(v))
            .map(|v| v as f32)
    };
    match (parse(w), parse(h)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err("expected WIDTHxHEIGHT with sides 64 to 16384".into()),
    }
}

fn input<T>(r: Result<T, scene::InputError>) -> T {
    r.unwrap_or_else(|e| fail(e.code, e))
}

fn fail(code: i32, message: impl std::fmt::Display) -> ! {
    eprintln!("error: {message}");
    std::process::exit(code)
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            std::process::exit(0)
        }
        Err(e) => {
            let msg = e.to_string();
            let first = msg
                .lines()
                .next()
                .unwrap_or("bad arguments")
                .trim_start_matches("error: ");
            fail(2, format_args!("{first} (see 'posefuse-viewer --help')"))
        }
    };
    if cli.image.is_none() && cli.depth.is_none() && cli.points.is_none() {
        fail(
            2,
            "nothing to show: give --image, --depth or --points (see 'posefuse-viewer --help')",
        );
    }
    if cli.keypoints && cli.image.is_none() {
        fail(2, "--keypoints needs --image (see 'posefuse-viewer --help')");
    }
    if !(cli.depth_scale.is_finite() && cli.depth_scale > 0.0) {
        fail(
            2,
            "--depth-scale must be a positive number (see 'posefuse-viewer --help')",
        );
    }
    let image = cli.image.as_deref().map(|p| input(Image::read(p)));
    let depth = cli.depth.as_deref().map(|p| input(Depth::read(p, cli.depth_scale)));
    let points = cli
        .points
        .as_deref()
        .map(|p| input(scene::read_points(p)))
        .unwrap_or_default();
    let only_image = cli.depth.is_none() && cli.points.is_none();
    let run_keypoints = image.is_some() && !cli.no_keypoints && (cli.keypoints || only_image);
    let models = cli
        .models_dir
        .clone()
        .unwrap_or_else(posefuse::keypoints::default_model_dir);
    if run_keypoints && !models.is_dir() {
        fail(66, format_args!("{}: no such models directory", models.display()));
    }
    let options = ViewerOptions {
        image,
        depth,
        points,
        keypoints: run_keypoints.then_some(models),
        intrinsics: cli.intrinsics,
    };
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("posefuse-viewer")
            .with_inner_size([cli.size.0, cli.size.1]),
        renderer: eframe::Renderer::Wgpu,
        wgpu_options: eframe::egui_wgpu::WgpuConfiguration {
            wgpu_setup: posefuse_viewer::wgpu_setup(),
            ..Default::default()
        },
        ..Default::default()
    };
    let screenshot = cli.screenshot.clone();
    let frames = cli.frames;
    let outcome: Outcome = Arc::default();
    let outcome_app = outcome.clone();
    let result = eframe::run_native(
        "posefuse-viewer",
        native,
        Box::new(move |cc| {
            let rs = cc
                .wgpu_render_state
                .as_ref()
                .ok_or("eframe gave no wgpu render state")?;
            rs.device.on_uncaptured_error(Arc::new(|e: eframe::wgpu::Error| {
                WGPU_ERRORS.fetch_add(1, Ordering::SeqCst);
                eprintln!("wgpu error: {e}");
            }));
            let viewer = Viewer::new(&cc.egui_ctx, rs, options);
            Ok(Box::new(App {
                viewer,
                smoke: screenshot.map(|path| Smoke {
                    path,
                    frames,
                    after: 0,
                    started: Instant::now(),
                    requested: false,
                    frame_times: Vec::new(),
                    shot: Arc::default(),
                    outcome: outcome_app,
                }),
            }))
        }),
    );
    if let Err(e) = result {
        fail(69, format_args!("the window could not start: {e}"));
    }
    let errors = WGPU_ERRORS.load(Ordering::SeqCst);
    if errors > 0 {
        fail(70, format_args!("{errors} wgpu validation error(s) (above)"));
    }
    let outcome = outcome.lock().expect("not poisoned").take();
    if let Some(r) = outcome {
        match r {
            Ok(report) => print!("{report}"),
            Err((code, message)) => fail(code, message),
        }
    } else if cli.screenshot.is_some() {
        fail(70, "the window closed before the screenshot");
    }
}

/// `--screenshot`: wait for BlazePose, render `frames` more, capture, exit.
struct Smoke {
    path: PathBuf,
    frames: u64,
    after: u64,
    started: Instant,
    requested: bool,
    frame_times: Vec<Duration>,
    shot: Arc<std::sync::Mutex<Option<Arc<egui::ColorImage>>>>,
    outcome: Outcome,
}

struct App {
    viewer: Viewer,
    smoke: Option<Smoke>,
}

impl eframe::App for App {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.viewer.ui(ui);
        let Some(s) = &mut self.smoke else { return };
        let ctx = ui.ctx().clone();
        let finish = |s: &mut Smoke, r: Result<String, (i32, String)>| {
            *s.outcome.lock().expect("not poisoned") = Some(r);
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        };
        let shot = s.shot.lock().expect("not poisoned").take();
        if let Some(image) = shot {
            let [w, h] = image.size;
            let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
            let img = image::RgbaImage::from_raw(w as u32, h as u32, bytes).expect("w · h · 4 bytes");
            let r = match img.save(&s.path) {
                Err(e) => Err((73, format!("{}: {e}", s.path.display()))),
                Ok(()) => {
                    let mut report = format!("screenshot {} ({w} × {h})\n", s.path.display());
                    report += &format!("rendered {} frames\n", self.viewer.frames());
                    if !s.frame_times.is_empty() {
                        let mean = s.frame_times.iter().sum::<Duration>() / s.frame_times.len() as u32;
                        report += &format!(
                            "frame time: {:.2} ms mean over {} frames, {} points in the 3-D view\n",
                            mean.as_secs_f64() * 1e3,
                            s.frame_times.len(),
                            self.viewer.point_count()
                        );
                    }
                    if let Some(Ok(o)) = self.viewer.keypoints() {
                        for (stage, d) in &o.timings {
                            report += &format!("blazepose {stage}: {:.1} ms\n", d.as_secs_f64() * 1e3);
                        }
                        report += &format!("person found: {}\n", o.estimate.pose.is_some());
                    }
                    Ok(report)
                }
            };
            finish(s, r);
            return;
        }
        let ready = match self.viewer.keypoints() {
            None if self.viewer.has_keypoint_job() => false,
            Some(Err(e)) => {
                finish(s, Err((70, format!("BlazePose: {e}"))));
                return;
            }
            _ => true,
        };
        if !ready {
            if s.started.elapsed() > KEYPOINT_TIMEOUT {
                finish(
                    s,
                    Err((
                        70,
                        format!("BlazePose did not finish in {} s", KEYPOINT_TIMEOUT.as_secs()),
                    )),
                );
                return;
            }
        } else if s.after < s.frames {
            if s.after > 0 {
                s.frame_times.push(self.viewer.frame_time());
            }
            s.after += 1;
        } else if !s.requested {
            s.requested = true;
            let (slot, repaint) = (s.shot.clone(), ctx.clone());
            ctx.request_screenshot(move |image| {
                *slot.lock().expect("not poisoned") = Some(image);
                repaint.request_repaint();
            });
        }
        ctx.request_repaint();
    }
}
