"""Golden fixture for Graph::ransac_voting: a NumPy implementation of the same deterministic
RANSAC voting (clean-pvnet's ransac_voting_layer_v3 semantics with the issue's pcg_hash
draws), on synthetic vector fields with noise and outliers.

Hypotheses and inlier tests are computed in float32 in the kernel's operation order (so
counts agree except where a cosine lies within rounding of the threshold); the refinement
is float64 about the winning hypothesis.

Writes tests/fixtures/ransac.safetensors: `mask` (B, H, W), `vertex` (B, 2K, H, W),
`truth` (B, K, 2), `hypotheses` (B, K, NH, 3), `votes` (B, K, NH) int32, `keypoints`
(B, K, 4) (x, y, inliers, status); metadata: the options.

Run: python tools/ref/gen_ransac.py   (numpy, safetensors)
"""
import json
import os

import numpy as np
from safetensors.numpy import save_file

M = 0xFFFFFFFF


def pcg_hash(v):
    s = (v * 747796405 + 2891336453) & M
    w = (((s >> ((s >> 28) + 4)) ^ s) * 277803737) & M
    return ((w >> 22) ^ w) & M


assert pcg_hash(0) == 129708002

B, H, W, K, NH, SEED, THR = 3, 36, 48, 3, 64, 7, np.float32(0.99)
rng = np.random.default_rng(11)
f32 = np.float32

mask = np.zeros((B, H, W), np.float32)
vertex = np.zeros((B, 2 * K, H, W), np.float32)
truth = np.zeros((B, K, 2), np.float32)
yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
for b in range(B):
    if b == 2:
        mask[b, 10, 10:13] = 1.0  # 3 pixels: too little foreground
    else:
        cx, cy, rx, ry = 16 + 10 * b, 18, 12, 9
        mask[b] = (((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1).astype(np.float32)
    for k in range(K):
        t = np.array([rng.uniform(5, W - 5), rng.uniform(5, H - 5)], np.float32)
        truth[b, k] = t
        d = np.stack([t[0] - xx, t[1] - yy])
        d = d / np.maximum(np.linalg.norm(d, axis=0), 1e-3)
        d = d + rng.normal(0, 0.02, d.shape)
        out = rng.random((H, W)) < 0.2
        ang = rng.uniform(0, 2 * np.pi, (H, W))
        d[0][out], d[1][out] = np.cos(ang[out]), np.sin(ang[out])
        # Not normalised: the network's raw output.
        d = d * rng.uniform(0.5, 2.0, (H, W))
        vertex[b, 2 * k: 2 * k + 2] = d.astype(np.float32)

hyps = np.zeros((B, K, NH, 3), np.float32)
votes = np.zeros((B, K, NH), np.int32)
result = np.zeros((B, K, 4), np.float32)
for b in range(B):
    fg = np.flatnonzero(mask[b].reshape(-1) > 0.5)
    n = len(fg)
    px = (fg % W).astype(np.float32)
    py = (fg // W).astype(np.float32)
    for k in range(K):
        dx = vertex[b, 2 * k].reshape(-1)[fg]
        dy = vertex[b, 2 * k + 1].reshape(-1)[fg]
        if n < 5:
            continue
        for h in range(NH):
            i0 = pcg_hash(SEED ^ pcg_hash(k ^ pcg_hash(2 * h))) % n
            i1 = pcg_hash(SEED ^ pcg_hash(k ^ pcg_hash(2 * h + 1))) % n
            n0 = np.array([dy[i0], -dx[i0]], f32)
            n1 = np.array([dy[i1], -dx[i1]], f32)
            det = f32(n0[0] * n1[1] - n0[1] * n1[0])
            if abs(det) < 1e-6:
                continue
            c0 = f32(n0[0] * px[i0] + n0[1] * py[i0])
            c1 = f32(n1[0] * px[i1] + n1[1] * py[i1])
            hyps[b, k, h] = [f32(c0 * n1[1] - n0[1] * c1) / det, f32(n0[0] * c1 - c0 * n1[0]) / det, 1.0]
        for h in range(NH):
            if hyps[b, k, h, 2] < 0.5:
                continue
            ex, ey = f32(hyps[b, k, h, 0]) - px, f32(hyps[b, k, h, 1]) - py
            nd = np.sqrt(ex * ex + ey * ey)
            nv = np.sqrt(dx * dx + dy * dy)
            cos = (ex * dx + ey * dy) / (nd * nv)
            votes[b, k, h] = int(np.sum((nd >= 1e-6) & (nv >= 1e-6) & (cos > THR)))
        valid = hyps[b, k, :, 2] > 0.5
        if not valid.any():
            continue
        c = np.where(valid, votes[b, k], -1)
        win = int(np.argmax(c))  # the first maximum: the lowest index on ties
        hx, hy = f32(hyps[b, k, win, 0]), f32(hyps[b, k, win, 1])
        ex, ey = hx - px, hy - py
        nd = np.sqrt(ex * ex + ey * ey)
        nv = np.sqrt(dx * dx + dy * dy)
        inl = (nd >= 1e-6) & (nv >= 1e-6) & ((ex * dx + ey * dy) / (nd * nv) > THR)
        nx, ny = dy[inl].astype(np.float64), -dx[inl].astype(np.float64)
        qx, qy = px[inl].astype(np.float64) - hx, py[inl].astype(np.float64) - hy
        cc = nx * qx + ny * qy
        A = np.array([[np.sum(nx * nx), np.sum(nx * ny)], [np.sum(nx * ny), np.sum(ny * ny)]])
        rhs = np.array([np.sum(nx * cc), np.sum(ny * cc)])
        det = A[0, 0] * A[1, 1] - A[0, 1] ** 2
        if abs(det) > 1e-6 * max(A[0, 0] * A[1, 1], 1e-30):
            delta = np.linalg.solve(A, rhs)
            result[b, k] = [hx + delta[0], hy + delta[1], votes[b, k, win], 2]
        else:
            result[b, k] = [hx, hy, votes[b, k, win], 1]

tensors = {"mask": mask, "vertex": vertex, "truth": truth, "hypotheses": hyps, "votes": votes, "keypoints": result}
meta = {"options": json.dumps({"hypotheses": NH, "threshold": float(THR), "seed": SEED})}
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "ransac.safetensors")
save_file(tensors, path, metadata=meta)
print(os.path.getsize(path), "bytes;", result.round(2).tolist(), truth.round(2).tolist())
