"""Fixture for the Rust BlazePose pipeline: tests/fixtures/blazepose_pipeline.safetensors, made by the
NumPy reference (tools/ref/blazepose_ref.py, networks in LiteRT's built-in kernels) on four images
derived from assets/astronaut.png, with the comparison against the `mediapipe` 0.10.21 wheel in the
metadata.

    python tools/ref/gen_blazepose.py [--out tests/fixtures/blazepose_pipeline.safetensors]

No image is stored: the Rust test decodes assets/astronaut.png and derives each case by the integer
operation in metadata `cases` (bit for bit). Keys, per case C in upright | rot90 | crop | grey
(float32 unless said; coordinates normalised to the frame unless said):

  C.image_hw               int32 (2,)      frame height, width
  C.det_pad                (4,)            detector letterbox padding [left, top, right, bottom]
  C.det_u8.row_sums        int32 (224, 3)  the u8 detector crop (before the [-1, 1] transform):
  C.det_u8.col_sums        int32 (224, 3)  sums over each row / column, per channel
  C.raw_detections         (M, 14)         decoded, score >= 0.5, anchor order, letterboxed (224
                                           frame) coords: score, xmin, ymin, w, h, kp0x, kp0y ..
                                           kp3y, anchor index (as float)
  C.nms_detections         (N, 13)         after weighted NMS (letterboxed coords): score, box, 4 kps
  C.detections             (N, 13)         after letterbox removal (frame coords), same columns
  -- when a detection exists:
  C.roi                    (5,)            x_center, y_center, width, height (normalised), rotation (rad)
  C.lm_roi_px              (5,)            the ROI in pixels after PadRoi (centre, size, rotation)
  C.lm_pad                 (4,)            landmark-crop letterbox padding
  C.matrix                 (4, 4)          ImageToTensor MATRIX (crop-normalised -> frame-normalised)
  C.lm_u8.row_sums         int32 (256, 3)  the u8 landmark crop (before / 255): row sums
  C.lm_u8.col_sums         int32 (256, 3)  column sums
  C.model_landmarks        (39, 5)         the landmark tensor as the model gives it: x, y, z in
                                           crop pixels (256), visibility and presence logits
  C.presence               (1,)            pose flag (the model's own sigmoid)
  C.pose_present           uint8 (1,)      presence >= 0.5
  -- when the pose is present:
  C.roi_landmarks          (39, 5)         decoded: x/256, y/256, z/256, sigmoid(vis), sigmoid(pres)
  C.refined_landmarks      (39, 5)         after the heatmap refinement (kernel 9)
  C.landmarks              (39, 5)         projected to the frame: x, y, z (x scale), visibility, presence
  C.landmarks_px           (39, 2)         x * W, y * H (pixels)
  C.world_landmarks        (39, 3)         metres, rotated by the ROI rotation
  C.roi_mask_8x8           (32, 32)        the 256 x 256 sigmoid mask (crop coords), 8 x 8 block means
  C.mask_8x8               (H//8, W//8)    the frame-size mask, 8 x 8 block means over the full
                                           blocks (rows / columns past the last full block dropped)
  upright only (the crops whole would pass the 300 KB budget):
  upright.det_u8.win.{tl,tr,bl,br,c}   uint8 (16, 16, 3)  16 x 16 windows of the detector crop at
  upright.lm_u8.win.{tl,tr,bl,br,c}    uint8 (16, 16, 3)  the corners and at the centre ([s/2-8, s/2+8))

Block means: float64 mean of the 64 values, stored as float32.
"""
import argparse
import json
import os
import sys

import numpy as np
from safetensors.numpy import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
import blazepose_ref as ref  # noqa: E402

F32 = np.float32


def det_rows(dets, with_anchor=False):
    rows = []
    for d in dets:
        r = [d["score"], *d["box"], *d["keypoints"].reshape(-1)]
        if with_anchor:
            r.append(d["anchor"])
        rows.append(r)
    n = 14 if with_anchor else 13
    return np.array(rows, F32).reshape(-1, n)


