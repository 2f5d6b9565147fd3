"""Golden fixture for models::pvnet: clean-pvnet's network (lib/networks/pvnet/resnet18.py,
`Resnet18(ver_dim=2K, seg_dim)`, and its backbone lib/networks/pvnet/resnet.py `resnet18(
fully_conv=True, output_stride=8, remove_avg_pool_layer=True)`), rewritten here from those
definitions (clean-pvnet imports its CUDA voting extension at module level, so it is not
imported). Eval mode, seeded weights (tools/ref/seeded.py; the engine regenerates them from
the key list) with the seeded, non-trivial batch-norm running means and variances.

Why not torchvision's `resnet18(replace_stride_with_dilation=[False, True, True])`: its first
block of a dilated stage keeps the previous dilation in conv1 (1 in layer3, 2 in layer4);
clean-pvnet's `_make_layer` updates the dilation before building the first block, so every
3x3 convolution of layer3 has dilation 2 and every one of layer4 dilation 4 (padding =
dilation), and both stages' 1x1 downsample convolutions have stride 1.

The decoder's `if fm.shape[2] == 136` resize (a 540 x 720 dataset) never fires here: the
engine takes H and W multiples of 8 only, and at H = 544 the reference itself fails.

Writes tests/fixtures/pvnet.safetensors: `image` (f16; the reference runs on the rounded
values), `seg`, `vertex` at a reduced (2, 3, 40, 48) input with K = 9, seg_dim = 2;
metadata `seed`, `num_keypoints`, `seg_dim` and `keys` (state_dict keys and shapes without
num_batches_tracked, asserted against the list written from the source below).

And tests/fixtures/pvnet_480x640.safetensors, the full-size (1, 3, 480, 640) case with the same
weights: no image (the test regenerates it: `seeded_tensor("image", shape, image_seed) * 20`,
see `large_image`), `seg_sub` / `vertex_sub` (f32, every `stride`-th row and column of the
outputs, stride 5: (1, C, 96, 128)), and per-channel f64 `{seg,vertex}_{sum,abs_sum,sq_sum}`
over the whole outputs; metadata as above plus `image_shape`, `image_seed`, `image_scale`,
`stride`. About 1 MB (the fixture budget rules out the full outputs, 24.6 MB).

The module's classes are importable (tools/bench/torch_pvnet.py): `build_model()` returns the
seeded network in eval mode and its key list.

Run: python tools/ref/gen_pvnet.py
"""
import json
import os
import sys

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 29
K = 9
SEG_DIM = 2
SHAPE = (2, 3, 40, 48)
# The full-size case: clean-pvnet's LINEMOD 480 x 640, batch 1; outputs kept every STRIDE-th
# row and column (5 is coprime with the decoder's strides 2, 4 and 8, so every phase of each
# upsampling grid is sampled).
LARGE_SHAPE = (1, 3, 480, 640)
STRIDE = 5
torch.set_num_threads(4)


def conv3x3(cin, cout, stride=1, dilation=1):
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)


class BasicBlock(nn.Module):
    def __init__(self, cin, c, stride, downsample, dilation):
        super().__init__()
        self.conv1 = conv3x3(cin, c, stride, dilation)
        self.bn1 = nn.BatchNorm2d(c)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(c, c, 1, dilation)
        self.bn2 = nn.BatchNorm2d(c)
        self.downsample = downsample

    def forward(self, x):
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + (x if self.downsample is None else self.downsample(x)))


