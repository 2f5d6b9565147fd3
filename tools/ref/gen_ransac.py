"""Golden fixture for Graph::ransac_voting: a NumPy implementation of the same deterministic
RANSAC voting (clean-pvnet's ransac_voting_layer_v3 semantics with the issue's pcg_hash
draws), on synthetic vector fields with noise and outliers.

Hypotheses and inlier tests are computed in float32 in the kernel's operation order (so
counts agree except where a cosine lies within rounding of the threshold); the refinement
is float64 about the winning hypothesis.

Writes tests/fixtures/ransac.safetensors: `mask` (B, H, W), `vertex` (B, 2K, H, W),
`truth` (B, K, 2), `hypotheses` (B, K, NH, 3), `votes` (B, K, NH) int32, `keypoints`
(B, K, 4) (x, y, inliers, status); `sub.keypoints` and `sub.covariance` (B, K, 2, 2) with 150
voting pixels and the voting distribution (2 rounds of 32); metadata: the options.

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

def draw_hypotheses(px, py, dx, dy, k, nh, offset, n_vote, slot):
    """Hypotheses with counters offset .. offset + nh − 1 over the voting slots."""
    out = np.zeros((nh, 3), np.float32)
    if n_vote < 5:
        return out
    for h in range(nh):
        hh = h + offset
        i0 = slot(pcg_hash(SEED ^ pcg_hash(k ^ pcg_hash(2 * hh))) % n_vote)
        i1 = slot(pcg_hash(SEED ^ pcg_hash(k ^ pcg_hash(2 * hh + 1))) % n_vote)
        n0 = np.array([dy[i0], -dx[i0]], f32)
        n1 = np.array([dy[i1], -dx[i1]], f32)
        det = f32(n0[0] * n1[1] - n0[1] * n1[0])
        if abs(det) < 1e-6:
            continue
        c0 = f32(n0[0] * px[i0] + n0[1] * py[i0])
        c1 = f32(n1[0] * px[i1] + n1[1] * py[i1])
        out[h] = [f32(c0 * n1[1] - n0[1] * c1) / det, f32(n0[0] * c1 - c0 * n1[0]) / det, 1.0]
    return out


def inliers(hx, hy, px, py, dx, dy):
    ex, ey = f32(hx) - px, f32(hy) - py
    nd = np.sqrt(ex * ex + ey * ey)
    nv = np.sqrt(dx * dx + dy * dy)
    return (nd >= 1e-6) & (nv >= 1e-6) & ((ex * dx + ey * dy) / (nd * nv) > THR)


def vote(mask, vertex, nh, max_pixels=0, uncertainty=None):
    hyps = np.zeros((B, K, nh, 3), np.float32)
    votes = np.zeros((B, K, nh), np.int32)
    result = np.zeros((B, K, 4), np.float32)
    cov = np.zeros((B, K, 2, 2), np.float32)
    for b in range(B):
        fg = np.flatnonzero(mask[b].reshape(-1) > 0.5)
        n = len(fg)
        m = min(n, max_pixels) if max_pixels > 0 else n
        # Voting slot i: all pixels in order, or above max_pixels the hashed draw.
        if max_pixels > 0 and n > max_pixels:
            slots = np.array([pcg_hash(SEED ^ pcg_hash(0x9E3779B9 ^ i)) % n for i in range(m)])
        else:
            slots = np.arange(n)
        for k in range(K):
            dx_all = vertex[b, 2 * k].reshape(-1)[fg]
            dy_all = vertex[b, 2 * k + 1].reshape(-1)[fg]
            px_all, py_all = (fg % W).astype(np.float32), (fg // W).astype(np.float32)
            px, py, dx, dy = px_all[slots], py_all[slots], dx_all[slots], dy_all[slots]
            if m < 5:
                continue
            hyps[b, k] = draw_hypotheses(px, py, dx, dy, k, nh, 0, m, lambda i: i)
            for h in range(nh):
                if hyps[b, k, h, 2] > 0.5:
                    votes[b, k, h] = int(np.sum(inliers(hyps[b, k, h, 0], hyps[b, k, h, 1], px, py, dx, dy)))
            valid = hyps[b, k, :, 2] > 0.5
            if not valid.any():
                continue
            win = int(np.argmax(np.where(valid, votes[b, k], -1)))  # the lowest index on ties
            hx, hy = f32(hyps[b, k, win, 0]), f32(hyps[b, k, win, 1])
            inl = inliers(hx, hy, px, py, dx, dy)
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
            if uncertainty:
                nu = uncertainty[0] * uncertainty[1]
                uh = draw_hypotheses(px, py, dx, dy, k, nu, nh, m, lambda i: i)
                ratio = np.array([np.sum(inliers(x, y, px, py, dx, dy)) / m if v > 0.5 else 0.0 for x, y, v in uh])
                ok = uh[:, 2] > 0.5
                best = ratio[ok].max() if ok.any() else 0.0
                w = np.where(ok & (ratio >= best - 0.1), ratio, 0.0)
                e = uh[:, :2].astype(np.float64) - result[b, k, :2].astype(np.float64)
                cov[b, k] = np.einsum("h,hi,hj->ij", w, e, e) / (w.sum() + 1e-3)
    return hyps, votes, result, cov


hyps, votes, result, _ = vote(mask, vertex, NH)
# Subsampled to 150 voting pixels, with the voting distribution (2 rounds of 32).
SUB, ROUNDS = 150, (2, 32)
_, _, result_sub, cov_sub = vote(mask, vertex, NH, max_pixels=SUB, uncertainty=ROUNDS)

tensors = {"mask": mask, "vertex": vertex, "truth": truth, "hypotheses": hyps, "votes": votes, "keypoints": result,
           "sub.keypoints": result_sub, "sub.covariance": cov_sub}
meta = {"options": json.dumps({"hypotheses": NH, "threshold": float(THR), "seed": SEED}),
        "sub_options": json.dumps({"max_pixels": SUB, "uncertainty": list(ROUNDS)})}
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "ransac.safetensors")
save_file(tensors, path, metadata=meta)
print(os.path.getsize(path), "bytes;", result.round(2).tolist(), truth.round(2).tolist())
