//! HMR2's person crop on the GPU (`models::box_crop`: the host box geometry, then
//! `Graph::gaussian_blur` + `Graph::warp_affine`) against tools/ref/gen_warp.py's
//! transcription of 4D-Humans' ViTDetDataset with skimage's gaussian and OpenCV 5's
//! warpAffine: a box inside the synthetic frame (no blur) and a huge one running off it
//! (anti-alias blur, σ 1.36, radius 5). Tolerance: relative L2 below 1e-5.

mod common;

use posefuse::engine::graph::invert_affine;
use posefuse::engine::{CompiledGraph, Graph};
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

/// `Graph::warp_perspective_u8` against OpenCV 4's fixed-point `cv2.warpPerspective` on an
/// 8-bit image (tools/ref/gen_warp_u8.py): MediaPipe-style rotated crops with the replicate
/// border (one mostly outside the frame), a letterbox and an upscale with the constant
/// border, and a true perspective. OpenCV computes positions in f64, the kernel in f32: a
/// position within ~1e-3 of a 1/32-pixel tie may round the other way, so at most 0.5 % of the
/// values may differ, by one grey level; every other value is equal.
#[test]
fn warp_perspective_u8_matches_opencv_4() {
    let fx = common::fixture("warp_u8.safetensors");
    let (shape, image) = fx.i32("image").unwrap();
    let image: Vec<f32> = image.iter().map(|&v| v as f32).collect();
    let mut cases: Vec<(&String, serde_json::Value)> = fx
        .metadata()
        .iter()
        .map(|(k, v)| (k, serde_json::from_str(v).unwrap()))
        .collect();
    cases.sort_by(|a, b| a.0.cmp(b.0));
    assert_eq!(cases.len(), 5);
    for (case, p) in cases {
        let size: [usize; 2] = serde_json::from_value(p["out_size"].clone()).unwrap();
        let replicate = p["border"] == "replicate";
        let mut g = Graph::new();
        let x = g.input("image", &shape).unwrap();
        let m = g.input("matrix", &[9]).unwrap();
        let y = g.warp_perspective_u8(x, m, size, replicate, 1.0, 0.0).unwrap();
        g.output("y", y).unwrap();
        let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
        let (_, inverse) = fx.f32(&format!("{case}.inverse")).unwrap();
        c.set_input("image", &image).unwrap();
        c.set_input("matrix", &inverse).unwrap();
        c.run().unwrap();
        let got = c.read_output("y").unwrap();
        let (_, want) = fx.i32(&format!("{case}.out")).unwrap();
        assert_eq!(got.len(), want.len(), "{case}");
        let diffs: Vec<f32> = got
            .iter()
            .zip(&want)
            .map(|(&g, &w)| (g - w as f32).abs())
            .filter(|&d| d > 0.0)
            .collect();
        let worst = diffs.iter().copied().fold(0.0, f32::max);
        println!(
            "{case}: {} of {} values differ, by at most {worst}",
            diffs.len(),
            want.len()
        );
        assert!(
            worst <= 1.0 && diffs.len() * 200 <= want.len(),
            "{case}: {} of {} values differ, by at most {worst}",
            diffs.len(),
            want.len()
        );
        assert!(got.iter().any(|&v| v > 0.0), "{case}: an empty crop");
    }
}