class Backbone(nn.Module):
    """resnet18(fully_conv=True, output_stride=8, remove_avg_pool_layer=True), fc replaced."""

    def __init__(self, fcdim=256):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        # (planes, stride as built, dilation, downsample stride); output stride 8 reached at layer2.
        stages = [(64, 1, 1, None), (128, 2, 1, 2), (256, 1, 2, 1), (512, 1, 4, 1)]
        cin = 64
        for i, (c, stride, dil, ds) in enumerate(stages):
            down = None if ds is None else nn.Sequential(nn.Conv2d(cin, c, 1, stride=ds, bias=False), nn.BatchNorm2d(c))
            blocks = [BasicBlock(cin, c, stride, down, dil), BasicBlock(c, c, 1, None, dil)]
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
            cin = c
        self.avgpool = nn.AvgPool2d(7, padding=3, stride=1)  # removed from the forward, no parameters
        self.fc = nn.Sequential(nn.Conv2d(512, fcdim, 3, 1, 1, bias=False), nn.BatchNorm2d(fcdim), nn.ReLU(True))

    def forward(self, x):
        x2s = self.relu(self.bn1(self.conv1(x)))
        x4s = self.layer1(self.maxpool(x2s))
        x8s = self.layer2(x4s)
        x32s = self.layer4(self.layer3(x8s))
        return x2s, x4s, x8s, self.fc(x32s)


def cbl(cin, cout):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout), nn.LeakyReLU(0.1, True))


class PVNet(nn.Module):
    def __init__(self, ver_dim, seg_dim, fcdim=256, s8dim=128, s4dim=64, s2dim=32, raw_dim=32):
        super().__init__()
        self.seg_dim = seg_dim
        self.resnet18_8s = Backbone(fcdim)
        self.conv8s = cbl(128 + fcdim, s8dim)
        self.up8sto4s = nn.UpsamplingBilinear2d(scale_factor=2)
        self.conv4s = cbl(64 + s8dim, s4dim)
        self.conv2s = cbl(64 + s4dim, s2dim)
        self.up4sto2s = nn.UpsamplingBilinear2d(scale_factor=2)
        self.convraw = nn.Sequential(
            nn.Conv2d(3 + s2dim, raw_dim, 3, 1, 1, bias=False),
            nn.BatchNorm2d(raw_dim),
            nn.LeakyReLU(0.1, True),
            nn.Conv2d(raw_dim, seg_dim + ver_dim, 1, 1),
        )
        self.up2storaw = nn.UpsamplingBilinear2d(scale_factor=2)

    def forward(self, x):
        x2s, x4s, x8s, xfc = self.resnet18_8s(x)
        fm = self.up8sto4s(self.conv8s(torch.cat([xfc, x8s], 1)))
        fm = self.up4sto2s(self.conv4s(torch.cat([fm, x4s], 1)))
        fm = self.up2storaw(self.conv2s(torch.cat([fm, x2s], 1)))
        out = self.convraw(torch.cat([fm, x], 1))
        return out[:, : self.seg_dim], out[:, self.seg_dim :]


def source_keys(ver_dim, seg_dim):
    """clean-pvnet's state_dict (without num_batches_tracked), written from the source."""
    keys = []

    def bn(p, c):
        keys.extend([[f"{p}.{n}", [c]] for n in ("weight", "bias", "running_mean", "running_var")])

    r = "resnet18_8s"
    keys.append([f"{r}.conv1.weight", [64, 3, 7, 7]])
    bn(f"{r}.bn1", 64)
    cin = 64
    for i, c in enumerate([64, 128, 256, 512]):
        for j in range(2):
            p = f"{r}.layer{i + 1}.{j}"
            keys.append([f"{p}.conv1.weight", [c, cin if j == 0 else c, 3, 3]])
            bn(f"{p}.bn1", c)
            keys.append([f"{p}.conv2.weight", [c, c, 3, 3]])
            bn(f"{p}.bn2", c)
            if j == 0 and i > 0:
                keys.append([f"{p}.downsample.0.weight", [c, cin, 1, 1]])
                bn(f"{p}.downsample.1", c)
        cin = c
    keys.append([f"{r}.fc.0.weight", [256, 512, 3, 3]])
    bn(f"{r}.fc.1", 256)
    for name, cin, c in [("conv8s", 384, 128), ("conv4s", 192, 64), ("conv2s", 128, 32), ("convraw", 35, 32)]:
        keys.append([f"{name}.0.weight", [c, cin, 3, 3]])
        bn(f"{name}.1", c)
    keys.append(["convraw.3.weight", [seg_dim + ver_dim, 32, 1, 1]])
    keys.append(["convraw.3.bias", [seg_dim + ver_dim]])
    return keys


