//! The one list of models the runner knows. A model implements [`Model`] in its own file
//! (name, one-line summary, config, graph, parameter list) and takes one line in
//! [`REGISTRY`]; the CLI's `run`, `keys` and `--help`, [`build`](crate::build) and
//! [`expected_weights`](crate::expected_weights) all go through it.

use std::collections::HashMap;

use posefuse_engine::{Graph, MemoryBudget, Weights};

use crate::{
    densefusion, dttdnet, hmr2, lifnet, maxvit, mm_pvnet, pnp, pointnet2, pvnet, ransac_voting, resnet, smpl, tflite,
    vifpe, vit, voxelposenet, ModelError,
};

/// The shapes of a model's input tensors, by name (the batch size comes from them).
pub type InputShapes = HashMap<String, Vec<usize>>;

/// A model's parameters as (checkpoint key, shape), in load order.
pub type WeightList = Vec<(String, Vec<usize>)>;

/// What building a graph gives.
pub type Built = Result<Graph, ModelError>;

/// A model the runner can build.
pub trait Model {
    /// The runner name (`posefuse run NAME`).
    const NAME: &'static str;
    /// One line for `--help` and the README's runner table.
    const SUMMARY: &'static str;
    /// The parsed and validated config.
    type Config;
    /// Parses and validates the runner's JSON config.
    fn config(json: &serde_json::Value) -> Result<Self::Config, ModelError>;
    /// Builds the graph for these weights and input shapes, for a device that binds `budget`
    /// bytes per tensor (work that would not fit is chunked; see [`Graph::memory_budget`]).
    fn build(
        cfg: &Self::Config,
        weights: &Weights,
        inputs: &InputShapes,
        budget: MemoryBudget,
    ) -> Result<Graph, ModelError>;
    /// Every parameter the model reads, with its shape, in load order; `model_file` is the
    /// file whose sizes define the parameter set, for models that have one (SMPL).
    fn weights(
        cfg: &Self::Config,
        inputs: &InputShapes,
        model_file: Option<&Weights>,
    ) -> Result<WeightList, ModelError>;
}

/// How the runner executes a registered model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Runs {
    /// One graph: config + weights + input tensors → output tensors.
    Graph,
    /// Several graphs with host steps between them, or host steps alone, driven by the
    /// `posefuse` facade (`voxelposenet`: `posefuse::rgbd`; `pnp`: `posefuse::geometry`); the
    /// parameters are those of the network.
    Pipeline,
}

/// A registry entry: a [`Model`] behind name-based calls.
pub struct Registered {
    /// The runner name.
    pub name: &'static str,
    /// One line of description.
    pub summary: &'static str,
    /// Graph or pipeline.
    pub runs: Runs,
    build: fn(&serde_json::Value, &Weights, &InputShapes, MemoryBudget) -> Result<Graph, ModelError>,
    weights: fn(&serde_json::Value, &InputShapes, Option<&Weights>) -> Result<WeightList, ModelError>,
}

fn build_json<M: Model>(
    json: &serde_json::Value,
    weights: &Weights,
    inputs: &InputShapes,
    budget: MemoryBudget,
) -> Result<Graph, ModelError> {
    M::build(&M::config(json)?, weights, inputs, budget)
}

fn weights_json<M: Model>(
    json: &serde_json::Value,
    inputs: &InputShapes,
    model_file: Option<&Weights>,
) -> Result<WeightList, ModelError> {
    M::weights(&M::config(json)?, inputs, model_file)
}

const fn entry<M: Model>(runs: Runs) -> Registered {
    Registered {
        name: M::NAME,
        summary: M::SUMMARY,
        runs,
        build: build_json::<M>,
        weights: weights_json::<M>,
    }
}

