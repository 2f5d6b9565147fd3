//! Frame sequences: a folder of frames or a manifest, and the [`Loader`] that decodes frames
//! off the UI thread ([`crate::player::Player`] steps through them).
//!
//! A sequence is a list of [`FrameFiles`], each an image, a depth PNG and a point cloud (any of
//! them, at least one). [`Sequence::open`] reads:
//!
//! - a **folder of frames**: its images (`.png`, `.jpg`, `.jpeg`) by sorted name, or, where it
//!   has them, the subfolders `rgb` (or `image`, `images`, `image_2`), `depth` and `points` (or
//!   `velodyne`, `lidar`), each sorted by name and paired by position, as `posefuse localize`
//!   pairs its folders (KITTI's `image_2` / `velodyne` and TUM RGB-D's `rgb` / `depth` read
//!   as they are). The subfolders present must hold as many files each.
//! - a **manifest** (`.json`, strict JSON, schema `posefuse.frames/1`):
//!   `{"schema": "posefuse.frames/1", "fps": 10, "frames": [{"name": "000", "image": "rgb/000.png",
//!   "depth": "depth/000.png", "points": "velodyne/000.bin"}, …]}`; paths relative to the
//!   manifest's folder, every file must exist; `name` defaults to the first file's stem, `fps`
//!   to 10.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::scene::{self, Depth, Image, InputError};

/// The schema a manifest names.
pub const MANIFEST_SCHEMA: &str = "posefuse.frames/1";

/// Playback rate when a manifest gives none.
pub const DEFAULT_FPS: f32 = 10.0;

/// Image files a folder of frames holds.
const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];
/// Point-cloud files (`posefuse::lidar::read_point_cloud`).
const POINT_EXTENSIONS: &[&str] = &["ply", "bin", "npy"];
/// Subfolder names of each stream, in order of preference.
const IMAGE_DIRS: &[&str] = &["rgb", "image", "images", "image_2"];
const DEPTH_DIRS: &[&str] = &["depth"];
const POINT_DIRS: &[&str] = &["points", "velodyne", "lidar"];

/// The files of one frame.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FrameFiles {
    /// What the timeline shows (the first file's stem unless a manifest names it).
    pub name: String,
    /// The frame (PNG or JPEG).
    pub image: Option<PathBuf>,
    /// A 16-bit depth PNG.
    pub depth: Option<PathBuf>,
    /// A point cloud (`.ply`, KITTI `.bin`, `.npy`).
    pub points: Option<PathBuf>,
}

impl FrameFiles {
    fn named(mut self) -> Self {
        if self.name.is_empty() {
            let first = [&self.image, &self.depth, &self.points].into_iter().flatten().next();
            self.name = first
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        self
    }
}

/// An error opening a sequence.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// The folder or manifest cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Nothing to play.
    #[error("{}: no frames (expected {expected})", path.display())]
    Empty {
        /// The folder or manifest.
        path: PathBuf,
        /// What a frame would be.
        expected: String,
    },
    /// The subfolders do not pair up.
    #[error("{}: {what} holds {found} files, expected {expected} (as many as {other})", path.display())]
    CountMismatch {
        /// The folder.
        path: PathBuf,
        /// The subfolder with the other count.
        what: String,
        /// The count of the first subfolder.
        expected: usize,
        /// That subfolder's name.
        other: String,
        /// The count found.
        found: usize,
    },
    /// The manifest is not a `posefuse.frames/1` document.
    #[error("{}: {what}: expected {expected}, found {found}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// Where in it.
        what: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: String,
    },
    /// A file a manifest names does not exist.
    #[error("{}: frame {frame}: {}: no such file", manifest.display(), file.display())]
    MissingFile {
        /// The manifest.
        manifest: PathBuf,
        /// The frame's index.
        frame: usize,
        /// The file.
        file: PathBuf,
    },
}

impl SequenceError {
    /// The exit code the binary uses: 66 when something is missing, 65 when it cannot be read
    /// as a sequence.
    pub fn code(&self) -> i32 {
        match self {
            SequenceError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => 66,
            SequenceError::MissingFile { .. } => 66,
            _ => 65,
        }
    }
}

/// Frames to play, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// Where they came from.
    pub source: PathBuf,
    /// The frames.
    pub frames: Vec<FrameFiles>,
    /// Playback rate in frames per second.
    pub fps: f32,
}

fn has_extension(path: &Path, exts: &[&str]) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

