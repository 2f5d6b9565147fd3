"""Golden fixture for models::maxvit: torchvision's maxvit_t (eval mode) at 224 x 224, batch 2,
with seeded weights for every float tensor (tools/ref/seeded.py; the engine regenerates them,
BN running statistics included) and the int64 `relative_position_index` buffers as torchvision
computes them. The input is not stored: it is `seeded_tensor("image", (2, 3, 224, 224), seed + 1)
* 200` (values in [-0.87, 0.87]), which tests/maxvit_golden.rs regenerates bit for bit.

Writes tests/fixtures/maxvit_t.safetensors: `features` (the last stage, (2, 512, 7, 7)),
`pooled` (the classifier's AdaptiveAvgPool + Flatten, before its LayerNorm, (2, 512)),
`logits` (2, 1000), `relative_position_index` (49, 49) as i32 (one copy: every layer's buffer
is the same); metadata `seed`, `image_shape`, `image_scale` and `keys` (the state_dict's keys and
shapes without num_batches_tracked).

Run: python tools/ref/gen_maxvit.py
"""
import json
import os
import sys

import numpy as np
import torch
import torchvision
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 17
IMAGE_SHAPE = (2, 3, 224, 224)
IMAGE_SCALE = 200.0
torch.set_num_threads(2)
model = torchvision.models.maxvit_t().eval()
sd = model.state_dict()
index = None
new = {}
for k, v in sd.items():
    if v.dtype == torch.float32:
        new[k] = torch.from_numpy(seeded_tensor(k, v.shape, SEED))
    else:
        new[k] = v
        if k.endswith("relative_position_index"):
            assert index is None or torch.equal(index, v)
            index = v
model.load_state_dict(new)
keys = [[k, list(v.shape)] for k, v in sd.items() if not k.endswith("num_batches_tracked")]
print(len(sd), "entries,", len(keys), "keys")
image = torch.from_numpy(seeded_tensor("image", IMAGE_SHAPE, SEED + 1) * np.float32(IMAGE_SCALE))
with torch.no_grad():
    x = model.stem(image)
    for block in model.blocks:
        x = block(x)
    features = x
    pooled = model.classifier[1](model.classifier[0](features))
    logits = model(image)
t = {
    "features": features.contiguous(),
    "pooled": pooled.contiguous(),
    "logits": logits.contiguous(),
    "relative_position_index": index.to(torch.int32).contiguous(),
}
for k, v in t.items():
    print(k, tuple(v.shape), v.float().abs().max().item(), v.float().std().item())
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "maxvit_t.safetensors")
save_file(t, path, metadata={"seed": str(SEED), "image_shape": json.dumps(list(IMAGE_SHAPE)),
                             "image_scale": str(IMAGE_SCALE), "keys": json.dumps(keys)})
print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")
