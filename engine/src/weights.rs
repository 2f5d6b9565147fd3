//! Weights from `.safetensors` files (memory-mapped), checked against what a model expects.
//!
//! Keys are the PyTorch `state_dict` names of the reference module. F32, F16, BF16 (and F64)
//! are converted to f32 on load. A model reads its parameters through a [`WeightReader`],
//! which records every missing key, unexpected key and shape mismatch and reports them all
//! in one [`WeightError::Mismatch`].

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use safetensors::tensor::Dtype;

mod header;

/// One expected-versus-found shape disagreement.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeMismatch {
    /// The key.
    pub name: String,
    /// Shape the model expects.
    pub expected: Vec<usize>,
    /// Shape the file holds.
    pub found: Vec<usize>,
}

/// Errors from opening or reading weight files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightError {
    /// The file could not be opened or mapped.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid safetensors (truncated, bad header, offsets out of range).
    #[error("{path}: not a valid safetensors file: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        reason: String,
    },
    /// A key appears in two of the files being merged.
    #[error("key {key} is in both {first} and {second}")]
    DuplicateKey {
        /// The key.
        key: String,
        /// First file holding it.
        first: PathBuf,
        /// Second file holding it.
        second: PathBuf,
    },
    /// A tensor of an element type that cannot be converted.
    #[error("tensor {name}: dtype {found} is not supported here (expected {expected})")]
    DType {
        /// The key.
        name: String,
        /// What is accepted.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// A tensor that was asked for is not in the file(s).
    #[error("tensor {name} not found")]
    NotFound {
        /// The key.
        name: String,
    },
    /// An integer tensor holds a value that does not fit i32.
    #[error("tensor {name}: value {value} does not fit in i32")]
    IntRange {
        /// The key.
        name: String,
        /// The value.
        value: i64,
    },
    /// Parameters holding NaN or infinity (every output would be NaN): each tensor with its
    /// first bad element.
    #[error("{}", non_finite_message(.model, .tensors))]
    NonFinite {
        /// Which model was being loaded.
        model: String,
        /// (key, element index, value) of each tensor's first non-finite element.
        tensors: Vec<(String, usize, f32)>,
    },
    /// The checkpoint does not match the model: every problem at once.
    #[error("{}", mismatch_message(.model, .missing, .unexpected, .shapes))]
    Mismatch {
        /// Which model was being loaded.
        model: String,
        /// Keys the model needs that the file lacks.
        missing: Vec<String>,
        /// Keys in the file the model does not use.
        unexpected: Vec<String>,
        /// Keys present with the wrong shape.
        shapes: Vec<ShapeMismatch>,
    },
}

/// Items an error message lists before it summarises (the error's fields keep them all).
const LISTED: usize = 6;

/// `items` for one line: all of them when few, else the count by group (the key up to its
/// last `.`, digits folded: `blocks.N.attn`) and the first few.
fn summary(items: &[String]) -> String {
    if items.len() <= LISTED {
        return items.join(", ");
    }
    let mut groups: Vec<(String, usize)> = Vec::new();
    for k in items {
        let group: String = k
            .rsplit_once('.')
            .map_or("", |(g, _)| g)
            .split('.')
            .map(|part| {
                if part.bytes().all(|b| b.is_ascii_digit()) {
                    "N"
                } else {
                    part
                }
            })
            .collect::<Vec<_>>()
            .join(".");
        match groups.iter_mut().find(|(g, _)| *g == group) {
            Some(e) => e.1 += 1,
            None => groups.push((group, 1)),
        }
    }
    let shown: Vec<String> = groups
        .iter()
        .take(LISTED)
        .map(|(g, n)| format!("{} × {n}", if g.is_empty() { "(top level)" } else { g }))
        .collect();
    let more = groups.len().saturating_sub(LISTED);
    format!(
        "first {}, …; by group: {}{}",
        items[..3].join(", "),
        shown.join(", "),
        if more > 0 {
            format!(" and {more} more groups")
        } else {
            String::new()
        }
    )
}

