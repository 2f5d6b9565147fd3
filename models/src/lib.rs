//! # posefuse-models
//!
//! One module per model. Each has a `Config` (deserialised from the runner's JSON), loads its
//! parameters by their PyTorch `state_dict` keys through a [`WeightScope`] (a
//! [`WeightReader`] positioned at the model's module, entered block by block with
//! [`WeightScope::pp`]), and builds an engine [`Graph`]; models never touch wgpu.
//!
//! The [`registry`] is the one list of models: each implements [`Model`] in its file, and
//! `posefuse run`, `keys`, [`build`] and [`expected_weights`] go through it by name.

#![warn(missing_docs)]

use std::collections::HashMap;

use posefuse_engine::{Graph, GraphError, MemoryBudget, WeightError, Weights};

pub mod blazepose;
pub mod box_crop;
pub mod densefusion;
pub mod dttdnet;
pub mod hmr2;
pub mod lifnet;
pub mod maxvit;
pub mod mm_pvnet;
pub mod object_input;
pub mod pnp;
pub mod pointnet2;
pub mod pose_math;
pub mod psp;
pub mod pvnet;
pub mod ransac_voting;
pub mod registry;
pub mod resnet;
pub mod smpl;
pub mod spectral;
pub mod tflite;
pub mod vifpe;
pub mod vit;
pub mod voxelposenet;

pub use posefuse_engine::nn::WeightScope;
pub use posefuse_engine::WeightReader;
pub use registry::{Built, InputShapes, Model, Runs, WeightList, REGISTRY};