/// Every model, by name.
pub static REGISTRY: &[Registered] = &[
    entry::<densefusion::DenseFusion>(Runs::Graph),
    entry::<dttdnet::DttdNetModel>(Runs::Graph),
    entry::<hmr2::Hmr2>(Runs::Graph),
    entry::<lifnet::LifNet>(Runs::Graph),
    entry::<maxvit::MaxVitT>(Runs::Graph),
    entry::<pointnet2::PointNet2>(Runs::Graph),
    entry::<pvnet::Pvnet>(Runs::Graph),
    entry::<ransac_voting::RansacVoting>(Runs::Graph),
    entry::<resnet::Resnet18>(Runs::Graph),
    entry::<smpl::Smpl>(Runs::Graph),
    entry::<tflite::Tflite>(Runs::Graph),
    entry::<vifpe::VifpeModel>(Runs::Graph),
    entry::<vit::Vit>(Runs::Graph),
    entry::<voxelposenet::VoxelPoseNetNet>(Runs::Graph),
    entry::<voxelposenet::VoxelPoseNet>(Runs::Pipeline),
    entry::<pnp::Pnp>(Runs::Pipeline),
    entry::<mm_pvnet::MmPvnet>(Runs::Pipeline),
];

impl Registered {
    /// Builds this model's graph from its JSON config for a device binding `budget` bytes per
    /// tensor (a pipeline has no single graph: [`ModelError::Pipeline`]).
    pub fn build(
        &self,
        json: &serde_json::Value,
        weights: &Weights,
        inputs: &InputShapes,
        budget: MemoryBudget,
    ) -> Result<Graph, ModelError> {
        if self.runs == Runs::Pipeline {
            return Err(ModelError::Pipeline { name: self.name });
        }
        (self.build)(json, weights, inputs, budget)
    }

    /// Every parameter this model reads for the JSON config (see [`Model::weights`]).
    pub fn weights(
        &self,
        json: &serde_json::Value,
        inputs: &InputShapes,
        model_file: Option<&Weights>,
    ) -> Result<WeightList, ModelError> {
        (self.weights)(json, inputs, model_file)
    }
}

/// The registered model called `name`.
pub fn find(name: &str) -> Result<&'static Registered, ModelError> {
    REGISTRY
        .iter()
        .find(|m| m.name == name)
        .ok_or_else(|| ModelError::UnknownModel {
            name: name.to_string(),
            known: names().collect::<Vec<_>>().join(", "),
        })
}

/// The registered names, in registry order.
pub fn names() -> impl Iterator<Item = &'static str> {
    REGISTRY.iter().map(|m| m.name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_unknown_names_list_them() {
        let mut all: Vec<&str> = names().collect();
        let n = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), n, "a name registered twice");
        match find("nope") {
            Err(ModelError::UnknownModel { name, known }) => {
                assert_eq!(name, "nope");
                assert!(known.contains("vit") && known.contains("voxelposenet"), "{known}");
            }
            other => panic!("{:?}", other.map(|m| m.name)),
        }
        let vpn = find("voxelposenet").unwrap();
        assert_eq!(vpn.runs, Runs::Pipeline);
        let empty = Weights::from_f32(Vec::new()).unwrap();
        assert!(matches!(
            vpn.build(
                &serde_json::json!({}),
                &empty,
                &InputShapes::new(),
                MemoryBudget::PORTABLE
            ),
            Err(ModelError::Pipeline { name: "voxelposenet" })
        ));
    }

    #[test]
    fn every_config_refuses_unknown_keys_and_defaults_from_its_default() {
        for m in REGISTRY {
            let err = m.weights(&serde_json::json!({"typo": 1}), &InputShapes::new(), None);
            assert!(
                matches!(&err, Err(ModelError::Config { what, found, .. })
                    if what == "JSON" && found.starts_with("unknown field `typo`")),
                "{}: {err:?}",
                m.name
            );
        }
        let empty = serde_json::json!({});
        assert_eq!(resnet::Config::from_json(&empty).unwrap(), resnet::Config::default());
        assert_eq!(smpl::Config::from_json(&empty).unwrap(), smpl::Config::default());
        assert_eq!(
            voxelposenet::Config::from_json(&empty).unwrap(),
            voxelposenet::Config::default()
        );
        // LIF-Net as published: HMR2's ViT-H and head, LIF-Net's encoder, global fusion.
        let lif = lifnet::Config::from_json(&serde_json::json!({"vit": "huge"})).unwrap();
        assert_eq!(lif.hmr2.vit, vit::Config::vitpose_preset("huge").unwrap());
        assert_eq!(lif.hmr2.head, hmr2::HeadConfig::default());
        assert_eq!(lif.pointnet2, pointnet2::Config::default());
        assert_eq!(lif.fusion, lifnet::FusionConfig::default());
    }
}
