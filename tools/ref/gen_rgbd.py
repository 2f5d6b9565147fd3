"""Golden fixture for VoxelPoseNet-SE's RGB-D pipeline (posefuse::rgbd, models::voxelposenet
roots_graph / keypoints_graph): a NumPy implementation of the five steps of issue 5 (root
joint, root depth search, occupancy grid, tiled keypoint Gaussians, decoding with the 2-D
fallback) around the PyTorch network of gen_voxelposenet.py (reduced widths, S = 16, K = 18),
on a synthetic RGB-D frame: spheres rendered at known 3-D joints of four people, their
projections as 2-D keypoints, a depth hole next to one root, one person without a confident
root, one NaN confidence and keypoints outside the image.

Writes tests/fixtures/rgbd.safetensors: inputs `depth` (H, W), `keypoints2d` (P, K, 3),
`intrinsics` (4,); expected `roots` (P, 5), `keypoints3d` (P, K, 3), `confidence3d` (P, K),
`found` (P,), and the found people's network inputs `volume` (F, 1 + K, S, S, S) as f16
(exact for the occupancy; the Gaussians to 5e-4). Metadata: `config`, `seed`, `keys`.

Run: python tools/ref/gen_rgbd.py
"""
import json
import os
import sys

import numpy as np
import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from gen_voxelposenet import SEED, VoxelPoseNetSE, seeded  # noqa: E402

f32 = np.float32
K, S, VOXEL, RADIUS, SIGMA = 18, 16, f32(0.12), 5, f32(3.0)
CHANNELS = (8, 12, 16)
H, W = 120, 160
FX, FY, CX, CY = f32(150.0), f32(150.0), f32(79.5), f32(59.5)
ROOT_JOINTS = (1, 8, 11)

# A COCO-18 skeleton (metres, y down): nose, neck, r-sho, r-elb, r-wri, l-sho, l-elb, l-wri,
# r-hip, r-knee, r-ank, l-hip, l-knee, l-ank, r-eye, l-eye, r-ear, l-ear.
SKELETON = np.array([
    [0, -0.65, 0], [0, -0.5, 0], [-0.18, -0.48, 0], [-0.3, -0.25, 0.05], [-0.35, -0.02, 0.1],
    [0.18, -0.48, 0], [0.3, -0.25, 0.05], [0.35, -0.02, 0.1], [-0.1, 0.0, 0], [-0.12, 0.4, 0.02],
    [-0.12, 0.8, 0.05], [0.1, 0.0, 0], [0.12, 0.4, 0.02], [0.12, 0.8, 0.05], [-0.04, -0.69, -0.05],
    [0.04, -0.69, -0.05], [-0.08, -0.66, 0.02], [0.08, -0.66, 0.02]], dtype=np.float64)
ROOT_POSITIONS = [(-0.9, 0.1, 2.6), (0.0, 0.15, 3.0), (0.9, 0.0, 2.8), (0.5, 0.2, 4.2)]


