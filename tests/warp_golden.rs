//! The GPU crop (`Graph::warp_affine`) against OpenCV's warpAffine(INTER_LINEAR,
//! BORDER_CONSTANT) + ImageNet normalisation + HMR2's 32-column cut (tools/ref/gen_warp.py):
//! a box inside the image and one running off its edge. Tolerance: relative L2 below 1e-5
//! (OpenCV 5's exact bilinear weights; f32 source coordinates on the GPU).

mod common;

use posefuse::engine::graph::invert_affine;
use posefuse::engine::{CompiledGraph, Graph};

#[test]
fn crop_matches_opencv_warp_affine() {
    let fx = common::fixture("warp.safetensors");
    let (shape, image) = fx.f32("image").unwrap();
    let mean = [0.485f32, 0.456, 0.406].map(|v| 255.0 * v);
    let std = [0.229f32, 0.224, 0.225].map(|v| 255.0 * v);
    for case in ["inside", "edge"] {
        let meta: serde_json::Value = serde_json::from_str(&fx.metadata()[case]).unwrap();
        let m: Vec<f64> = serde_json::from_value(meta["m"].clone()).unwrap();
        let inverse = invert_affine(m.try_into().unwrap()).unwrap().map(|v| v as f32);
        let mut g = Graph::new();
        let img = g.input("image", &shape).unwrap();
        let t = g.input("inverse_transform", &[6]).unwrap();
        let norm = g
            .weight("mean_std", &[6], mean.iter().chain(&std).copied().collect())
            .unwrap();
        let out = g.warp_affine(img, t, norm, [256, 192], 32).unwrap();
        assert_eq!(g.shape(out), &[3, 256, 192]);
        g.output("crop", out).unwrap();
        let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
        c.set_input("image", &image).unwrap();
        c.set_input("inverse_transform", &inverse).unwrap();
        c.run().unwrap();
        let got = c.read_output("crop").unwrap();
        let (_, want) = fx.f32(&format!("{case}.out")).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{case}: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(case, &got, &want, 1e-5);
    }
    assert!(
        invert_affine([1.0, 2.0, 0.0, 2.0, 4.0, 0.0]).is_none(),
        "a singular transform"
    );
}
