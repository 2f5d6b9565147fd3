"""Golden fixture for the GPU crop (Graph::warp_affine): OpenCV 5's warpAffine(INTER_LINEAR,
BORDER_CONSTANT 0) of a float image (exact bilinear weights; OpenCV 4 rounds positions to
1/32 pixel) with HMR2's bounding-box transform (our transcription of 4D-Humans'
gen_trans_from_patch_cv: the box centre and half-extents mapped onto the patch),
ImageNet normalisation and the 32-column cut to 256 x 192. One box inside the image, one
running off its edge.

Writes tests/fixtures/warp.safetensors: `image` (H, W, 3) and `<case>.out` (3, 256, 192),
with each case's 2x3 transform as JSON metadata (full precision).

Run: python tools/ref/gen_warp.py
"""
import json
import os

import cv2
import numpy as np
from safetensors.numpy import save_file

rng = np.random.default_rng(9)
h, w = 120, 160
# A smooth image with detail, in 0..255 (float, as after HMR2's anti-alias blur).
yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
image = np.stack([127 + 100 * np.sin(xx / 7.0 + c) * np.cos(yy / 11.0 - c) for c in range(3)], -1).astype(np.float32)
image += rng.normal(size=image.shape).astype(np.float32) * 5

MEAN = 255.0 * np.array([0.485, 0.456, 0.406])
STD = 255.0 * np.array([0.229, 0.224, 0.225])


def box_transform(cx, cy, size, patch=256):
    src = np.float32([[cx, cy], [cx, cy + size * 0.5], [cx + size * 0.5, cy]])
    dst = np.float32([[patch * 0.5, patch * 0.5], [patch * 0.5, patch], [patch, patch * 0.5]])
    return cv2.getAffineTransform(src, dst)


tensors = {"image": image}
meta = {}
for name, (x0, y0, x1, y1) in {"inside": (40.0, 20.0, 100.0, 110.0), "edge": (120.0, -10.0, 175.0, 90.0)}.items():
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    bw, bh = x1 - x0, y1 - y0
    # expand_to_aspect_ratio to 192:256, then the square of the larger side.
    if bh / bw < 256 / 192:
        bh = max(bw * 256 / 192, bh)
    else:
        bw = max(bh * 192 / 256, bw)
    size = max(bw, bh)
    m = box_transform(cx, cy, size)
    patch = cv2.warpAffine(image, m, (256, 256), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out = ((patch.transpose(2, 0, 1).astype(np.float64) - MEAN[:, None, None]) / STD[:, None, None]).astype(np.float32)
    tensors[f"{name}.out"] = np.ascontiguousarray(out[:, :, 32:-32])
    meta[name] = json.dumps({"m": [float(v) for v in m.reshape(-1)]})

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "warp.safetensors")
save_file(tensors, path, metadata=meta)
print(path, os.path.getsize(path) / 1e6, "MB")
