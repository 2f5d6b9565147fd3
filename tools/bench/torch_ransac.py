"""RANSAC voting on the CPU with PyTorch, vectorised, for benches/geometry.rs: the same
algorithm (hypotheses from hashed pixel pairs, strict cosine inliers, the winner refined by
least squares) on the same synthetic 480 x 640 field (9 keypoints, 512 hypotheses, a disk of
radius 80). Prints `ransac_voting/480x640_k9_h512: median X ms`.

Run: python tools/bench/torch_ransac.py   (torch, numpy)
"""
import time

import numpy as np
import torch

torch.set_num_threads(2)
M = 0xFFFFFFFF


def pcg_hash(v):
    s = (v * 747796405 + 2891336453) & M
    w = (((s >> ((s >> 28) + 4)) ^ s) * 277803737) & M
    return ((w >> 22) ^ w) & M


H, W, K, NH, SEED = 480, 640, 9, 512, 0
yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
mask = ((xx - 320) ** 2 + (yy - 240) ** 2 <= 80 ** 2)
vertex = np.zeros((2 * K, H, W), np.float32)
for k in range(K):
    a = k * 0.7
    tx, ty = 320 + 60 * np.cos(a), 240 + 60 * np.sin(a)
    vx, vy = tx - xx, ty - yy
    out = (xx.astype(int) * 31 + yy.astype(int) * 17 + k) % 7 == 0
    vx[out], vy[out] = np.sin(xx[out] * 0.37), np.cos(yy[out] * 0.53)
    vertex[2 * k], vertex[2 * k + 1] = vx, vy
draws = np.array([[[pcg_hash(SEED ^ pcg_hash(k ^ pcg_hash(2 * h + j))) for j in range(2)] for h in range(NH)]
                  for k in range(K)], np.int64)
mask_t, vertex_t, draws_t = torch.from_numpy(mask), torch.from_numpy(vertex), torch.from_numpy(draws)


def vote():
    fg = torch.nonzero(mask_t.reshape(-1)).squeeze(1)
    n = fg.numel()
    p = torch.stack([(fg % W).float(), (fg // W).float()], 1)  # (n, 2)
    d = vertex_t.reshape(2 * K, -1)[:, fg].reshape(K, 2, n).permute(0, 2, 1)  # (K, n, 2)
    idx = draws_t % n  # (K, NH, 2)
    q = p[idx]  # (K, NH, 2, 2)
    dd = torch.gather(d, 1, idx.reshape(K, -1, 1).expand(-1, -1, 2)).reshape(K, NH, 2, 2)
    nrm = torch.stack([dd[..., 1], -dd[..., 0]], -1)
    det = nrm[:, :, 0, 0] * nrm[:, :, 1, 1] - nrm[:, :, 0, 1] * nrm[:, :, 1, 0]
    c = (nrm * q).sum(-1)
    hx = (c[:, :, 0] * nrm[:, :, 1, 1] - nrm[:, :, 0, 1] * c[:, :, 1]) / det
    hy = (nrm[:, :, 0, 0] * c[:, :, 1] - c[:, :, 0] * nrm[:, :, 1, 0]) / det
    hyp = torch.stack([hx, hy], -1)  # (K, NH, 2)
    valid = det.abs() >= 1e-6
    diff = hyp[:, :, None, :] - p[None, None]  # (K, NH, n, 2)
    nd = diff.norm(dim=-1)
    nv = d.norm(dim=-1)[:, None, :]
    cos = (diff * d[:, None]).sum(-1) / (nd * nv)
    inl = (cos > 0.99) & (nd >= 1e-6) & (nv >= 1e-6)
    counts = torch.where(valid, inl.sum(-1), torch.full_like(valid, -1, dtype=torch.long))
    win = counts.argmax(1)
    out = []
    for k in range(K):
        m = inl[k, win[k]]
        nn = torch.stack([d[k, m, 1], -d[k, m, 0]], 1).double()
        A = nn.T @ nn
        b = (nn * (nn * p[m].double()).sum(1, keepdim=True)).sum(0)
        out.append(torch.linalg.solve(A, b))
    return torch.stack(out)


vote()
times = []
for _ in range(5):
    t = time.perf_counter()
    kp = vote()
    times.append(time.perf_counter() - t)
print(f"ransac_voting/480x640_k9_h512: median {1e3 * float(np.median(times)):.1f} ms ({int(mask.sum())} foreground pixels)")
