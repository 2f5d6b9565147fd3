"""Golden fixtures for VoxelPoseNet-SE (models::voxelposenet), a PyTorch module written to
issue 5's reading of seed 003's Table 1 plus the original VoxelPoseNet's side outputs (see
the module docs), with seeded weights (tools/ref/seeded.py; the engine regenerates them).

Cases:
- `reduced`: S = 16, K = 4, widths (8, 12, 16), batch 2, random volume; every output stored.
- `full`: S = 64, K = 18, the paper's widths, batch 1, on the synthetic volume that
  tests/common::synthetic_volume rebuilds (occupancy from an integer pattern, Gaussian
  keypoint maps tiled along z); outputs stored at every 97th element plus each keypoint's
  argmax (index and value).

Writes tests/fixtures/voxelposenet_<case>.safetensors with metadata `config` and `seed`.

Run: python tools/ref/gen_voxelposenet.py
"""
import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 31


class SE(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.fc1 = nn.Linear(c, max(1, c // 4))
        self.fc2 = nn.Linear(max(1, c // 4), c)

    def forward(self, x):
        return x * torch.sigmoid(self.fc2(F.relu(self.fc1(x.mean((2, 3, 4))))))[:, :, None, None, None]


class EncBlock(nn.Module):
    def __init__(self, cin, c):
        super().__init__()
        self.conv1 = nn.Conv3d(cin, c, 3, padding=1)
        self.se1 = SE(cin + c)
        self.conv2 = nn.Conv3d(cin + c, c, 3, padding=1)
        self.se2 = SE(c)

    def forward(self, x):
        y = self.se1(torch.cat([x, F.relu(self.conv1(x))], 1))
        y = self.se2(F.relu(self.conv2(y)))
        return F.max_pool3d(y, 2)


class Side(nn.Module):
    def __init__(self, c, k, f):
        super().__init__()
        self.conv = nn.Conv3d(c, k, 1)
        self.up = nn.ConvTranspose3d(k, k, 2 * f, stride=f, padding=f // 2)

    def forward(self, x):
        return self.up(self.conv(x))


class VoxelPoseNetSE(nn.Module):
    def __init__(self, k, channels=(64, 128, 256)):
        super().__init__()
        c1, c2, c3 = channels
        self.enc1, self.enc2, self.enc3 = EncBlock(1 + k, c1), EncBlock(c1, c2), EncBlock(c2, c3)
        self.up1 = nn.ConvTranspose3d(c3, c3, 4, stride=2, padding=1)
        self.conv4, self.se4 = nn.Conv3d(c3 + c2, c2, 3, padding=1), SE(c2)
        self.up2 = nn.ConvTranspose3d(c2, c2, 4, stride=2, padding=1)
        self.conv5, self.se5 = nn.Conv3d(c2 + c1, c1, 3, padding=1), SE(c1)
        self.up_fin = nn.ConvTranspose3d(c1, c1, 4, stride=2, padding=1)
        self.conv_fin, self.se_fin = nn.Conv3d(c1, k, 1), SE(k)
        self.side1, self.side2 = Side(c3, k, 8), Side(c2, k, 4)

    def forward(self, v):
        p1 = self.enc1(v)
        p2 = self.enc2(p1)
        p3 = self.enc3(p2)
        d1 = self.se4(F.relu(self.conv4(torch.cat([self.up1(p3), p2], 1))))
        d2 = self.se5(F.relu(self.conv5(torch.cat([self.up2(d1), p1], 1))))
        s = self.se_fin(F.relu(self.conv_fin(self.up_fin(d2))))
        sides = [self.side1(p3), self.side2(d1)]
        return s + sum(sides), sides


def seeded(model):
    sd = model.state_dict()
    model.load_state_dict({k: torch.from_numpy(seeded_tensor(k, v.shape, SEED)) for k, v in sd.items()})
    return [[k, list(v.shape)] for k, v in sd.items()]


def synthetic_volume(k, s):
    """(1, 1 + k, s, s, s): occupancy 1 where (5x + 3y + 7z) % 13 == 0 or inside a ball of
    radius s/4 at the centre; keypoint i's map exp(-((x - cx)^2 + (y - cy)^2) / 18) with
    (cx, cy) = (s/4 + (5i) % (s/2), s/4 + (3i) % (s/2)), tiled along z (f64, then f32)."""
    z, y, x = np.meshgrid(np.arange(s), np.arange(s), np.arange(s), indexing="ij")
    c = s / 2 - 0.5
    occ = (((5 * x + 3 * y + 7 * z) % 13) == 0) | ((x - c) ** 2 + (y - c) ** 2 + (z - c) ** 2 < (s / 4) ** 2)
    v = [occ.astype(np.float32)]
    for i in range(k):
        cx, cy = s // 4 + (5 * i) % (s // 2), s // 4 + (3 * i) % (s // 2)
        v.append(np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 18.0).astype(np.float32))
    return torch.from_numpy(np.stack(v)[None])


def main():
    out_dir = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures")
    torch.set_num_threads(2)
    with torch.no_grad():
        k, s, ch = 4, 16, (8, 12, 16)
        model = VoxelPoseNetSE(k, ch).eval()
        keys = seeded(model)
        g = torch.Generator().manual_seed(3)
        volume = torch.cat([(torch.rand(2, 1, s, s, s, generator=g) < 0.2).float(),
                            torch.rand(2, k, s, s, s, generator=g)], 1)
        scores, (side1, side2) = model(volume)
        config = {"num_keypoints": k, "grid_size": s, "channels": list(ch)}
        path = os.path.join(out_dir, "voxelposenet_reduced.safetensors")
        save_file({"volume": volume, "scoremaps": scores, "side1": side1, "side2": side2}, path,
                  metadata={"config": json.dumps(config), "seed": str(SEED), "keys": json.dumps(keys)})
        print("reduced:", tuple(scores.shape), f"{os.path.getsize(path) / 1e6:.2f} MB")

        k, s = 18, 64
        model = VoxelPoseNetSE(k).eval()
        keys = seeded(model)
        volume = synthetic_volume(k, s)
        scores, (side1, side2) = model(volume)
        flat = scores.reshape(k, -1)
        value, index = flat.max(1)
        t = {"scoremaps_every_97": scores.reshape(-1)[::97].clone(), "side1_every_97": side1.reshape(-1)[::97].clone(),
             "side2_every_97": side2.reshape(-1)[::97].clone(), "argmax_index": index.int(), "argmax_value": value}
        path = os.path.join(out_dir, "voxelposenet_full.safetensors")
        save_file(t, path, metadata={"config": json.dumps({"num_keypoints": k, "grid_size": s}), "seed": str(SEED),
                                     "keys": json.dumps(keys)})
        print("full:", tuple(scores.shape), f"{os.path.getsize(path) / 1e6:.2f} MB", value[:4].tolist())


if __name__ == "__main__":
    main()
