//! posefuse::resize against torchvision's antialiased bilinear `resize` on float tensors
//! (tools/ref/gen_resize.py): 480 × 640 → 224 × 224 (VIFPE's input; every 3rd row and column
//! stored), odd factors, enlarging, one axis only; seeded inputs regenerated here. Within the
//! golden tolerance, relative L2 1e-4 (measured ≤ 1.2e-5: the reference accumulates in f32,
//! this module in f64). No GPU.

mod common;

use posefuse::engine::weights::seeded_tensor;
use posefuse::resize::resize_antialiased;

#[test]
fn resize_matches_torchvision() {
    let fx = common::fixture("resize.safetensors");
    let meta = fx.metadata().clone();
    let seed: u64 = meta["seed"].parse().unwrap();
    for name in ["vifpe", "odd", "up", "one_axis"] {
        let dims: Vec<usize> = serde_json::from_str(&meta[name]).unwrap();
        let [h, w, oh, ow, stride] = dims[..] else {
            panic!("{name}: {dims:?}")
        };
        let x: Vec<f32> = seeded_tensor(&format!("resize.{name}"), &[3, h, w], seed)
            .iter()
            .map(|v| v * 100.0)
            .collect();
        let y = resize_antialiased(&x, 3, h, w, oh, ow).unwrap();
        let sub: Vec<f32> = (0..3)
            .flat_map(|c| (0..oh).step_by(stride).map(move |r| (c, r)))
            .flat_map(|(c, r)| (0..ow).step_by(stride).map(move |q| (c * oh + r) * ow + q))
            .map(|i| y[i])
            .collect();
        let (_, want) = fx.f32(name).unwrap();
        let (max_abs, rel) = common::errors(&sub, &want);
        println!("{name}: {h}×{w} → {oh}×{ow}: max abs {max_abs:.2e}, rel L2 {rel:.2e}");
        common::assert_close(name, &sub, &want, common::REL_L2_TOL);
    }
}