def block_means(m, b=8):
    h, w = (m.shape[0] // b) * b, (m.shape[1] // b) * b
    return m[:h, :w].astype(np.float64).reshape(h // b, b, w // b, b).mean(axis=(1, 3)).astype(F32)


def windows(u8, k=16):
    s = u8.shape[0]
    c = s // 2 - k // 2
    return {"tl": u8[:k, :k], "tr": u8[:k, -k:], "bl": u8[-k:, :k], "br": u8[-k:, -k:], "c": u8[c:c + k, c:c + k]}


def sums(u8):
    return u8.astype(np.int32).sum(axis=1).astype(np.int32), u8.astype(np.int32).sum(axis=0).astype(np.int32)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(ROOT, "tests", "fixtures", "blazepose_pipeline.safetensors"))
    args = ap.parse_args()

    rep_builtin, ours, _ = ref.compare(xnnpack=False, verbose=False)
    rep_xnn, _, _ = ref.compare(xnnpack=True, verbose=False)
    images = ref.case_images()

    t = {}
    for k, o in ours.items():
        h, w = images[k].shape[:2]
        t[f"{k}.image_hw"] = np.array([h, w], np.int32)
        t[f"{k}.det_pad"] = o["det_pad"]
        t[f"{k}.det_u8.row_sums"], t[f"{k}.det_u8.col_sums"] = sums(o["det_u8"])
        t[f"{k}.raw_detections"] = det_rows(o["raw_detections"], with_anchor=True)
        t[f"{k}.nms_detections"] = det_rows(o["nms_detections"])
        t[f"{k}.detections"] = det_rows(o["detections"])
        if "roi" in o:
            t[f"{k}.roi"] = o["roi"]
            t[f"{k}.lm_roi_px"] = o["lm_roi_px"]
            t[f"{k}.lm_pad"] = o["lm_pad"]
            t[f"{k}.matrix"] = o["matrix"]
            t[f"{k}.lm_u8.row_sums"], t[f"{k}.lm_u8.col_sums"] = sums(o["lm_u8"])
            t[f"{k}.model_landmarks"] = o["model_landmarks"]
            t[f"{k}.presence"] = np.array([o["presence"]], F32)
            t[f"{k}.pose_present"] = np.array([o["pose_present"]], np.uint8)
        if o.get("pose_present"):
            t[f"{k}.roi_landmarks"] = o["roi_landmarks"]
            t[f"{k}.refined_landmarks"] = o["refined_landmarks"]
            t[f"{k}.landmarks"] = o["landmarks"]
            t[f"{k}.landmarks_px"] = (o["landmarks"][:, :2] * np.array([w, h], F32)).astype(F32)
            t[f"{k}.world_landmarks"] = o["world_landmarks"]
            t[f"{k}.roi_mask_8x8"] = block_means(o["roi_mask"])
            t[f"{k}.mask_8x8"] = block_means(o["mask"])
        if k == "upright":
            for name, key in (("det_u8", "det_u8"), ("lm_u8", "lm_u8")):
                for wn, wv in windows(o[key]).items():
                    t[f"{k}.{name}.win.{wn}"] = np.ascontiguousarray(wv)

    meta = {
        "generator": "tools/ref/gen_blazepose.py (reference: tools/ref/blazepose_ref.py)",
        "source_image": "assets/astronaut.png (scikit-image data.astronaut(), 512 x 512 RGB, public domain, NASA)",
        "cases": json.dumps({k: v[0] for k, v in ref.CASES.items()}),
        "constants": json.dumps({
            "detector_input": {"size": ref.DET_SIZE, "range": ref.DET_RANGE, "border": "zero (u8 0 -> -1.0)",
                               "keep_aspect_ratio": True},
            "anchors": ref.ANCHOR_OPTIONS, "num_boxes": ref.NUM_BOXES, "box_scale": ref.BOX_SCALE,
            "score_clipping": ref.SCORE_CLIP, "min_score": ref.MIN_SCORE, "nms": {"algorithm": "WEIGHTED",
            "overlap": "IoU", "min_suppression_threshold": ref.NMS_IOU},
            "roi": {"keypoints": [0, 1], "target_angle_deg": ref.ROI_TARGET_ANGLE_DEG, "scale": ref.ROI_SCALE,
                    "square_long": True},
            "landmark_input": {"size": ref.LM_SIZE, "range": ref.LM_RANGE, "border": "replicate",
                               "keep_aspect_ratio": True},
            "num_landmarks": ref.NUM_LANDMARKS, "heatmap": ref.HM_SIZE, "refine_kernel_size": ref.KERNEL_SIZE,
            "min_confidence_to_refine": ref.MIN_CONFIDENCE_TO_REFINE,
            "presence_threshold": ref.PRESENCE_THRESHOLD,
            "opencv_warp": {"inter_bits": ref.INTER_BITS, "remap_coef_bits": ref.REMAP_COEF_BITS,
                            "warp_affine_ab_bits": ref.AB_BITS, "warp_perspective_block": [64, 16]},
        }),
        "runtime": "LiteRT (ai-edge-litert) built-in op resolver, no XNNPACK; models pose_detection.tflite "
                   "(npm, sha256 a63c614b...), pose_landmark_lite.tflite (sha256 f17bfbec...)",
        "wheel_comparison_builtin": json.dumps(rep_builtin),
        "wheel_comparison_xnnpack": json.dumps(rep_xnn),
        "wheel_notes": ("mediapipe 0.10.21 legacy Pose(static_image_mode=True, model_complexity=0, "
                        "enable_segmentation=True); landmarks_px_max in frame pixels, world_m_max in metres, "
                        "mask_max_abs on the frame-size mask; det/lm_input_max_abs: the wheel's own "
                        "ImageToTensorCalculator tensors vs ours (0 = bit-exact). results.pose_landmarks "
                        "carries visibility but not presence (unset, reads 0.0: PoseLandmarkFiltering drops "
                        "it); the unfiltered stream and this fixture keep presence."),
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    save_file(t, args.out, metadata=meta)
    print(f"wrote {args.out}: {len(t)} tensors, {os.path.getsize(args.out)} bytes")
    for k in ("upright", "rot90", "crop", "grey"):
        print(k, "builtin", rep_builtin[k])
        print(k, "xnnpack", rep_xnn[k])


if __name__ == "__main__":
    main()
