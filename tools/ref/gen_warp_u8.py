"""Golden fixture for Graph::warp_perspective_u8 against OpenCV 4's cv2.warpPerspective on
8-bit images (the fixed-point INTER_LINEAR path MediaPipe's CPU crops use; OpenCV 5's float
path gives different values, so this must run with an OpenCV 4.x wheel, e.g.
opencv-python-headless 4.11).

Writes tests/fixtures/warp_u8.safetensors: `image` (H, W, 3) uint8 and per case
`<case>.matrix` (9,) f64 as given to warpPerspective (source -> destination),
`<case>.inverse` (9,) f64 (destination -> source, numpy's inverse), `<case>.out` uint8, with
each case's size and border in the metadata.

Run: python tools/ref/gen_warp_u8.py   (numpy, opencv-python-headless 4.x, safetensors)
"""
import json
import os

import cv2
import numpy as np
from safetensors.numpy import save_file

assert cv2.__version__.startswith("4."), f"needs OpenCV 4's fixed-point warp, found {cv2.__version__}"
rng = np.random.default_rng(5)
h, w = 61, 83
# A smooth image plus noise: gradients make a 1/32-pixel position error visible.
yy, xx = np.mgrid[0:h, 0:w]
base = np.stack([xx * 3.0, yy * 4.0, (xx + yy) * 1.5], -1)
image = np.clip(base + rng.normal(0, 20, base.shape), 0, 255).astype(np.uint8)

tensors = {"image": image}
meta = {}


def rect_to_tensor(cx, cy, rw, rh, angle, out_w, out_h):
    """MediaPipe's crop: the rotated rectangle's corners onto the tensor's pixel corners."""
    c, s = np.cos(angle), np.sin(angle)
    corners = []
    for dx, dy in [(-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5), (0.5, 0.5)]:
        x, y = dx * rw, dy * rh
        corners.append((cx + x * c - y * s, cy + x * s + y * c))
    src = np.array(corners, np.float32)
    dst = np.array([(0, out_h), (0, 0), (out_w, 0), (out_w, out_h)], np.float32)
    return cv2.getPerspectiveTransform(src, dst)


def case(name, m, out_w, out_h, border):
    mode = {"constant": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE}[border]
    out = cv2.warpPerspective(image, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=mode, borderValue=0)
    tensors[f"{name}.matrix"] = m.astype(np.float64).reshape(9)
    tensors[f"{name}.inverse"] = np.linalg.inv(m.astype(np.float64)).reshape(9)
    tensors[f"{name}.out"] = np.ascontiguousarray(out)
    meta[name] = json.dumps({"out_size": [out_h, out_w], "border": border})


case("rotated_roi_replicate", rect_to_tensor(40.3, 29.7, 47.1, 47.1, 0.61, 32, 32), 32, 32, "replicate")
case("rotated_roi_outside_replicate", rect_to_tensor(70.0, 10.0, 60.0, 60.0, -2.3, 40, 40), 40, 40, "replicate")
case("letterbox_constant", rect_to_tensor(41.5, 30.5, 83.0, 83.0, 0.0, 48, 48), 48, 48, "constant")
case("upscale_constant", rect_to_tensor(20.2, 40.9, 13.0, 9.0, 0.2, 37, 29), 37, 29, "constant")
persp = np.array([[0.9, 0.12, 3.0], [-0.05, 1.1, 2.0], [0.001, -0.0015, 1.0]])
case("perspective_constant", persp, 70, 50, "constant")

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "warp_u8.safetensors")
save_file(tensors, path, metadata=meta)
print(len(meta), "cases,", os.path.getsize(path), "bytes")
