//! The object model file of 6-D object pose (PVNet): an object's 3-D keypoints, the corners
//! of its bounding box and its diameter, computed from a mesh as clean-pvnet
//! (github.com/zju3dv/clean-pvnet) computes them, and read and written as versioned JSON.
//!
//! # clean-pvnet's conventions, and where posefuse follows them
//!
//! - **Keypoints** are `kpt_3d = concat(fps_3d, [center_3d])` (lib/evaluators/custom/pvnet.py,
//!   lib/datasets/custom/pvnet.py): the farthest-point-sampled points first, the centre last.
//!   [`ObjectModel::keypoints3d`] has that order.
//! - **Farthest-point sampling** is clean-pvnet's `farthest_point_sampling(pts, 8,
//!   init_center=True)` (lib/csrc/fps/fps_utils.py; the C++ in
//!   lib/csrc/fps/src/farthest_point_sampling.cpp, `sample_farthest_points_init_center`), as
//!   tools/handle_custom_dataset.py calls it on the mesh's vertices: the centre of the
//!   vertices' axis-aligned bounding box, `(max + min) / 2` in f32, acts as an already chosen
//!   point. Every vertex's running distance starts as its squared distance to that centre;
//!   the first keypoint is the vertex farthest from the centre, and each next one the vertex
//!   whose squared distance to the nearest of {centre, keypoints so far} is largest. Ties go
//!   to the lowest vertex index (its `find_max_dist_idx` keeps the first strict maximum).
//!   Distances are f32 `(dx·dx + dy·dy) + dz·dz`, as its `squared_norm`.
//!
//!   posefuse runs this on the GPU with [`Graph::farthest_point_sample`], which starts at
//!   index 0 and breaks ties to the lowest index: the bounding-box centre is put in front of
//!   the vertices as point 0, `K + 1` points are sampled, and the first (the centre) is
//!   dropped. The running distances are then the same f32 values as clean-pvnet's, and so is
//!   every choice. Where they could differ — fewer than `K` distinct vertices away from the
//!   centre, where clean-pvnet would repeat vertex 0 — [`ObjectModelError::Points`] is
//!   returned instead. clean-pvnet's other start rule (`init_center=False`: a random vertex
//!   from `srand(time(0))`) is not reproducible and not offered.
//! - **Centre**: `center_3d = (max(corner_3d) + min(corner_3d)) / 2`, the bounding-box centre
//!   (tools/handle_custom_dataset.py `custom_to_coco`, lib/datasets/linemod/linemod_to_coco.py),
//!   not the vertices' mean.
//! - **Corners**: `get_model_corners` (the same two files): the 8 corners of the axis-aligned
//!   bounding box in the order `[min_x, min_y, min_z], [min_x, min_y, max_z], [min_x, max_y,
//!   min_z], [min_x, max_y, max_z], [max_x, min_y, min_z], …, [max_x, max_y, max_z]`, i.e.
//!   corner `i` takes max x when bit 2 of `i` is set, max y for bit 1, max z for bit 0.
//! - **Diameter**: clean-pvnet computes none for custom objects: it reads `diameter.txt`
//!   (metres, README "Training on the custom object"; lib/evaluators/custom/pvnet.py), and its
//!   LINEMOD diameters are a table in centimetres (lib/utils/linemod/linemod_config.py, divided
//!   by 100 in lib/evaluators/linemod/pvnet.py). Its vendored SIXD toolkit defines the
//!   diameter as the largest distance between two model points (`calc_pts_diameter`,
//!   lib/utils/pysixd/misc.py), which is what posefuse computes when no diameter is given
//!   (exactly, in f64; see [`exact_diameter`]). Give the dataset's value through
//!   [`ObjectModelOptions::diameter`] to match a published evaluation.
//! - **Units**: clean-pvnet divides LINEMOD's and custom meshes' millimetre coordinates by
//!   1000 for the corners and the centre, but samples its FPS points on the PLY's coordinates
//!   as read (its custom `fps.txt` is then in the mesh's units). posefuse samples on the
//!   coordinates as read too (so the same vertices are chosen), then multiplies *every*
//!   output by [`ObjectModelOptions::scale`] (f64) and rounds to f32: keypoints, corners,
//!   centre and diameter are all in metres (`scale = 0.001` for millimetre meshes such as
//!   LINEMOD's).
//!
//! # The file (`"schema": "posefuse.object/1"`)
//!
//! ```json
//! {"schema": "posefuse.object/1", "name": "cat", "units": "m",
//!  "keypoints3d": [[x, y, z], ...], "corners3d": [[x, y, z] × 8], "diameter": 0.152}
//! ```
//!
//! Every key is required (`name` may be `null`), no other key is accepted, and a key given
//! twice is refused ([`crate::json`]). `keypoints3d` holds 4 to [`MAX_KEYPOINTS`] + 1 rows (the
//! centre last), `corners3d` exactly 8 rows in clean-pvnet's order (the corners of one box),
//! every number finite in f32, `diameter` > 0, `units` `"m"`.
//! A problem is an [`ObjectModelError::Field`] naming the file and the field.

