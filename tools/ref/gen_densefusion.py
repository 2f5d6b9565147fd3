"""Golden fixture for models::densefusion: DenseFusion's `PoseNet(num_points, num_obj)` and
`PoseRefineNet(num_points, num_obj)` (j96w/DenseFusion lib/network.py, lib/pspnet.py,
lib/extractors.py), rewritten here from those definitions, and the refinement loop of
tools/eval_linemod.py (with lib/transformations.py's `quaternion_matrix` and
`quaternion_from_matrix(M, isprecise=True)`), ported to run row by row on the host.

The module trees below reproduce the originals' state_dict exactly: `cnn.model.module.*` (the
image branch sits in `nn.DataParallel`), the PSP `classifier.*` (in the checkpoint, unused by
the forward pass), `feat.*`, `conv{1..4}_{r,t,c}.*`; the refiner's keys go under `refiner.`
(its names clash with the estimator's). The no-BatchNorm ResNet-18 of extractors.py: layer3 and
layer4 take dilation 2 and 4 in block 1 only (block 0 gets none, its 1x1 downsample stride 1).
`nn.LogSoftmax()` without `dim` is dim 1 on a 4-D tensor; `F.upsample(mode='bilinear')` is
`interpolate(align_corners=False)`. Dropout is inactive (eval).

Weights: seeded (tools/ref/seeded.py; the engine regenerates them from the key list). Inputs:
a normalised-image-like crop (f16; the reference runs on the rounded values), points around
(0, 0, 0.7) m with a 5 cm spread, random `choose` and per-row `object`.

Writes tests/fixtures/densefusion.safetensors with two cases, prefixes `small.` (B = 2, crop
40 x 48, N = 50, O = 3, refiner 2 iterations) and `linemod.` (the released LINEMOD config,
B = 1, crop 80 x 80, N = 500, O = 13, refiner 4 iterations): inputs `image_crop`, `points`,
`choose` (i32), `object` (i32); outputs `quaternions` (B, N, 4, the network's raw pred_r),
`translations` (B, N, 3, the raw pred_t offsets), `confidences` (B, N), `embedding` (B, N, 32,
the gathered log-softmax features the refiner takes), the selected `rotation` (B, 4, w x y z,
normalised), `translation` (B, 3, point + offset), `confidence` (B,), `index` (i32, the
argmax), and after refinement `refined_rotation` (B, 4), `refined_translation` (B, 3) and the
first iteration's raw refiner output `refiner_rotation` (B, 4), `refiner_translation` (B, 3).
Metadata: `seed`, per case `{case}.num_points`, `{case}.num_obj`, `{case}.iterations`, and
`keys` (the state_dict keys and shapes of estimator + `refiner.`, identical for both cases but
for the object count, so stored per case as `{case}.keys`).

Run: python tools/ref/gen_densefusion.py
"""
import json
import math
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 41
torch.set_num_threads(2)
CASES = {
    "small": dict(batch=2, crop=(40, 48), num_points=50, num_obj=3, iterations=2),
    "linemod": dict(batch=1, crop=(80, 80), num_points=500, num_obj=13, iterations=4),
}


def conv3x3(cin, cout, stride=1, dilation=1):
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False)


class BasicBlock(nn.Module):
    def __init__(self, cin, c, stride=1, downsample=None, dilation=1):
        super().__init__()
        self.conv1 = conv3x3(cin, c, stride, dilation)
        self.conv2 = conv3x3(c, c, 1, dilation)
        self.downsample = downsample

    def forward(self, x):
        out = self.conv2(F.relu(self.conv1(x)))
        res = x if self.downsample is None else self.downsample(x)
        return F.relu(out + res)


class ResNet18(nn.Module):
    """extractors.py's ResNet with BasicBlock, layers (2, 2, 2, 2), no batch norm."""

    def __init__(self):
        super().__init__()
        self.inplanes = 64
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = self._make_layer(64, 2)
        self.layer2 = self._make_layer(128, 2, stride=2)
        self.layer3 = self._make_layer(256, 2, stride=1, dilation=2)
        self.layer4 = self._make_layer(512, 2, stride=1, dilation=4)

    def _make_layer(self, c, blocks, stride=1, dilation=1):
        down = None
        if stride != 1 or self.inplanes != c:
            down = nn.Sequential(nn.Conv2d(self.inplanes, c, 1, stride=stride, bias=False))
        # Block 0 gets no dilation (as extractors.py), only the later blocks.
        layers = [BasicBlock(self.inplanes, c, stride, down)]
        self.inplanes = c
        for _ in range(1, blocks):
            layers.append(BasicBlock(c, c, dilation=dilation))
        return nn.Sequential(*layers)

    def forward(self, x):
        x = self.maxpool(F.relu(self.conv1(x)))
        x = self.layer2(self.layer1(x))
        x3 = self.layer3(x)
        return self.layer4(x3), x3


