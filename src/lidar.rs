//! LiDAR point clouds: file readers and LIF-Net's preprocessing (section III-B).
//!
//! Readers: PLY (ASCII and binary little-endian; `x y z` plus any other vertex properties,
//! `intensity` kept when present), KITTI/Waymo-style `.bin` (float32 `x y z intensity`
//! records) and `.npy` (float32 or float64, shape `(N, 3)` or `(N, 4)`). A bad file is a
//! [`PointCloudError`] naming the file and what is wrong.
//!
//! [`preprocess`] maps sensor points to what the PointNet++ encoder takes: transform by a 4×4
//! extrinsic, centre on a root point, then sample or pad to exactly `num_points`.
//!
//! Sizes a file claims (a PLY vertex count, an `.npy` shape) are checked, with overflow-checked
//! arithmetic, against the bytes actually present before anything is allocated; the points
//! out are capped at [`MAX_POINTS`]; the extrinsic must be rigid ([`check_extrinsic`]).

use std::path::{Path, PathBuf};

/// Errors from reading or preprocessing a point cloud.
#[derive(Debug, thiserror::Error)]
pub enum PointCloudError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a valid cloud of the format its name says.
    #[error("{path}: {what}: expected {expected}, found {found}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The part that is wrong.
        what: String,
        /// What a valid file has.
        expected: String,
        /// What this one has.
        found: String,
    },
    /// Preprocessing cannot run on this cloud or with these settings.
    #[error("preprocessing: {what}: expected {expected}, found {found}")]
    Preprocess {
        /// The setting or input.
        what: String,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
}

/// Points (and intensities when the file has them), in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Coordinates.
    pub points: Vec<[f32; 3]>,
    /// Per-point intensity or reflectance, if the file has it.
    pub intensity: Option<Vec<f32>>,
}