use std::path::{Path, PathBuf};

use glam::Vec3;
use posefuse_engine::{CompiledGraph, ExecError, Gpu, Graph, GraphError};
use serde_json::{json, Value};

use crate::lidar::{self, PointCloudError};

/// The `schema` of an object model file.
pub const SCHEMA: &str = "posefuse.object/1";

/// The length unit of every coordinate and the diameter in the file.
pub const UNITS: &str = "m";

/// The fewest keypoints (centre included) a model file may hold: PnP needs 4.
pub const MIN_KEYPOINTS: usize = 4;

/// The most farthest-point keypoints sampled ([`ObjectModelOptions::num_keypoints`]).
pub const MAX_KEYPOINTS: usize = 256;

/// clean-pvnet's keypoint count (`fps_8`): 8 sampled points, then the centre.
pub const DEFAULT_NUM_KEYPOINTS: usize = 8;

/// Errors of building, reading or writing an object model.
#[derive(Debug, thiserror::Error)]
pub enum ObjectModelError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The mesh file cannot be read as points (PLY through [`crate::lidar::read_ply`]).
    #[error(transparent)]
    Mesh(#[from] PointCloudError),
    /// The text is not JSON (or names a key twice).
    #[error("{}: invalid JSON: {reason}", .file.display())]
    Json {
        /// The file (`JSON` for text without one).
        file: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// A field of the model file is missing, unknown, of the wrong length or out of range.
    #[error("{}: {field}: expected {expected}, found {found}", .file.display())]
    Field {
        /// The file (`JSON` for text without one).
        file: PathBuf,
        /// The field (`keypoints3d[3][1]`, `diameter`, ...).
        field: String,
        /// What a valid file has.
        expected: String,
        /// What this one has.
        found: String,
    },
    /// The points or options cannot give a model.
    #[error("object model: {what}: expected {expected}, found {found}")]
    Points {
        /// The input or option (`points`, `num_keypoints`, `scale`, `diameter`).
        what: String,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
    /// Building the sampling graph failed.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// Compiling or running the sampling on the GPU failed.
    #[error(transparent)]
    Executor(#[from] ExecError),
}

fn points_error(what: &str, expected: impl Into<String>, found: impl Into<String>) -> ObjectModelError {
    ObjectModelError::Points {
        what: what.into(),
        expected: expected.into(),
        found: found.into(),
    }
}

/// How [`ObjectModel::from_points`] builds a model.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectModelOptions {
    /// Farthest-point keypoints sampled, 3 to [`MAX_KEYPOINTS`] (the centre is added after
    /// them). clean-pvnet: 8.
    pub num_keypoints: usize,
    /// Every output coordinate (and a computed diameter) is multiplied by this, finite > 0:
    /// 0.001 for a mesh in millimetres (LINEMOD's), 1 for one in metres. Sampling runs on the
    /// coordinates as read, as clean-pvnet's does.
    pub scale: f64,
    /// The diameter in metres (after scaling), finite > 0; `None`: the exact largest distance
    /// between two vertices ([`exact_diameter`]).
    pub diameter: Option<f32>,
    /// The object's name, written to the file.
    pub name: Option<String>,
}

impl Default for ObjectModelOptions {
    fn default() -> Self {
        Self {
            num_keypoints: DEFAULT_NUM_KEYPOINTS,
            scale: 1.0,
            diameter: None,
            name: None,
        }
    }
}

impl ObjectModelOptions {
    /// Checks the options on their own (before any mesh is read).
    pub fn validate(&self) -> Result<(), ObjectModelError> {
        if !(MIN_KEYPOINTS - 1..=MAX_KEYPOINTS).contains(&self.num_keypoints) {
            return Err(points_error(
                "num_keypoints",
                format!(
                    "{} to {MAX_KEYPOINTS} (the centre makes at least {MIN_KEYPOINTS} keypoints)",
                    MIN_KEYPOINTS - 1
                ),
                self.num_keypoints.to_string(),
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(points_error("scale", "a finite number > 0", self.scale.to_string()));
        }
        if let Some(d) = self.diameter {
            if !(d.is_finite() && d > 0.0) {
                return Err(points_error("diameter", "a finite number > 0 (metres)", d.to_string()));
            }
        }
        Ok(())
    }
}

/// An object's model for 6-D pose: what PVNet's voting head predicts in 2-D and PnP pairs
/// with, in metres in the object's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectModel {
    /// The object's name, if known.
    pub name: Option<String>,
    /// The farthest-point keypoints, then the bounding-box centre last (clean-pvnet's
    /// `kpt_3d = concat(fps_3d, center_3d)`), metres.
    pub keypoints3d: Vec<Vec3>,
    /// The bounding box's corners in clean-pvnet's `get_model_corners` order (corner `i`: max
    /// x if `i & 4`, max y if `i & 2`, max z if `i & 1`), metres.
    pub corners3d: [Vec3; 8],
    /// The diameter (metres): given, or the largest distance between two vertices.
    pub diameter: f32,
}

impl ObjectModel {
    /// The centre keypoint (the last of [`Self::keypoints3d`]).
    pub fn center(&self) -> Vec3 {
        *self
            .keypoints3d
            .last()
            .expect("a model holds at least MIN_KEYPOINTS keypoints")
    }

    /// The farthest-point keypoints without the centre.
    pub fn fps_keypoints(&self) -> &[Vec3] {
        &self.keypoints3d[..self.keypoints3d.len() - 1]
    }

    /// Builds the model of a mesh's vertices (in the mesh's units; `options.scale` converts to
    /// metres). The farthest-point sampling runs on `gpu` (see the module's documentation for
    /// clean-pvnet's rule and how the engine's kernel realises it); the corners, centre and
    /// diameter are computed on the host.
    ///
    /// Errors: invalid options; fewer than `num_keypoints + 1` points, more than
    /// [`lidar::MAX_POINTS`], a non-finite coordinate, or fewer than `num_keypoints` distinct
    /// vertices away from the centre ([`ObjectModelError::Points`]); GPU failures.
    pub fn from_points(gpu: &Gpu, points: &[Vec3], options: &ObjectModelOptions) -> Result<Self, ObjectModelError> {
        let indices = farthest_point_indices(gpu, points, options)?;
        Ok(Self::from_indices(points, &indices, options))
    }

    /// The model of a mesh file's vertices ([`read_mesh_points`]).
    pub fn from_mesh_file(
        gpu: &Gpu,
        path: impl AsRef<Path>,
        options: &ObjectModelOptions,
    ) -> Result<Self, ObjectModelError> {
        options.validate()?;
        let points = read_mesh_points(path)?;
        Self::from_points(gpu, &points, options)
    }

    /// The model from already sampled vertex indices (checked points and options).
    fn from_indices(points: &[Vec3], indices: &[usize], options: &ObjectModelOptions) -> Self {
        let s = options.scale;
        let scaled = |v: Vec3| {
            Vec3::new(
                (v.x as f64 * s) as f32,
                (v.y as f64 * s) as f32,
                (v.z as f64 * s) as f32,
            )
        };
        let (min, max) = bounds(points);
        let mut keypoints3d: Vec<Vec3> = indices.iter().map(|&i| scaled(points[i])).collect();
        // clean-pvnet: (max(corner_3d) + min(corner_3d)) / 2 of the scaled corners, in f64.
        let center = |lo: f32, hi: f32| ((lo as f64 * s + hi as f64 * s) / 2.0) as f32;
        keypoints3d.push(Vec3::new(
            center(min.x, max.x),
            center(min.y, max.y),
            center(min.z, max.z),
        ));
        let corners3d = box_corners(scaled(min), scaled(max));
        let diameter = options.diameter.unwrap_or_else(|| (exact_diameter(points) * s) as f32);
        Self {
            name: options.name.clone(),
            keypoints3d,
            corners3d,
            diameter,
        }
    }

    /// The model as its JSON record (`"schema": "posefuse.object/1"`).
    pub fn to_json(&self) -> Value {
        let rows = |v: &[Vec3]| Value::Array(v.iter().map(|p| json!([num(p.x), num(p.y), num(p.z)])).collect());
        json!({
            "schema": SCHEMA,
            "name": self.name,
            "units": UNITS,
            "keypoints3d": rows(&self.keypoints3d),
            "corners3d": rows(&self.corners3d),
            "diameter": num(self.diameter),
        })
    }

    /// The JSON record as text: `schema` first, one `[x, y, z]` row per line, a final newline.
    pub fn to_json_string(&self) -> String {
        let v = self.to_json();
        let text = |k: &str| v[k].to_string();
        let rows = |k: &str| {
            let lines: Vec<String> = v[k]
                .as_array()
                .expect("rows")
                .iter()
                .map(|r| {
                    let xs: Vec<String> = r.as_array().expect("a row").iter().map(Value::to_string).collect();
                    format!("    [{}]", xs.join(", "))
                })
                .collect();
            format!("[\n{}\n  ]", lines.join(",\n"))
        };
        format!(
            "{{\n  \"schema\": {},\n  \"name\": {},\n  \"units\": {},\n  \"keypoints3d\": {},\n  \"corners3d\": {},\n  \"diameter\": {}\n}}\n",
            text("schema"),
            text("name"),
            text("units"),
            rows("keypoints3d"),
            rows("corners3d"),
            text("diameter")
        )
    }

    /// Writes the JSON record atomically ([`crate::output::write_atomic`]).
    pub fn write_json_file(&self, path: impl AsRef<Path>) -> Result<(), crate::output::OutputError> {
        crate::output::write_atomic(path, self.to_json_string().as_bytes())
    }

    /// Reads a model file strictly (see the module's documentation); errors name the file
    /// and the field.
    pub fn from_json_file(path: impl AsRef<Path>) -> Result<Self, ObjectModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ObjectModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Reads a model from JSON text (errors name the file as `JSON`).
    pub fn from_json_str(text: &str) -> Result<Self, ObjectModelError> {
        Self::parse(text, Path::new("JSON"))
    }

    fn parse(text: &str, file: &Path) -> Result<Self, ObjectModelError> {
        let value = crate::json::from_str(text).map_err(|e| ObjectModelError::Json {
            file: file.to_path_buf(),
            reason: e.to_string(),
        })?;
        Self::from_json_value(&value, file)
    }

    /// Reads a model from a parsed JSON value; `file` names the source in errors.
    pub fn from_json_value(value: &Value, file: &Path) -> Result<Self, ObjectModelError> {
        let err = |field: &str, expected: &str, found: String| ObjectModelError::Field {
            file: file.to_path_buf(),
            field: field.into(),
            expected: expected.into(),
            found,
        };
        let obj = value
            .as_object()
            .ok_or_else(|| err("(top level)", "an object", describe(value)))?;
        const KEYS: [&str; 6] = ["schema", "name", "units", "keypoints3d", "corners3d", "diameter"];
        if let Some(k) = obj.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(err(
                k,
                "no such field (posefuse.object/1 has schema, name, units, keypoints3d, corners3d, diameter)",
                "an unknown field".into(),
            ));
        }
        let get = |k: &str| {
            obj.get(k)
                .ok_or_else(|| err(k, "the field (it is required)", "none".into()))
        };
        let schema = get("schema")?;
        if schema.as_str() != Some(SCHEMA) {
            return Err(err("schema", &format!("\"{SCHEMA}\""), describe(schema)));
        }
        let units = get("units")?;
        if units.as_str() != Some(UNITS) {
            return Err(err("units", "\"m\" (metres)", describe(units)));
        }
        let name = match get("name")? {
            Value::Null => None,
            Value::String(s) => Some(s.clone()),
            other => return Err(err("name", "a string or null", describe(other))),
        };
        let keypoints3d = rows_of(
            get("keypoints3d")?,
            "keypoints3d",
            MIN_KEYPOINTS..=MAX_KEYPOINTS + 1,
            file,
        )?;
        let corners = rows_of(get("corners3d")?, "corners3d", 8..=8, file)?;
        let corners3d: [Vec3; 8] = corners.try_into().expect("8 rows checked");
        let (lo, hi) = (corners3d[0], corners3d[7]);
        if box_corners(lo, hi) != corners3d || lo.cmpgt(hi).any() {
            return Err(err(
                "corners3d",
                "the 8 corners of one axis-aligned box in clean-pvnet's order (min x min y min z, min x min y max z, ..., max x max y max z)",
                "other points".into(),
            ));
        }
        let d = get("diameter")?;
        let diameter = match finite_f32(d) {
            Some(x) if x > 0.0 => x,
            _ => return Err(err("diameter", "a finite number > 0 (metres)", describe(d))),
        };
        Ok(Self {
            name,
            keypoints3d,
            corners3d,
            diameter,
        })
    }
}

/// An f32 as the JSON number of its shortest decimal (0.1, not 0.10000000149011612); reading
/// it back as f64 and rounding to f32 gives the same f32.
fn num(x: f32) -> Value {
    let short: f64 = x.to_string().parse().expect("an f32's decimal parses");
    serde_json::Number::from_f64(short).map_or(Value::Null, Value::Number)
}

fn describe(v: &Value) -> String {
    let text = v.to_string();
    if text.chars().count() > 40 {
        format!("{}…", text.chars().take(40).collect::<String>())
    } else {
        text
    }
}

fn finite_f32(v: &Value) -> Option<f32> {
    let x = v.as_f64()? as f32;
    x.is_finite().then_some(x)
}

/// Rows `[x, y, z]` of finite f32 numbers, their count in `count`.
fn rows_of(
    v: &Value,
    field: &str,
    count: std::ops::RangeInclusive<usize>,
    file: &Path,
) -> Result<Vec<Vec3>, ObjectModelError> {
    let err = |field: String, expected: String, found: String| ObjectModelError::Field {
        file: file.to_path_buf(),
        field,
        expected,
        found,
    };
    let want = if count.start() == count.end() {
        format!("{} rows [x, y, z]", count.start())
    } else {
        format!("{} to {} rows [x, y, z]", count.start(), count.end())
    };
    let items = v
        .as_array()
        .ok_or_else(|| err(field.into(), want.clone(), describe(v)))?;
    if !count.contains(&items.len()) {
        return Err(err(field.into(), want, format!("{} rows", items.len())));
    }
    items
        .iter()
        .enumerate()
        .map(|(r, row)| {
            let xs = row
                .as_array()
                .filter(|xs| xs.len() == 3)
                .ok_or_else(|| err(format!("{field}[{r}]"), "[x, y, z]".into(), describe(row)))?;
            let mut p = [0f32; 3];
            for (c, x) in xs.iter().enumerate() {
                p[c] = finite_f32(x).ok_or_else(|| {
                    err(
                        format!("{field}[{r}][{c}]"),
                        "a finite number (in f32's range)".into(),
                        describe(x),
                    )
                })?;
            }
            Ok(Vec3::from_array(p))
        })
        .collect()
}

/// clean-pvnet's `get_model_corners` order: corner `i` takes `max` in x if bit 2 of `i` is
/// set, in y for bit 1, in z for bit 0.
pub fn box_corners(min: Vec3, max: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|i| {
        Vec3::new(
            if i & 4 != 0 { max.x } else { min.x },
            if i & 2 != 0 { max.y } else { min.y },
            if i & 1 != 0 { max.z } else { min.z },
        )
    })
}

/// The axis-aligned bounds of non-empty, finite points.
fn bounds(points: &[Vec3]) -> (Vec3, Vec3) {
    points
        .iter()
        .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        })
}

