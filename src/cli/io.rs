//! Files in and out: the up-front check of every input and output, strict JSON, images,
//! extrinsics, safetensors bytes, and standard output (data) versus standard error (notes).

use std::io::Write;
use std::path::{Path, PathBuf};

use posefuse::engine::{DType, Weights};
use posefuse::output::{FilesRead, OutputSet};

use super::args::Extrinsics;
use super::error::{CliError, Result};

/// The files one command reads (role, path), checked to exist before anything is read.
#[derive(Default)]
pub struct Inputs {
    files: Vec<(String, PathBuf)>,
}

impl Inputs {
    /// No files.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a file the command reads, `role` naming it in errors (`--weights`).
    pub fn add(&mut self, role: &str, path: &Path) -> &mut Self {
        self.files.push((role.to_string(), path.to_path_buf()));
        self
    }

    /// Adds `path` when it is given.
    pub fn add_opt(&mut self, role: &str, path: Option<&Path>) -> &mut Self {
        if let Some(p) = path {
            self.add(role, p);
        }
        self
    }

    /// Checks that every file exists and can be opened for reading (exit 66 otherwise), and
    /// returns the output set that refuses to overwrite any of them.
    pub fn check(&self) -> Result<OutputSet> {
        let mut reads = FilesRead::new();
        for (role, path) in &self.files {
            let missing = |problem: String| CliError::MissingInput {
                role: role.clone(),
                path: path.clone(),
                problem,
            };
            match std::fs::metadata(path) {
                Ok(m) if m.is_dir() => return Err(missing("is a directory, expected a file".into())),
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(missing("no such file".into())),
                Err(e) => return Err(missing(e.to_string())),
            }
            if let Err(e) = std::fs::File::open(path) {
                return Err(missing(format!("cannot be opened for reading: {e}")));
            }
            reads.add(role, path);
        }
        Ok(OutputSet::new(reads))
    }
}

/// Plans every given output of `set` (directory exists and is writable, not an input, not
/// named twice) before any work.
pub fn plan_outputs(set: &mut OutputSet, outputs: &[Option<&Path>]) -> Result<()> {
    for p in outputs.iter().flatten() {
        set.plan(p)?;
    }
    Ok(())
}

/// Whether a JSON output path means standard output.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// Reads a JSON file strictly: a duplicate key is an error (`posefuse::json`).
pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|source| CliError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    posefuse::json::from_str(&text)
        .map_err(|e| CliError::bad_input(path.display().to_string(), format!("invalid JSON: {e}")))
}

/// A short description of a JSON value for errors.
pub fn describe(v: &serde_json::Value) -> String {
    let text = v.to_string();
    if text.chars().count() > 40 {
        format!("{}…", text.chars().take(40).collect::<String>())
    } else {
        text
    }
}

/// A JSON number as a finite f32 (`None` for anything else, or a number beyond f32's range).
pub fn finite_f32(v: &serde_json::Value) -> Option<f32> {
    let x = v.as_f64()? as f32;
    x.is_finite().then_some(x)
}

/// The matrix of `--extrinsics`: given inline, or read from its JSON file.
pub fn extrinsics(e: &Extrinsics) -> Result<[[f32; 4]; 4]> {
    match e {
        Extrinsics::Inline(m) => Ok(*m),
        Extrinsics::File(p) => read_extrinsics(p),
    }
}

