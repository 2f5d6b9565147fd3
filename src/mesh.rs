//! Triangle mesh export (OBJ and binary PLY), e.g. a skinned SMPL body with the model file's
//! `faces`.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors from writing a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// Writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The vertex or face arrays are malformed.
    #[error("mesh {what}: expected {expected}, found {found}")]
    Invalid {
        /// The array.
        what: &'static str,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
    /// The file name does not say which format.
    #[error("{path}: extension: expected .obj or .ply")]
    Extension {
        /// The file.
        path: PathBuf,
    },
}

fn check(vertices: &[f32], faces: &[i32]) -> Result<usize, MeshError> {
    if !vertices.len().is_multiple_of(3) || vertices.is_empty() {
        return Err(MeshError::Invalid {
            what: "vertices",
            expected: "a non-empty multiple of 3 floats (x, y, z)".into(),
            found: format!("{} floats", vertices.len()),
        });
    }
    let v = vertices.len() / 3;
    if !faces.len().is_multiple_of(3) {
        return Err(MeshError::Invalid {
            what: "faces",
            expected: "a multiple of 3 indices".into(),
            found: format!("{} indices", faces.len()),
        });
    }
    if let Some((i, f)) = faces.iter().enumerate().find(|(_, &f)| f < 0 || f as usize >= v) {
        return Err(MeshError::Invalid {
            what: "faces",
            expected: format!("vertex indices in [0, {v})"),
            found: format!("{f} at index {i}"),
        });
    }
    Ok(v)
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> MeshError + '_ {
    move |source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes Wavefront OBJ (`v` lines, then `f` lines with 1-based indices).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn write_obj(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    let path = path.as_ref();
    check(vertices, faces)?;
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut w = std::io::BufWriter::new(file);
    for p in vertices.chunks_exact(3) {
        writeln!(w, "v {} {} {}", p[0], p[1], p[2]).map_err(io(path))?;
    }
    for f in faces.chunks_exact(3) {
        writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1).map_err(io(path))?;
    }
    w.flush().map_err(io(path))
}

/// Writes binary little-endian PLY (float x y z vertices, uchar-counted int faces).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn write_ply(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    let path = path.as_ref();
    let v = check(vertices, faces)?;
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment posefuse\nelement vertex {v}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        faces.len() / 3
    )
    .into_bytes();
    for x in vertices {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for f in faces.chunks_exact(3) {
        out.push(3);
        for i in f {
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    std::fs::write(path, out).map_err(io(path))
}

/// Writes OBJ or PLY by the file's extension.
pub fn write_mesh(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    let path = path.as_ref();
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("obj") => write_obj(path, vertices, faces),
        Some("ply") => write_ply(path, vertices, faces),
        _ => Err(MeshError::Extension {
            path: path.to_path_buf(),
        }),
    }
}
