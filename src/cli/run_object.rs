//! `posefuse run densefusion | dttdnet`: the host steps around the graph. Before the run, the
//! index inputs are checked (the graph gathers zeros for an index out of range, where PyTorch
//! raises); after it, DenseFusion's refinement when the config asks for it
//! (`refine_iterations`): the refiner graph compiled once, iterated by
//! `densefusion::refine_poses`, its result added as `refined_rotation (B, 4)` (w, x, y, z) and
//! `refined_translation (B, 3)`. `--runs` times the estimator graph alone.

use posefuse::engine::{CompiledGraph, DType, Gpu, MemoryBudget, Weights};
use posefuse::models::{densefusion, dttdnet};
use posefuse::object_dense;
use serde_json::Value;

use super::error::Result;
use super::io::{self, HostTensor};

/// Refuses a `choose` outside the crop or an `object` outside the config's objects.
pub(super) fn check_indices(model: &str, config: &Value, input: &Weights) -> Result<()> {
    let num_obj = match model {
        "densefusion" => densefusion::Config::from_json(config)?.num_obj,
        "dttdnet" => dttdnet::Config::from_json(config)?.num_obj,
        _ => return Ok(()),
    };
    // Missing or mis-typed tensors are reported by the build and the input step.
    let (Some(image), Ok((_, choose)), Ok((_, object))) =
        (input.shape("image_crop"), input.i32("choose"), input.i32("object"))
    else {
        return Ok(());
    };
    let pixels = image.get(2..4).map_or(0, |s| s[0] * s[1]);
    Ok(densefusion::check_indices(&choose, &object, pixels, num_obj)?)
}

fn tensor_f32(outputs: &[HostTensor], name: &str) -> Vec<f32> {
    outputs
        .iter()
        .find(|t| t.0 == name)
        .map(|t| {
            t.3.chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        })
        .unwrap_or_default()
}

/// Appends the refined pose to `outputs` (DenseFusion with `refine_iterations` > 0).
pub(super) fn refine(
    gpu: &Gpu,
    model: &str,
    config: &Value,
    weights: &Weights,
    input: &Weights,
    outputs: &mut Vec<HostTensor>,
) -> Result<()> {
    if model != "densefusion" {
        return Ok(());
    }
    let cfg = densefusion::Config::from_json(config)?;
    if cfg.refine_iterations == 0 {
        return Ok(());
    }
    let (shape, points) = input.f32("points")?;
    let (_, object) = input.i32("object")?;
    let (b, n) = (shape[0], shape[1]);
    let graph = densefusion::build_refiner_graph(&cfg, weights, b, n, MemoryBudget::of(gpu))?;
    let mut c = CompiledGraph::compile(gpu, &graph)?;
    let (rotation, translation) = (tensor_f32(outputs, "rotation"), tensor_f32(outputs, "translation"));
    let mut poses: Vec<densefusion::Pose> = (0..b)
        .map(|i| densefusion::Pose {
            rotation: std::array::from_fn(|k| rotation[4 * i + k] as f64),
            translation: std::array::from_fn(|k| translation[3 * i + k] as f64),
        })
        .collect();
    let embedding = tensor_f32(outputs, "embedding");
    object_dense::refine(&mut c, &embedding, &object, &points, &mut poses, cfg.refine_iterations)?;
    let q: Vec<f32> = poses.iter().flat_map(|p| p.rotation.map(|v| v as f32)).collect();
    let t: Vec<f32> = poses.iter().flat_map(|p| p.translation.map(|v| v as f32)).collect();
    outputs.push(("refined_rotation".into(), vec![b, 4], DType::F32, io::f32_bytes(&q)));
    outputs.push(("refined_translation".into(), vec![b, 3], DType::F32, io::f32_bytes(&t)));
    Ok(())
}