class PSPModule(nn.Module):
    def __init__(self, features, out_features=1024, sizes=(1, 2, 3, 6)):
        super().__init__()
        self.stages = nn.ModuleList(
            [nn.Sequential(nn.AdaptiveAvgPool2d((s, s)), nn.Conv2d(features, features, 1, bias=False)) for s in sizes])
        self.bottleneck = nn.Conv2d(features * (len(sizes) + 1), out_features, 1)

    def forward(self, feats):
        h, w = feats.shape[2:]
        priors = [F.interpolate(st(feats), size=(h, w), mode="bilinear", align_corners=False) for st in self.stages]
        return F.relu(self.bottleneck(torch.cat(priors + [feats], 1)))


class PSPUpsample(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Sequential(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
                                  nn.Conv2d(cin, cout, 3, padding=1), nn.PReLU())

    def forward(self, x):
        return self.conv(x)


class PSPNet(nn.Module):
    """pspnet.py's PSPNet(sizes=(1, 2, 3, 6), psp_size=512, deep_features_size=256, 'resnet18'),
    up widths and the final width as parameters (DenseFusion 256, 64, 64 -> 32; DTTDNet 512,
    256, 256 -> 256)."""

    def __init__(self, ups=(256, 64, 64), out_dim=32, n_classes=21):
        super().__init__()
        self.feats = ResNet18()
        self.psp = PSPModule(512, 1024)
        self.up_1 = PSPUpsample(1024, ups[0])
        self.up_2 = PSPUpsample(ups[0], ups[1])
        self.up_3 = PSPUpsample(ups[1], ups[2])
        self.final = nn.Sequential(nn.Conv2d(ups[2], out_dim, 1), nn.LogSoftmax(dim=1))
        self.classifier = nn.Sequential(nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, n_classes))

    def forward(self, x):
        f, _ = self.feats(x)
        return self.final(self.up_3(self.up_2(self.up_1(self.psp(f)))))


class ModifiedResnet(nn.Module):
    def __init__(self):
        super().__init__()
        self.model = nn.DataParallel(PSPNet())

    def forward(self, x):
        return self.model(x)


class PoseNetFeat(nn.Module):
    def __init__(self, num_points):
        super().__init__()
        self.conv1 = nn.Conv1d(3, 64, 1)
        self.conv2 = nn.Conv1d(64, 128, 1)
        self.e_conv1 = nn.Conv1d(32, 64, 1)
        self.e_conv2 = nn.Conv1d(64, 128, 1)
        self.conv5 = nn.Conv1d(256, 512, 1)
        self.conv6 = nn.Conv1d(512, 1024, 1)
        self.num_points = num_points

    def forward(self, x, emb):
        x = F.relu(self.conv1(x))
        emb = F.relu(self.e_conv1(emb))
        pf1 = torch.cat((x, emb), 1)
        x = F.relu(self.conv2(x))
        emb = F.relu(self.e_conv2(emb))
        pf2 = torch.cat((x, emb), 1)
        x = F.relu(self.conv6(F.relu(self.conv5(pf2))))
        ap = F.avg_pool1d(x, self.num_points).view(-1, 1024, 1).repeat(1, 1, self.num_points)
        return torch.cat([pf1, pf2, ap], 1)


class PoseNet(nn.Module):
    def __init__(self, num_points, num_obj):
        super().__init__()
        self.num_points, self.num_obj = num_points, num_obj
        self.cnn = ModifiedResnet()
        self.feat = PoseNetFeat(num_points)
        # Declared in the original's order (conv1_r, conv1_t, conv1_c, conv2_r, ...).
        for i, (cin, cout) in enumerate([(1408, 640), (640, 256), (256, 128)], 1):
            for k in "rtc":
                setattr(self, f"conv{i}_{k}", nn.Conv1d(cin, cout, 1))
        for k, o in (("r", 4), ("t", 3), ("c", 1)):
            setattr(self, f"conv4_{k}", nn.Conv1d(128, num_obj * o, 1))

    def forward(self, img, x, choose, obj):
        out = self.cnn(img)
        bs, di = out.shape[:2]
        emb = torch.gather(out.view(bs, di, -1), 2, choose.long().view(bs, 1, -1).repeat(1, di, 1))
        ap = self.feat(x.transpose(2, 1), emb)
        heads = []
        for k, o in (("r", 4), ("t", 3), ("c", 1)):
            h = ap
            for i in (1, 2, 3):
                h = F.relu(getattr(self, f"conv{i}_{k}")(h))
            h = getattr(self, f"conv4_{k}")(h)
            if k == "c":
                h = torch.sigmoid(h)
            h = h.view(bs, self.num_obj, o, self.num_points)
            # The original selects batch row 0's object for every row; each row's own here
            # (identical at B = 1, the original's only batch size).
            heads.append(torch.stack([h[b, obj[b].long()] for b in range(bs)]).transpose(2, 1))
        return heads[0], heads[1], heads[2], emb


