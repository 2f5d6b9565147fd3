"""Golden fixture for models::vifpe: VIFPE (seed 001, sections 3.1-3.3, Figure 1) as we read it,
in PyTorch on torchvision's maxvit_t encoders, eval mode, seeded weights (tools/ref/seeded.py;
BN running statistics seeded non-trivially; the engine regenerates them from the key list).

Module layout (= the engine's checkpoint keys):
  ir.*, rgb.*            torchvision maxvit_t without its classifier (stem, blocks): z1, z2
                         (B, 512, 7, 7) from the infrared and the visible image
  fusion.mix             Conv 3x3 (1024 -> 512, no bias) + BN + LeakyReLU(0.01) on cat[z1, z2]: F
  fusion.weight_ir/_rgb  Conv 3x3 (1024 -> 512, no bias) + BN + LeakyReLU(0.01) on cat[F, z_i],
                         then the sigmoid: W_i (Eqs. 7-9)
                         F_w = W_ir * z1 + W_rgb * z2
  regressor_{ir,rgb,fused}  global average pooling, then position = Linear(512, 1024) -> ReLU ->
                         Linear(1024, 3) and orientation (the log-quaternion) the same, on z1,
                         z2 and F_w.

Inputs are not stored: `ir` = seeded_tensor("ir", (2, 3, 224, 224), seed + 1) * 200 and `rgb`
= seeded_tensor("rgb", ...) * 200 (tests/vifpe_golden.rs regenerates them). Stored: every
regressor's position and log-quaternion, the weight maps, and the key list (metadata).

Writes tests/fixtures/vifpe.safetensors. Run: /work/venv/bin/python tools/ref/gen_vifpe.py
"""
import json
import os
import sys

import numpy as np
import torch
import torchvision
from safetensors.torch import save_file
from torch import nn

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 23
SHAPE = (2, 3, 224, 224)
SCALE = 200.0
HIDDEN = 1024
torch.set_num_threads(2)


def encoder():
    m = torchvision.models.maxvit_t()
    del m.classifier
    return m


def cbl(cin, cout):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.LeakyReLU(0.01))


class Awmf(nn.Module):
    def __init__(self, c=512):
        super().__init__()
        self.mix = cbl(2 * c, c)
        self.weight_ir = cbl(2 * c, c)
        self.weight_rgb = cbl(2 * c, c)

    def forward(self, z1, z2):
        f = self.mix(torch.cat([z1, z2], 1))
        w1 = torch.sigmoid(self.weight_ir(torch.cat([f, z1], 1)))
        w2 = torch.sigmoid(self.weight_rgb(torch.cat([f, z2], 1)))
        return w1 * z1 + w2 * z2, w1, w2


class Regressor(nn.Module):
    def __init__(self, c=512, hidden=HIDDEN):
        super().__init__()
        self.position = nn.Sequential(nn.Linear(c, hidden), nn.ReLU(), nn.Linear(hidden, 3))
        self.orientation = nn.Sequential(nn.Linear(c, hidden), nn.ReLU(), nn.Linear(hidden, 3))

    def forward(self, z):
        p = z.mean(dim=(2, 3))
        return self.position(p), self.orientation(p)


class Vifpe(nn.Module):
    def __init__(self):
        super().__init__()
        self.ir = encoder()
        self.rgb = encoder()
        self.fusion = Awmf()
        self.regressor_ir = Regressor()
        self.regressor_rgb = Regressor()
        self.regressor_fused = Regressor()

    @staticmethod
    def features(m, x):
        x = m.stem(x)
        for b in m.blocks:
            x = b(x)
        return x

    def forward(self, ir, rgb):
        z1, z2 = self.features(self.ir, ir), self.features(self.rgb, rgb)
        fw, w1, w2 = self.fusion(z1, z2)
        out = {"weight_ir": w1, "weight_rgb": w2}
        for name, z, r in [("fused", fw, self.regressor_fused), ("ir", z1, self.regressor_ir), ("rgb", z2, self.regressor_rgb)]:
            p, lq = r(z)
            out[f"{name}.position"] = p
            out[f"{name}.log_quaternion"] = lq
        return out


def main():
    model = Vifpe().eval()
    sd = model.state_dict()
    model.load_state_dict(
        {k: (torch.from_numpy(seeded_tensor(k, v.shape, SEED)) if v.dtype == torch.float32 else v) for k, v in sd.items()}
    )
    keys = [[k, list(v.shape)] for k, v in sd.items() if not k.endswith("num_batches_tracked")]
    ir = torch.from_numpy(seeded_tensor("ir", SHAPE, SEED + 1) * np.float32(SCALE))
    rgb = torch.from_numpy(seeded_tensor("rgb", SHAPE, SEED + 1) * np.float32(SCALE))
    with torch.no_grad():
        out = model(ir, rgb)
    t = {k: v.contiguous() for k, v in out.items()}
    for k, v in t.items():
        print(k, tuple(v.shape), f"{v.abs().max().item():.3f}")
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "vifpe.safetensors")
    meta = {"seed": str(SEED), "shape": json.dumps(list(SHAPE)), "scale": str(SCALE), "hidden": str(HIDDEN),
            "keys": json.dumps(keys)}
    save_file(t, path, metadata=meta)
    print(len(keys), "keys;", path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