fn mismatch_message(model: &str, missing: &[String], unexpected: &[String], shapes: &[ShapeMismatch]) -> String {
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("{} missing: {}", missing.len(), summary(missing)));
    }
    if !unexpected.is_empty() {
        parts.push(format!("{} unexpected: {}", unexpected.len(), summary(unexpected)));
    }
    if !shapes.is_empty() {
        let s: Vec<String> = shapes
            .iter()
            .map(|m| format!("{} expected {:?} found {:?}", m.name, m.expected, m.found))
            .collect();
        parts.push(format!("{} shape mismatches: {}", shapes.len(), summary(&s)));
    }
    format!("weights do not match {model}: {}", parts.join("; "))
}

fn non_finite_message(model: &str, tensors: &[(String, usize, f32)]) -> String {
    let listed: Vec<String> = tensors
        .iter()
        .map(|(k, i, v)| format!("{k} (element {i} is {v})"))
        .collect();
    format!(
        "weights of {model}: {} tensors hold NaN or infinity, expected finite values: {}",
        tensors.len(),
        summary(&listed)
    )
}

#[derive(Debug, Clone)]
struct Entry {
    file: usize,
    dtype: Dtype,
    shape: Vec<usize>,
    range: std::ops::Range<usize>,
}

enum Storage {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Storage {
    fn bytes(&self) -> &[u8] {
        match self {
            Storage::Mapped(m) => m,
            Storage::Owned(v) => v,
        }
    }
}

struct Source {
    path: PathBuf,
    storage: Storage,
}

/// A set of named tensors from one or more safetensors files (merged; a key in two files is
/// an error), or built in memory.
#[derive(Clone)]
pub struct Weights {
    sources: Arc<Vec<Source>>,
    entries: BTreeMap<String, Entry>,
    metadata: HashMap<String, String>,
}

impl fmt::Debug for Weights {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Weights").field("tensors", &self.entries.len()).finish()
    }
}

/// A file's tensors and its `__metadata__`.
type FileIndex = (Vec<(String, Entry)>, HashMap<String, String>);

fn index_file(path: &Path, bytes: &[u8], file: usize) -> Result<FileIndex, WeightError> {
    let parse = |e: safetensors::SafeTensorError| WeightError::Parse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    if let Some(key) = header::duplicate_key(bytes) {
        return Err(WeightError::Parse {
            path: path.to_path_buf(),
            reason: format!("the header names {key:?} twice"),
        });
    }
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(parse)?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(parse)?;
    let base = bytes.as_ptr() as usize;
    let entries = st
        .iter()
        .map(|(name, view)| {
            let start = view.data().as_ptr() as usize - base;
            let entry = Entry {
                file,
                dtype: view.dtype(),
                shape: view.shape().to_vec(),
                range: start..start + view.data().len(),
            };
            (name.to_string(), entry)
        })
        .collect();
    Ok((entries, meta.metadata().clone().unwrap_or_default()))
}

