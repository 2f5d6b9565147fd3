"""Golden fixtures for posefuse::metrics: MPJPE and PA-MPJPE computed with NumPy (float64,
np.linalg.svd), the similarity alignment as SPIN's compute_similarity_transform.

Cases: random 17-joint poses against noisy, rotated, scaled and translated copies; a ground
truth that is a mirror image (the alignment must not reflect); an exact similarity
transform (PA-MPJPE 0); collinear joints; all joints equal. Writes
tests/fixtures/metrics.safetensors: `<case>.pred`, `<case>.gt` (B, J, 3) and `<case>.errors`
(B, 2) = per-pose (MPJPE, PA-MPJPE), float64.

Run: python tools/ref/gen_metrics.py
"""
import os

import numpy as np
from safetensors.numpy import save_file

rng = np.random.default_rng(11)


def align(s1, s2):
    """s1, s2: (J, 3); returns s1 mapped by the best similarity onto s2."""
    x1, x2 = s1.T, s2.T
    mu1, mu2 = x1.mean(1, keepdims=True), x2.mean(1, keepdims=True)
    x1c, x2c = x1 - mu1, x2 - mu2
    var1 = np.sum(x1c ** 2)
    if var1 == 0:
        return np.repeat(mu2.T, len(s1), 0)
    k = x1c @ x2c.T
    u, _, vh = np.linalg.svd(k)
    v = vh.T
    z = np.eye(3)
    z[-1, -1] *= np.sign(np.linalg.det(u @ v.T))
    r = v @ z @ u.T
    scale = np.trace(r @ k) / var1
    t = mu2 - scale * (r @ mu1)
    return (scale * r @ x1 + t).T


def mpjpe(p, g):
    return np.linalg.norm(p - g, axis=-1).mean()


def random_rotation():
    q, rr = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(rr))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


tensors = {}


def case(name, preds, gts):
    preds = np.asarray(preds, np.float32)
    gts = np.asarray(gts, np.float32)
    errs = [[mpjpe(p.astype(np.float64), g.astype(np.float64)),
             mpjpe(align(p.astype(np.float64), g.astype(np.float64)), g.astype(np.float64))] for p, g in zip(preds, gts)]
    tensors[f"{name}.pred"] = preds
    tensors[f"{name}.gt"] = gts
    tensors[f"{name}.errors"] = np.asarray(errs, np.float64)


gt = rng.normal(size=(6, 17, 3)) * [0.3, 0.8, 0.2]
pred = np.stack([1.1 * g @ random_rotation().T + rng.normal(size=3) + rng.normal(size=g.shape) * 0.03 for g in gt])
case("noisy_similarity", pred, gt)
mirror = gt * np.array([-1.0, 1.0, 1.0])
case("mirror", gt + rng.normal(size=gt.shape) * 0.01, mirror)
case("exact_similarity", np.stack([0.7 * g @ random_rotation().T + 2.0 for g in gt]), gt)
line = np.linspace(0, 1, 17)[:, None] * np.array([[0.2, 0.9, -0.1]])
case("collinear", [line, line * 2 + 1], [gt[0], line @ random_rotation().T])
case("all_equal", [np.full((17, 3), 0.5)], [gt[0]])

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "metrics.safetensors")
save_file(tensors, path)
print(path, {k: v.shape for k, v in tensors.items() if k.endswith("errors")})
