"""Golden fixture for posefuse::metrics::object: ADD, ADD-S (scipy's cKDTree nearest
neighbours), their AUC up to 0.1 m (PoseCNN's VOCap as DenseFusion's YCB evaluation has it,
re-implemented here), accuracies, rotation and translation errors, 5 cm 5 deg, the 2-D
projection error and mask IoU, in float64 from float32 inputs.

Writes tests/fixtures/object_metrics.safetensors: `model` (N, 3), `pred_R`/`gt_R` (P, 3, 3),
`pred_t`/`gt_t` (P, 3), `K` (4,), `mask_pred`/`mask_gt` (H, W), and the expected values.

Run: python tools/ref/gen_object_metrics.py   (numpy, scipy, safetensors)
"""
import os

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from safetensors.numpy import save_file

rng = np.random.default_rng(5)
N, P = 1500, 24
model = (rng.uniform(-0.06, 0.06, (N, 3)) * [1.0, 0.7, 0.4]).astype(np.float32)
gt_R = Rotation.random(P, random_state=3).as_matrix().astype(np.float32)
gt_t = np.stack([rng.uniform(-0.2, 0.2, P), rng.uniform(-0.2, 0.2, P), rng.uniform(0.6, 1.2, P)], 1).astype(np.float32)
# Small errors for most, a few large ones (above 0.1 m, above 5 deg).
angle = np.where(np.arange(P) % 6 == 5, 0.4, rng.uniform(0, 0.06, P))
axes = rng.normal(size=(P, 3))
dR = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True) * angle[:, None]).as_matrix()
pred_R = np.einsum("pij,pjk->pik", dR, gt_R.astype(np.float64)).astype(np.float32)
dt = rng.normal(0, 0.01, (P, 3)) + np.where(np.arange(P) % 8 == 7, 0.15, 0.0)[:, None]
pred_t = (gt_t + dt).astype(np.float32)
K = np.array([600.0, 610.0, 320.0, 240.0], np.float32)

m = model.astype(np.float64)
add, adds, proj, rot, tra = [], [], [], [], []
for i in range(P):
    a = m @ pred_R[i].astype(np.float64).T + pred_t[i]
    b = m @ gt_R[i].astype(np.float64).T + gt_t[i]
    add.append(np.mean(np.linalg.norm(a - b, axis=1)))
    adds.append(np.mean(cKDTree(b).query(a, k=1)[0]))
    pa = np.stack([K[0] * a[:, 0] / a[:, 2] + K[2], K[1] * a[:, 1] / a[:, 2] + K[3]], 1)
    pb = np.stack([K[0] * b[:, 0] / b[:, 2] + K[2], K[1] * b[:, 1] / b[:, 2] + K[3]], 1)
    proj.append(np.mean(np.linalg.norm(pa - pb, axis=1)))
    c = (np.trace(pred_R[i].astype(np.float64) @ gt_R[i].astype(np.float64).T) - 1) / 2
    rot.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    tra.append(np.linalg.norm(pred_t[i].astype(np.float64) - gt_t[i]))
add, adds, proj, rot, tra = map(np.array, (add, adds, proj, rot, tra))


def vocap(rec, prec):
    idx = np.where(rec != np.inf)
    if len(idx[0]) == 0:
        return 0
    rec, prec = rec[idx], prec[idx]
    mrec = np.array([0.0] + list(rec) + [0.1])
    mpre = np.array([0.0] + list(prec) + [prec[-1]])
    for i in range(1, prec.shape[0]):
        mpre[i] = max(mpre[i], mpre[i - 1])
    i = np.where(mrec[1:] != mrec[:-1])[0] + 1
    return np.sum((mrec[i] - mrec[i - 1]) * mpre[i]) * 10


def auc(d):
    d = np.sort(np.where(d > 0.1, np.inf, d))
    acc = np.arange(1, len(d) + 1) / len(d)
    return vocap(d, acc)


diam = max(np.max(np.linalg.norm(m[i] - m, axis=1)) for i in range(N))
mask_pred = (rng.random((30, 40)) < 0.4)
mask_gt = mask_pred.copy()
mask_gt[5:15, 5:25] = ~mask_gt[5:15, 5:25]
iou = np.sum(mask_pred & mask_gt) / np.sum(mask_pred | mask_gt)
expected = {
    "add": add, "add_s": adds, "proj": proj, "rot_deg": rot, "trans": tra,
    "auc_add": np.array([auc(add)]), "auc_add_s": np.array([auc(adds)]),
    "acc_add_s_2cm": np.array([np.mean(adds < 0.02)]), "acc_add_10pct": np.array([np.mean(add < 0.1 * diam)]),
    "acc_proj_5px": np.array([np.mean(proj < 5)]), "acc_5cm5deg": np.array([np.mean((tra < 0.05) & (rot < 5))]),
    "diameter": np.array([diam]), "mask_iou": np.array([iou]),
}
# ATE: a trajectory scaled, rotated and moved, with noise; aligned by Umeyama (with scale)
# and by Kabsch (without), NumPy SVD with the reflection fix.
traj_gt = rng.uniform(-2, 2, (50, 3)).astype(np.float32)
Rt = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
traj_pred = (0.8 * traj_gt.astype(np.float64) @ Rt.T + [0.5, -0.1, 0.2] + rng.normal(0, 0.02, (50, 3))).astype(np.float32)


def align(src, dst, with_scale):
    src, dst = src.astype(np.float64), dst.astype(np.float64)
    ms, md = src.mean(0), dst.mean(0)
    xs, xd = src - ms, dst - md
    U, S, Vt = np.linalg.svd(xd.T @ xs / len(src))
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    c = np.trace(np.diag(S) @ D) / (xs ** 2).sum(1).mean() if with_scale else 1.0
    return c, R, md - c * R @ ms


def ate(with_scale):
    c, R, t = align(traj_pred, traj_gt, with_scale)
    a = c * traj_pred.astype(np.float64) @ R.T + t
    return np.sqrt(np.mean(np.sum((a - traj_gt) ** 2, 1)))


# Mask AP over 12 images, one instance each: COCO's thresholds 0.50:0.05:0.95.
ious = rng.uniform(0.3, 1.0, 12)
expected["mask_ap"] = np.array([np.mean([np.mean(ious >= t) for t in np.linspace(0.5, 0.95, 10)])])
expected["ate_sim3"] = np.array([ate(True)])
expected["ate_se3"] = np.array([ate(False)])
tensors = {"ious": ious.astype(np.float32), "traj_pred": traj_pred, "traj_gt": traj_gt, "model": model, "pred_R": pred_R, "gt_R": gt_R, "pred_t": pred_t, "gt_t": gt_t, "K": K,
           "mask_pred": mask_pred.astype(np.float32), "mask_gt": mask_gt.astype(np.float32)}
tensors.update({f"expected.{k}": v.astype(np.float64) for k, v in expected.items()})
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "object_metrics.safetensors")
save_file(tensors, path)
print(os.path.getsize(path), "bytes", {k: np.round(v[:3], 5).tolist() for k, v in expected.items()})
