//! A TensorFlow Lite graph on engine ops: the operators of a `.tflite` file, converted by
//! `tools/convert_tflite.py` into a JSON graph (`posefuse.tflite/1`, the runner's config) and
//! safetensors weights (`tensors.{index}`: every constant tensor in its TFLite layout and
//! dtype; float16 is decoded to f32 at load).
//!
//! The graph is built operator by operator in file order (TFLite stores them topologically).
//! TFLite is channels-last; the engine's convolutions are channels-first. Every 4-D activation
//! is kept as NCHW inside the graph and its TFLite (NHWC) shape is remembered beside it, so
//! the layout changes once per tensor that needs its logical order (a reshape, a concat on a
//! non-channel axis, a graph output), never per convolution. Inputs and outputs are in TFLite's
//! own shapes and layouts, named by their tensor names.
//!
//! Supported operators ([`SUPPORTED`]): `CONV_2D`, `DEPTHWISE_CONV_2D` (SAME padding
//! asymmetric as TensorFlow pads, dilation, depth multiplier), `MAX_POOL_2D`, `AVERAGE_POOL_2D`
//! (VALID, or SAME without padding), `ADD`, `SUB`, `MUL` (broadcasting), `PAD`, `RESHAPE`,
//! `CONCATENATION`, `RESIZE_BILINEAR` (half-pixel centres or aligned corners),
//! `DEPTH_TO_SPACE`, `LOGISTIC`, `TANH`, `RELU`, `RELU6`, and `DEQUANTIZE` / `DENSIFY` of
//! constants (the converter stores the dense, dequantised data). Fused activations `NONE`,
//! `RELU`, `RELU6`, `TANH`. Anything else is refused at [`Config::validate`], every
//! unsupported operator named with its index.

mod lower;

use std::collections::HashMap;

use posefuse_engine::{Graph, MemoryBudget, Weights};
use serde::Deserialize;

use crate::ModelError;

/// The runner name, and the model in error messages.
pub const NAME: &str = "tflite";

/// The converter's format tag.
pub const FORMAT: &str = "posefuse.tflite/1";

/// Operators the builder lowers.
pub const SUPPORTED: &[&str] = &[
    "ADD",
    "AVERAGE_POOL_2D",
    "CONCATENATION",
    "CONV_2D",
    "DENSIFY",
    "DEPTHWISE_CONV_2D",
    "DEPTH_TO_SPACE",
    "DEQUANTIZE",
    "LOGISTIC",
    "MAX_POOL_2D",
    "MUL",
    "PAD",
    "RELU",
    "RELU6",
    "RESHAPE",
    "RESIZE_BILINEAR",
    "SUB",
    "TANH",
];

/// Operators (and tensors) a graph may hold at most.
pub const MAX_OPERATORS: usize = 100_000;

/// A converted TFLite graph (`tools/convert_tflite.py`'s JSON). Unknown top-level keys are
/// refused (a typo); operators and tensors may carry keys this builder does not read.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct Config {
    /// [`FORMAT`].
    pub format: String,
    /// The `.tflite` file it came from.
    #[serde(default)]
    pub source: String,
    /// That file's SHA-256.
    #[serde(default)]
    pub sha256: String,
    /// Graph input tensors (indices into `tensors`).
    pub inputs: Vec<usize>,
    /// Graph output tensors.
    pub outputs: Vec<usize>,
    /// Every tensor of subgraph 0, by index.
    pub tensors: Vec<TensorInfo>,
    /// The operators in execution order.
    pub operators: Vec<Operator>,
    /// Operators the converter folded into constants (`DENSIFY` of pruned weights: the dense
    /// data is stored under the sparse input's index and the consumers read it), for the
    /// record; the builder reads nothing from them.
    #[serde(default)]
    pub folded: Vec<serde_json::Value>,
}

/// One tensor of the graph.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[non_exhaustive]
pub struct TensorInfo {
    /// Its index (equal to its position in `tensors`).
    pub index: usize,
    /// TFLite's name.
    pub name: String,
    /// Its shape (TFLite's layout).
    pub shape: Vec<usize>,
    /// `float32`, `float16`, `int32`, ...
    pub dtype: String,
    /// Whether it holds data (a weight, `tensors.{index}` in the safetensors file).
    #[serde(default)]
    pub constant: bool,
}

/// One operator.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[non_exhaustive]
pub struct Operator {
    /// Its index in the file.
    pub index: usize,
    /// The builtin operator (`CONV_2D`, ...), or `CUSTOM`.
    pub op: String,
    /// Input tensors; −1 for an omitted optional input.
    pub inputs: Vec<i64>,
    /// Output tensors.
    pub outputs: Vec<usize>,
    /// The builtin options, the schema's field names in snake case, enums as their names.
    #[serde(default)]
    pub options: serde_json::Map<String, serde_json::Value>,
    /// A custom operator's code.
    #[serde(default)]
    pub custom_code: Option<String>,
}

