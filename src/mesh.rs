//! Triangle mesh export (OBJ and binary PLY), e.g. a skinned SMPL body with the model file's
//! `faces`. Files are written atomically ([`crate::output`]); [`MeshFormat::encode`] gives the
//! bytes for a caller that stages several files together.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::output::{write_atomic, OutputError};

/// Errors from writing a mesh.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// Writing failed (the previous file, if any, is unchanged).
    #[error(transparent)]
    Output(#[from] OutputError),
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

/// A mesh file format, chosen by the file's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (`.obj`).
    Obj,
    /// Binary little-endian PLY (`.ply`).
    Ply,
}

impl MeshFormat {
    /// The format `path`'s extension names (case-insensitive `.obj` or `.ply`); check this
    /// before doing the work whose result the file is.
    pub fn from_path(path: impl AsRef<Path>) -> Result<MeshFormat, MeshError> {
        let path = path.as_ref();
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("obj") => Ok(MeshFormat::Obj),
            Some("ply") => Ok(MeshFormat::Ply),
            _ => Err(MeshError::Extension {
                path: path.to_path_buf(),
            }),
        }
    }

    /// The file's bytes in this format.
    ///
    /// # Shapes
    /// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
    pub fn encode(self, vertices: &[f32], faces: &[i32]) -> Result<Vec<u8>, MeshError> {
        match self {
            MeshFormat::Obj => encode_obj(vertices, faces),
            MeshFormat::Ply => encode_ply(vertices, faces),
        }
    }
}

/// Wavefront OBJ bytes (`v` lines, then `f` lines with 1-based indices).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn encode_obj(vertices: &[f32], faces: &[i32]) -> Result<Vec<u8>, MeshError> {
    check(vertices, faces)?;
    let mut w = Vec::with_capacity(vertices.len() * 12 + faces.len() * 6);
    for p in vertices.chunks_exact(3) {
        writeln!(w, "v {} {} {}", p[0], p[1], p[2]).expect("writing to memory");
    }
    for f in faces.chunks_exact(3) {
        writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1).expect("writing to memory");
    }
    Ok(w)
}

/// Binary little-endian PLY bytes (float x y z vertices, uchar-counted int faces).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn encode_ply(vertices: &[f32], faces: &[i32]) -> Result<Vec<u8>, MeshError> {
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
    Ok(out)
}

/// Writes Wavefront OBJ atomically ([`crate::output::write_atomic`]).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn write_obj(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    Ok(write_atomic(path, &encode_obj(vertices, faces)?)?)
}

/// Writes binary little-endian PLY atomically ([`crate::output::write_atomic`]).
///
/// # Shapes
/// `vertices (V·3)`, `faces (F·3)` with indices in `[0, V)`.
pub fn write_ply(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    Ok(write_atomic(path, &encode_ply(vertices, faces)?)?)
}

/// Writes OBJ or PLY by the file's extension, atomically.
pub fn write_mesh(path: impl AsRef<Path>, vertices: &[f32], faces: &[i32]) -> Result<(), MeshError> {
    let path = path.as_ref();
    let bytes = MeshFormat::from_path(path)?.encode(vertices, faces)?;
    Ok(write_atomic(path, &bytes)?)
}