impl Weights {
    /// Memory-maps and indexes one safetensors file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, WeightError> {
        Self::open_many(&[path.as_ref()])
    }

    /// Memory-maps several files and merges their keys; a key found in two files is an error.
    pub fn open_many<P: AsRef<Path>>(paths: &[P]) -> Result<Self, WeightError> {
        let mut sources = Vec::new();
        for p in paths {
            let path = p.as_ref().to_path_buf();
            let io = |source| WeightError::Io {
                path: path.clone(),
                source,
            };
            let file = std::fs::File::open(&path).map_err(io)?;
            // SAFETY: the map is read-only; a file truncated underneath us would fault, which
            // is the accepted contract of memory-mapped weights (the same as safetensors' own).
            let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
            sources.push(Source {
                path,
                storage: Storage::Mapped(map),
            });
        }
        Self::index(sources)
    }

    /// Parses safetensors bytes held in memory.
    pub fn from_bytes(bytes: Vec<u8>, label: &str) -> Result<Self, WeightError> {
        Self::index(vec![Source {
            path: PathBuf::from(label),
            storage: Storage::Owned(bytes),
        }])
    }

    /// Builds weights from f32 tensors in memory (seeded test models, benchmarks).
    pub fn from_f32(tensors: Vec<(String, Vec<usize>, Vec<f32>)>) -> Result<Self, WeightError> {
        Self::from_f32_i32(tensors, Vec::new())
    }

    /// Builds weights from f32 and i32 tensors in memory (e.g. a model file with `parents`).
    pub fn from_f32_i32(
        floats: Vec<(String, Vec<usize>, Vec<f32>)>,
        ints: Vec<(String, Vec<usize>, Vec<i32>)>,
    ) -> Result<Self, WeightError> {
        let mut bytes_store = Vec::with_capacity(floats.len() + ints.len());
        for (name, shape, data) in &floats {
            bytes_store.push((
                name.clone(),
                shape.clone(),
                Dtype::F32,
                bytemuck::cast_slice::<f32, u8>(data).to_vec(),
            ));
        }
        for (name, shape, data) in &ints {
            bytes_store.push((
                name.clone(),
                shape.clone(),
                Dtype::I32,
                bytemuck::cast_slice::<i32, u8>(data).to_vec(),
            ));
        }
        // safetensors' serializer indexes past its end on a repeated name: refuse it first.
        let mut seen = std::collections::HashSet::new();
        if let Some((name, ..)) = bytes_store.iter().find(|(name, ..)| !seen.insert(name.as_str())) {
            return Err(WeightError::DuplicateKey {
                key: name.clone(),
                first: PathBuf::from("<memory>"),
                second: PathBuf::from("<memory>"),
            });
        }
        let mut views = Vec::with_capacity(bytes_store.len());
        for (name, shape, dtype, bytes) in &bytes_store {
            let view =
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), bytes).map_err(|e| WeightError::Parse {
                    path: PathBuf::from(name),
                    reason: e.to_string(),
                })?;
            views.push((name.clone(), view));
        }
        let bytes = safetensors::serialize(views, None).map_err(|e| WeightError::Parse {
            path: PathBuf::from("<memory>"),
            reason: e.to_string(),
        })?;
        Self::from_bytes(bytes, "<memory>")
    }

    fn index(sources: Vec<Source>) -> Result<Self, WeightError> {
        let mut entries: BTreeMap<String, Entry> = BTreeMap::new();
        let mut metadata = HashMap::new();
        for (i, src) in sources.iter().enumerate() {
            let (list, meta) = index_file(&src.path, src.storage.bytes(), i)?;
            for (name, entry) in list {
                if let Some(prev) = entries.get(&name) {
                    return Err(WeightError::DuplicateKey {
                        key: name,
                        first: sources[prev.file].path.clone(),
                        second: src.path.clone(),
                    });
                }
                entries.insert(name, entry);
            }
            metadata.extend(meta);
        }
        Ok(Self {
            sources: Arc::new(sources),
            entries,
            metadata,
        })
    }

    /// All keys, sorted.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.entries.keys().map(String::as_str)
    }

    /// Whether a key exists.
    pub fn contains(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }

    /// The shape of a key, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.entries.get(name).map(|e| e.shape.as_slice())
    }

    /// The `__metadata__` string map of the file(s).
    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    fn entry(&self, name: &str) -> Result<(&Entry, &[u8]), WeightError> {
        let e = self
            .entries
            .get(name)
            .ok_or_else(|| WeightError::NotFound { name: name.to_string() })?;
        Ok((e, &self.sources[e.file].storage.bytes()[e.range.clone()]))
    }

    /// Reads a float tensor as f32 (F32, F16, BF16 and F64 are converted).
    pub fn f32(&self, name: &str) -> Result<(Vec<usize>, Vec<f32>), WeightError> {
        let (e, bytes) = self.entry(name)?;
        let data = match e.dtype {
            Dtype::F32 => bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F16 => bytes
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            Dtype::BF16 => bytes
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            Dtype::F64 => bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
                .collect(),
            other => {
                return Err(WeightError::DType {
                    name: name.to_string(),
                    expected: "F32, F16, BF16 or F64",
                    found: format!("{other:?}"),
                })
            }
        };
        Ok((e.shape.clone(), data))
    }

    /// Reads an integer tensor (I32, I64, U8, BOOL) as i32.
    pub fn i32(&self, name: &str) -> Result<(Vec<usize>, Vec<i32>), WeightError> {
        let (e, bytes) = self.entry(name)?;
        let data = match e.dtype {
            Dtype::I32 => bytes
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::I64 => bytes
                .chunks_exact(8)
                .map(|c| {
                    let v = i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
                    i32::try_from(v).map_err(|_| WeightError::IntRange {
                        name: name.to_string(),
                        value: v,
                    })
                })
                .collect::<Result<_, _>>()?,
            Dtype::U8 | Dtype::BOOL => bytes.iter().map(|&b| b as i32).collect(),
            other => {
                return Err(WeightError::DType {
                    name: name.to_string(),
                    expected: "I32, I64, U8 or BOOL",
                    found: format!("{other:?}"),
                })
            }
        };
        Ok((e.shape.clone(), data))
    }
}