class PoseRefineNetFeat(nn.Module):
    def __init__(self, num_points):
        super().__init__()
        self.conv1 = nn.Conv1d(3, 64, 1)
        self.conv2 = nn.Conv1d(64, 128, 1)
        self.e_conv1 = nn.Conv1d(32, 64, 1)
        self.e_conv2 = nn.Conv1d(64, 128, 1)
        self.conv5 = nn.Conv1d(384, 512, 1)
        self.conv6 = nn.Conv1d(512, 1024, 1)
        self.num_points = num_points

    def forward(self, x, emb):
        x = F.relu(self.conv1(x))
        emb = F.relu(self.e_conv1(emb))
        pf1 = torch.cat([x, emb], 1)
        x = F.relu(self.conv2(x))
        emb = F.relu(self.e_conv2(emb))
        pf2 = torch.cat([x, emb], 1)
        x = F.relu(self.conv6(F.relu(self.conv5(torch.cat([pf1, pf2], 1)))))
        return F.avg_pool1d(x, self.num_points).view(-1, 1024)


class PoseRefineNet(nn.Module):
    def __init__(self, num_points, num_obj):
        super().__init__()
        self.num_obj = num_obj
        self.feat = PoseRefineNetFeat(num_points)
        self.conv1_r = nn.Linear(1024, 512)
        self.conv1_t = nn.Linear(1024, 512)
        self.conv2_r = nn.Linear(512, 128)
        self.conv2_t = nn.Linear(512, 128)
        self.conv3_r = nn.Linear(128, num_obj * 4)
        self.conv3_t = nn.Linear(128, num_obj * 3)

    def forward(self, x, emb, obj):
        bs = x.shape[0]
        ap = self.feat(x.transpose(2, 1), emb)
        rx = self.conv3_r(F.relu(self.conv2_r(F.relu(self.conv1_r(ap))))).view(bs, self.num_obj, 4)
        tx = self.conv3_t(F.relu(self.conv2_t(F.relu(self.conv1_t(ap))))).view(bs, self.num_obj, 3)
        b = torch.arange(bs)
        return rx[b, obj.long()], tx[b, obj.long()]


def quaternion_matrix(q):
    """lib/transformations.py: (w, x, y, z) -> 4 x 4 homogeneous rotation (f64)."""
    q = np.array(q, dtype=np.float64)
    n = np.dot(q, q)
    if n < np.finfo(float).eps * 4.0:
        return np.identity(4)
    q = np.outer(q * math.sqrt(2.0 / n), q * math.sqrt(2.0 / n))
    return np.array([
        [1.0 - q[2, 2] - q[3, 3], q[1, 2] - q[3, 0], q[1, 3] + q[2, 0], 0.0],
        [q[1, 2] + q[3, 0], 1.0 - q[1, 1] - q[3, 3], q[2, 3] - q[1, 0], 0.0],
        [q[1, 3] - q[2, 0], q[2, 3] + q[1, 0], 1.0 - q[1, 1] - q[2, 2], 0.0],
        [0.0, 0.0, 0.0, 1.0]])


def quaternion_from_matrix(m):
    """lib/transformations.py's `quaternion_from_matrix(M, isprecise=True)`."""
    M = np.array(m, dtype=np.float64)[:4, :4]
    q = np.empty(4)
    t = np.trace(M)
    if t > M[3, 3]:
        q[0] = t
        q[3] = M[1, 0] - M[0, 1]
        q[2] = M[0, 2] - M[2, 0]
        q[1] = M[2, 1] - M[1, 2]
    else:
        i, j, k = 0, 1, 2
        if M[1, 1] > M[0, 0]:
            i, j, k = 1, 2, 0
        if M[2, 2] > M[i, i]:
            i, j, k = 2, 0, 1
        t = M[i, i] - (M[j, j] + M[k, k]) + M[3, 3]
        q[i] = t
        q[j] = M[i, j] + M[j, i]
        q[k] = M[k, i] + M[i, k]
        q[3] = M[k, j] - M[j, k]
        q = q[[3, 0, 1, 2]]
    return q * (0.5 / math.sqrt(t * M[3, 3]))


