//! `posefuse-viewer`: the frame with the models' overlays, the depth as a colour map, the point
//! cloud in 3-D, the adapter, GPU timings and the engine's memory, in one eframe window whose
//! wgpu device the engine shares.
//!
//! ```text
//! posefuse-viewer --image assets/astronaut.png                      # BlazePose on the frame
//! posefuse-viewer --image frame.png --depth depth.png --points cloud.ply --keypoints
//! posefuse-viewer pose --image frame.png --points person.ply --weights lifnet.safetensors --smpl smpl.safetensors
//! posefuse-viewer pose-rgbd --depth depth.png --keypoints people.json --intrinsics 580,580,320,240 --weights rgbd.safetensors
//! posefuse-viewer keypoints --image photo.jpg --model full
//! posefuse-viewer pose-object --rgb frame.png --object cat.json --intrinsics 572,573,325,242 --weights pvnet.safetensors
//! xvfb-run -a posefuse-viewer --image assets/astronaut.png --screenshot out.png --frames 10
//! ```
//!
//! The subcommands take the flags of the `posefuse` commands of the same names (same meanings;
//! the output flags aside: the viewer shows what they would write). `--screenshot`, `--frames`
//! and `--size` go anywhere.
//!
//! Exit codes (as `posefuse`'s): 0 success, 2 usage, 65 an input cannot be decoded (or a
//! config or object file does not fit), 66 an input is missing, 69 no usable adapter or window
//! (eframe could not start), 70 a wgpu validation error, a model failing or timing out in
//! `--screenshot` mode, 73 the screenshot cannot be written.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use eframe::egui;
use posefuse_viewer::cli::{self, Cli};
use posefuse_viewer::runs::RunState;
use posefuse_viewer::Viewer;

/// wgpu validation (and other uncaptured) errors seen on the shared device.
static WGPU_ERRORS: AtomicUsize = AtomicUsize::new(0);

/// What `--screenshot` ends with: the report to print, or the exit code and message.
type Outcome = Arc<std::sync::Mutex<Option<Result<String, (i32, String)>>>>;

/// How long `--screenshot` waits for the models before giving up.
const MODEL_TIMEOUT: Duration = Duration::from_secs(300);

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
            // clap's message: a first line, for some errors continued by indented lines (the
            // missing arguments), then a blank line and the usage: all but the usage, one line.
            let msg = e.to_string();
            let first = msg
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect::<Vec<_>>()
                .join(" ");
            let first = first.trim_start_matches("error: ");
            fail(2, format_args!("{first} (see 'posefuse-viewer --help')"))
        }
    };
    let options = cli::options(&cli).unwrap_or_else(|e| fail(e.code, e));
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("posefuse-viewer")
            .with_inner_size([cli.size.width, cli.size.height]),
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

/// `--screenshot`: wait for the models, render `frames` more, capture, exit.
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
                    report += &posefuse_viewer::panel::summary(&mut self.viewer);
                    Ok(report)
                }
            };
            finish(s, r);
            return;
        }
        let ready = match self.viewer.run_state() {
            RunState::Running(..) => false,
            RunState::Failed(e) => {
                finish(s, Err((70, e)));
                return;
            }
            RunState::Idle | RunState::Done => true,
        };
        if !ready {
            if s.started.elapsed() > MODEL_TIMEOUT {
                let what = match self.viewer.run_state() {
                    RunState::Running(what, _) => what,
                    _ => "the model".into(),
                };
                finish(
                    s,
                    Err((70, format!("{what} did not finish in {} s", MODEL_TIMEOUT.as_secs()))),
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
