//! What the user opens while the viewer runs: files dropped on the window, picked in the
//! system's dialog or typed, and a sequence being played ([`Playback`]). The viewer asks
//! [`Inputs::update`] once per frame for what to show next.

use std::path::PathBuf;
use std::time::Instant;

use eframe::egui::{self, Color32};

use crate::files::{self, FileDialog, Opened, PathField, Picked};
use crate::frames::{LoadedFrame, Sequence};
use crate::player::Playback;

/// Depth units per metre when none is given (millimetres, as `posefuse pose-rgbd`).
pub const DEFAULT_DEPTH_SCALE: f32 = 1000.0;

/// What [`Inputs::update`] asks the viewer to do.
pub enum Show {
    /// Show a sequence's next frame (keep the camera).
    Frame(LoadedFrame),
    /// Replace the shown image, depth or cloud with an opened file (frame the new scene).
    Opened(Opened),
}

/// The open controls, the dialog, the sequence and the last status line.
pub struct Inputs {
    depth_scale: f32,
    dialog: FileDialog,
    path: PathField,
    playback: Option<Playback>,
    /// The last thing opened, or why it could not be.
    status: Option<Result<String, String>>,
    /// Paths waiting to be opened (dropped together, or a dialog's answer).
    queue: Vec<PathBuf>,
}

impl Inputs {
    /// No sequence yet; depth PNGs opened later read with `depth_scale` units per metre
    /// (`None`: [`DEFAULT_DEPTH_SCALE`]).
    pub fn new(depth_scale: Option<f32>) -> Inputs {
        Inputs {
            depth_scale: depth_scale
                .filter(|s| s.is_finite() && *s > 0.0)
                .unwrap_or(DEFAULT_DEPTH_SCALE),
            dialog: FileDialog::default(),
            path: PathField::default(),
            playback: None,
            status: None,
            queue: Vec::new(),
        }
    }

    /// Plays `sequence` from its first frame (decoded on the loader thread, shown when ready).
    pub fn play(&mut self, sequence: Sequence, ctx: &egui::Context) {
        self.status = Some(Ok(format!(
            "sequence {} ({} frames)",
            sequence.source.display(),
            sequence.len()
        )));
        self.playback = Some(Playback::new(sequence, self.depth_scale, ctx));
    }

    /// The sequence being played.
    pub fn playback(&mut self) -> Option<&mut Playback> {
        self.playback.as_mut()
    }

    /// Queues `path` to be opened on the next [`update`](Self::update) (what a drop or the
    /// dialog does; tests call it directly).
    pub fn open(&mut self, path: PathBuf) {
        self.queue.push(path);
    }

    /// Collects this frame's drops and the dialog's answer, advances the sequence (`ready`: the
    /// models have finished with the shown frame) and opens what was asked for. Never blocks
    /// on the GPU; a file is decoded here, on the UI thread, as a drop is a one-off.
    pub fn update(&mut self, ctx: &egui::Context, now: Instant, ready: bool) -> Vec<Show> {
        self.queue.extend(files::dropped(ctx));
        match self.dialog.poll() {
            Some(Picked::Path(p)) => self.queue.push(p),
            Some(Picked::Unavailable) => {
                self.status = Some(Err(
                    "no system file dialog here (no desktop portal, no zenity): type a path or drop a file".into(),
                ))
            }
            Some(Picked::Cancelled) | None => {}
        }
        let mut out = Vec::new();
        if let Some(frame) = self.playback.as_mut().and_then(|p| p.update(now, ready, ctx)) {
            out.push(Show::Frame(frame));
        }
        for path in std::mem::take(&mut self.queue) {
            match files::open(&path, self.depth_scale) {
                Ok(Opened::Sequence(seq)) => self.play(seq, ctx),
                Ok(o) => {
                    self.status = Some(Ok(format!("{} {}", o.kind(), path.display())));
                    out.push(Show::Opened(o));
                }
                Err(e) => self.status = Some(Err(e.message)),
            }
        }
        out
    }

    /// The top bar: the dialog's buttons, the path field and the status line.
    pub fn bar_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            let repaint = |ctx: &egui::Context| {
                let ctx = ctx.clone();
                move || ctx.request_repaint()
            };
            let open = !self.dialog.is_open();
            if ui
                .add_enabled(open, egui::Button::new("Open file…"))
                .on_hover_text("a frame, depth PNG, point cloud or frame manifest (or drop one on the window)")
                .clicked()
            {
                self.dialog.show(false, None, repaint(ui.ctx()));
            }
            if ui
                .add_enabled(open, egui::Button::new("Open folder…"))
                .on_hover_text("a folder of frames (rgb/, depth/, points/ subfolders, or images)")
                .clicked()
            {
                self.dialog.show(true, None, repaint(ui.ctx()));
            }
            ui.add_space(8.0);
            if let Some(p) = self.path.ui(ui) {
                self.queue.push(p);
                ui.ctx().request_repaint();
            }
        });
        match &self.status {
            Some(Ok(s)) => {
                ui.label(format!("opened {s}"));
            }
            Some(Err(e)) => {
                ui.colored_label(Color32::from_rgb(255, 90, 90), e.as_str());
            }
            None => {}
        }
    }
}