/// Reads a model's parameters from [`Weights`], collecting every problem instead of stopping
/// at the first, so one error lists all missing keys, unexpected keys and shape mismatches.
pub struct WeightReader<'a> {
    weights: &'a Weights,
    model: String,
    used: BTreeSet<String>,
    missing: Vec<(String, Vec<usize>)>,
    shapes: Vec<ShapeMismatch>,
    non_finite: Vec<(String, usize, f32)>,
    other: Option<WeightError>,
}

impl<'a> WeightReader<'a> {
    /// Starts reading for `model` (named in the error).
    pub fn new(weights: &'a Weights, model: &str) -> Self {
        Self {
            weights,
            model: model.to_string(),
            used: BTreeSet::new(),
            missing: Vec::new(),
            shapes: Vec::new(),
            non_finite: Vec::new(),
            other: None,
        }
    }

    /// Reads `name` expecting `shape`. On any problem the problem is recorded and `None` is
    /// returned; the model keeps building so that [`WeightReader::finish`] can report all of them.
    pub fn read(&mut self, name: &str, shape: &[usize]) -> Option<Vec<f32>> {
        if !self.check(name, shape) {
            return None;
        }
        match self.weights.f32(name) {
            Ok((_, data)) => {
                if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                    self.non_finite.push((name.to_string(), i, data[i]));
                    return None;
                }
                Some(data)
            }
            Err(e) => {
                self.other.get_or_insert(e);
                None
            }
        }
    }

    /// Reads the integer tensor `name` (I32, I64, U8 or BOOL, as [`Weights::i32`]) expecting
    /// `shape`, e.g. a `register_buffer` index table; problems are recorded as by
    /// [`WeightReader::read`].
    pub fn read_i32(&mut self, name: &str, shape: &[usize]) -> Option<Vec<i32>> {
        if !self.check(name, shape) {
            return None;
        }
        match self.weights.i32(name) {
            Ok((_, data)) => Some(data),
            Err(e) => {
                self.other.get_or_insert(e);
                None
            }
        }
    }

    /// Like [`WeightReader::read`] without decoding the data: records a use, a missing key or
    /// a shape mismatch, and says whether `name` is there with `shape` (for checking a weights
    /// file against a model before building it).
    pub fn check(&mut self, name: &str, shape: &[usize]) -> bool {
        self.used.insert(name.to_string());
        let Some(found) = self.weights.shape(name) else {
            self.missing.push((name.to_string(), shape.to_vec()));
            return false;
        };
        if found != shape {
            self.shapes.push(ShapeMismatch {
                name: name.to_string(),
                expected: shape.to_vec(),
                found: found.to_vec(),
            });
            return false;
        }
        true
    }

    /// Whether the weights hold `name` (does not count as a use).
    pub fn contains(&self, name: &str) -> bool {
        self.weights.contains(name)
    }

    /// Shape of `name` in the weights, if present (does not count as a use).
    pub fn shape_of(&self, name: &str) -> Option<&[usize]> {
        self.weights.shape(name)
    }

    /// Marks keys under these prefixes as deliberately unused (e.g. a classifier head).
    pub fn ignore_prefix(&mut self, prefix: &str) {
        let keys: Vec<String> = self
            .weights
            .keys()
            .filter(|k| k.starts_with(prefix))
            .map(str::to_string)
            .collect();
        self.used.extend(keys);
    }

    /// Marks keys ending in `suffix` as deliberately unused (e.g. batch norm's
    /// `num_batches_tracked`).
    pub fn ignore_suffix(&mut self, suffix: &str) {
        let keys: Vec<String> = self
            .weights
            .keys()
            .filter(|k| k.ends_with(suffix))
            .map(str::to_string)
            .collect();
        self.used.extend(keys);
    }

    /// Keys (with shapes) asked for but absent, in request order: reading a model against
    /// empty [`Weights`] lists its whole parameter set.
    pub fn missing(&self) -> &[(String, Vec<usize>)] {
        &self.missing
    }

    /// Succeeds only if every expected key was present with the right shape and no key was left unused.
    pub fn finish(self) -> Result<(), WeightError> {
        if let Some(e) = self.other {
            return Err(e);
        }
        if !self.non_finite.is_empty() {
            return Err(WeightError::NonFinite {
                model: self.model,
                tensors: self.non_finite,
            });
        }
        let unexpected: Vec<String> = self
            .weights
            .keys()
            .filter(|k| !self.used.contains(*k))
            .map(str::to_string)
            .collect();
        if self.missing.is_empty() && unexpected.is_empty() && self.shapes.is_empty() {
            return Ok(());
        }
        Err(WeightError::Mismatch {
            model: self.model,
            missing: self.missing.into_iter().map(|(n, _)| n).collect(),
            unexpected,
            shapes: self.shapes,
        })
    }
}