/// Checks the points [`farthest_point_indices`] samples (and the options): `num_keypoints + 1`
/// to [`lidar::MAX_POINTS`] − 1 of them, all finite. Run by [`ObjectModel::from_points`]; a
/// caller may run it before creating a device.
pub fn check_points(points: &[Vec3], options: &ObjectModelOptions) -> Result<(), ObjectModelError> {
    options.validate()?;
    let k = options.num_keypoints;
    // One slot is the centre put in front (a (1, N + 1, 3) tensor).
    if points.len() <= k || points.len() >= lidar::MAX_POINTS {
        return Err(points_error(
            "points",
            format!(
                "{} to {} vertices (more than the {k} keypoints sampled)",
                k + 1,
                lidar::MAX_POINTS - 1
            ),
            format!("{} vertices", points.len()),
        ));
    }
    if let Some((i, p)) = points.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(points_error(
            &format!("points[{i}]"),
            "finite coordinates",
            format!("{p:?}"),
        ));
    }
    Ok(())
}

/// clean-pvnet's `farthest_point_sampling(points, K, init_center=True)`, as vertex indices in
/// sampling order, run on the GPU: the bounding-box centre (f32 `(max + min) / 2`) is put in
/// front of the points as point 0 of [`Graph::farthest_point_sample`], which starts there;
/// the `K` points after it are clean-pvnet's choices (the same f32 distances, ties to the
/// lowest index). Fewer than `K` distinct vertices away from the centre is an error (the
/// kernel would return to the centre where clean-pvnet repeats vertex 0).
pub fn farthest_point_indices(
    gpu: &Gpu,
    points: &[Vec3],
    options: &ObjectModelOptions,
) -> Result<Vec<usize>, ObjectModelError> {
    check_points(points, options)?;
    let k = options.num_keypoints;
    let (min, max) = bounds(points);
    // f32, as the C++'s (max_coords + min_coords) / 2.f.
    let center = (max + min) / 2.0;
    let n = points.len() + 1;
    let mut g = Graph::new();
    let cloud = g.input("points", &[1, n, 3])?;
    let idx = g.farthest_point_sample(cloud, k + 1)?;
    g.output("indices", idx)?;
    let mut c = CompiledGraph::compile(gpu, &g)?;
    let mut flat = Vec::with_capacity(3 * n);
    flat.extend_from_slice(&center.to_array());
    flat.extend(points.iter().flat_map(|p| p.to_array()));
    c.set_input("points", &flat)?;
    c.run()?;
    let got = c.read_output_i32("indices")?;
    let mut out = Vec::with_capacity(k);
    for &i in &got[1..] {
        if i <= 0 || i as usize >= n {
            return Err(points_error(
                "points",
                format!("at least {k} distinct vertices away from the bounding-box centre"),
                format!("only {} ({} vertices)", out.len(), points.len()),
            ));
        }
        out.push(i as usize - 1);
    }
    Ok(out)
}

