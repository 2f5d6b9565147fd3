"""Golden fixtures for PointNet++: sampling, ball query and grouping kernels, and whole
set-abstraction encoders (single- and multi-scale), in pure PyTorch.

The reference follows posefuse's documented conventions (issue 3), which mix those of the
public implementations: farthest point sampling starts at index 0 with exact distances and no
origin skip (yanx27 starts at a random index, pointnet2_ops skips points near the origin);
ball query is strict d² < r² in index order, padded with the first hit, 0 for an empty ball
(pointnet2_ops; yanx27 is inclusive); grouping is [xyz - centroid, features] for single scale
and [features, xyz - centroid] for multi scale (yanx27). The modules below are our own code
with yanx27/Pointnet_Pointnet2_pytorch's state_dict keys (sa{i}.mlp_convs.{j}, mlp_bns, ...).
Weights come from tools/ref/seeded.py, so the engine regenerates them; only points and the
expected outputs are committed.

Writes tests/fixtures/pointnet2.safetensors: kernel cases `<case>.<tensor>` with JSON metadata
under `<case>`, encoder cases with metadata `<case>` = {"config", "seed", "batch", "n", ...}.

Run: python tools/ref/gen_pointnet2.py
"""
import json
import os
import sys

import torch
import torch.nn as nn
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

torch.manual_seed(3)
tensors = {}
meta = {}


def sqdist(a, b):
    # (B, S, 1, 3) against (B, 1, N, 3); the same association as point_cloud.wgsl.
    d = a.unsqueeze(2) - b.unsqueeze(1)
    return (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]


def farthest_point_sample(xyz, npoint):
    bsz, n, _ = xyz.shape
    out = torch.zeros(bsz, npoint, dtype=torch.int32)
    for b in range(bsz):
        dist = torch.full((n,), float("inf"))
        last = 0
        for j in range(1, npoint):
            d = sqdist(xyz[b:b + 1, last:last + 1], xyz[b:b + 1])[0, 0]
            dist = torch.minimum(dist, d)
            m = dist.max()
            last = int(torch.nonzero(dist == m)[0, 0])  # lowest index among ties
            out[b, j] = last
    return out


def ball_query(xyz, centroids, radius, nsample):
    bsz, n, _ = xyz.shape
    inside = sqdist(centroids, xyz) < radius * radius  # (B, S, N)
    order = torch.arange(n).expand_as(inside)
    idx = torch.where(inside, order, torch.full_like(order, n)).sort(dim=-1).values[..., :nsample]
    if idx.shape[-1] < nsample:
        idx = torch.cat([idx, torch.full(idx.shape[:-1] + (nsample - idx.shape[-1],), n)], -1)
    first = idx[..., :1].expand_as(idx)
    idx = torch.where(idx == n, first, idx)
    idx = torch.where(idx == n, torch.zeros_like(idx), idx)  # no point at all
    return idx.to(torch.int32)


def gather_rows(x, idx):
    # x (B, N, C), idx (B, ...) -> (B, ..., C)
    b = torch.arange(x.shape[0]).view(-1, *([1] * (idx.dim() - 1)))
    return x[b, idx.long()]


def group(xyz, centroids, idx, feats, xyz_first):
    rel = gather_rows(xyz, idx) - centroids.unsqueeze(2)
    if feats is None:
        return rel
    f = gather_rows(feats, idx)
    return torch.cat([rel, f] if xyz_first else [f, rel], -1)


class SharedMlp(nn.Module):
    def __init__(self, in_ch, widths, convs, bns):
        super().__init__()
        for w in widths:
            convs.append(nn.Conv2d(in_ch, w, 1))
            bns.append(nn.BatchNorm2d(w))
            in_ch = w

    @staticmethod
    def run(convs, bns, grouped):
        # grouped (B, S, K, C) -> channels-first (B, C, K, S) as yanx27, conv/bn/relu, max over K.
        x = grouped.permute(0, 3, 2, 1)
        for conv, bn in zip(convs, bns):
            x = torch.relu(bn(conv(x)))
        return x.max(2)[0].permute(0, 2, 1)  # (B, S, C)


