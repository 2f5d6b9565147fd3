//! The BlazePose pipeline (`posefuse::keypoints`, `posefuse::models::blazepose`) against
//! tools/ref/blazepose_ref.py, a NumPy implementation of MediaPipe's legacy Pose solution
//! (static images, lite model, segmentation on) that matches the released `mediapipe` 0.10.21
//! wheel (crops bit for bit, detections and ROIs within 5e-7, landmarks within 0.16 px; see
//! the fixture's `wheel_comparison_builtin`). Fixture tests/fixtures/blazepose_pipeline.safetensors
//! from tools/ref/gen_blazepose.py; the frames are assets/astronaut.png as is, turned a
//! quarter (the person lying: the ROI's rotation), cropped to a portrait (the letterbox), and
//! a flat grey frame with nobody in it.
//!
//! Compared at each step: the detector's 8-bit crop (row and column sums, exact), the
//! detections before NMS (count exact, values within 1e-4), after NMS and letterbox removal,
//! the ROI (1e-4), the landmark crop (sums within 0.01 % of their total: the kernel computes
//! source positions in f32 where OpenCV uses f64, and the ROI's last bits differ, so a
//! position near a 1/32-pixel tie can round the other way; measured 64 to 198 grey levels of
//! 20 million), the model's landmarks (0.5 crop px, measured ≤ 0.23), the final landmarks
//! (0.5 frame px, so within 1 px of the wheel; normalised, half a crop pixel carried to the
//! frame), world landmarks (2e-3 m) and the segmentation mask (8 × 8 block means within 0.1, 0.002 on
//! average).

mod common;

use posefuse::keypoints::{default_model_dir, BlazePose, LandmarkModel};
use posefuse::models::blazepose::{self, detect, landmarks, Options};
use posefuse::pose::Frame;

fn astronaut() -> (usize, usize, Vec<u8>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/astronaut.png");
    let img = image::open(path).unwrap().to_rgb8();
    (img.height() as usize, img.width() as usize, img.into_raw())
}

/// The case's frame, derived exactly as the fixture's metadata says.
fn frame(case: &str) -> Frame {
    let (h, w, px) = astronaut();
    let at = |y: usize, x: usize, c: usize| px[(y * w + x) * 3 + c];
    let (oh, ow, data): (usize, usize, Vec<u8>) = match case {
        "upright" => (h, w, px.clone()),
        // np.rot90(img, 1): out[i, j] = img[j, W − 1 − i].
        "rot90" => (
            w,
            h,
            (0..w)
                .flat_map(|i| (0..h).flat_map(move |j| (0..3).map(move |c| (i, j, c))))
                .map(|(i, j, c)| at(j, w - 1 - i, c))
                .collect(),
        ),
        "crop" => (
            460,
            330,
            (40..500)
                .flat_map(|y| (0..330).flat_map(move |x| (0..3).map(move |c| (y, x, c))))
                .map(|(y, x, c)| at(y, x, c))
                .collect(),
        ),
        "grey" => (300, 400, vec![128; 300 * 400 * 3]),
        other => panic!("case {other}"),
    };
    Frame::from_rgb8(ow, oh, &data).unwrap()
}

fn close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let worst = got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0, f32::max);
    println!("{what}: max |Δ| {worst:.3e}");
    assert!(
        worst <= tol,
        "{what}: max |Δ| {worst:.3e} > {tol:e}\n got {got:?}\nwant {want:?}"
    );
}

fn detection_row(d: &detect::Detection) -> Vec<f32> {
    let mut r = vec![d.score, d.xmin, d.ymin, d.width, d.height];
    r.extend(d.keypoints.iter().flatten());
    r
}

/// (row sums, column sums) per channel of an (S, S, 3) crop in 8-bit values.
fn sums(crop: &[f32], side: usize, to_u8: impl Fn(f32) -> i32) -> (Vec<i32>, Vec<i32>) {
    let (mut rows, mut cols) = (vec![0; side * 3], vec![0; side * 3]);
    for y in 0..side {
        for x in 0..side {
            for c in 0..3 {
                let q = to_u8(crop[(y * side + x) * 3 + c]);
                rows[y * 3 + c] += q;
                cols[x * 3 + c] += q;
            }
        }
    }
    (rows, cols)
}