/// The largest distance between two points (SIXD's `calc_pts_diameter`, exact), in f64 on
/// the f32 coordinates. Pairs are pruned by the triangle inequality through the bounding-box
/// centre (points sorted by their distance to it): exact, and fast on object meshes, though
/// O(N²) in the worst case (points on a sphere). 0 for fewer than 2 points.
pub fn exact_diameter(points: &[Vec3]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let (min, max) = bounds(points);
    let c = (min.as_dvec3() + max.as_dvec3()) / 2.0;
    let mut by_radius: Vec<(f64, glam::DVec3)> = points
        .iter()
        .map(|p| {
            let p = p.as_dvec3();
            (p.distance(c), p)
        })
        .collect();
    by_radius.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut best2 = 0f64;
    for (i, &(ri, pi)) in by_radius.iter().enumerate() {
        // No pair with a point at or past i can beat best (|a − b| ≤ r_a + r_b); the slack
        // keeps rounding from pruning a pair that ties.
        let best = best2.sqrt();
        if ri + by_radius[0].0 < best * (1.0 - 1e-12) {
            break;
        }
        for &(rj, pj) in &by_radius[i + 1..] {
            if ri + rj < best2.sqrt() * (1.0 - 1e-12) {
                break;
            }
            let d = pi - pj;
            best2 = best2.max((d.x * d.x + d.y * d.y) + d.z * d.z);
        }
    }
    best2.sqrt()
}