def build_model():
    model = PVNet(2 * K, SEG_DIM).eval()
    sd = model.state_dict()
    keys = [[k, list(v.shape)] for k, v in sd.items() if not k.endswith("num_batches_tracked")]
    assert sorted(keys) == sorted(source_keys(2 * K, SEG_DIM)), "module keys differ from clean-pvnet's"
    model.load_state_dict({k: (torch.from_numpy(seeded_tensor(k, v.shape, SEED)) if v.dtype == torch.float32 else v)
                           for k, v in sd.items()})
    return model, keys


def large_image(seed=SEED + 1):
    """The 480 x 640 input, regenerated on the Rust side (tests/pvnet_golden.rs): seeded_tensor
    ("image", LARGE_SHAPE, seed) x 20, uniform in [-2, 2] (a normalised image's range)."""
    return torch.from_numpy(seeded_tensor("image", LARGE_SHAPE, seed) * np.float32(20.0))


def stats(x):
    """Per-channel sum, sum of |x| and sum of squares over (B, H, W), in f64."""
    x = x.double()
    return x.sum((0, 2, 3)), x.abs().sum((0, 2, 3)), (x * x).sum((0, 2, 3))


def save(t, path, meta):
    """Writes the fixture unless the file already holds the same tensors and metadata (the
    header's metadata order follows a hash map, so rewriting equal content changes bytes)."""
    if os.path.exists(path):
        with safe_open(path, "pt") as f:
            same = f.metadata() == meta and set(f.keys()) == set(t) and all(
                f.get_tensor(k).dtype == v.dtype and torch.equal(f.get_tensor(k), v) for k, v in t.items())
        if same:
            print(path, "unchanged")
            return
    save_file(t, path, metadata=meta)


def main():
    model, keys = build_model()
    fixtures = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures")
    meta = {"seed": str(SEED), "num_keypoints": str(K), "seg_dim": str(SEG_DIM), "keys": json.dumps(keys)}

    g = torch.Generator().manual_seed(5)
    image = torch.randn(*SHAPE, generator=g).half().float()
    with torch.no_grad():
        seg, vertex = model(image)
    print("seg", tuple(seg.shape), seg.abs().max().item(), "vertex", tuple(vertex.shape), vertex.abs().max().item())
    t = {"image": image.half(), "seg": seg.contiguous(), "vertex": vertex.contiguous()}
    path = os.path.join(fixtures, "pvnet.safetensors")
    save(t, path, meta)
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")

    # 480 x 640, batch 1: the image is regenerated from the seed, the outputs kept every
    # STRIDE-th row and column (from 0), plus whole-tensor per-channel statistics.
    image = large_image()
    with torch.no_grad():
        seg, vertex = model(image)
    print("seg", tuple(seg.shape), seg.abs().max().item(), "vertex", tuple(vertex.shape), vertex.abs().max().item())
    t = {}
    for name, x in [("seg", seg), ("vertex", vertex)]:
        t[f"{name}_sub"] = x[:, :, ::STRIDE, ::STRIDE].contiguous()
        for suffix, s in zip(("sum", "abs_sum", "sq_sum"), stats(x)):
            t[f"{name}_{suffix}"] = s.contiguous()
    large = dict(meta, image_shape=json.dumps(list(LARGE_SHAPE)), image_seed=str(SEED + 1), image_scale="20",
                 stride=str(STRIDE))
    path = os.path.join(fixtures, "pvnet_480x640.safetensors")
    save(t, path, large)
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