/// The files of `dir` with one of `exts`, sorted by name.
fn files_in(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>, SequenceError> {
    let io = |source| SequenceError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_file() && has_extension(&path, exts) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// The first of `names` that is a subfolder of `dir`.
fn subfolder(dir: &Path, names: &[&str]) -> Option<(String, PathBuf)> {
    names
        .iter()
        .map(|n| (n.to_string(), dir.join(n)))
        .find(|(_, p)| p.is_dir())
}

impl Sequence {
    /// A folder of frames or a manifest (see the module's documentation).
    pub fn open(path: &Path) -> Result<Sequence, SequenceError> {
        if path.is_dir() {
            Sequence::from_dir(path)
        } else {
            Sequence::from_manifest(path)
        }
    }

    /// A folder of frames: its `rgb` / `depth` / `points` subfolders paired by position, or
    /// its own images.
    pub fn from_dir(dir: &Path) -> Result<Sequence, SequenceError> {
        let streams = [
            (subfolder(dir, IMAGE_DIRS), IMAGE_EXTENSIONS),
            (subfolder(dir, DEPTH_DIRS), &["png"][..]),
            (subfolder(dir, POINT_DIRS), POINT_EXTENSIONS),
        ];
        let mut lists: Vec<Option<(String, Vec<PathBuf>)>> = Vec::new();
        for (sub, exts) in streams {
            lists.push(match sub {
                Some((name, p)) => Some((name, files_in(&p, exts)?)),
                None => None,
            });
        }
        if lists.iter().all(Option::is_none) {
            lists[0] = Some((".".into(), files_in(dir, IMAGE_EXTENSIONS)?));
        }
        let present: Vec<&(String, Vec<PathBuf>)> = lists.iter().flatten().collect();
        let (first_name, first) = present[0];
        for (name, files) in &present[1..] {
            if files.len() != first.len() {
                return Err(SequenceError::CountMismatch {
                    path: dir.to_path_buf(),
                    what: name.clone(),
                    expected: first.len(),
                    other: first_name.clone(),
                    found: files.len(),
                });
            }
        }
        let at = |k: usize, i: usize| lists[k].as_ref().map(|(_, f)| f[i].clone());
        let frames: Vec<FrameFiles> = (0..first.len())
            .map(|i| {
                FrameFiles {
                    name: String::new(),
                    image: at(0, i),
                    depth: at(1, i),
                    points: at(2, i),
                }
                .named()
            })
            .collect();
        if frames.is_empty() {
            return Err(SequenceError::Empty {
                path: dir.to_path_buf(),
                expected: "images (.png, .jpg), or rgb/, depth/ or points/ subfolders with files".into(),
            });
        }
        Ok(Sequence {
            source: dir.to_path_buf(),
            frames,
            fps: DEFAULT_FPS,
        })
    }

    /// A `posefuse.frames/1` manifest.
    pub fn from_manifest(path: &Path) -> Result<Sequence, SequenceError> {
        let text = std::fs::read_to_string(path).map_err(|source| SequenceError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |what: &str, expected: &str, found: String| SequenceError::Manifest {
            path: path.to_path_buf(),
            what: what.into(),
            expected: expected.into(),
            found,
        };
        let doc: serde_json::Value =
            posefuse::json::from_str(&text).map_err(|e| bad("the document", "strict JSON", e.to_string()))?;
        let obj = doc
            .as_object()
            .ok_or_else(|| bad("the document", "an object", kind(&doc)))?;
        for key in obj.keys() {
            if !["schema", "fps", "frames"].contains(&key.as_str()) {
                return Err(bad("a key", "schema, fps or frames", format!("{key:?}")));
            }
        }
        match obj.get("schema").and_then(|s| s.as_str()) {
            Some(MANIFEST_SCHEMA) => {}
            other => {
                return Err(bad(
                    "schema",
                    &format!("{MANIFEST_SCHEMA:?}"),
                    other.map_or_else(|| "none".into(), |s| format!("{s:?}")),
                ))
            }
        }
        let fps = match obj.get("fps") {
            None => DEFAULT_FPS,
            Some(v) => v
                .as_f64()
                .filter(|f| f.is_finite() && *f > 0.0 && *f <= 1000.0)
                .ok_or_else(|| bad("fps", "a number in (0, 1000]", v.to_string()))? as f32,
        };
        let list = obj
            .get("frames")
            .and_then(|f| f.as_array())
            .ok_or_else(|| bad("frames", "an array", obj.get("frames").map_or("none".into(), kind)))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut frames = Vec::with_capacity(list.len());
        for (i, f) in list.iter().enumerate() {
            let here = format!("frames[{i}]");
            let f = f.as_object().ok_or_else(|| bad(&here, "an object", kind(f)))?;
            let mut files = FrameFiles::default();
            for (key, value) in f {
                let s = value
                    .as_str()
                    .ok_or_else(|| bad(&format!("{here}.{key}"), "a string", kind(value)))?;
                let slot = match key.as_str() {
                    "name" => {
                        files.name = s.to_string();
                        continue;
                    }
                    "image" => &mut files.image,
                    "depth" => &mut files.depth,
                    "points" => &mut files.points,
                    _ => return Err(bad(&here, "the keys name, image, depth, points", format!("{key:?}"))),
                };
                let file = base.join(s);
                if !file.is_file() {
                    return Err(SequenceError::MissingFile {
                        manifest: path.to_path_buf(),
                        frame: i,
                        file,
                    });
                }
                *slot = Some(file);
            }
            if files.image.is_none() && files.depth.is_none() && files.points.is_none() {
                return Err(bad(&here, "at least one of image, depth, points", "none".into()));
            }
            frames.push(files.named());
        }
        if frames.is_empty() {
            return Err(SequenceError::Empty {
                path: path.to_path_buf(),
                expected: "at least one entry in frames".into(),
            });
        }
        Ok(Sequence {
            source: path.to_path_buf(),
            frames,
            fps,
        })
    }

    /// Frames in the sequence (at least one).
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Always false: a sequence has at least one frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

fn kind(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
    .into()
}

/// One frame decoded: what it has of image, depth and points.
#[derive(Clone, Debug, Default)]
pub struct LoadedFrame {
    /// The image.
    pub image: Option<Image>,
    /// The depth map.
    pub depth: Option<Depth>,
    /// The point cloud.
    pub points: Option<Vec<[f32; 3]>>,
}

impl LoadedFrame {
    /// Reads `files` (depth with `units_per_metre` units per metre).
    pub fn read(files: &FrameFiles, units_per_metre: f32) -> Result<LoadedFrame, InputError> {
        Ok(LoadedFrame {
            image: files.image.as_deref().map(Image::read).transpose()?,
            depth: files
                .depth
                .as_deref()
                .map(|p| Depth::read(p, units_per_metre))
                .transpose()?,
            points: files.points.as_deref().map(scene::read_points).transpose()?,
        })
    }
}

/// A decoded frame or why it could not be read, with its index.
pub type Loaded = (usize, Result<LoadedFrame, InputError>);

/// Decodes frames on a worker thread: the newest request wins (frames skipped over while
/// scrubbing are never decoded), and the UI polls without blocking.
pub struct Loader {
    requests: mpsc::Sender<(usize, FrameFiles)>,
    results: mpsc::Receiver<Loaded>,
    pending: Option<usize>,
}

impl Loader {
    /// A loader thread reading depth PNGs with `units_per_metre`; `on_loaded` runs on that thread
    /// after each frame (the UI's repaint request).
    pub fn new(units_per_metre: f32, on_loaded: impl Fn() + Send + 'static) -> Loader {
        let (requests, rx) = mpsc::channel::<(usize, FrameFiles)>();
        let (tx, results) = mpsc::channel();
        std::thread::Builder::new()
            .name("posefuse-frames".into())
            .spawn(move || {
                while let Ok(mut next) = rx.recv() {
                    // Only the newest request matters.
                    while let Ok(newer) = rx.try_recv() {
                        next = newer;
                    }
                    let (i, files) = next;
                    if tx.send((i, LoadedFrame::read(&files, units_per_metre))).is_err() {
                        return;
                    }
                    on_loaded();
                }
            })
            .expect("spawning the frame loader thread");
        Loader {
            requests,
            results,
            pending: None,
        }
    }

    /// Asks for frame `index` of `sequence` (replacing any earlier request not yet started).
    pub fn request(&mut self, sequence: &Sequence, index: usize) {
        if let Some(files) = sequence.frames.get(index) {
            self.pending = Some(index);
            // The thread lives as long as the loader: a send cannot fail while it exists.
            let _ = self.requests.send((index, files.clone()));
        }
    }

    /// The frame asked for last once it is decoded (older ones are dropped); never blocks.
    pub fn poll(&mut self) -> Option<Loaded> {
        let mut newest = None;
        while let Ok(r) = self.results.try_recv() {
            if Some(r.0) == self.pending {
                newest = Some(r);
            }
        }
        if newest.is_some() {
            self.pending = None;
        }
        newest
    }

    /// Blocks until the frame asked for last is decoded, at most `timeout` (tests, screenshots).
    pub fn wait(&mut self, timeout: Duration) -> Option<Loaded> {
        let deadline = Instant::now() + timeout;
        while self.pending.is_some() {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.results.recv_timeout(left) {
                Ok(r) if Some(r.0) == self.pending => {
                    self.pending = None;
                    return Some(r);
                }
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        None
    }

    /// Whether a requested frame is still being decoded.
    pub fn is_loading(&self) -> bool {
        self.pending.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("posefuse-frames-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn touch(p: &Path) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"x").unwrap();
    }

    #[test]
    fn a_folder_of_images_plays_in_name_order() {
        let d = tmp("flat");
        for n in ["b.png", "a.jpg", "c.JPEG", "notes.txt"] {
            touch(&d.join(n));
        }
        let s = Sequence::open(&d).unwrap();
        let names: Vec<&str> = s.frames.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "c"]);
        assert!(s.frames.iter().all(|f| f.depth.is_none() && f.points.is_none()));
        assert_eq!(s.fps, DEFAULT_FPS);
    }

    #[test]
    fn subfolders_pair_by_position_and_must_match() {
        let d = tmp("kitti");
        for i in 0..3 {
            touch(&d.join(format!("image_2/{i:06}.png")));
            touch(&d.join(format!("velodyne/{i:06}.bin")));
        }
        let s = Sequence::open(&d).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s.frames[2].image, Some(d.join("image_2/000002.png")));
        assert_eq!(s.frames[2].points, Some(d.join("velodyne/000002.bin")));
        assert_eq!(s.frames[2].name, "000002");
        touch(&d.join("velodyne/000003.bin"));
        match Sequence::open(&d) {
            Err(SequenceError::CountMismatch {
                what, expected, found, ..
            }) => assert_eq!((what.as_str(), expected, found), ("velodyne", 3, 4)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn an_empty_folder_is_an_error() {
        let d = tmp("empty");
        let e = Sequence::open(&d).unwrap_err();
        assert!(matches!(e, SequenceError::Empty { .. }), "{e}");
        assert_eq!(e.code(), 65);
        let gone = Sequence::open(&d.join("nope.json")).unwrap_err();
        assert_eq!(gone.code(), 66, "{gone}");
    }

    #[test]
    fn a_manifest_names_files_relative_to_itself() {
        let d = tmp("manifest");
        touch(&d.join("rgb/0.png"));
        touch(&d.join("depth/0.png"));
        touch(&d.join("scan.ply"));
        let m = d.join("frames.json");
        std::fs::write(
            &m,
            r#"{"schema": "posefuse.frames/1", "fps": 2.5, "frames": [
                {"image": "rgb/0.png", "depth": "depth/0.png"},
                {"name": "cloud", "points": "scan.ply"}]}"#,
        )
        .unwrap();
        let s = Sequence::open(&m).unwrap();
        assert_eq!(s.fps, 2.5);
        assert_eq!(
            s.frames,
            vec![
                FrameFiles {
                    name: "0".into(),
                    image: Some(d.join("rgb/0.png")),
                    depth: Some(d.join("depth/0.png")),
                    points: None,
                },
                FrameFiles {
                    name: "cloud".into(),
                    image: None,
                    depth: None,
                    points: Some(d.join("scan.ply")),
                },
            ]
        );
    }

    #[test]
    fn bad_manifests_say_where() {
        let d = tmp("bad");
        touch(&d.join("a.png"));
        let cases = [
            (r#"{"frames": []}"#, "schema"),
            (r#"{"schema": "posefuse.frames/1", "frames": []}"#, "no frames"),
            (
                r#"{"schema": "posefuse.frames/1", "fps": 0, "frames": [{"image": "a.png"}]}"#,
                "fps",
            ),
            (r#"{"schema": "posefuse.frames/1", "frames": [{}]}"#, "frames[0]"),
            (
                r#"{"schema": "posefuse.frames/1", "frames": [{"image": "a.png", "rgb": "a.png"}]}"#,
                "\"rgb\"",
            ),
            (
                r#"{"schema": "posefuse.frames/1", "frames": [{"image": 3}]}"#,
                "frames[0].image",
            ),
            (
                r#"{"schema": "posefuse.frames/1", "frames": [{"image": "b.png"}]}"#,
                "b.png: no such file",
            ),
            (
                r#"{"schema": "posefuse.frames/1", "schema": "x", "frames": []}"#,
                "strict JSON",
            ),
            (r#"{"schema": "posefuse.frames/1", "frame": []}"#, "\"frame\""),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let m = d.join(format!("m{i}.json"));
            std::fs::write(&m, text).unwrap();
            let e = Sequence::open(&m).unwrap_err().to_string();
            assert!(e.contains(want), "case {i}: {e}");
        }
    }
}