/// Deterministic pseudo-random parameters, identical to `tools/ref/seeded.py`, so tests and
/// demos can use full-size models whose weights are regenerated rather than committed.
///
/// Element `i` of tensor `key` is `u = splitmix64(fnv1a64(key) ^ seed, i)` mapped to
/// `r = 2u - 1 ∈ [-1, 1)` with 24-bit resolution, then scaled by the tensor's role:
/// 1-D `*weight` (norm scales) and `*running_var` `1 + 0.1 r`; other 1-D (biases) `0.05 r`; `cls_token`,
/// `pos_embed` and other tensors with leading dimension 1 `0.1 r`; everything else
/// `r · sqrt(3 / fan_in)` with `fan_in = numel / shape[0]` (unit-variance activations).
pub fn seeded_tensor(key: &str, shape: &[usize], seed: u64) -> Vec<f32> {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in key.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    let base = h ^ seed;
    let numel: usize = shape.iter().product();
    let scale_of = |r: f32| -> f32 {
        if shape.len() == 1 {
            if key.ends_with("weight") || key.ends_with("running_var") {
                1.0 + 0.1 * r
            } else {
                0.05 * r
            }
        } else if shape.first() == Some(&1) {
            0.1 * r
        } else {
            let fan_in = (numel / shape[0].max(1)).max(1) as f32;
            r * (3.0 / fan_in).sqrt()
        }
    };
    (0..numel as u64)
        .map(|i| {
            let mut z = base.wrapping_add((i + 1).wrapping_mul(0x9e3779b97f4a7c15));
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
            z ^= z >> 31;
            let u = (z >> 40) as f32 / (1u64 << 24) as f32;
            scale_of(2.0 * u - 1.0)
        })
        .collect()
}