def render(joints_list, radius=0.07):
    """Depth of the nearest sphere hit per pixel (0 = background), rays through pixel points."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    d = np.stack([(x - CX) / FX, (y - CY) / FY, np.ones_like(x)], -1)
    depth = np.full((H, W), np.inf)
    for joints in joints_list:
        for c in joints:
            # |t d - c|^2 = r^2 with t the depth (d has z = 1).
            a = (d * d).sum(-1)
            b = -2 * (d * c).sum(-1)
            cc = (c * c).sum() - radius ** 2
            disc = b * b - 4 * a * cc
            t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
            depth = np.where((disc > 0) & (t < depth), t, depth)
    depth[np.isinf(depth)] = 0
    return depth.astype(f32)


def back_project(u, v, d):
    return np.array([(f32(u) - CX) / FX * f32(d), (f32(v) - CY) / FY * f32(d), f32(d)], dtype=f32)


def voxel_index(p, root):
    return int(np.floor((f32(p) - f32(root)) / VOXEL + f32(S * 0.5)))


def root_depth(depth, kp):
    out = np.zeros(5, dtype=f32)
    conf = np.nan_to_num(kp[:, 2], nan=0.0)
    root = next((j for j in ROOT_JOINTS if j < K and conf[j] >= 0.5), None)
    if root is None:
        return out
    u, v = kp[root, 0], kp[root, 1]
    cu, cv = int(np.floor(u + f32(0.5))), int(np.floor(v + f32(0.5)))
    best, d_r = RADIUS * RADIUS + 1, 0.0
    for dy in range(-RADIUS, RADIUS + 1):
        for dx in range(-RADIUS, RADIUS + 1):
            x, y, d2 = cu + dx, cv + dy, dx * dx + dy * dy
            if d2 < best and 0 <= x < W and 0 <= y < H and depth[y, x] > 0:
                best, d_r = d2, depth[y, x]
    if best > RADIUS * RADIUS:
        return out
    b = back_project(u, v, d_r)
    return np.array([1, d_r, *b], dtype=f32)


def voxelize(depth, kp, root):
    vol = np.zeros((1 + K, S, S, S), dtype=f32)
    b, d_r = root[2:5], root[1]
    ys, xs = np.nonzero(depth > 0)
    for y, x in zip(ys, xs):
        p = back_project(x, y, depth[y, x])
        i, j, k = (voxel_index(p[a], b[a]) for a in range(3))
        if 0 <= i < S and 0 <= j < S and 0 <= k < S:
            vol[0, k, j, i] = 1
    yy, xx = np.mgrid[0:S, 0:S].astype(f32)
    for n in range(K):
        u, v = (kp[n, 0], kp[n, 1]) if np.isfinite(kp[n]).all() else (f32(0), f32(0))
        p = back_project(u, v, d_r)
        ix, iy = voxel_index(p[0], b[0]), voxel_index(p[1], b[1])
        g = np.exp(-((xx - f32(ix)) ** 2 + (yy - f32(iy)) ** 2) / (f32(2) * SIGMA * SIGMA)).astype(f32)
        vol[1 + n] = g[None]
    return vol


def decode(scores, kp, root):
    b = root[2:5]
    out, conf = np.zeros((K, 3), dtype=f32), np.zeros(K, dtype=f32)
    flat = scores.reshape(K, -1)
    for n in range(K):
        idx = int(np.argmax(flat[n]))
        c3d = flat[n, idx]
        top2 = np.sort(flat[n])[-2:]
        assert top2[1] - top2[0] > 1e-5 * np.abs(flat).max(), f"near-tie at keypoint {n}: pick another seed"
        cell = np.array([idx % S, (idx // S) % S, idx // (S * S)], dtype=f32)
        centre = b + (cell - f32(S * 0.5) + f32(0.5)) * VOXEL
        c2d = kp[n, 2] if np.isfinite(kp[n]).all() else f32(0)
        if c3d >= c2d:
            out[n] = centre
        else:
            u, v = (kp[n, 0], kp[n, 1]) if np.isfinite(kp[n]).all() else (f32(0), f32(0))
            out[n] = back_project(u, v, centre[2])
        conf[n] = c3d
    return out, conf


def main():
    rng = np.random.default_rng(5)
    joints = [SKELETON + np.array(r) for r in ROOT_POSITIONS]
    depth = render(joints)
    kps = []
    for j in joints:
        uv = np.stack([FX * j[:, 0] / j[:, 2] + CX, FY * j[:, 1] / j[:, 2] + CY], -1)
        uv = uv + rng.normal(scale=0.7, size=uv.shape)
        kps.append(np.concatenate([uv, rng.uniform(0.3, 1.0, size=(K, 1))], -1).astype(f32))
    kps = np.stack(kps)
    kps[0, 1, 2] = 0.9  # person 0: the neck is the root ...
    kps[0, 4, 0] = -20.0  # ... and a wrist lies outside the image
    kps[1, 1, 2], kps[1, 8, 2] = 0.3, 0.8  # person 1: neck unsure, right hip is the root ...
    cu, cv = int(np.floor(kps[1, 8, 0] + 0.5)), int(np.floor(kps[1, 8, 1] + 0.5))
    depth[cv - 2:cv + 3, cu - 2:cu + 3] = 0  # ... with a hole under it (the search finds radius ≥ 3)
    kps[2, [1, 8, 11], 2] = [0.2, 0.4, 0.49]  # person 2: no confident root -> not found
    kps[3, 1, 2], kps[3, 8, 2], kps[3, 11, 2] = np.nan, 0.2, 0.7  # person 3: NaN neck, left hip root
    kps[3, 5, 2] = 0.0  # undetected keypoints: the 3-D peak wins where it is ≥ 0
    kps[0, 14:18, 2] = 0.0
    roots = np.stack([root_depth(depth, kp) for kp in kps])
    found = roots[:, 0] == 1
    assert list(found) == [True, True, False, True], found
    model = VoxelPoseNetSE(K, CHANNELS).eval()
    keys = seeded(model)
    vols = np.stack([voxelize(depth, kps[p], roots[p]) for p in range(len(kps)) if found[p]])
    with torch.no_grad():
        scores, _ = model(torch.from_numpy(vols))
    kp3d = np.zeros((len(kps), K, 3), dtype=f32)
    c3d = np.zeros((len(kps), K), dtype=f32)
    for i, p in enumerate(np.nonzero(found)[0]):
        kp3d[p], c3d[p] = decode(scores[i].numpy(), kps[p], roots[p])
    print("roots", roots.tolist())
    print("fallbacks:", int(sum((c3d[p] < np.nan_to_num(kps[p, :, 2])).sum() for p in range(len(kps)) if found[p])))
    config = {"num_keypoints": K, "grid_size": S, "voxel_size": float(VOXEL), "root_search_radius": RADIUS,
              "channels": list(CHANNELS)}
    t = {"depth": torch.from_numpy(depth), "keypoints2d": torch.from_numpy(kps),
         "intrinsics": torch.tensor([FX, FY, CX, CY]), "roots": torch.from_numpy(roots),
         "found": torch.from_numpy(found.astype(f32)), "keypoints3d": torch.from_numpy(kp3d),
         "confidence3d": torch.from_numpy(c3d), "volume": torch.from_numpy(vols).half()}
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "rgbd.safetensors")
    save_file(t, path, metadata={"config": json.dumps(config), "seed": str(SEED), "keys": json.dumps(keys)})
    print(path, f"{os.path.getsize(path) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