def refine(refiner, points, emb, obj, my_r, my_t, iterations):
    """tools/eval_linemod.py's loop for one row (batch 1): move the cloud into the current
    pose's frame, predict a correction, compose. Also returns the first iteration's raw output."""
    n = points.shape[1]
    first = None
    for _ in range(iterations):
        T = torch.from_numpy(my_t.astype(np.float32)).view(1, 3).repeat(n, 1).view(1, n, 3)
        my_mat = quaternion_matrix(my_r)
        R = torch.from_numpy(my_mat[:3, :3].astype(np.float32)).view(1, 3, 3)
        my_mat[0:3, 3] = my_t
        new_points = torch.bmm(points - T, R)
        pred_r, pred_t = refiner(new_points, emb, obj)
        if first is None:
            first = (pred_r.view(-1).clone(), pred_t.view(-1).clone())
        pred_r = pred_r.view(1, 1, -1)
        pred_r = pred_r / torch.norm(pred_r, dim=2).view(1, 1, 1)
        mat2 = quaternion_matrix(pred_r.view(-1).numpy())
        mat2[0:3, 3] = pred_t.view(-1).numpy()
        final = np.dot(my_mat, mat2)
        my_t = final[0:3, 3].copy()
        final[0:3, 3] = 0
        my_r = quaternion_from_matrix(final)
    return my_r, my_t, first


def seeded_state(model, seed, prefix=""):
    sd = model.state_dict()
    model.load_state_dict({k: torch.from_numpy(seeded_tensor(prefix + k, v.shape, seed)) for k, v in sd.items()})
    return [[prefix + k, list(v.shape)] for k, v in sd.items()]


def save(t, path, meta):
    """Writes the fixture unless the file already holds the same tensors and metadata."""
    if os.path.exists(path):
        with safe_open(path, "pt") as f:
            same = f.metadata() == meta and set(f.keys()) == set(t) and all(
                f.get_tensor(k).dtype == v.dtype and torch.equal(f.get_tensor(k), v) for k, v in t.items())
        if same:
            print(path, "unchanged")
            return
    save_file(t, path, metadata=meta)


def run_case(name, batch, crop, num_points, num_obj, iterations, tensors, meta):
    est = PoseNet(num_points, num_obj).eval()
    ref = PoseRefineNet(num_points, num_obj).eval()
    keys = seeded_state(est, SEED) + seeded_state(ref, SEED, "refiner.")
    g = torch.Generator().manual_seed(num_points)
    h, w = crop
    img = torch.randn(batch, 3, h, w, generator=g).half().float()
    points = (torch.randn(batch, num_points, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.7]))
    choose = torch.randint(0, h * w, (batch, num_points), generator=g, dtype=torch.int32)
    obj = torch.randint(0, num_obj, (batch,), generator=g, dtype=torch.int32)
    with torch.no_grad():
        pred_r, pred_t, pred_c, emb = est(img, points, choose, obj)
        pred_c = pred_c.view(batch, num_points)
        which = pred_c.argmax(1)
        b = torch.arange(batch)
        rot = pred_r[b, which] / torch.norm(pred_r[b, which], dim=1, keepdim=True)
        trans = points[b, which] + pred_t[b, which]
        refined_r, refined_t, first_r, first_t = [], [], [], []
        for i in range(batch):
            r, t, first = refine(ref, points[i:i + 1], emb[i:i + 1], obj[i:i + 1], rot[i].numpy(),
                                 trans[i].numpy(), iterations)
            refined_r.append(r)
            refined_t.append(t)
            first_r.append(first[0])
            first_t.append(first[1])
    out = {
        "image_crop": img.half(), "points": points, "choose": choose, "object": obj,
        "quaternions": pred_r, "translations": pred_t, "confidences": pred_c,
        "embedding": emb.transpose(2, 1), "rotation": rot, "translation": trans,
        "confidence": pred_c[b, which], "index": which.to(torch.int32),
        "refined_rotation": torch.from_numpy(np.stack(refined_r)).float(),
        "refined_translation": torch.from_numpy(np.stack(refined_t)).float(),
        "refiner_rotation": torch.stack(first_r), "refiner_translation": torch.stack(first_t),
    }
    for k, v in out.items():
        tensors[f"{name}.{k}"] = v.contiguous()
    meta[f"{name}.num_points"] = str(num_points)
    meta[f"{name}.num_obj"] = str(num_obj)
    meta[f"{name}.iterations"] = str(iterations)
    meta[f"{name}.keys"] = json.dumps(keys)
    print(name, "confidence", pred_c.min().item(), pred_c.max().item(), "argmax", which.tolist(),
          "refined", refined_r[0], refined_t[0])


def main():
    tensors, meta = {}, {"seed": str(SEED)}
    for name, c in CASES.items():
        run_case(name, tensors=tensors, meta=meta, **c)
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "densefusion.safetensors")
    save(tensors, path, meta)
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
