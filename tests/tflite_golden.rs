//! MediaPipe's BlazePose models (assets/blazepose, converted from npm `@mediapipe/pose` by
//! tools/convert_tflite.py) on the engine against LiteRT's own interpreter (built-in op
//! resolver, no XNNPACK) running the same `.tflite` files: tests/fixtures/tflite_blazepose.safetensors
//! from tools/ref/gen_tflite.py. Two inputs per model: seeded noise (regenerated here from the
//! same `seeded_tensor`) and a real photo (scikit-image's astronaut). Every graph output must
//! be within relative L2 1e-4 (the segmentation logits and the heatmap on every 7th value,
//! which is what the fixture stores; a reference that is zero at f32 precision, below 1e-9
//! everywhere, within 1e-12 absolute); intermediate activations of each operator kind are
//! compared too, so a failure names the kind that went wrong.

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use posefuse::engine::weights::seeded_tensor;
use posefuse::engine::{CompiledGraph, MemoryBudget, Weights};
use posefuse::models::tflite::{self, Config};

fn asset(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join("blazepose")
        .join(name)
}

fn load(stem: &str) -> (Config, Weights) {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(asset(&format!("{stem}.json"))).unwrap()).unwrap();
    let cfg = Config::from_json(&json).unwrap();
    let w = Weights::open(asset(&format!("{stem}.safetensors"))).unwrap();
    (cfg, w)
}

struct Key {
    case: String,
    tensor: Option<String>,
    index: Option<usize>,
    shape: Vec<usize>,
    slice: Option<Vec<[usize; 2]>>,
    stride: usize,
}

fn keys(fx: &Weights, model: &str) -> Vec<(String, Key)> {
    let all: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&fx.metadata()["keys"]).unwrap();
    let mut out: Vec<(String, Key)> = all
        .into_iter()
        .filter(|(_, v)| v["model"] == model)
        .map(|(k, v)| {
            let key = Key {
                case: v["case"].as_str().unwrap().to_string(),
                tensor: v["tensor"].as_str().map(str::to_string),
                index: v["index"].as_u64().map(|i| i as usize),
                shape: serde_json::from_value(v["shape"].clone()).unwrap(),
                slice: v.get("slice").map(|s| serde_json::from_value(s.clone()).unwrap()),
                stride: v["stride"].as_u64().unwrap_or(1) as usize,
            };
            (k, key)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// `data` (row-major `shape`) cut to `slice` (per axis [start, stop]).
fn cut(data: &[f32], shape: &[usize], slice: &[[usize; 2]]) -> Vec<f32> {
    let mut idx: Vec<usize> = slice.iter().map(|s| s[0]).collect();
    let mut out = Vec::new();
    loop {
        let flat = idx.iter().zip(shape).fold(0, |acc, (&i, &d)| acc * d + i);
        out.push(data[flat]);
        let mut a = shape.len();
        loop {
            if a == 0 {
                return out;
            }
            a -= 1;
            idx[a] += 1;
            if idx[a] < slice[a][1] {
                break;
            }
            idx[a] = slice[a][0];
        }
    }
}

/// Runs `stem` on both cases and compares every stored tensor of `model` in the fixture.
fn check(stem: &str, model: &str, seeded: (&str, f32, f32), image: impl Fn(&[i32]) -> Vec<f32>) {
    let fx = common::fixture("tflite_blazepose.safetensors");
    let (mut cfg, w) = load(stem);
    let keys = keys(&fx, model);
    // The intermediates become extra outputs.
    let input = cfg.tensors[cfg.inputs[0]].clone();
    for (_, k) in keys.iter().filter(|(_, k)| k.slice.is_some()) {
        let i = k.index.unwrap();
        if !cfg.outputs.contains(&i) {
            cfg.outputs.push(i);
        }
    }
    let shapes = HashMap::from([(input.name.clone(), input.shape.clone())]);
    let g = tflite::build_graph(&cfg, &w, &shapes, MemoryBudget::PORTABLE).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    let n: usize = input.shape.iter().product();
    let (seeded_key, mul, add) = seeded;
    let seeded_x: Vec<f32> = seeded_tensor(seeded_key, &input.shape, 0)
        .iter()
        .map(|v| v * mul + add)
        .collect();
    let (_, head) = fx.f32(&format!("seeded.{model}.input_head")).unwrap();
    assert_eq!(&seeded_x[..16], &head[..], "the seeded input is the reference's");
    let (_, u8_image) = fx.i32("image.input_u8").unwrap();
    let image_x = image(&u8_image);
    assert_eq!(image_x.len(), n);
    let mut failures = Vec::new();
    let mut compared = 0;
    for (case, x) in [("seeded", seeded_x), ("image", image_x)] {
        c.set_input(&input.name, &x).unwrap();
        c.run().unwrap();
        // Outputs and intermediates (the input heads were checked above).
        for (key, k) in keys.iter().filter(|(_, k)| k.case == case && k.index.is_some()) {
            let name = match (&k.tensor, k.slice.is_some()) {
                (Some(t), false) => t.clone(),
                _ => cfg.tensors[k.index.unwrap()].name.clone(),
            };
            let got = c.read_output(&name).unwrap();
            let (_, want) = fx.f32(key).unwrap();
            let got = match &k.slice {
                Some(s) => cut(&got, &k.shape, s),
                None => got.iter().step_by(k.stride).copied().collect(),
            };
            let (max_abs, rel) = common::errors(&got, &want);
            println!("{key}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
            compared += 1;
            // A value that is zero at f32 precision (the presence flag of noise is
            // sigmoid(−35) ≈ 7e-16) has no meaningful relative error: there the difference
            // must be below 1e-12 absolute instead.
            let tiny = want.iter().all(|v| v.abs() < 1e-9);
            if !(rel <= common::REL_L2_TOL || tiny && max_abs < 1e-12) {
                failures.push(format!("{key}: rel L2 {rel:.3e}, max abs {max_abs:.3e}"));
            }
        }
    }
    assert!(compared >= 10, "only {compared} tensors compared");
    assert!(
        failures.is_empty(),
        "{stem} differs from LiteRT:\n{}",
        failures.join("\n")
    );
}

#[test]
fn blazepose_lite_landmarks_match_litert() {
    check(
        "pose_landmark_lite",
        "landmark_lite",
        ("tflite.landmark_input", 5.0, 0.5),
        |q| q.iter().map(|&v| v as f32 / 255.0).collect(),
    );
}

#[test]
fn blazepose_detector_matches_litert() {
    check(
        "pose_detection",
        "detector",
        ("tflite.detector_input", 10.0, 0.0),
        |q| {
            // The centre 224 × 224 of the 256 × 256 image, in [−1, 1].
            let mut out = Vec::with_capacity(224 * 224 * 3);
            for y in 16..240 {
                for x in 16..240 {
                    for ch in 0..3 {
                        out.push(q[(y * 256 + x) * 3 + ch] as f32 / 127.5 - 1.0);
                    }
                }
            }
            out
        },
    );
}
