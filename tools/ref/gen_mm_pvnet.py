"""Golden fixture for models::mm_pvnet: mm-PVNet as we read CoLLaboratE D4.10 section 3.2
(Figures 16-17), in PyTorch, on PVNet's modules from gen_pvnet.py (clean-pvnet's network) and
the depth colourisation in NumPy + OpenCV (gen_depth_colorize.py's definition: the mask's
centroid, the mean depth of the 10 mask pixels with depth nearest to it, relative depth clipped
to [-D/2, D], cv2.applyColorMap(COLORMAP_JET) as RGB / 255, then the ImageNet mean/std).

Module layout (= the engine's checkpoint keys):
  rgb.*                    a whole PVNet (its seg's argmax is the colourisation's mask)
  depth.resnet18_8s.*      PVNet's backbone on the normalised colourised depth
  fusion.conv8s  on cat[rgb xfc, rgb x8s, depth xfc, depth x8s]   768 -> 128, x2 (align_corners)
  fusion.conv4s  on cat[., rgb x4s, depth x4s]                     256 -> 64,  x2
  fusion.conv2s  on cat[., rgb x2s, depth x2s]                     192 -> 32,  x2
  fusion.convraw on cat[., image, normalised colourised depth]     38 -> 32, then 1x1 -> 2 + 2K

Two cases at (2, 3, 32, 40), K = 9, D = 0.15 m, seeded weights (seeded.py):
  `given_*`: the colourisation uses the `mask` input (the paper's training setting);
  `pred_*`:  it uses the RGB network's argmax. The input image is drawn (seed search) so that
             no pixel's |fg - bg| logit margin is below 1e-3: the engine's mask (computed to
             ~1e-6) is then the reference's, pixel for pixel.
Depth: a tilted plane at ~0.8 m with a bump and zero-depth holes (f32 metres).

Run: /work/venv/bin/python tools/ref/gen_mm_pvnet.py   (torch, numpy, safetensors, cv2)
"""
import json
import os
import sys

import cv2
import numpy as np
import torch
from safetensors.torch import save_file
from torch import nn
import torch.nn.functional as F

HERE = os.path.dirname(__file__)
sys.path.insert(0, HERE)
from seeded import seeded_tensor  # noqa: E402


def _pvnet_definitions():
    """gen_pvnet.py's module classes, without running its fixture generation."""
    path = os.path.join(HERE, "gen_pvnet.py")
    src = open(path).read()
    ns = {"__name__": "gen_pvnet_definitions", "__file__": path}
    exec(compile(src.split("\nmodel = PVNet(")[0], path, "exec"), ns)
    return ns


P = _pvnet_definitions()
PVNet, Backbone, cbl = P["PVNet"], P["Backbone"], P["cbl"]

SEED = 31
K = 9
SHAPE = (2, 3, 32, 40)
DIAMETER = 0.15
NEIGHBOURS = 10
MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
torch.set_num_threads(2)


def colorize(mask, depth, diameter, neighbours=NEIGHBOURS):
    """(H, W) bool mask, (H, W) f32 depth -> ((3, H, W) f32 RGB in [0, 1], d_ref, found)."""
    f32 = np.float32
    h, w = depth.shape
    ys, xs = np.nonzero(mask)
    d_ref, found = f32(0.0), 0
    if len(xs):
        n = f32(len(xs))
        cx = f32(f32(xs.astype(np.uint64).sum()) / n)
        cy = f32(f32(ys.astype(np.uint64).sum()) / n)
        valid = depth[ys, xs] > 0
        xs, ys = xs[valid], ys[valid]
        if len(xs):
            dx = xs.astype(f32) - cx
            dy = ys.astype(f32) - cy
            dist = dx * dx + dy * dy
            index = ys * w + xs
            order = np.lexsort((index, dist))[:neighbours]
            total = f32(0.0)
            for i in order:
                total = f32(total + depth[ys[i], xs[i]])
            d_ref, found = f32(total / f32(len(order))), 1
    D = f32(diameter)
    half = f32(D / f32(2))
    scale = f32(f32(255) / f32(f32(1.5) * D))  # (rel + D/2) / (3D/2) · 255 as the engine rounds it
    rel = np.clip(depth.astype(f32) - d_ref, -half, D).astype(f32)
    u = np.clip(np.rint(((rel + half).astype(f32) * scale).astype(f32)), 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(u, cv2.COLORMAP_JET)
    rgb = bgr[:, :, ::-1].astype(f32) / f32(255)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1)), d_ref, found


class Fusion(nn.Module):
    def __init__(self, ver_dim, seg_dim):
        super().__init__()
        self.conv8s = cbl(768, 128)
        self.conv4s = cbl(256, 64)
        self.conv2s = cbl(192, 32)
        self.convraw = nn.Sequential(
            nn.Conv2d(38, 32, 3, 1, 1, bias=False),
            nn.BatchNorm2d(32),
            nn.LeakyReLU(0.1, True),
            nn.Conv2d(32, seg_dim + ver_dim, 1, 1),
        )


class Depth(nn.Module):
    def __init__(self):
        super().__init__()
        self.resnet18_8s = Backbone(256)