impl Weights {
    /// Seeded weights (see [`seeded_tensor`]) for the given keys and shapes.
    pub fn seeded(specs: &[(String, Vec<usize>)], seed: u64) -> Result<Self, WeightError> {
        Self::from_f32(
            specs
                .iter()
                .map(|(k, s)| (k.clone(), s.clone(), seeded_tensor(k, s, seed)))
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::TensorView;

    fn file(tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
        let views: Vec<(String, TensorView<'_>)> = tensors
            .iter()
            .map(|(n, d, s, b)| (n.to_string(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        safetensors::serialize(views, None).unwrap()
    }

    #[test]
    fn half_precision_is_converted_to_f32() {
        let vals = [1.5f32, -2.25, 0.0, 65504.0];
        let f16: Vec<u8> = vals
            .iter()
            .flat_map(|v| half::f16::from_f32(*v).to_le_bytes())
            .collect();
        let bf16: Vec<u8> = vals
            .iter()
            .flat_map(|v| half::bf16::from_f32(*v).to_le_bytes())
            .collect();
        let w = Weights::from_bytes(
            file(&[("a", Dtype::F16, vec![4], f16), ("b", Dtype::BF16, vec![2, 2], bf16)]),
            "mem",
        )
        .unwrap();
        assert_eq!(w.f32("a").unwrap().1, vals.to_vec());
        let (shape, b) = w.f32("b").unwrap();
        assert_eq!(shape, vec![2, 2]);
        assert_eq!(&b[..3], &vals[..3]);
    }

    #[test]
    fn truncated_and_garbage_files_are_typed_errors() {
        let bytes = file(&[("a", Dtype::F32, vec![8], vec![0u8; 32])]);
        for cut in [0, 5, 8, 20, bytes.len() - 1] {
            assert!(
                matches!(
                    Weights::from_bytes(bytes[..cut].to_vec(), "cut"),
                    Err(WeightError::Parse { .. })
                ),
                "cut at {cut}"
            );
        }
        assert!(matches!(
            Weights::from_bytes(b"not a safetensors file at all".to_vec(), "junk"),
            Err(WeightError::Parse { .. })
        ));
        assert!(matches!(
            Weights::open("/nonexistent/w.safetensors"),
            Err(WeightError::Io { .. })
        ));
    }

    #[test]
    fn wrong_dtype_and_missing_keys_are_typed_errors() {
        let w = Weights::from_bytes(file(&[("idx", Dtype::I32, vec![2], vec![0u8; 8])]), "mem").unwrap();
        assert!(matches!(w.f32("idx"), Err(WeightError::DType { .. })));
        assert!(matches!(w.f32("nope"), Err(WeightError::NotFound { .. })));
        assert_eq!(w.i32("idx").unwrap().1, vec![0, 0]);
    }

    #[test]
    fn reader_reads_int64_buffers_and_records_their_problems() {
        let idx: Vec<u8> = [84i64, 83, 0, 168].iter().flat_map(|v| v.to_le_bytes()).collect();
        let w = Weights::from_bytes(
            file(&[
                ("idx", Dtype::I64, vec![2, 2], idx),
                ("f", Dtype::F32, vec![1], vec![0u8; 4]),
            ]),
            "mem",
        )
        .unwrap();
        let mut r = WeightReader::new(&w, "test");
        assert_eq!(r.read_i32("idx", &[2, 2]), Some(vec![84, 83, 0, 168]));
        assert_eq!(r.read_i32("missing", &[1]), None);
        assert_eq!(r.missing(), [("missing".to_string(), vec![1])]);
        let mut r = WeightReader::new(&w, "test");
        assert_eq!(r.read_i32("idx", &[2, 2]), Some(vec![84, 83, 0, 168]));
        // A float tensor where an index is expected: the dtype error is kept for finish.
        assert_eq!(r.read_i32("f", &[1]), None);
        assert!(matches!(r.finish(), Err(WeightError::DType { name, .. }) if name == "f"));
    }

    #[test]
    fn a_key_in_two_files_is_an_error() {
        let dir = std::env::temp_dir().join(format!("posefuse-weights-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (p1, p2) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
        std::fs::write(&p1, file(&[("x", Dtype::F32, vec![1], vec![0u8; 4])])).unwrap();
        std::fs::write(
            &p2,
            file(&[
                ("x", Dtype::F32, vec![1], vec![0u8; 4]),
                ("y", Dtype::F32, vec![1], vec![0u8; 4]),
            ]),
        )
        .unwrap();
        assert!(matches!(
            Weights::open_many(&[&p1, &p2]),
            Err(WeightError::DuplicateKey { .. })
        ));
        std::fs::write(&p2, file(&[("y", Dtype::F32, vec![1], vec![0u8; 4])])).unwrap();
        let merged = Weights::open_many(&[&p1, &p2]).unwrap();
        assert_eq!(merged.keys().collect::<Vec<_>>(), vec!["x", "y"]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn tensors_in_memory_with_one_name_twice_are_refused() {
        let t = |n: &str| (n.to_string(), vec![1], vec![0.0f32]);
        assert!(matches!(
            Weights::from_f32(vec![t("a"), t("b"), t("a")]),
            Err(WeightError::DuplicateKey { key, .. }) if key == "a"
        ));
        let ints = vec![("b".to_string(), vec![1], vec![0i32])];
        assert!(matches!(
            Weights::from_f32_i32(vec![t("a"), t("b")], ints),
            Err(WeightError::DuplicateKey { key, .. }) if key == "b"
        ));
    }

    #[test]
    fn reader_reports_everything_at_once() {
        let w = Weights::from_f32(vec![
            ("a".into(), vec![2], vec![1.0, 2.0]),
            ("b".into(), vec![3], vec![0.0; 3]),
            ("c".into(), vec![1], vec![0.0]),
        ])
        .unwrap();
        let mut r = WeightReader::new(&w, "test");
        assert_eq!(r.read("a", &[2]), Some(vec![1.0, 2.0]));
        assert_eq!(r.read("b", &[4]), None);
        assert_eq!(r.read("d", &[5]), None);
        match r.finish() {
            Err(WeightError::Mismatch {
                missing,
                unexpected,
                shapes,
                ..
            }) => {
                assert_eq!(missing, vec!["d".to_string()]);
                assert_eq!(unexpected, vec!["c".to_string()]);
                assert_eq!(
                    shapes,
                    vec![ShapeMismatch {
                        name: "b".into(),
                        expected: vec![4],
                        found: vec![3]
                    }]
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn non_finite_parameters_are_refused_by_name() {
        let mut bad = vec![0.5f32; 6];
        bad[4] = f32::NAN;
        let w = Weights::from_f32(vec![
            ("ok".into(), vec![2], vec![1.0, 2.0]),
            ("nan".into(), vec![6], bad),
            ("inf".into(), vec![1], vec![f32::NEG_INFINITY]),
        ])
        .unwrap();
        let mut r = WeightReader::new(&w, "m");
        assert!(r.read("ok", &[2]).is_some());
        assert!(r.read("nan", &[6]).is_none());
        assert!(r.read("inf", &[1]).is_none());
        match r.finish() {
            Err(WeightError::NonFinite { model, tensors }) => {
                assert_eq!(model, "m");
                assert_eq!(tensors.len(), 2);
                assert_eq!((tensors[0].0.as_str(), tensors[0].1), ("nan", 4));
                assert_eq!((tensors[1].0.as_str(), tensors[1].1), ("inf", 0));
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_header_naming_a_key_twice_is_refused() {
        let header = r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#;
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&[0u8; 8]);
        match Weights::from_bytes(bytes, "dup.safetensors") {
            Err(WeightError::Parse { reason, .. }) => assert!(reason.contains("\"a\" twice"), "{reason}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn long_key_lists_are_summarised_by_group() {
        let keys: Vec<(String, Vec<usize>)> = (0..400)
            .map(|i| (format!("backbone.blocks.{}.mlp.fc{}.weight", i / 2, i % 2), vec![1]))
            .chain([("head.weight".to_string(), vec![1])])
            .collect();
        let w = Weights::seeded(&[], 0).unwrap();
        let mut r = WeightReader::new(&w, "vit");
        for (k, s) in &keys {
            r.read(k, s);
        }
        let err = r.finish().unwrap_err();
        let text = err.to_string();
        assert!(text.len() < 400, "{} bytes: {text}", text.len());
        assert!(text.contains("401 missing"), "{text}");
        assert!(
            text.contains("backbone.blocks.N.mlp.fc0 × 200") && text.contains("head × 1"),
            "{text}"
        );
        match err {
            WeightError::Mismatch { missing, .. } => assert_eq!(missing.len(), 401),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn seeded_values_are_stable() {
        // Pinned against tools/ref/seeded.py (python -c "from seeded import *; print(seeded_tensor('w', (2, 3), 7))").
        let a = seeded_tensor("w", &[2, 3], 7);
        let python = [
            -0.20392609f32,
            -0.79051816,
            -0.7518059,
            0.24128997,
            -0.6072459,
            0.78957915,
        ];
        for (x, y) in a.iter().zip(python) {
            assert!((x - y).abs() < 1e-7, "{a:?} vs {python:?}");
        }
        assert_ne!(a, seeded_tensor("w", &[2, 3], 8));
        assert!(a.iter().all(|v| v.abs() <= 1.0));
    }
}