fn format_error(path: &Path, what: &str, expected: &str, found: impl Into<String>) -> PointCloudError {
    PointCloudError::Format {
        path: path.to_path_buf(),
        what: what.into(),
        expected: expected.into(),
        found: found.into(),
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, PointCloudError> {
    std::fs::read(path).map_err(|source| PointCloudError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a cloud, choosing the reader by extension (`.ply`, `.bin`, `.npy`).
pub fn read_point_cloud(path: impl AsRef<Path>) -> Result<PointCloud, PointCloudError> {
    let path = path.as_ref();
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("ply") => read_ply(path),
        Some("bin") => read_kitti_bin(path),
        Some("npy") => read_npy(path),
        other => Err(format_error(
            path,
            "extension",
            ".ply, .bin (KITTI float32 x y z intensity) or .npy",
            other.unwrap_or("none").to_string(),
        )),
    }
}

/// KITTI/Waymo-style binary: consecutive float32 little-endian `x y z intensity` records.
pub fn read_kitti_bin(path: impl AsRef<Path>) -> Result<PointCloud, PointCloudError> {
    let path = path.as_ref();
    let bytes = read_bytes(path)?;
    if !bytes.len().is_multiple_of(16) {
        return Err(format_error(
            path,
            "size",
            "a multiple of 16 bytes (float32 x, y, z, intensity per point)",
            format!("{} bytes", bytes.len()),
        ));
    }
    let mut points = Vec::with_capacity(bytes.len() / 16);
    let mut intensity = Vec::with_capacity(bytes.len() / 16);
    for rec in bytes.chunks_exact(16) {
        let f = |i: usize| f32::from_le_bytes([rec[i], rec[i + 1], rec[i + 2], rec[i + 3]]);
        points.push([f(0), f(4), f(8)]);
        intensity.push(f(12));
    }
    Ok(PointCloud {
        points,
        intensity: Some(intensity),
    })
}

/// NumPy `.npy`: little-endian float32 or float64, C order, shape `(N, 3)` or `(N, 4)`
/// (the fourth column is taken as intensity).
pub fn read_npy(path: impl AsRef<Path>) -> Result<PointCloud, PointCloudError> {
    let path = path.as_ref();
    let bytes = read_bytes(path)?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(format_error(path, "magic", "\\x93NUMPY", "something else"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format_error(path, "version", "1, 2 or 3", v.to_string())),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| format_error(path, "header", "an ASCII dictionary", "a truncated or binary header"))?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        Some(header[at..].trim_start_matches([':', ' ']))
    };
    let descr = field("descr").unwrap_or("");
    let size = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(format_error(
            path,
            "dtype",
            "'<f4' or '<f8'",
            descr.split(',').next().unwrap_or(""),
        ));
    };
    if field("fortran_order").is_some_and(|v| v.starts_with("True")) {
        return Err(format_error(path, "fortran_order", "False", "True"));
    }
    let shape_text = field("shape").unwrap_or("");
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .unwrap_or("");
    let dims: Option<Vec<usize>> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect();
    let (n, cols) = match dims.as_deref() {
        Some(&[n, c]) if c == 3 || c == 4 => (n, c),
        _ => {
            return Err(format_error(
                path,
                "shape",
                "(N, 3) or (N, 4) with N a non-negative integer",
                format!("({inner})"),
            ))
        }
    };
    let data = &bytes[start + header_len..];
    // n comes from the file: the byte count may not fit in usize.
    let want = n.checked_mul(cols).and_then(|v| v.checked_mul(size));
    if want != Some(data.len()) {
        return Err(format_error(
            path,
            "data",
            &match want {
                Some(w) => format!("{w} bytes for shape ({n}, {cols})"),
                None => format!("shape ({n}, {cols}) × {size} bytes, which overflows the address space"),
            },
            format!("{} bytes", data.len()),
        ));
    }
    let value = |i: usize| -> f32 {
        let o = i * size;
        if size == 4 {
            f32::from_le_bytes([data[o], data[o + 1], data[o + 2], data[o + 3]])
        } else {
            let mut b = [0u8; 8];
            b.copy_from_slice(&data[o..o + 8]);
            f64::from_le_bytes(b) as f32
        }
    };
    let points = (0..n)
        .map(|r| [value(r * cols), value(r * cols + 1), value(r * cols + 2)])
        .collect();
    let intensity = (cols == 4).then(|| (0..n).map(|r| value(r * cols + 3)).collect());
    Ok(PointCloud { points, intensity })
}

#[derive(Clone, Copy, Debug)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

/// PLY with a `vertex` element as its first element: ASCII or binary little-endian, scalar
/// properties of any type; `x`, `y`, `z` required, `intensity` (or `reflectance`) kept.
pub fn read_ply(path: impl AsRef<Path>) -> Result<PointCloud, PointCloudError> {
    let path = path.as_ref();
    let bytes = read_bytes(path)?;
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| format_error(path, "header", "a PLY header ending in end_header", "none"))?;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| format_error(path, "header", "ASCII", "non-ASCII bytes"))?;
    let mut body = end + 10;
    while body < bytes.len() && (bytes[body] == b'\r' || bytes[body] == b'\n') {
        body += 1;
        if bytes[body - 1] == b'\n' {
            break;
        }
    }
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(format_error(path, "magic", "ply", "something else"));
    }
    let mut binary = None;
    let mut count = None;
    let mut props: Vec<(String, PlyType)> = Vec::new();
    let mut in_vertex = false;
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", other, _] => return Err(format_error(path, "format", "ascii or binary_little_endian", *other)),
            ["element", name, n] => {
                if count.is_none() {
                    if *name != "vertex" {
                        return Err(format_error(path, "first element", "vertex", *name));
                    }
                    count = Some(
                        n.parse::<usize>()
                            .map_err(|_| format_error(path, "vertex count", "an integer", *n))?,
                    );
                    in_vertex = true;
                } else {
                    in_vertex = false;
                }
            }
            ["property", "list", ..] if in_vertex => {
                return Err(format_error(path, "vertex property", "scalar properties", "a list"))
            }
            ["property", ty, name] if in_vertex => {
                let t =
                    PlyType::parse(ty).ok_or_else(|| format_error(path, "property type", "a PLY scalar type", *ty))?;
                props.push((name.to_string(), t));
            }
            _ => {}
        }
    }
    let binary =
        binary.ok_or_else(|| format_error(path, "format line", "format ascii|binary_little_endian 1.0", "none"))?;
    let count = count.ok_or_else(|| format_error(path, "vertex element", "element vertex N", "none"))?;
    let find = |names: &[&str]| props.iter().position(|(n, _)| names.contains(&n.as_str()));
    let (ix, iy, iz) = match (find(&["x"]), find(&["y"]), find(&["z"])) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => {
            let names: Vec<&str> = props.iter().map(|(n, _)| n.as_str()).collect();
            return Err(format_error(path, "vertex properties", "x, y and z", names.join(" ")));
        }
    };
    let ii = find(&["intensity", "reflectance", "scalar_intensity"]);
    let data = &bytes[body.min(bytes.len())..];
    // The count is the file's claim: check it against the bytes present before allocating.
    // Binary: `stride` bytes per vertex. ASCII: at least one character and one separator per
    // value.
    let stride: usize = props.iter().map(|(_, t)| t.size()).sum();
    let per_vertex = if binary { stride } else { 2 * props.len() };
    let need = count.checked_mul(per_vertex);
    let have = if binary { data.len() } else { data.len() + 1 };
    if need.is_none_or(|n| n > have) {
        let expected = match (binary, need) {
            (true, Some(n)) => format!("{n} bytes for {count} vertices of {stride} bytes"),
            (false, Some(n)) => format!(
                "at least {n} bytes of text for {count} vertices of {} values",
                props.len()
            ),
            (_, None) => format!("{count} vertices × {per_vertex} bytes, which overflows the address space"),
        };
        return Err(format_error(
            path,
            "vertex data",
            &expected,
            format!("{} bytes after the header", data.len()),
        ));
    }
    let mut points = Vec::with_capacity(count);
    let mut intensity = ii.map(|_| Vec::with_capacity(count));
    let mut row = vec![0f64; props.len()];
    if binary {
        for rec in data.chunks_exact(stride).take(count) {
            let mut o = 0;
            for (slot, (_, t)) in row.iter_mut().zip(&props) {
                *slot = t.read_le(&rec[o..]);
                o += t.size();
            }
            points.push([row[ix] as f32, row[iy] as f32, row[iz] as f32]);
            if let (Some(i), Some(v)) = (ii, intensity.as_mut()) {
                v.push(row[i] as f32);
            }
        }
    } else {
        let text = std::str::from_utf8(data).map_err(|_| format_error(path, "ASCII body", "text", "binary bytes"))?;
        let mut rows = text.lines().filter(|l| !l.trim().is_empty());
        for v in 0..count {
            let line = rows
                .next()
                .ok_or_else(|| format_error(path, "vertex lines", &format!("{count} vertices"), format!("{v}")))?;
            let values: Vec<&str> = line.split_whitespace().collect();
            if values.len() < props.len() {
                return Err(format_error(
                    path,
                    &format!("vertex {v}"),
                    &format!("{} values", props.len()),
                    format!("{}", values.len()),
                ));
            }
            for (slot, s) in row.iter_mut().zip(&values) {
                *slot = s
                    .parse::<f64>()
                    .map_err(|_| format_error(path, &format!("vertex {v}"), "numbers", *s))?;
            }
            points.push([row[ix] as f32, row[iy] as f32, row[iz] as f32]);
            if let (Some(i), Some(v)) = (ii, intensity.as_mut()) {
                v.push(row[i] as f32);
            }
        }
    }
    Ok(PointCloud { points, intensity })
}

