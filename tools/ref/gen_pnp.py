"""Golden fixtures for posefuse::geometry::pnp: synthetic PnP scenes solved by OpenCV 5
(solvePnP EPNP / ITERATIVE / SQPNP, solvePnPRansac) and, for the uncertainty-weighted path,
SciPy's least_squares(method="lm") on clean-pvnet's weighted residual from clean-pvnet's
initialisation (P3P on the 4 points with the largest W_xx + W_xy).

Scenes (seeded): random pose, 3-D points in a cube in front of the camera, 0.5 px Gaussian
noise; `general{0,1,2}` (20 points), `outliers{0,1}` (40 points, 30 % replaced by uniform
pixels; RANSAC), `planar` (20 points, out-of-plane spread 1 % of the extent), `four`
(exactly 4 points), `weighted{0,1}` (16 points, per-point anisotropic covariances, noise
drawn from them; one point with cov[0,0] < 1e-6 and one with a NaN: both weight zero).

Every tensor is float64. Per case `<c>.`: `k` (4: fx fy cx cy), `points3d` (n, 3),
`points2d` (n, 2), `gt_rvec`, `gt_tvec` (3), `epnp`, `iterative`, `sqpnp` (6: rvec, tvec),
and for outlier cases `ransac` (6), `ransac_threshold` (1), `gt_inlier` (n; 1 inlier, 0
outlier); for weighted cases `cov` (n, 2, 2), `w` (n, 2, 2), `scipy` (6), `scipy_cost` (1:
Σ ‖W r‖², i.e. 2 × SciPy's cost). Metadata `cases`: comma-separated case names.

Run: /work/venv-tfl/bin/python tools/ref/gen_pnp.py
"""
import os

import cv2
import numpy as np
import scipy.linalg
from safetensors.numpy import save_file
from scipy.optimize import least_squares

rng = np.random.default_rng(14)
out = {}
cases = []


def rodrigues(r):
    m, _ = cv2.Rodrigues(np.asarray(r, np.float64).reshape(3, 1))
    return m


def project(k, r, t, x):
    pc = x @ rodrigues(r).T + t
    return np.stack([k[0] * pc[:, 0] / pc[:, 2] + k[2], k[1] * pc[:, 1] / pc[:, 2] + k[3]], 1)


def kmat(k):
    return np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]])


def scene(n, planar=False):
    k = np.array([rng.uniform(500, 900), rng.uniform(500, 900), rng.uniform(300, 340), rng.uniform(220, 260)])
    rvec = rng.normal(size=3)
    rvec *= rng.uniform(0.2, 2.5) / np.linalg.norm(rvec)
    tvec = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(4, 8)])
    x = rng.uniform(-1, 1, size=(n, 3))
    if planar:
        x[:, 2] = rng.normal(scale=0.01, size=n)
    return k, rvec, tvec, x


def opencv(name, k, x, u):
    res = {}
    for key, flag in [("epnp", cv2.SOLVEPNP_EPNP), ("iterative", cv2.SOLVEPNP_ITERATIVE), ("sqpnp", cv2.SOLVEPNP_SQPNP)]:
        if key == "iterative" and len(x) < 6:
            # OpenCV's DLT init needs 6 points: start ITERATIVE from its EPnP pose instead.
            e = res["epnp"]
            ok, r, t = cv2.solvePnP(x, u, kmat(k), None, e[:3].copy(), e[3:].copy(), True, flags=flag)
        else:
            ok, r, t = cv2.solvePnP(x, u, kmat(k), None, flags=flag)
        assert ok, (name, key)
        res[key] = np.concatenate([r.ravel(), t.ravel()])
    return res


def put(name, **tensors):
    cases.append(name)
    for key, v in tensors.items():
        out[f"{name}.{key}"] = np.ascontiguousarray(np.asarray(v, np.float64))


def plain(name, n, planar=False):
    k, r, t, x = scene(n, planar)
    u = project(k, r, t, x) + rng.normal(scale=0.5, size=(n, 2))
    put(name, k=k, points3d=x, points2d=u, gt_rvec=r, gt_tvec=t, **opencv(name, k, x, u))


def outliers(name, n, frac=0.3, th=3.0):
    k, r, t, x = scene(n)
    u = project(k, r, t, x) + rng.normal(scale=0.5, size=(n, 2))
    bad = rng.permutation(n)[: int(round(frac * n))]
    u[bad] = rng.uniform([0, 0], [2 * k[2], 2 * k[3]], size=(len(bad), 2))
    inl = np.ones(n)
    inl[bad] = 0
    ok, rr, tt, _ = cv2.solvePnPRansac(x, u, kmat(k), None, iterationsCount=1000, reprojectionError=th,
                                       confidence=0.99, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    put(name, k=k, points3d=x, points2d=u, gt_rvec=r, gt_tvec=t, gt_inlier=inl, ransac_threshold=[th],
        ransac=np.concatenate([rr.ravel(), tt.ravel()]), **opencv(name, k, x, u))


def weighted(name, n):
    k, r, t, x = scene(n)
    cov = np.zeros((n, 2, 2))
    for i in range(n):
        a = rng.normal(size=(2, 2))
        cov[i] = a @ a.T * rng.uniform(0.2, 2.0) + 0.05 * np.eye(2)
    u = project(k, r, t, x)
    for i in range(n):
        u[i] += np.linalg.cholesky(cov[i]) @ rng.normal(size=2)
    cov[3, 0, 0] = 1e-7   # skipped by clean-pvnet's rule
    cov[5, 1, 0] = np.nan  # skipped too
    w = np.zeros((n, 2, 2))
    for i in range(n):
        if cov[i, 0, 0] < 1e-6 or np.isnan(cov[i]).any():
            continue
        w[i] = np.real(np.linalg.inv(scipy.linalg.sqrtm(cov[i])))
    idx = np.argsort(w[:, 0, 0] + w[:, 0, 1], kind="stable")[-4:]
    _, r0, t0 = cv2.solvePnP(x[idx][None], u[idx][None], kmat(k), None, flags=cv2.SOLVEPNP_P3P)

    def resid(p):
        e = project(k, p[:3], p[3:], x) - u
        return np.einsum("nij,nj->ni", w, e).ravel()

    p0 = np.concatenate([r0.ravel(), t0.ravel()])
    sol = least_squares(resid, p0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000)
    cost = float(np.sum(resid(sol.x) ** 2))
    put(name, k=k, points3d=x, points2d=u, gt_rvec=r, gt_tvec=t, cov=cov, w=w, scipy=sol.x,
        scipy_cost=[cost], init=p0, **opencv(name, k, x, u))


for i in range(3):
    plain(f"general{i}", 20)
plain("planar", 20, planar=True)
plain("four", 4)
for i in range(2):
    outliers(f"outliers{i}", 40)
for i in range(2):
    weighted(f"weighted{i}", 16)

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "pnp.safetensors")
save_file(out, path, metadata={"cases": ",".join(cases)})
print(path, os.path.getsize(path), "bytes;", ", ".join(cases))