class SetAbstraction(nn.Module):
    def __init__(self, npoint, radius, nsample, in_ch, mlp, group_all):
        super().__init__()
        self.npoint, self.radius, self.nsample, self.group_all = npoint, radius, nsample, group_all
        self.mlp_convs, self.mlp_bns = nn.ModuleList(), nn.ModuleList()
        SharedMlp(in_ch + 3, mlp, self.mlp_convs, self.mlp_bns)

    def forward(self, xyz, feats):
        if self.group_all:
            grouped = xyz.unsqueeze(1) if feats is None else torch.cat([xyz, feats], -1).unsqueeze(1)
            new_xyz = torch.zeros(xyz.shape[0], 1, 3)
            return new_xyz, SharedMlp.run(self.mlp_convs, self.mlp_bns, grouped), None
        fps = farthest_point_sample(xyz, self.npoint)
        new_xyz = gather_rows(xyz, fps)
        idx = ball_query(xyz, new_xyz, self.radius, self.nsample)
        grouped = group(xyz, new_xyz, idx, feats, True)
        return new_xyz, SharedMlp.run(self.mlp_convs, self.mlp_bns, grouped), fps


class SetAbstractionMsg(nn.Module):
    def __init__(self, npoint, radii, nsamples, in_ch, mlps):
        super().__init__()
        self.npoint, self.radii, self.nsamples = npoint, radii, nsamples
        self.conv_blocks, self.bn_blocks = nn.ModuleList(), nn.ModuleList()
        for mlp in mlps:
            convs, bns = nn.ModuleList(), nn.ModuleList()
            SharedMlp(in_ch + 3, mlp, convs, bns)
            self.conv_blocks.append(convs)
            self.bn_blocks.append(bns)

    def forward(self, xyz, feats):
        fps = farthest_point_sample(xyz, self.npoint)
        new_xyz = gather_rows(xyz, fps)
        outs = []
        for s, (r, k) in enumerate(zip(self.radii, self.nsamples)):
            idx = ball_query(xyz, new_xyz, r, k)
            grouped = group(xyz, new_xyz, idx, feats, False)
            outs.append(SharedMlp.run(self.conv_blocks[s], self.bn_blocks[s], grouped))
        return new_xyz, torch.cat(outs, -1), fps


class Encoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        c = cfg.get("in_channels", 0)
        for i, lv in enumerate(cfg["sa"]):
            if lv.get("group_all"):
                m = SetAbstraction(None, None, None, c, lv["mlp"], True)
                c = lv["mlp"][-1]
            elif "radii" in lv:
                m = SetAbstractionMsg(lv["npoint"], lv["radii"], lv["nsamples"], c, lv["mlps"])
                c = sum(m_[-1] for m_ in lv["mlps"])
            else:
                m = SetAbstraction(lv["npoint"], lv["radius"], lv["nsample"], c, lv["mlp"], False)
                c = lv["mlp"][-1]
            self.add_module(f"sa{i + 1}", m)

    def forward(self, xyz, feats):
        outs = []
        for m in self.children():
            xyz, feats, idx = m(xyz, feats)
            outs.append((xyz, feats, idx))
        return outs


def human_cloud(b, n, seed):
    # Roughly a person: 1.8 m tall, centred at the root, as LIF-Net feeds the encoder.
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, n, 3, generator=g) * torch.tensor([0.25, 0.5, 0.15])


def encoder_case(name, cfg, batch, n, seed):
    model = Encoder(cfg).eval()
    sd = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    model.load_state_dict({k: torch.from_numpy(seeded_tensor(k, v.shape, seed)) for k, v in sd.items()}, strict=False)
    xyz = human_cloud(batch, n, seed)
    feats = None
    if cfg.get("in_channels", 0):
        feats = torch.rand(batch, n, cfg["in_channels"])
        tensors[f"{name}.features"] = feats
    tensors[f"{name}.points"] = xyz
    with torch.no_grad():
        outs = model(xyz, feats)
    for i, (x, f, idx) in enumerate(outs):
        tensors[f"{name}.sa{i + 1}_xyz"] = x.contiguous()
        tensors[f"{name}.sa{i + 1}_features"] = f.contiguous()
        if idx is not None:
            tensors[f"{name}.sa{i + 1}_indices"] = idx.contiguous()
    tensors[f"{name}.global_feature"] = outs[-1][1].max(1)[0].contiguous()
    meta[name] = json.dumps({"kind": "encoder", "config": cfg, "seed": seed,
                             "keys": [[k, list(v.shape)] for k, v in sd.items()]})
    print(f"{name}: global {tuple(tensors[f'{name}.global_feature'].shape)}, {len(sd)} keys")


