//! HMR2's person crop on the GPU (`models::box_crop`: the host box geometry, then
//! `Graph::gaussian_blur` + `Graph::warp_affine`) against tools/ref/gen_warp.py's
//! transcription of 4D-Humans' ViTDetDataset with skimage's gaussian and OpenCV 5's
//! warpAffine: a box inside the synthetic frame (no blur) and a huge one running off it
//! (anti-alias blur, σ 1.36, radius 5). Tolerance: relative L2 below 1e-5.

mod common;

use posefuse::engine::graph::invert_affine;
use posefuse::engine::CompiledGraph;
use posefuse::models::box_crop::{crop_graph, BoxCrop};

#[test]
fn box_crop_matches_vitdet_dataset() {
    let fx = common::fixture("warp.safetensors");
    let meta = fx.metadata();
    let [h, w]: [usize; 2] = serde_json::from_str(&meta["frame"]).unwrap();
    let frame: Vec<f32> = common::synthetic_frame(h, w).into_iter().map(f32::from).collect();
    for case in ["frame_inside", "frame_blur"] {
        let info: serde_json::Value = serde_json::from_str(&meta[case]).unwrap();
        let bbox: [f64; 4] = serde_json::from_value(info["bbox"].clone()).unwrap();
        let crop = BoxCrop::hmr2(bbox).unwrap();
        // The host geometry: centre, square size, σ and the transform itself.
        let center: [f64; 2] = serde_json::from_value(info["center"].clone()).unwrap();
        assert_eq!(crop.center, center, "{case}: centre");
        assert!(
            (crop.size - info["size"].as_f64().unwrap()).abs() < 1e-9,
            "{case}: size"
        );
        assert!(
            (crop.blur_sigma - info["sigma"].as_f64().unwrap()).abs() < 1e-9,
            "{case}: σ"
        );
        let m: Vec<f64> = serde_json::from_value(info["m"].clone()).unwrap();
        for (a, b) in crop.transform.iter().zip(&m) {
            assert!(
                (a - b).abs() < 1e-5 * (1.0 + b.abs()),
                "{case}: transform {:?} vs {m:?}",
                crop.transform
            );
        }
        let radius = crop.blur_radius();
        assert_eq!(radius > 0, case == "frame_blur");
        let graph = crop_graph(h, w, radius).unwrap();
        let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
        c.set_input("frame", &frame).unwrap();
        c.set_input("inverse_transform", &crop.inverse_transform).unwrap();
        if radius > 0 {
            c.set_input("blur_taps", &crop.blur_taps(radius)).unwrap();
        }
        c.run().unwrap();
        let got = c.read_output("image").unwrap();
        let (_, want) = fx.f32(&format!("{case}.out")).unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        println!("{case}: radius {radius}, max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(case, &got, &want, 1e-5);
        if radius > 0 {
            // Zero-padded taps of a larger radius give the same crop (one graph for all σ).
            let graph = crop_graph(h, w, radius + 3).unwrap();
            let mut c = CompiledGraph::compile(&common::gpu(), &graph).unwrap();
            c.set_input("frame", &frame).unwrap();
            c.set_input("inverse_transform", &crop.inverse_transform).unwrap();
            c.set_input("blur_taps", &crop.blur_taps(radius + 3)).unwrap();
            c.run().unwrap();
            common::assert_close("padded taps", &c.read_output("image").unwrap(), &want, 1e-5);
        }
    }
    assert!(
        invert_affine([1.0, 2.0, 0.0, 2.0, 4.0, 0.0]).is_none(),
        "a singular transform"
    );
}