/// Errors from configuring or building a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// The JSON config is malformed or inconsistent.
    #[error("config of {model}: {what}: expected {expected}, found {found}")]
    Config {
        /// The model.
        model: &'static str,
        /// The key or rule.
        what: String,
        /// What is accepted.
        expected: String,
        /// What was given.
        found: String,
    },
    /// An input tensor is missing or has the wrong shape.
    #[error("input {name:?} of {model}: expected {expected}, found {found}")]
    Input {
        /// The model.
        model: &'static str,
        /// The input.
        name: String,
        /// Expected shape.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A registered pipeline (several graphs with host steps between them) was asked for as
    /// one graph.
    #[error("{name} is a pipeline (several graphs with host steps, or host steps alone), not one graph: run it through the posefuse facade (posefuse run {name})")]
    Pipeline {
        /// The pipeline.
        name: &'static str,
    },
    /// The model file (SMPL's converted file, whose sizes define the model) is inconsistent.
    #[error("model file of {model}: {what}: expected {expected}, found {found}")]
    ModelFile {
        /// The model.
        model: &'static str,
        /// The tensor or rule.
        what: String,
        /// What is accepted.
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// Weight groups the configured modality reads are absent from the weights.
    #[error("weights of {model} for {needed_by}: missing weight groups {}; present: {}", .missing.join(" "), if .present.is_empty() { "none".to_string() } else { .present.join(" ") })]
    MissingGroups {
        /// The model.
        model: &'static str,
        /// What needs them (the modality).
        needed_by: String,
        /// Key prefixes of the absent groups.
        missing: Vec<String>,
        /// Key prefixes of the groups present.
        present: Vec<String>,
    },
    /// The model holds things this engine does not implement (a TFLite graph's operators).
    #[error("{model}: unsupported {what}: {}; supported: {supported}", .found.join(", "))]
    Unsupported {
        /// The model.
        model: &'static str,
        /// What kind of thing (`operators`, `options`).
        what: String,
        /// What is supported.
        supported: String,
        /// Every unsupported one, with where it is.
        found: Vec<String>,
    },
    /// No model of that name.
    #[error("unknown model {name:?}; known models: {known}")]
    UnknownModel {
        /// The name given.
        name: String,
        /// The registry.
        known: String,
    },
    /// The weights do not fit the model.
    #[error(transparent)]
    Weights(#[from] WeightError),
    /// Graph construction failed (a shape error names the node).
    #[error(transparent)]
    Graph(#[from] GraphError),
}

impl ModelError {
    /// A sub-model's config error reported as `model`'s (mm-PVNet's PVNet keys, VIFPE's
    /// MaxViT ones); other errors unchanged.
    pub(crate) fn in_model(self, model: &'static str) -> Self {
        match self {
            ModelError::Config {
                what, expected, found, ..
            } => ModelError::Config {
                model,
                what,
                expected,
                found,
            },
            other => other,
        }
    }

    /// A config key or rule broken: what, what is accepted, what was given.
    pub fn config(
        model: &'static str,
        what: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        ModelError::Config {
            model,
            what: what.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }

    /// An input tensor missing or of the wrong shape or value.
    pub fn input(
        model: &'static str,
        name: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        ModelError::Input {
            model,
            name: name.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }

    /// A model file inconsistent with itself or the config.
    pub fn model_file(
        model: &'static str,
        what: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        ModelError::ModelFile {
            model,
            what: what.into(),
            expected: expected.into(),
            found: found.into(),
        }
    }
}

/// Builds the graph of `model` from its JSON config, weights and the shapes of the given
/// input tensors (the batch size comes from the inputs), through the [`registry`], for any
/// device ([`MemoryBudget::PORTABLE`]: every adapter binds it). With a device at hand,
/// [`build_for`] chunks to what it binds instead.
pub fn build(
    model: &str,
    config: &serde_json::Value,
    weights: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
) -> Result<Graph, ModelError> {
    build_for(model, config, weights, inputs, MemoryBudget::PORTABLE)
}

/// [`build`] for a device binding `budget` bytes per tensor (`MemoryBudget::of(&gpu)`): work
/// that would not fit one binding is split into chunks of it.
pub fn build_for(
    model: &str,
    config: &serde_json::Value,
    weights: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
    budget: MemoryBudget,
) -> Result<Graph, ModelError> {
    registry::find(model)?.build(config, weights, inputs, budget)
}

/// Every parameter `model` reads for this config, with its shape, in load order (the model
/// is built against empty weights and the reader's requests are collected). SMPL's sizes
/// come from its model file, so `smpl` needs `model_file`; the others ignore it.
pub fn expected_weights(
    model: &str,
    config: &serde_json::Value,
    inputs: &HashMap<String, Vec<usize>>,
    model_file: Option<&Weights>,
) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    registry::find(model)?.weights(config, inputs, model_file)
}

/// ImageNet mean (RGB, 0..1): the normalisation of every image model here (HMR2's crop, the
/// ViT demo, ResNet).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation (RGB, 0..1).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The largest count or width a config may give: centroids, neighbours, keypoints, channels,
/// widths, image sides, heads (2^24 = 16 777 216). Every tensor a model builds must also stay
/// within [`posefuse_engine::MAX_ELEMENTS`] (u32 indices), which the graph checks with the
/// tensor's name; this cap refuses absurd numbers in the config itself, before anything is
/// derived from them.
pub const MAX_CONFIG_COUNT: usize = 1 << 24;

/// The most chunks a model splits one piece of work into for its memory budget (a PointNet++
/// level's grouped rows, SMPL's skinning, VoxelPoseNet-SE's volumes): each chunk is a few
/// graph nodes, so this bounds the graph a config and a batch can ask for (4096 chunks of
/// 128 MiB are 512 GiB of activations).
pub const MAX_CHUNKS: u64 = 4096;

/// The most layers a config may stack in one place (transformer blocks, decoder layers, basic
/// blocks per ResNet stage): each is a few graph nodes and weights built at load, so this
/// bounds the memory a config alone can ask for (ViT-H has 32 blocks).
pub const MAX_CONFIG_DEPTH: usize = 1024;

/// Deserialises a model's config, or the raw JSON form of one, from the runner's JSON.
/// Configs are `#[serde(deny_unknown_fields, default)]`, so a key left out takes its value
/// from the config's `Default`; serde's errors (an unknown key, a value of the wrong type, a
/// required key missing) become [`ModelError::Config`] naming `what` ("JSON" for the whole
/// config), what is accepted, and serde's message as what was found. Values are checked
/// afterwards, by each config's `validate`.
pub(crate) fn deserialize<T: serde::de::DeserializeOwned>(
    model: &'static str,
    what: &str,
    expected: &str,
    json: &serde_json::Value,
) -> Result<T, ModelError> {
    T::deserialize(json).map_err(|e| ModelError::config(model, what, expected, e.to_string()))
}

/// Checks one size from a config: `min ..= max`, else [`ModelError::Config`] naming the key
/// and the range.
pub(crate) fn check_size(
    model: &'static str,
    what: impl Into<String>,
    value: usize,
    min: usize,
    max: usize,
) -> Result<usize, ModelError> {
    if (min..=max).contains(&value) {
        return Ok(value);
    }
    Err(ModelError::config(
        model,
        what,
        format!("{min} to {max}"),
        value.to_string(),
    ))
}

/// The product of sizes derived from a config, overflow-checked and at most `max`, else
/// [`ModelError::Config`] naming what the product is (`what`) and the limit (`why`).
pub(crate) fn checked_product(
    model: &'static str,
    what: impl Into<String>,
    factors: &[usize],
    max: usize,
    why: &str,
) -> Result<usize, ModelError> {
    match factors.iter().try_fold(1usize, |acc, &f| acc.checked_mul(f)) {
        Some(n) if n <= max => Ok(n),
        product => Err(ModelError::Config {
            model,
            what: what.into(),
            expected: format!("at most {max} ({why})"),
            found: match product {
                Some(n) => format!("{} = {n}", dims(factors)),
                None => format!("{} (overflows)", dims(factors)),
            },
        }),
    }
}

fn dims(factors: &[usize]) -> String {
    factors.iter().map(usize::to_string).collect::<Vec<_>>().join(" × ")
}

pub(crate) fn input_shape<'a>(
    model: &'static str,
    inputs: &'a HashMap<String, Vec<usize>>,
    name: &str,
    expected: &str,
) -> Result<&'a [usize], ModelError> {
    inputs
        .get(name)
        .map(Vec::as_slice)
        .ok_or_else(|| ModelError::input(model, name, expected, "no such tensor in the input file"))
}

/// Rejects NaN and infinite values in an input tensor (sampling, ball queries and skinning
/// would silently produce garbage from them).
pub fn check_finite(model: &'static str, name: &str, data: &[f32]) -> Result<(), ModelError> {
    match data.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ModelError::input(
            model,
            name,
            "finite values",
            format!("{} at element {i}", data[i]),
        )),
    }
}
