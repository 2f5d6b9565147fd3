//! The RGB-D object-pose inputs (models::object_input) against tools/ref/gen_object_input.py,
//! DenseFusion's LINEMOD loader rewritten from datasets/linemod/dataset.py: `get_bbox` on
//! boxes at the edges, of zero and exact-multiple sides; on a synthetic 480 × 640 frame (both
//! sides compute it from integer formulas) the wrap-padded `choose` of a mask with fewer
//! pixels than N, its points and the normalised crop. The hashed subsampling (ours, not
//! NumPy's generator) is checked for what the original guarantees: N distinct mask pixels in
//! increasing order, the same for the same seed.

mod common;

use posefuse::models::object_input::{back_project, crop_box, normalize_crop, sample_choose, CropBox};
use posefuse::models::ModelError;

const H: usize = 480;
const W: usize = 640;

/// The fixture's frame: (RGB (H, W, 3), depth in mm (H, W), the object's mask).
fn frame(ellipse: [f64; 4]) -> (Vec<u8>, Vec<f32>, Vec<bool>) {
    let mut rgb = vec![0u8; H * W * 3];
    let mut depth = vec![0f32; H * W];
    let mut label = vec![false; H * W];
    let [cu, cv, ru, rv] = ellipse;
    for v in 0..H {
        for u in 0..W {
            for c in 0..3 {
                rgb[(v * W + u) * 3 + c] = ((3 * v + 5 * u + 70 * c) % 256) as u8;
            }
            if (v + u) % 13 != 0 {
                depth[v * W + u] = (500 + (7 * v + 11 * u) % 300) as f32;
            }
            let (du, dv) = ((u as f64 - cu) / ru, (v as f64 - cv) / rv);
            label[v * W + u] = du * du + dv * dv <= 1.0;
        }
    }
    (rgb, depth, label)
}

fn crop_mask(mask: &[bool], crop: &CropBox) -> Vec<bool> {
    (crop.rmin..crop.rmax)
        .flat_map(|v| (crop.cmin..crop.cmax).map(move |u| mask[v * W + u]))
        .collect()
}

#[test]
fn inputs_match_densefusions_linemod_loader() {
    let fx = common::fixture("object_input.safetensors");
    let meta = fx.metadata();
    let (_, boxes) = fx.i32("boxes").unwrap();
    let (_, crops) = fx.i32("crops").unwrap();
    for (b, want) in boxes.chunks(4).zip(crops.chunks(4)) {
        let got = crop_box([b[0], b[1], b[2], b[3]].map(i64::from), H, W).unwrap();
        let got = [got.rmin, got.rmax, got.cmin, got.cmax].map(|v| v as i32);
        assert_eq!(got, want, "box {b:?}");
    }
    let last = &boxes[boxes.len() - 4..];
    let crop = crop_box([last[0], last[1], last[2], last[3]].map(i64::from), H, W).unwrap();
    let ellipse: [f64; 4] = serde_json::from_str(&meta["ellipse"]).unwrap();
    let (rgb, depth, label) = frame(ellipse);
    let mask: Vec<bool> = label.iter().zip(&depth).map(|(&l, &d)| l && d != 0.0).collect();
    let num: usize = meta["num_points"].parse().unwrap();
    let choose = sample_choose(&crop_mask(&mask, &crop), num, 7).unwrap();
    assert_eq!(choose, fx.i32("choose").unwrap().1, "wrap-padded choose");
    let intrinsics: [f32; 4] = serde_json::from_str(&meta["intrinsics"]).unwrap();
    let cloud = back_project(&depth, W, &crop, &choose, intrinsics, 1000.0);
    let (max_abs, rel) = common::errors(&cloud, &fx.f32("cloud").unwrap().1);
    println!("cloud: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
    assert!(rel < 1e-6, "cloud rel L2 {rel:.3e}");
    let image = normalize_crop(&rgb, W, &crop);
    let (max_abs, rel) = common::errors(&image, &fx.f32("image_crop").unwrap().1);
    println!("image_crop: max abs {max_abs:.3e}, rel L2 {rel:.3e}");
    assert!(rel < 1e-6, "image_crop rel L2 {rel:.3e}");
}

#[test]
fn subsampling_keeps_distinct_mask_pixels_in_order() {
    let mask: Vec<bool> = (0..4000).map(|i| i % 3 != 0).collect();
    let choose = sample_choose(&mask, 500, 11).unwrap();
    assert_eq!(choose.len(), 500);
    assert!(choose.windows(2).all(|p| p[0] < p[1]), "increasing, hence distinct");
    assert!(choose.iter().all(|&i| mask[i as usize]));
    assert_eq!(choose, sample_choose(&mask, 500, 11).unwrap(), "deterministic");
    assert_ne!(choose, sample_choose(&mask, 500, 12).unwrap(), "the seed matters");
    // Spread over the mask, not its first 500 pixels.
    assert!(*choose.last().unwrap() > 3000, "{:?}", choose.last());
}

#[test]
fn empty_masks_and_boxes_outside_are_errors() {
    let err = sample_choose(&[false; 16], 10, 0).unwrap_err();
    assert!(
        matches!(&err, ModelError::Input { name, found, .. } if name == "mask" && found == "0 pixels, N = 10"),
        "{err}"
    );
    assert!(sample_choose(&[true; 4], 0, 0).is_err());
    for b in [[700, 10, 20, 20], [10, 10, -1, 5], [-50, -50, 10, 10]] {
        let err = crop_box(b, H, W).unwrap_err();
        assert!(
            matches!(&err, ModelError::Input { name, .. } if name == "box"),
            "{b:?}: {err}"
        );
    }
    // Another image size: the borders continue in steps of 40, the crop stays inside.
    let c = crop_box([0, 0, 700, 30], 100, 800).unwrap();
    assert_eq!((c.rmin, c.rmax, c.cmin, c.cmax), (0, 40, 0, 720));
}