/// The most points [`preprocess`] returns: `(1, N, 3)` f32 then fits in 128 MiB, the
/// storage-buffer binding size every WebGPU adapter supports (wgpu's default limit), so the
/// result can be bound by `run pointnet2` on any adapter. LIF-Net takes 512.
pub const MAX_POINTS: usize = (128 << 20) / 12;

/// Tolerance of [`check_extrinsic`]: per entry of `RᵀR − I` and of the bottom row.
pub const RIGID_TOLERANCE: f64 = 1e-3;

/// Checks that a row-major 4×4 extrinsic is a rigid transform: finite, bottom row
/// `(0, 0, 0, 1)`, rotation block `R` orthonormal (every entry of `RᵀR` within
/// [`RIGID_TOLERANCE`] of the identity's, so a rotation printed to 4 decimals passes) and
/// proper (`det R > 0`, no mirror). An all-zero, scaled, sheared or singular matrix is refused.
pub fn check_extrinsic(m: &[[f32; 4]; 4]) -> Result<(), PointCloudError> {
    let bad = |found: String| {
        PointCloudError::Preprocess {
        what: "extrinsic".into(),
        expected: format!(
            "a rigid transform: finite, bottom row (0, 0, 0, 1), rotation block R with |RᵀR − I| ≤ {RIGID_TOLERANCE} per entry and det R > 0"
        ),
        found,
    }
    };
    if let Some(i) = m.iter().flatten().position(|x| !x.is_finite()) {
        return Err(bad(format!("{} at row {}, column {}", m[i / 4][i % 4], i / 4, i % 4)));
    }
    let bottom = [0.0, 0.0, 0.0, 1.0];
    if (0..4).any(|c| (m[3][c] as f64 - bottom[c]).abs() > RIGID_TOLERANCE) {
        return Err(bad(format!("bottom row {:?}", m[3])));
    }
    let r = |i: usize, j: usize| m[i][j] as f64;
    let mut deviation = 0f64;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
            deviation = deviation.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    if deviation > RIGID_TOLERANCE || det <= 0.0 {
        return Err(bad(format!("max |RᵀR − I| = {deviation:.3e}, det R = {det:.3e}")));
    }
    Ok(())
}