/// A mesh's vertices, as read: PLY (ASCII or binary little-endian, the vertex element first,
/// through [`lidar::read_ply`]: LINEMOD's `x y z nx ny nz red green blue` with faces is
/// fine) or Wavefront OBJ (`v x y z` lines; faces and everything else ignored).
pub fn read_mesh_points(path: impl AsRef<Path>) -> Result<Vec<Vec3>, ObjectModelError> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let points = match ext.as_deref() {
        Some("ply") => lidar::read_ply(path)?.points,
        Some("obj") => read_obj_vertices(path)?,
        other => {
            return Err(PointCloudError::Format {
                path: path.to_path_buf(),
                what: "extension".into(),
                expected: ".ply or .obj".into(),
                found: other.unwrap_or("none").into(),
            }
            .into())
        }
    };
    Ok(points.into_iter().map(Vec3::from_array).collect())
}

/// The `v` lines of an OBJ file (3 numbers, an optional 4th `w` or colour ignored).
fn read_obj_vertices(path: &Path) -> Result<Vec<[f32; 3]>, PointCloudError> {
    let format = |what: String, expected: &str, found: String| PointCloudError::Format {
        path: path.to_path_buf(),
        what,
        expected: expected.into(),
        found,
    };
    let bytes = std::fs::read(path).map_err(|source| PointCloudError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let text = std::str::from_utf8(&bytes).map_err(|_| format("text".into(), "UTF-8 text", "binary bytes".into()))?;
    let mut points = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        let values: Vec<&str> = words.collect();
        if values.len() < 3 {
            return Err(format(
                format!("line {}", n + 1),
                "v x y z",
                format!("{} numbers", values.len()),
            ));
        }
        let mut p = [0f32; 3];
        for (slot, s) in p.iter_mut().zip(&values) {
            *slot = s
                .parse::<f64>()
                .map_err(|_| format(format!("line {}", n + 1), "numbers", (*s).to_string()))?
                as f32;
        }
        points.push(p);
        if points.len() > lidar::MAX_POINTS {
            return Err(format(
                "vertices".into(),
                &format!("at most {}", lidar::MAX_POINTS),
                "more".into(),
            ));
        }
    }
    if points.is_empty() {
        return Err(format("vertices".into(), "v x y z lines", "none".into()));
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Map;

    fn model() -> ObjectModel {
        let corners = box_corners(Vec3::new(-0.1, -0.05, -0.02), Vec3::new(0.1, 0.05, 0.03));
        ObjectModel {
            name: Some("cat".into()),
            keypoints3d: vec![
                Vec3::new(0.1, 0.0, 0.0),
                Vec3::new(-0.1, 0.01, 0.0),
                Vec3::new(0.0, 0.05, 0.0),
                Vec3::new(0.0, 0.0, 0.005),
            ],
            corners3d: corners,
            diameter: 0.2345,
        }
    }

    #[test]
    fn the_json_round_trips_exactly() {
        let m = model();
        let text = m.to_json_string();
        assert!(
            text.contains("\"posefuse.object/1\"") && text.contains("0.2345"),
            "{text}"
        );
        assert_eq!(ObjectModel::from_json_str(&text).unwrap(), m);
        assert_eq!(serde_json::from_str::<Value>(&text).unwrap(), m.to_json());
        assert!(text.starts_with("{\n  \"schema\": \"posefuse.object/1\",\n"), "{text}");
        let mut unnamed = m.clone();
        unnamed.name = None;
        assert_eq!(ObjectModel::from_json_str(&unnamed.to_json_string()).unwrap(), unnamed);
    }

    fn refused(edit: impl FnOnce(&mut Map<String, Value>), field: &str) -> String {
        let mut v = model().to_json();
        edit(v.as_object_mut().unwrap());
        let e = ObjectModel::from_json_str(&v.to_string()).expect_err(field);
        match &e {
            ObjectModelError::Field { field: f, .. } => assert_eq!(f, field, "{e}"),
            other => panic!("{field}: {other}"),
        }
        e.to_string()
    }

    #[test]
    fn bad_files_name_the_field() {
        refused(
            |o| {
                o.remove("diameter");
            },
            "diameter",
        );
        refused(
            |o| {
                o.insert("extra".into(), json!(1));
            },
            "extra",
        );
        refused(
            |o| {
                o.insert("schema".into(), json!("posefuse.object/2"));
            },
            "schema",
        );
        refused(
            |o| {
                o.insert("units".into(), json!("mm"));
            },
            "units",
        );
        refused(
            |o| {
                o.insert("diameter".into(), json!(0.0));
            },
            "diameter",
        );
        refused(
            |o| {
                o.insert("diameter".into(), json!(-1.0));
            },
            "diameter",
        );
        refused(
            |o| {
                o.insert("diameter".into(), json!(1e39));
            },
            "diameter",
        );
        let e = refused(
            |o| {
                o["keypoints3d"].as_array_mut().unwrap().truncate(3);
            },
            "keypoints3d",
        );
        assert!(e.contains("4 to 257 rows") && e.contains("found 3 rows"), "{e}");
        refused(
            |o| {
                o["keypoints3d"][1] = json!([1.0, 2.0]);
            },
            "keypoints3d[1]",
        );
        refused(
            |o| {
                o["keypoints3d"][2][1] = json!("x");
            },
            "keypoints3d[2][1]",
        );
        refused(
            |o| {
                o["corners3d"].as_array_mut().unwrap().pop();
            },
            "corners3d",
        );
        refused(
            |o| {
                o["corners3d"][3][0] = json!(0.5);
            },
            "corners3d",
        );
        refused(
            |o| {
                o.insert("name".into(), json!(3));
            },
            "name",
        );
        let e = ObjectModel::from_json_str("{\"diameter\": 1, \"diameter\": 2}").unwrap_err();
        assert!(matches!(e, ObjectModelError::Json { .. }), "{e}");
        let e = ObjectModel::from_json_str("[1]").unwrap_err();
        assert!(
            e.to_string().starts_with("JSON: (top level): expected an object"),
            "{e}"
        );
    }

    #[test]
    fn corners_follow_get_model_corners() {
        let c = box_corners(Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, 5.0, 6.0));
        assert_eq!(c[0], Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(c[1], Vec3::new(1.0, 2.0, 6.0));
        assert_eq!(c[2], Vec3::new(1.0, 5.0, 3.0));
        assert_eq!(c[3], Vec3::new(1.0, 5.0, 6.0));
        assert_eq!(c[4], Vec3::new(4.0, 2.0, 3.0));
        assert_eq!(c[7], Vec3::new(4.0, 5.0, 6.0));
    }

    #[test]
    fn the_pruned_diameter_is_the_exact_one() {
        // A seeded cloud with a few far outliers, against the plain O(N²) maximum.
        let mut s = 12345u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
        };
        let mut pts: Vec<Vec3> = (0..600)
            .map(|_| Vec3::new(r() * 80.0, r() * 30.0, r() * 20.0))
            .collect();
        pts.push(Vec3::new(70.0, 1.0, -3.0));
        pts.push(Vec3::new(-60.0, 2.0, 9.0));
        let mut want = 0f64;
        for a in &pts {
            for b in &pts {
                want = want.max(a.as_dvec3().distance(b.as_dvec3()));
            }
        }
        assert!(
            (exact_diameter(&pts) - want).abs() <= want * 1e-15,
            "{} vs {want}",
            exact_diameter(&pts)
        );
        assert_eq!(exact_diameter(&pts[..1]), 0.0);
    }

    #[test]
    fn options_are_checked() {
        let bad = |o: ObjectModelOptions, what: &str| match o.validate() {
            Err(ObjectModelError::Points { what: w, .. }) => assert_eq!(w, what),
            other => panic!("{what}: {other:?}"),
        };
        bad(
            ObjectModelOptions {
                num_keypoints: 0,
                ..Default::default()
            },
            "num_keypoints",
        );
        bad(
            ObjectModelOptions {
                num_keypoints: MAX_KEYPOINTS + 1,
                ..Default::default()
            },
            "num_keypoints",
        );
        bad(
            ObjectModelOptions {
                scale: 0.0,
                ..Default::default()
            },
            "scale",
        );
        bad(
            ObjectModelOptions {
                diameter: Some(f32::NAN),
                ..Default::default()
            },
            "diameter",
        );
        let few = vec![Vec3::ONE; 8];
        assert!(matches!(
            check_points(&few, &ObjectModelOptions::default()),
            Err(ObjectModelError::Points { .. })
        ));
        let mut nan = vec![Vec3::ONE; 20];
        nan[7].y = f32::NAN;
        let e = check_points(&nan, &ObjectModelOptions::default()).unwrap_err();
        assert!(e.to_string().contains("points[7]"), "{e}");
    }
}