def kernel_case(name, op, params, **ts):
    for k, v in ts.items():
        tensors[f"{name}.{k}"] = v.contiguous().clone()
    meta[name] = json.dumps({"kind": op, **params})


def main():
    # Farthest point sampling.
    x = human_cloud(3, 1000, 1)
    kernel_case("fps_random", "fps", {"npoint": 100}, points=x, out=farthest_point_sample(x, 100))
    x = human_cloud(2, 5000, 2)  # beyond the workgroup-resident capacity: scratch path
    kernel_case("fps_large", "fps", {"npoint": 64}, points=x, out=farthest_point_sample(x, 64))
    x = human_cloud(1, 40, 3).repeat(1, 3, 1)  # every point three times
    kernel_case("fps_duplicates", "fps", {"npoint": 50}, points=x, out=farthest_point_sample(x, 50))
    x = torch.full((2, 10, 3), 0.5)
    kernel_case("fps_identical", "fps", {"npoint": 4}, points=x, out=farthest_point_sample(x, 4))
    x = human_cloud(1, 5, 4)
    kernel_case("fps_fewer_points", "fps", {"npoint": 8}, points=x, out=farthest_point_sample(x, 8))

    # Ball query.
    x = human_cloud(2, 512, 5)
    c = gather_rows(x, farthest_point_sample(x, 64))
    kernel_case("ball_random", "ball_query", {"radius": 0.2, "nsample": 32}, points=x, centroids=c,
                out=ball_query(x, c, 0.2, 32))
    kernel_case("ball_full", "ball_query", {"radius": 0.6, "nsample": 16}, points=x, centroids=c,
                out=ball_query(x, c, 0.6, 16))
    x = human_cloud(1, 64, 6)
    x[0, 7] = torch.tensor([5.0, 5.0, 5.0])  # an outlier: its ball holds only itself
    c = torch.stack([x[0, 7], x[0, 0], torch.tensor([-9.0, 0.0, 0.0])]).unsqueeze(0)  # last: no point
    kernel_case("ball_edges", "ball_query", {"radius": 0.3, "nsample": 8}, points=x, centroids=c,
                out=ball_query(x, c, 0.3, 8))

    # Grouping (both concatenation orders).
    x = human_cloud(2, 300, 7)
    f = torch.randn(2, 300, 5)
    c = gather_rows(x, farthest_point_sample(x, 32))
    idx = ball_query(x, c, 0.3, 16)
    kernel_case("group_ssg", "group", {"xyz_first": True}, points=x, centroids=c, index=idx, features=f,
                out=group(x, c, idx, f, True))
    kernel_case("group_msg", "group", {"xyz_first": False}, points=x, centroids=c, index=idx, features=f,
                out=group(x, c, idx, f, False))
    kernel_case("group_xyz_only", "group", {"xyz_first": True}, points=x, centroids=c, index=idx,
                out=group(x, c, idx, None, True))

    # Encoders.
    lifnet = {"sa": [{"npoint": 512, "radius": 0.2, "nsample": 32, "mlp": [64, 64, 128]},
                     {"npoint": 128, "radius": 0.4, "nsample": 64, "mlp": [128, 128, 256]},
                     {"group_all": True, "mlp": [256, 512, 1024]}], "in_channels": 0}
    encoder_case("ssg_lifnet", lifnet, 2, 512, 11)
    msg = {"sa": [{"npoint": 64, "radii": [0.1, 0.2, 0.4], "nsamples": [8, 16, 32],
                   "mlps": [[16, 16, 32], [32, 32, 64], [32, 48, 64]]},
                  {"npoint": 16, "radii": [0.2, 0.4, 0.8], "nsamples": [8, 16, 32],
                   "mlps": [[32, 32, 64], [64, 64, 128], [64, 64, 128]]},
                  {"group_all": True, "mlp": [128, 256]}], "in_channels": 1}
    encoder_case("msg_reduced", msg, 2, 256, 12)

    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "pointnet2.safetensors")
    save_file(tensors, path, metadata=meta)
    print(f"{path}: {len(meta)} cases, {os.path.getsize(path) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