/// LIF-Net's point preprocessing settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Preprocess {
    /// Row-major 4×4 transform applied to `[x, y, z, 1]` (world or vehicle → sensor/camera).
    pub extrinsic: [[f32; 4]; 4],
    /// Subtracted after the transform (e.g. the person's pelvis or box centre).
    pub root: [f32; 3],
    /// Points out (`N_P`, 512 in LIF-Net), 1 to [`MAX_POINTS`].
    pub num_points: usize,
    /// σ of the Gaussian noise added to duplicated points when padding (metres).
    pub noise_sigma: f32,
    /// Seed of the sampling and padding generator.
    pub seed: u64,
}

impl Preprocess {
    /// These settings with `extrinsic` given as a glam matrix (column-major, as glam and wgpu
    /// apps hold transforms); stored row-major.
    pub fn with_extrinsic(mut self, extrinsic: glam::Mat4) -> Self {
        self.extrinsic = extrinsic.transpose().to_cols_array_2d();
        self
    }

    /// The extrinsic as a glam matrix.
    pub fn extrinsic_mat4(&self) -> glam::Mat4 {
        glam::Mat4::from_cols_array_2d(&self.extrinsic).transpose()
    }
}

impl Default for Preprocess {
    fn default() -> Self {
        Preprocess {
            extrinsic: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            root: [0.0; 3],
            num_points: 512,
            noise_sigma: 0.01,
            seed: 0,
        }
    }
}

/// What preprocessing did.
#[derive(Clone, Debug, PartialEq)]
pub struct Preprocessed {
    /// Exactly `num_points` points, transformed and centred.
    pub points: Vec<[f32; 3]>,
    /// Input points dropped because a coordinate was NaN or infinite.
    pub dropped_non_finite: usize,
    /// Points added by duplication + noise (0 when the cloud had enough).
    pub padded: usize,
}