impl Config {
    /// Parses the converter's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(
            NAME,
            "JSON",
            "tools/convert_tflite.py's graph: format, inputs, outputs, tensors, operators",
            v,
        )?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks the format tag, that every index is in range and every tensor is written once
    /// before it is read, and that every operator is [`SUPPORTED`] (all unsupported ones are
    /// named at once, with their indices).
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.format != FORMAT {
            return Err(ModelError::config(NAME, "format", FORMAT, self.format.clone()));
        }
        let n = self.tensors.len();
        crate::check_size(NAME, "tensors", n, 1, MAX_OPERATORS)?;
        crate::check_size(NAME, "operators", self.operators.len(), 1, MAX_OPERATORS)?;
        if let Some((i, t)) = self.tensors.iter().enumerate().find(|(i, t)| t.index != *i) {
            return Err(ModelError::config(
                NAME,
                format!("tensors[{i}].index"),
                i.to_string(),
                t.index.to_string(),
            ));
        }
        for t in &self.tensors {
            if t.shape.len() > posefuse_engine::MAX_RANK {
                return Err(ModelError::config(
                    NAME,
                    format!("tensor {} ({:?}) shape", t.index, t.name),
                    format!("at most {} dimensions", posefuse_engine::MAX_RANK),
                    format!("{:?}", t.shape),
                ));
            }
        }
        let unsupported: Vec<String> = self
            .operators
            .iter()
            .filter(|o| !SUPPORTED.contains(&o.op.as_str()))
            .map(|o| match &o.custom_code {
                Some(code) => format!("{} {code:?} (operator {})", o.op, o.index),
                None => format!("{} (operator {})", o.op, o.index),
            })
            .collect();
        if !unsupported.is_empty() {
            return Err(ModelError::Unsupported {
                model: NAME,
                what: "operators".into(),
                supported: SUPPORTED.join(", "),
                found: unsupported,
            });
        }
        // Each tensor is produced once (a graph input, a constant or one operator's output)
        // before any operator reads it.
        let mut ready = vec![false; n];
        let bad = |what: String, expected: &str, found: String| ModelError::config(NAME, what, expected, found);
        for &i in &self.inputs {
            if i >= n || self.tensors[i].constant {
                return Err(bad("inputs".into(), "indices of non-constant tensors", i.to_string()));
            }
            ready[i] = true;
        }
        for t in self.tensors.iter().filter(|t| t.constant) {
            ready[t.index] = true;
        }
        for o in &self.operators {
            for &i in &o.inputs {
                if i >= 0 && (i as usize >= n || !ready[i as usize]) {
                    return Err(bad(
                        format!("operator {} ({}) input", o.index, o.op),
                        "a tensor written before it (an input, a constant or an earlier output)",
                        i.to_string(),
                    ));
                }
            }
            for &i in &o.outputs {
                if i >= n || ready[i] {
                    return Err(bad(
                        format!("operator {} ({}) output", o.index, o.op),
                        "a tensor not written before",
                        i.to_string(),
                    ));
                }
                ready[i] = true;
            }
        }
        if let Some(&i) = self.outputs.iter().find(|&&i| i >= n || !ready[i]) {
            return Err(bad("outputs".into(), "tensors the operators write", i.to_string()));
        }
        Ok(())
    }

    /// The tensor `index` (validated in range).
    pub(crate) fn tensor(&self, index: usize) -> &TensorInfo {
        &self.tensors[index]
    }

    /// Every constant an operator reads, as (`tensors.{index}`, TFLite shape), in operator
    /// order.
    pub fn expected_weights(&self) -> crate::WeightList {
        let mut seen = vec![false; self.tensors.len()];
        let mut out = Vec::new();
        for o in &self.operators {
            for &i in o.inputs.iter().filter(|&&i| i >= 0) {
                let t = &self.tensors[i as usize];
                if t.constant && !std::mem::replace(&mut seen[t.index], true) {
                    out.push((weight_key(t.index), t.shape.clone()));
                }
            }
        }
        out
    }
}

/// The safetensors key of constant tensor `index`.
pub fn weight_key(index: usize) -> String {
    format!("tensors.{index}")
}

/// Builds the graph: inputs by tensor name in TFLite's shapes (which `inputs` must match),
/// outputs by tensor name.
pub fn build_graph(
    cfg: &Config,
    weights: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
    budget: MemoryBudget,
) -> Result<Graph, ModelError> {
    cfg.validate()?;
    lower::build(cfg, weights, inputs, budget)
}

/// The graph's operators on `g`, from `inputs` (by tensor name, TFLite's shapes) to its
/// outputs (by tensor name, TFLite's shapes and layouts): for pipelines that put their own
/// preprocessing before a TFLite model in one graph.
pub fn forward(
    g: &mut Graph,
    cfg: &Config,
    weights: &Weights,
    inputs: &HashMap<String, posefuse_engine::Value>,
) -> Result<HashMap<String, posefuse_engine::Value>, ModelError> {
    cfg.validate()?;
    lower::forward(g, cfg, weights, inputs)
}

/// The `tflite` runner.
pub struct Tflite;

impl crate::Model for Tflite {
    const NAME: &'static str = NAME;
    const SUMMARY: &'static str = "a TensorFlow Lite graph converted by tools/convert_tflite.py (BlazePose)";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, weights, inputs, budget)
    }
    fn weights(cfg: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        Ok(cfg.expected_weights())
    }
}

#[cfg(test)]
mod tests;