/// A JSON 4x4 sensor → camera transform: 4 rows of 4 numbers, or 16 numbers, row-major;
/// numbers only, and rigid (`posefuse::lidar::check_extrinsic`).
fn read_extrinsics(path: &Path) -> Result<[[f32; 4]; 4]> {
    let v = read_json(path)?;
    let bad = |found: String| {
        CliError::bad_input(
            path.display().to_string(),
            format!("expected a 4x4 matrix (4 rows of 4 numbers, or 16 numbers, row-major), found {found}"),
        )
    };
    let items = v.as_array().ok_or_else(|| bad(describe(&v)))?;
    let mut values: Vec<(String, &serde_json::Value)> = Vec::with_capacity(16);
    if items.iter().any(|r| r.is_array()) {
        if items.len() != 4 {
            return Err(bad(format!("{} rows", items.len())));
        }
        for (r, row) in items.iter().enumerate() {
            match row.as_array() {
                Some(row) if row.len() == 4 => {
                    values.extend(row.iter().enumerate().map(|(c, x)| (format!("[{r}][{c}]"), x)))
                }
                Some(row) => return Err(bad(format!("row {r} with {} values", row.len()))),
                None => return Err(bad(format!("row {r} = {}", describe(row)))),
            }
        }
    } else if items.len() == 16 {
        values.extend(items.iter().enumerate().map(|(i, x)| (format!("[{i}]"), x)));
    } else {
        return Err(bad(format!("{} values", items.len())));
    }
    let mut m = [[0f32; 4]; 4];
    for (i, (at, x)) in values.iter().enumerate() {
        m[i / 4][i % 4] = finite_f32(x).ok_or_else(|| {
            CliError::bad_input(
                format!("{}: {at}", path.display()),
                format!("expected a finite number, found {}", describe(x)),
            )
        })?;
    }
    posefuse::lidar::check_extrinsic(&m).map_err(|e| CliError::from(e).context(path.display().to_string()))?;
    Ok(m)
}

/// Opens an image file (PNG or JPEG).
pub fn open_image(path: &Path) -> Result<image::DynamicImage> {
    image::open(path).map_err(|source| CliError::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// Opens and merges weight files (memory-mapped).
pub fn open_weights(paths: &[PathBuf]) -> Result<Weights> {
    if paths.is_empty() {
        // A model without parameters; one that has them reports every missing key.
        return Ok(Weights::from_f32(Vec::new())?);
    }
    Ok(Weights::open_many(paths)?)
}

/// Opens one safetensors file of input tensors (`--input`, `--pred`, ...).
pub fn open_tensors(role: &str, path: &Path) -> Result<Weights> {
    Weights::open(path).map_err(|e| CliError::from(e).context(role))
}

/// A tensor read back: name, shape, element type, little-endian bytes.
pub type HostTensor = (String, Vec<usize>, DType, Vec<u8>);

/// Little-endian bytes of f32 values.
pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The safetensors file of `tensors`, in memory (staged and renamed into place by the caller).
pub fn safetensors_bytes(tensors: &[HostTensor]) -> Result<Vec<u8>> {
    let mut views = Vec::new();
    for (name, shape, dtype, bytes) in tensors {
        let dt = match dtype {
            DType::F32 => safetensors::Dtype::F32,
            DType::I32 => safetensors::Dtype::I32,
        };
        let view = safetensors::tensor::TensorView::new(dt, shape.clone(), bytes).map_err(|e| CliError::Internal {
            what: format!("output {name}: {e}"),
        })?;
        views.push((name.clone(), view));
    }
    safetensors::serialize(views, None).map_err(|e| CliError::Internal {
        what: format!("serialising the outputs: {e}"),
    })
}

/// Pretty JSON text with a final newline.
pub fn json_text(v: &serde_json::Value) -> String {
    let mut text = serde_json::to_string_pretty(v).expect("a serde_json::Value always serialises");
    text.push('\n');
    text
}

/// Writes `text` to standard output (the command's data); a failed write is exit 74.
pub fn print(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|_| out.flush())
        .map_err(CliError::Stdout)
}

/// Writes one JSON record to standard output.
pub fn print_json(v: &serde_json::Value) -> Result<()> {
    print(&json_text(v))
}

/// A note for people on standard error (never mixed into the data on stdout).
pub fn note(text: &str) {
    let _ = writeln!(std::io::stderr(), "{text}");
}
