"""Golden fixture for the GPU crop (models::box_crop::crop_graph: Graph::gaussian_blur +
Graph::warp_affine): HMR2's ViTDetDataset crop (tools/ref/hmr2_crop.py) of the synthetic
uint8 frame the Rust test rebuilds, warped as float32 with OpenCV 5 (exact bilinear weights;
OpenCV 4 rounds positions to 1/32 pixel). Two boxes: one inside the frame (no blur) and a
huge one running far off it (HMR2's anti-alias blur, σ 1.36, and the zero border).

Writes tests/fixtures/warp.safetensors: `<case>.out` (3, 256, 192), each case's numbers as
JSON metadata (box, centre, size, σ, the 2x3 transform at full precision, and how far
HMR2's own uint8 warp lands from the float one, in grey levels).

Run: python tools/ref/gen_warp.py
"""
import json
import os

import numpy as np
from safetensors.numpy import save_file

from hmr2_crop import STD, hmr2_crop, synthetic_frame

FRAME = (240, 320)
CASES = {"frame_inside": (100.0, 30.0, 190.0, 220.0), "frame_blur": (-500.0, -700.0, 820.0, 1200.0)}

frame = synthetic_frame(*FRAME)
tensors, meta = {}, {"frame": json.dumps(FRAME)}
for name, box in CASES.items():
    out, info = hmr2_crop(frame, box)
    tensors[f"{name}.out"] = out
    u8, _ = hmr2_crop(frame, box, float_frame=False)
    info["uint8_max_abs_grey"] = float(np.abs((u8 - out) * STD[:, None, None]).max())
    info["bbox"] = list(box)
    meta[name] = json.dumps(info)
    print(name, info)

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "warp.safetensors")
save_file(tensors, path, metadata=meta)
print(path, os.path.getsize(path) / 1e6, "MB")