fn run_case(case: &str) {
    let fx = common::fixture("blazepose_pipeline.safetensors");
    let f32s = |k: &str| fx.f32(&format!("{case}.{k}")).unwrap().1;
    let i32s = |k: &str| fx.i32(&format!("{case}.{k}")).unwrap().1;
    let fr = frame(case);
    assert_eq!(i32s("image_hw"), [fr.height as i32, fr.width as i32]);
    let size = [fr.width, fr.height];
    let gpu = common::gpu();
    let dir = default_model_dir();
    let det_model = posefuse::keypoints::load_model(&dir, "pose_detection").unwrap();
    let lm_model = posefuse::keypoints::load_model(&dir, "pose_landmark_lite").unwrap();

    // 1. The detector's crop and outputs.
    let mut det = posefuse::engine::CompiledGraph::compile(
        &gpu,
        &blazepose::detector_graph(&det_model, [fr.height, fr.width]).unwrap(),
    )
    .unwrap();
    let (matrix, padding) = blazepose::letterbox_matrix(size);
    close("letterbox padding", &padding, &f32s("det_pad"), 1e-7);
    det.set_input("frame", &fr.rgb).unwrap();
    det.set_input("matrix", &matrix).unwrap();
    let out = det.run_and_read(&["Identity", "Identity_1", "crop"]).unwrap();
    let (rows, cols) = sums(&out.f32("crop").unwrap(), 224, |v| ((v + 1.0) * 127.5).round() as i32);
    assert_eq!(rows, i32s("det_u8.row_sums"), "{case}: detector crop rows");
    assert_eq!(cols, i32s("det_u8.col_sums"), "{case}: detector crop columns");
    let anchors = detect::ssd_anchors(&detect::AnchorOptions::pose_detector());
    assert_eq!(anchors.len(), 2254);
    let raw = detect::decode(
        &out.f32("Identity").unwrap(),
        &out.f32("Identity_1").unwrap(),
        &anchors,
        &detect::DecodeOptions::pose_detector(),
    );
    let want_raw = f32s("raw_detections");
    assert_eq!(raw.len(), want_raw.len() / 14, "{case}: detections before NMS");
    let got: Vec<f32> = raw.iter().flat_map(detection_row).collect();
    let want: Vec<f32> = want_raw.chunks(14).flat_map(|r| r[..13].to_vec()).collect();
    close(&format!("{case}: detections before NMS"), &got, &want, 1e-4);
    let nms = detect::weighted_nms(raw, 0.3);
    let got: Vec<f32> = nms.iter().flat_map(detection_row).collect();
    close(&format!("{case}: after NMS"), &got, &f32s("nms_detections"), 1e-4);
    let dets: Vec<detect::Detection> = nms.iter().map(|d| detect::remove_letterbox(d, padding)).collect();
    let got: Vec<f32> = dets.iter().flat_map(detection_row).collect();
    close(&format!("{case}: detections"), &got, &f32s("detections"), 1e-4);
    let Some(first) = dets.first() else {
        assert!(
            fx.f32(&format!("{case}.roi")).is_err(),
            "{case}: the reference found someone"
        );
        return;
    };

    // 2. The ROI, the landmark crop, the model.
    let roi = detect::roi_from_detection(first, size);
    let r = [roi.x_center, roi.y_center, roi.width, roi.height, roi.rotation];
    close(&format!("{case}: roi"), &r, &f32s("roi"), 1e-4);
    let mut lm = posefuse::engine::CompiledGraph::compile(
        &gpu,
        &blazepose::landmark_graph(&lm_model, [fr.height, fr.width], true).unwrap(),
    )
    .unwrap();
    let crop_matrix = blazepose::roi_matrix(&roi, size);
    lm.set_input("frame", &fr.rgb).unwrap();
    lm.set_input("matrix", &crop_matrix).unwrap();
    lm.set_input("mask_transform", &blazepose::mask_transform(&crop_matrix).unwrap())
        .unwrap();
    let names = ["Identity", "Identity_1", "Identity_3", "Identity_4", "crop", "mask"];
    let out = lm.run_and_read(&names).unwrap();
    let (rows, cols) = sums(&out.f32("crop").unwrap(), 256, |v| (v * 255.0).round() as i32);
    for (what, got, want) in [
        ("rows", rows, i32s("lm_u8.row_sums")),
        ("columns", cols, i32s("lm_u8.col_sums")),
    ] {
        let off: i32 = got.iter().zip(&want).map(|(g, w)| (g - w).abs()).sum();
        let total: i32 = want.iter().sum();
        println!("{case}: landmark crop {what}: {off} of {total} grey levels differ");
        assert!(
            off as f64 <= total as f64 * 1e-4,
            "{case}: landmark crop {what}: {off} of {total}"
        );
    }
    let presence = out.f32("Identity_1").unwrap()[0];
    close(&format!("{case}: presence"), &[presence], &f32s("presence"), 1e-4);
    let raw = out.f32("Identity").unwrap();
    let want = f32s("model_landmarks");
    let xyz = |v: &[f32]| -> Vec<f32> { v.chunks(5).flat_map(|r| r[..3].to_vec()).collect() };
    close(
        &format!("{case}: model landmarks (crop px)"),
        &xyz(&raw),
        &xyz(&want),
        0.5,
    );
    let flags = |v: &[f32]| -> Vec<f32> { v.chunks(5).flat_map(|r| r[3..].to_vec()).collect() };
    close(
        &format!("{case}: visibility and presence logits"),
        &flags(&raw),
        &flags(&want),
        0.05,
    );

    // 3. Refinement, projection, world landmarks, the mask.
    // Half a crop pixel carried to the frame (z, in x's units, scales with the ROI's width).
    let tol = 0.5 / 256.0 * roi.width.max(roi.height);
    let mut lms = landmarks::decode(&raw, [256, 256]);
    let as_rows = |l: &[landmarks::Landmark]| -> Vec<f32> {
        l.iter()
            .flat_map(|p| [p.x, p.y, p.z, p.visibility, p.presence])
            .collect()
    };
    // Positions within `tol`, visibility and presence (probabilities) within 5e-3.
    let compare = |what: &str, got: &[landmarks::Landmark], want: &[f32], tol: f32| {
        let got = as_rows(got);
        close(&format!("{case}: {what} positions"), &xyz(&got), &xyz(want), tol);
        close(
            &format!("{case}: {what} visibility and presence"),
            &flags(&got),
            &flags(want),
            5e-3,
        );
    };
    compare("decoded", &lms, &f32s("roi_landmarks"), 0.5 / 256.0);
    landmarks::refine_from_heatmap(&mut lms, &out.f32("Identity_3").unwrap(), [64, 64], 9, 0.5);
    compare("refined", &lms, &f32s("refined_landmarks"), 0.5 / 256.0);
    let projected = landmarks::project(&lms, &roi);
    compare("landmarks", &projected, &f32s("landmarks"), tol);
    let px: Vec<f32> = projected
        .iter()
        .flat_map(|p| [p.x * fr.width as f32, p.y * fr.height as f32])
        .collect();
    close(
        &format!("{case}: landmarks (frame px)"),
        &px,
        &f32s("landmarks_px"),
        0.5,
    );
    let world: Vec<f32> = landmarks::world(&out.f32("Identity_4").unwrap(), &roi)
        .into_iter()
        .flatten()
        .collect();
    close(
        &format!("{case}: world landmarks (m)"),
        &world,
        &f32s("world_landmarks"),
        2e-3,
    );
    let mask = out.f32("mask").unwrap();
    let (bh, bw) = (fr.height / 8, fr.width / 8);
    let blocks: Vec<f32> = (0..bh * bw)
        .map(|b| {
            let (by, bx) = (b / bw, b % bw);
            let mut s = 0.0;
            for y in 0..8 {
                for x in 0..8 {
                    s += mask[(by * 8 + y) * fr.width + bx * 8 + x];
                }
            }
            s / 64.0
        })
        .collect();
    // The mask's edge is where the network is most sensitive to the crop's few differing
    // grey levels (the wheel and the reference differ by up to 0.05 there too): every block
    // within 0.1, on average within 0.002.
    let want = f32s("mask_8x8");
    close(&format!("{case}: mask (8 × 8 means)"), &blocks, &want, 0.1);
    let mean = blocks.iter().zip(&want).map(|(g, w)| (g - w).abs()).sum::<f32>() / want.len() as f32;
    println!("{case}: mask mean |Δ| {mean:.2e}");
    assert!(mean < 2e-3, "{case}: mask mean |Δ| {mean:.2e}");

    // 4. The facade gives the same.
    let mut options = Options::default();
    options.segmentation = true;
    let mut bp = BlazePose::open(&gpu, &dir, LandmarkModel::Lite, options).unwrap();
    let est = bp.estimate(&fr).unwrap();
    assert_eq!(est.detections, dets, "{case}: the facade's detections");
    let pose = est.pose.expect("present");
    assert_eq!(
        as_rows(&pose.landmarks),
        as_rows(&projected),
        "{case}: the facade's landmarks"
    );
    assert_eq!(pose.mask.as_deref(), Some(&mask[..]), "{case}: the facade's mask");
}

#[test]
fn upright_astronaut_matches_mediapipe() {
    run_case("upright");
}

#[test]
fn lying_astronaut_matches_mediapipe() {
    run_case("rot90");
}

#[test]
fn portrait_crop_matches_mediapipe() {
    run_case("crop");
}

#[test]
fn nobody_in_a_grey_frame() {
    run_case("grey");
    let mut bp = BlazePose::open(
        &common::gpu(),
        &default_model_dir(),
        LandmarkModel::Lite,
        Options::default(),
    )
    .unwrap();
    let est = bp.estimate(&frame("grey")).unwrap();
    assert!(est.detections.is_empty() && est.pose.is_none());
}
