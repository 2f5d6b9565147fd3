"""Golden fixture of posefuse::resize (issue 17: VIFPE's 224 x 224 input), against torchvision
0.29's `transforms.functional.resize(..., antialias=True)` on float tensors (bilinear,
align_corners=False: ATen's `_upsample_bilinear2d_aa`).

Inputs are seeded (`seeded_tensor("resize.<case>", (3, H, W), 41) * 100`: the Rust test
regenerates them); stored: each case's output (the 224 x 224 one at every 3rd row and column). Cases: 480 x 640 -> 224 x 224 (shrink by 2.1
and 2.9, the VIFPE input), 97 x 131 -> 56 x 56 (odd factors), 30 x 40 -> 56 x 72 (enlarge),
64 x 48 -> 64 x 20 (one axis only).

Writes tests/fixtures/resize.safetensors. Run: /work/venv/bin/python tools/ref/gen_resize.py
"""
import json
import os
import sys

import torch
import torchvision.transforms.functional as TF
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 41
CASES = {"vifpe": (480, 640, 224, 224), "odd": (97, 131, 56, 56), "up": (30, 40, 56, 72), "one_axis": (64, 48, 64, 20)}
out, meta = {}, {}
for name, (h, w, oh, ow) in CASES.items():
    x = torch.from_numpy(seeded_tensor(f"resize.{name}", (3, h, w), SEED) * 100)
    y = TF.resize(x, [oh, ow], interpolation=TF.InterpolationMode.BILINEAR, antialias=True)
    stride = 3 if oh * ow > 10_000 else 1  # the 224 x 224 case: every 3rd row and column
    out[name] = y[:, ::stride, ::stride].contiguous()
    meta[name] = json.dumps([h, w, oh, ow, stride])
meta["seed"] = str(SEED)
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "resize.safetensors")
save_file(out, path, metadata=meta)
print(path, os.path.getsize(path), "bytes")
