//! Opening files while the viewer runs: dropped on the window, picked in the system's file
//! dialog, or typed into the viewer's own path field.
//!
//! [`open`] decides what a path is: a folder or a `.json` manifest is a [`Sequence`]; `.ply`,
//! `.bin`, `.npy` a point cloud; a PNG or JPEG a depth map when it is 16-bit single-channel
//! (what `posefuse pose-rgbd` reads), a frame otherwise.
//!
//! The system dialog is [`rfd`]'s XDG desktop portal (no GTK at build time; zenity where there
//! is no portal), run on its own thread so the frame loop never waits on it. Where neither
//! exists (a bare X server, CI) it reports that, and the path field still works.

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use eframe::egui;

use crate::frames::Sequence;
use crate::scene::{self, Depth, Image, InputError};

/// What a path opened as.
#[derive(Clone, Debug)]
pub enum Opened {
    /// A frame.
    Image(Image),
    /// A depth map.
    Depth(Depth),
    /// A point cloud.
    Points(Vec<[f32; 3]>),
    /// A folder of frames or a manifest.
    Sequence(Sequence),
}

impl Opened {
    /// One word for the status line.
    pub fn kind(&self) -> &'static str {
        match self {
            Opened::Image(_) => "image",
            Opened::Depth(_) => "depth map",
            Opened::Points(_) => "point cloud",
            Opened::Sequence(_) => "sequence",
        }
    }
}

fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// Opens `path` as what it is (see the module's documentation); depth PNGs hold
/// `units_per_metre` units per metre.
pub fn open(path: &Path, units_per_metre: f32) -> Result<Opened, InputError> {
    if !path.exists() {
        return Err(InputError {
            message: format!("{}: no such file or folder", path.display()),
            code: 66,
        });
    }
    if path.is_dir() {
        return sequence(path);
    }
    match extension(path).as_str() {
        "json" => sequence(path),
        "ply" | "bin" | "npy" => scene::read_points(path).map(Opened::Points),
        "png" | "jpg" | "jpeg" => {
            let img = image::open(path).map_err(|e| InputError {
                message: format!("{}: {e}", path.display()),
                code: 65,
            })?;
            if img.color() == image::ColorType::L16 {
                Depth::from_decoded(path, img, units_per_metre).map(Opened::Depth)
            } else {
                Ok(Opened::Image(Image::from_decoded(img)))
            }
        }
        other => Err(InputError {
            message: format!(
                "{}: expected a frame (.png, .jpg), a depth PNG, a point cloud (.ply, .bin, .npy), \
                 a manifest (.json) or a folder, found {}",
                path.display(),
                if other.is_empty() {
                    "no extension".into()
                } else {
                    format!(".{other}")
                }
            ),
            code: 65,
        }),
    }
}

fn sequence(path: &Path) -> Result<Opened, InputError> {
    Sequence::open(path).map(Opened::Sequence).map_err(|e| InputError {
        message: e.to_string(),
        code: e.code(),
    })
}

/// The paths dropped on the window this frame (in drop order).
pub fn dropped(ctx: &egui::Context) -> Vec<PathBuf> {
    ctx.input(|i| i.raw.dropped_files.iter().map(|f| f.path().to_path_buf()).collect())
}

/// While files are dragged over the window: a dimmed overlay saying what a drop does.
pub fn drop_hint(ctx: &egui::Context) {
    let hovering = ctx.input(|i| i.raw.hovered_files.len());
    if hovering == 0 {
        return;
    }
    let layer = egui::LayerId::new(egui::Order::Foreground, egui::Id::unique("posefuse-drop"));
    let painter = ctx.layer_painter(layer);
    let rect = ctx.content_rect();
    painter.rect_filled(rect, 0.0, egui::Color32::from_black_alpha(180));
    painter.text(
        rect.center(),
        egui::Align2::CENTER_CENTER,
        format!(
            "drop to open {hovering} file{}: frame, depth PNG, point cloud, manifest or folder",
            if hovering == 1 { "" } else { "s" }
        ),
        egui::FontId::proportional(18.0),
        egui::Color32::WHITE,
    );
}

/// What the system dialog came back with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Picked {
    /// A file or folder.
    Path(PathBuf),
    /// The user closed the dialog.
    Cancelled,
    /// No dialog could be shown (no portal and no zenity).
    Unavailable,
}

/// The system file dialog on its own thread, polled by the frame loop.
#[derive(Default)]
pub struct FileDialog {
    rx: Option<mpsc::Receiver<Picked>>,
}

impl FileDialog {
    /// Shows the dialog for a file (`folder`: a folder) unless one is open; `on_done` runs on
    /// the dialog's thread when it closes (the UI's repaint request).
    pub fn show(&mut self, folder: bool, start: Option<&Path>, on_done: impl FnOnce() + Send + 'static) {
        if self.rx.is_some() {
            return;
        }
        let (tx, rx) = mpsc::channel();
        let start = start.map(Path::to_path_buf);
        let spawned = std::thread::Builder::new()
            .name("posefuse-file-dialog".into())
            .spawn(move || {
                let _ = tx.send(pick(folder, start));
                on_done();
            });
        // A thread that cannot start is a dialog that cannot be shown.
        self.rx = match spawned {
            Ok(_) => Some(rx),
            Err(_) => {
                let (tx, rx) = mpsc::channel();
                let _ = tx.send(Picked::Unavailable);
                Some(rx)
            }
        };
    }

