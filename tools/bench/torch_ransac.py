"""RANSAC voting on the CPU with PyTorch, vectorised, for benches/geometry.rs: the same
algorithm (hypotheses from hashed pixel pairs, strict cosine inliers, the winner refined by
least squares) on the same synthetic 480 x 640 field (9 keypoints, 512 hypotheses, a disk of
radius 80). Prints `ransac_voting/480x640_k9_h512: median X ms`.

Importable (tools/bench/torch_pvnet.py): `synthetic_field()`, `draws(K, NH, seed)` and
`vote(mask, vertex, draws, k_chunk)`; running it as a script is the benchmark.

Run: python tools/bench/torch_ransac.py   (torch, numpy)
"""
import time

import numpy as np
import torch

M = 0xFFFFFFFF


def pcg_hash(v):
    s = (v * 747796405 + 2891336453) & M
    w = (((s >> ((s >> 28) + 4)) ^ s) * 277803737) & M
    return ((w >> 22) ^ w) & M


H, W, K, NH, SEED = 480, 640, 9, 512, 0


def synthetic_field(h=H, w=W, k=K):
    """benches/geometry.rs's field: a disk of radius 80 at the centre, keypoint kk on a circle of
    radius 60, vectors pointing at it, every 7th pixel an outlier. (mask (H, W) bool, vertex
    (2K, H, W) f32, keypoints (K, 2))."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    mask = ((xx - 320) ** 2 + (yy - 240) ** 2 <= 80 ** 2)
    vertex = np.zeros((2 * k, h, w), np.float32)
    kps = []
    for kk in range(k):
        a = kk * 0.7
        tx, ty = 320 + 60 * np.cos(a), 240 + 60 * np.sin(a)
        kps.append((tx, ty))
        vx, vy = tx - xx, ty - yy
        out = (xx.astype(int) * 31 + yy.astype(int) * 17 + kk) % 7 == 0
        vx[out], vy[out] = np.sin(xx[out] * 0.37), np.cos(yy[out] * 0.53)
        vertex[2 * kk], vertex[2 * kk + 1] = vx, vy
    return mask, vertex, np.array(kps)


def draws(k=K, nh=NH, seed=SEED):
    """The hashed pixel-pair indices (before `% n`), (K, NH, 2) int64."""
    return torch.from_numpy(np.array(
        [[[pcg_hash(seed ^ pcg_hash(kk ^ pcg_hash(2 * h + j))) for j in range(2)] for h in range(nh)]
         for kk in range(k)], np.int64))


def vote(mask_t, vertex_t, draws_t, k_chunk=None):
    """Keypoints (K, 2) f64 from `mask_t (H, W)` bool, `vertex_t (2K, H, W)` and `draws_t (K, NH,
    2)`; keypoints are voted `k_chunk` at a time (all at once by default; fewer bounds the
    (k, NH, n, 2) temporaries for large foregrounds)."""
    k_all, nh = draws_t.shape[0], draws_t.shape[1]
    w = mask_t.shape[1]
    fg = torch.nonzero(mask_t.reshape(-1)).squeeze(1)
    n = fg.numel()
    p = torch.stack([(fg % w).float(), (fg // w).float()], 1)  # (n, 2)
    d_all = vertex_t.reshape(2 * k_all, -1)[:, fg].reshape(k_all, 2, n).permute(0, 2, 1)  # (K, n, 2)
    out = []
    step = k_chunk or k_all
    for k0 in range(0, k_all, step):
        d = d_all[k0:k0 + step]
        kc = d.shape[0]
        idx = draws_t[k0:k0 + step] % n  # (kc, NH, 2)
        q = p[idx]  # (kc, NH, 2, 2)
        dd = torch.gather(d, 1, idx.reshape(kc, -1, 1).expand(-1, -1, 2)).reshape(kc, nh, 2, 2)
        nrm = torch.stack([dd[..., 1], -dd[..., 0]], -1)
        det = nrm[:, :, 0, 0] * nrm[:, :, 1, 1] - nrm[:, :, 0, 1] * nrm[:, :, 1, 0]
        c = (nrm * q).sum(-1)
        hx = (c[:, :, 0] * nrm[:, :, 1, 1] - nrm[:, :, 0, 1] * c[:, :, 1]) / det
        hy = (nrm[:, :, 0, 0] * c[:, :, 1] - c[:, :, 0] * nrm[:, :, 1, 0]) / det
        hyp = torch.stack([hx, hy], -1)  # (kc, NH, 2)
        valid = det.abs() >= 1e-6
        diff = hyp[:, :, None, :] - p[None, None]  # (kc, NH, n, 2)
        nd = diff.norm(dim=-1)
        nv = d.norm(dim=-1)[:, None, :]
        cos = (diff * d[:, None]).sum(-1) / (nd * nv)
        inl = (cos > 0.99) & (nd >= 1e-6) & (nv >= 1e-6)
        counts = torch.where(valid, inl.sum(-1), torch.full_like(valid, -1, dtype=torch.long))
        win = counts.argmax(1)
        for k in range(kc):
            m = inl[k, win[k]]
            nn = torch.stack([d[k, m, 1], -d[k, m, 0]], 1).double()
            A = nn.T @ nn
            b = (nn * (nn * p[m].double()).sum(1, keepdim=True)).sum(0)
            out.append(torch.linalg.solve(A, b))
    return torch.stack(out)


def main():
    torch.set_num_threads(2)
    mask, vertex, _ = synthetic_field()
    mask_t, vertex_t, draws_t = torch.from_numpy(mask), torch.from_numpy(vertex), draws()
    vote(mask_t, vertex_t, draws_t)
    times = []
    for _ in range(5):
        t = time.perf_counter()
        vote(mask_t, vertex_t, draws_t)
        times.append(time.perf_counter() - t)
    print(f"ransac_voting/480x640_k9_h512: median {1e3 * float(np.median(times)):.1f} ms "
          f"({int(mask.sum())} foreground pixels)")


if __name__ == "__main__":
    main()
