"""Golden fixtures for models::resnet: torchvision's resnet18 (eval mode) with seeded weights
(tools/ref/seeded.py; the engine regenerates them), at the realistic 224 x 224 (batch 1)
and a reduced 64 x 48 input (batch 2). Inputs are stored as f16 (the reference runs on the
rounded values).

Writes tests/fixtures/resnet18.safetensors: `<case>.image`, `<case>.features` (layer4),
`<case>.logits`; metadata `seed` and `keys` (the state_dict's keys and shapes).

Run: python tools/ref/gen_resnet.py
"""
import json
import os
import sys

import torch
import torchvision
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 13
torch.set_num_threads(2)
model = torchvision.models.resnet18().eval()
sd = model.state_dict()
model.load_state_dict({k: (torch.from_numpy(seeded_tensor(k, v.shape, SEED)) if v.dtype == torch.float32 else v)
                       for k, v in sd.items()})
keys = [[k, list(v.shape)] for k, v in sd.items() if not k.endswith("num_batches_tracked")]
body = torch.nn.Sequential(*list(model.children())[:-2])
t = {}
g = torch.Generator().manual_seed(4)
with torch.no_grad():
    for name, shape in {"full_224": (1, 3, 224, 224), "reduced_64x48": (2, 3, 64, 48)}.items():
        image = torch.randn(*shape, generator=g).half().float()
        t[f"{name}.image"] = image.half()
        t[f"{name}.features"] = body(image)
        t[f"{name}.logits"] = model(image)
        print(name, tuple(t[f"{name}.features"].shape), t[f"{name}.logits"].abs().max().item())
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "resnet18.safetensors")
save_file(t, path, metadata={"seed": str(SEED), "keys": json.dumps(keys)})
print(path, f"{os.path.getsize(path) / 1e6:.2f} MB")