    /// Whether the dialog is open.
    pub fn is_open(&self) -> bool {
        self.rx.is_some()
    }

    /// The dialog's answer once it has closed; never blocks.
    pub fn poll(&mut self) -> Option<Picked> {
        let r = match self.rx.as_ref()?.try_recv() {
            Ok(p) => p,
            Err(mpsc::TryRecvError::Empty) => return None,
            Err(mpsc::TryRecvError::Disconnected) => Picked::Unavailable,
        };
        self.rx = None;
        Some(r)
    }
}

fn pick(folder: bool, start: Option<PathBuf>) -> Picked {
    let mut dialog = rfd::FileDialog::new().set_title(if folder {
        "posefuse-viewer: open a folder of frames"
    } else {
        "posefuse-viewer: open a frame, depth PNG, point cloud or manifest"
    });
    if let Some(dir) = start {
        dialog = dialog.set_directory(dir);
    }
    let picked = if folder {
        dialog.pick_folder()
    } else {
        dialog
            .add_filter(
                "everything posefuse-viewer opens",
                &["png", "jpg", "jpeg", "ply", "bin", "npy", "json"],
            )
            .add_filter("images and depth PNGs", &["png", "jpg", "jpeg"])
            .add_filter("point clouds", &["ply", "bin", "npy"])
            .add_filter("frame manifests", &["json"])
            .pick_file()
    };
    match picked {
        Some(p) => Picked::Path(p),
        // rfd answers None both for a cancelled dialog and for one it could not show; a
        // session without a portal bus or zenity cannot have shown one.
        None if dialog_available() => Picked::Cancelled,
        None => Picked::Unavailable,
    }
}

/// Whether the system can show a dialog: a D-Bus session (the portal) or zenity on `PATH`.
fn dialog_available() -> bool {
    let bus = std::env::var_os("DBUS_SESSION_BUS_ADDRESS").is_some_and(|v| !v.is_empty());
    let zenity =
        std::env::var_os("PATH").is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join("zenity").is_file()));
    bus || zenity
}

/// The viewer's own "open a path" field (for systems without a dialog, and for pasting).
#[derive(Clone, Debug, Default)]
pub struct PathField {
    /// The text typed so far.
    pub text: String,
}

impl PathField {
    /// The field and its button; the path when the user pressed Enter or "open".
    pub fn ui(&mut self, ui: &mut egui::Ui) -> Option<PathBuf> {
        let mut go = false;
        ui.horizontal(|ui| {
            let edit = ui.add(
                egui::TextEdit::singleline(&mut self.text)
                    .hint_text("a path: frame, depth, cloud, manifest, folder")
                    .desired_width(ui.available_width() - 50.0),
            );
            go |= edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            go |= ui.button("open").clicked();
        });
        let text = self.text.trim();
        (go && !text.is_empty()).then(|| PathBuf::from(text))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("posefuse-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn paths_open_as_what_they_are() {
        let d = tmp("kinds");
        let rgb = d.join("frame.png");
        image::RgbImage::from_pixel(4, 3, image::Rgb([10, 20, 30]))
            .save(&rgb)
            .unwrap();
        let depth = d.join("depth.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(5, 2, image::Luma([1500u16]))
            .save(&depth)
            .unwrap();
        let cloud = d.join("scan.bin");
        let xyzi: Vec<u8> = [1.0f32, 2.0, 3.0, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&cloud, xyzi).unwrap();
        match open(&rgb, 1000.0).unwrap() {
            Opened::Image(i) => assert_eq!((i.width, i.height, &i.rgb[..3]), (4, 3, &[10, 20, 30][..])),
            o => panic!("{}", o.kind()),
        }
        match open(&depth, 1000.0).unwrap() {
            Opened::Depth(dm) => assert_eq!((dm.width, dm.height, dm.metres[0]), (5, 2, 1.5)),
            o => panic!("{}", o.kind()),
        }
        match open(&cloud, 1000.0).unwrap() {
            Opened::Points(p) => assert_eq!(p, vec![[1.0, 2.0, 3.0]]),
            o => panic!("{}", o.kind()),
        }
        match open(&d, 1000.0).unwrap() {
            Opened::Sequence(s) => assert_eq!(s.len(), 2, "the folder's two PNGs"),
            o => panic!("{}", o.kind()),
        }
    }

    #[test]
    fn unknown_and_missing_paths_are_errors_with_codes() {
        let d = tmp("bad");
        let txt = d.join("notes.txt");
        std::fs::write(&txt, "x").unwrap();
        let e = open(&txt, 1000.0).unwrap_err();
        assert_eq!(e.code, 65);
        assert!(e.message.contains("found .txt"), "{e}");
        let e = open(&d.join("gone.png"), 1000.0).unwrap_err();
        assert_eq!(e.code, 66);
        let broken = d.join("broken.png");
        std::fs::write(&broken, b"not a png").unwrap();
        assert_eq!(open(&broken, 1000.0).unwrap_err().code, 65);
    }
}