/// splitmix64: the documented generator of [`preprocess`].
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, n)` (n ≥ 1).
    fn below(&mut self, n: usize) -> usize {
        (((self.next() >> 11) as u128 * n as u128) >> 53) as usize
    }

    /// Uniform in `(0, 1]`.
    fn unit(&mut self) -> f64 {
        ((self.next() >> 11) + 1) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.unit(), self.unit());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// Transforms, centres and samples or pads a cloud to exactly `num_points` (LIF-Net III-B).
///
/// `num_points` must be 1 to [`MAX_POINTS`] and the extrinsic rigid ([`check_extrinsic`]).
/// Non-finite points are dropped first (and counted). With more points than wanted, a
/// uniformly random subset (partial Fisher–Yates on a splitmix64 stream seeded by `seed`) is
/// kept in its original order; with fewer, points picked uniformly at random (with
/// replacement) are appended with N(0, σ²) noise on each coordinate. The same cloud,
/// settings and seed always give the same points.
pub fn preprocess(points: &[[f32; 3]], settings: &Preprocess) -> Result<Preprocessed, PointCloudError> {
    let bad = |what: &str, expected: &str, found: String| PointCloudError::Preprocess {
        what: what.into(),
        expected: expected.into(),
        found,
    };
    if settings.num_points == 0 || settings.num_points > MAX_POINTS {
        return Err(bad(
            "num_points",
            &format!("1 to {MAX_POINTS} (MAX_POINTS: (1, N, 3) f32 within the 128 MiB binding every adapter supports)"),
            settings.num_points.to_string(),
        ));
    }
    if !(settings.noise_sigma.is_finite() && settings.noise_sigma >= 0.0) {
        return Err(bad("noise_sigma", "a finite σ ≥ 0", settings.noise_sigma.to_string()));
    }
    if settings.root.iter().any(|x| !x.is_finite()) {
        return Err(bad("root", "finite numbers", format!("{:?}", settings.root)));
    }
    check_extrinsic(&settings.extrinsic)?;
    let m = &settings.extrinsic;
    let r = settings.root;
    let mut dropped = 0;
    let mut out: Vec<[f32; 3]> = Vec::with_capacity(points.len().min(1 << 24));
    for p in points {
        if p.iter().any(|x| !x.is_finite()) {
            dropped += 1;
            continue;
        }
        let t = |i: usize| (m[i][0] * p[0] + m[i][1] * p[1]) + (m[i][2] * p[2] + m[i][3]);
        out.push([t(0) - r[0], t(1) - r[1], t(2) - r[2]]);
    }
    if out.is_empty() {
        return Err(bad(
            "points",
            "at least one finite point",
            format!("{} points, {dropped} of them non-finite", points.len()),
        ));
    }
    let n = settings.num_points;
    let mut rng = SplitMix64(settings.seed);
    let mut padded = 0;
    if out.len() > n {
        let mut order: Vec<usize> = (0..out.len()).collect();
        for i in 0..n {
            let j = i + rng.below(out.len() - i);
            order.swap(i, j);
        }
        let mut keep = order[..n].to_vec();
        keep.sort_unstable();
        out = keep.into_iter().map(|i| out[i]).collect();
    } else {
        let have = out.len();
        while out.len() < n {
            let src = out[rng.below(have)];
            let sigma = settings.noise_sigma as f64;
            let jitter = [rng.normal(), rng.normal(), rng.normal()];
            out.push([
                src[0] + (sigma * jitter[0]) as f32,
                src[1] + (sigma * jitter[1]) as f32,
                src[2] + (sigma * jitter[2]) as f32,
            ]);
            padded += 1;
        }
    }
    Ok(Preprocessed {
        points: out,
        dropped_non_finite: dropped,
        padded,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrinsics_round_trip_through_glam_row_major() {
        // A translation of (1, 2, 3): row-major, the last column.
        let m = glam::Mat4::from_translation(glam::Vec3::new(1.0, 2.0, 3.0));
        let p = Preprocess::default().with_extrinsic(m);
        assert_eq!(p.extrinsic[0], [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(p.extrinsic[2], [0.0, 0.0, 1.0, 3.0]);
        assert_eq!(p.extrinsic_mat4(), m);
    }
}