class MmPVNet(nn.Module):
    def __init__(self, ver_dim, seg_dim=2):
        super().__init__()
        self.seg_dim = seg_dim
        self.rgb = PVNet(ver_dim, seg_dim)
        self.depth = Depth()
        self.fusion = Fusion(ver_dim, seg_dim)

    def rgb_forward(self, x):
        r = self.rgb
        x2s, x4s, x8s, xfc = r.resnet18_8s(x)
        fm = r.up8sto4s(r.conv8s(torch.cat([xfc, x8s], 1)))
        fm = r.up4sto2s(r.conv4s(torch.cat([fm, x4s], 1)))
        fm = r.up2storaw(r.conv2s(torch.cat([fm, x2s], 1)))
        out = r.convraw(torch.cat([fm, x], 1))
        return out[:, : self.seg_dim], (x2s, x4s, x8s, xfc)

    def forward(self, image, depth, mask=None):
        rgb_seg, (x2s, x4s, x8s, xfc) = self.rgb_forward(image)
        if mask is None:
            mask = rgb_seg[:, 1] > rgb_seg[:, 0]
        colours, refs = [], []
        for b in range(image.shape[0]):
            c, d_ref, found = colorize(mask[b].numpy(), depth[b].numpy(), DIAMETER)
            colours.append(c)
            refs.append([d_ref, found])
        colour = torch.from_numpy(np.stack(colours))
        norm = (colour - torch.from_numpy(MEAN).view(1, 3, 1, 1)) / torch.from_numpy(STD).view(1, 3, 1, 1)
        d2s, d4s, d8s, dfc = self.depth.resnet18_8s(norm)
        f = self.fusion
        up = lambda t: F.interpolate(t, scale_factor=2, mode="bilinear", align_corners=True)  # noqa: E731
        fm = up(f.conv8s(torch.cat([xfc, x8s, dfc, d8s], 1)))
        fm = up(f.conv4s(torch.cat([fm, x4s, d4s], 1)))
        fm = up(f.conv2s(torch.cat([fm, x2s, d2s], 1)))
        out = f.convraw(torch.cat([fm, image, norm], 1))
        return {
            "seg": out[:, : self.seg_dim].contiguous(),
            "vertex": out[:, self.seg_dim :].contiguous(),
            "rgb_seg": rgb_seg.contiguous(),
            "depth_color": colour,
            "reference": torch.tensor(refs, dtype=torch.float32),
        }


def depth_map(b, h, w):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d = 0.8 + 0.002 * xx - 0.001 * yy + 0.05 * b
    d += 0.06 * np.exp(-((xx - w * 0.55) ** 2 + (yy - h * 0.45) ** 2) / (2 * (w * 0.15) ** 2))
    d = np.round(d * 1000) / 1000  # millimetre steps, as from a 16-bit PNG at scale 1000
    d[(xx.astype(int) * 7 + yy.astype(int) * 3) % 11 == 0] = 0  # holes
    return d.astype(np.float32)


def main():
    model = MmPVNet(2 * K).eval()
    sd = model.state_dict()
    keys = [[k, list(v.shape)] for k, v in sd.items() if not k.endswith("num_batches_tracked")]
    model.load_state_dict(
        {k: (torch.from_numpy(seeded_tensor(k, v.shape, SEED)) if v.dtype == torch.float32 else v) for k, v in sd.items()}
    )
    b, _, h, w = SHAPE
    depth = torch.from_numpy(np.stack([depth_map(i, h, w) for i in range(b)]))
    yy, xx = np.mgrid[0:h, 0:w]
    given = np.stack([((xx - 18 - 3 * i) ** 2 + (yy - 15) ** 2 < 60) for i in range(b)])
    for attempt in range(200):
        g = torch.Generator().manual_seed(100 + attempt)
        image = torch.randn(*SHAPE, generator=g).half().float()
        with torch.no_grad():
            seg, _ = model.rgb_forward(image)
        margin = (seg[:, 1] - seg[:, 0]).abs().min().item()
        fg = (seg[:, 1] > seg[:, 0]).float().mean().item()
        if margin > 1e-3 and 0.05 < fg < 0.95:
            break
    else:
        raise SystemExit("no image with a clear mask margin")
    print(f"image seed {100 + attempt}: min margin {margin:.2e}, foreground {fg:.2f}")
    with torch.no_grad():
        pred = model(image, depth)
        given_out = model(image, depth, torch.from_numpy(given))
    t = {"image": image.half(), "depth": depth, "mask": torch.from_numpy(given.astype(np.float32))}
    for name, v in pred.items():
        t[f"pred_{name}"] = v
    for name in ["seg", "vertex", "depth_color", "reference"]:
        t[f"given_{name}"] = given_out[name]
    for k, v in t.items():
        print(k, tuple(v.shape))
    print("references", pred["reference"].tolist(), given_out["reference"].tolist())
    path = os.path.join(HERE, "..", "..", "tests", "fixtures", "mm_pvnet.safetensors")
    meta = {
        "seed": str(SEED),
        "num_keypoints": str(K),
        "diameter": str(DIAMETER),
        "neighbours": str(NEIGHBOURS),
        "keys": json.dumps(keys),
    }
    save_file(t, path, metadata=meta)
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
