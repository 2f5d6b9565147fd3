"""Golden fixtures of posefuse-geometry's rect and camera modules (issue 14), against OpenCV 5.1
and NumPy, all in float64 (OpenCV's float32-only functions get float32-representable inputs).

Seeded cases (SEED below):
- hull/<k>: point sets (uniform, Gaussian, with duplicates, integer grids with collinear points
  on the hull, all collinear, a single repeated point) -> cv2.convexHull (canonicalised:
  counter-clockwise, starting at the smallest (x, y) point), cv2.minAreaRect (raw: cx, cy, w,
  h, angle in degrees, and its cv2.boxPoints) and the minimum area by brute force over the
  hull's edges in float64 (exact math);
- riou: pairs of rotated rectangles (random, identical, disjoint, nested, touching along an
  edge, touching at a corner, a square and its 45-degree turn) as OpenCV (cx, cy, w, h, deg)
  -> intersection area by cv2.rotatedRectangleIntersection + cv2.contourArea (float32 inside
  OpenCV) and a NumPy/shapely-free float64 reference (vertices inside the other rectangle plus
  edge crossings, sorted by angle, shoelace), with both IoUs; aiou: axis-aligned boxes xywh and
  their IoU in float64;
- assoc/<k>: two rotated-box lists, a threshold, the float64 IoU matrix, the greedy matching
  (descending IoU, ties by (a, b), iou > threshold) and the optimum by brute force over all
  assignments (maximum total IoU of the pairs above the threshold);
- proj/<k>: cameras (fx, fy, cx, cy, k1, k2, p1, p2, k3), rvec, tvec, points -> cv2.Rodrigues and
  cv2.projectPoints (float64); ext: a LiDAR -> camera 4x4, LiDAR points, the camera-frame points,
  np.linalg.inv of the 4x4, and points behind the camera (the first index);
- align/<k>: src, dst = s R src + t (+ noise; one mirrored case; one minimal N = 3; one planar)
  -> Umeyama and Kabsch by NumPy's SVD with the reflection fix.

Writes tests/fixtures/rect_camera.safetensors. Run: /work/venv-tfl/bin/python tools/ref/gen_rect_camera.py
"""
import itertools
import math
import os

import cv2
import numpy as np
from safetensors.numpy import save_file

SEED = 14
rng = np.random.default_rng(SEED)
f32 = np.float32
f64 = np.float64
tensors = {}
meta = {"generator": "tools/ref/gen_rect_camera.py", "seed": str(SEED), "opencv": cv2.__version__, "numpy": np.__version__}


def put(key, arr, dtype=f64):
    tensors[key] = np.ascontiguousarray(np.asarray(arr, dtype=dtype))


# ---------------------------------------------------------------- hulls and min-area rects
def canon_hull(h):
    h = [tuple(map(float, p)) for p in h.reshape(-1, 2)]
    if len(h) >= 3:
        x = np.array([p[0] for p in h])
        y = np.array([p[1] for p in h])
        if 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
            h = h[::-1]
    k = min(range(len(h)), key=lambda i: h[i])
    return np.array(h[k:] + h[:k], f64).reshape(-1, 2)


def brute_min_area(hull):
    n = len(hull)
    if n < 3:
        return 0.0
    best = math.inf
    for i in range(n):
        e = hull[(i + 1) % n] - hull[i]
        u = e / math.hypot(*e)
        w = np.array([-u[1], u[0]])
        a = hull @ u
        b = hull @ w
        best = min(best, (a.max() - a.min()) * (b.max() - b.min()))
    return best


point_sets = []
for n in [3, 4, 5, 8, 12, 20, 40, 60]:
    point_sets.append(rng.uniform(-50, 50, (n, 2)))
    point_sets.append(rng.normal(0, 1, (n, 2)) * [30, 5] + [100, -20])
for n in [6, 15]:
    p = rng.uniform(0, 10, (n, 2))
    point_sets.append(np.concatenate([p, p[: n // 2], p[:2]]))  # duplicates
for s in [3, 5]:
    g = np.array([(i, j) for i in range(s) for j in range(s)], f64)
    point_sets.append(g * 2.0 + 1.0)  # integer grid: collinear points along the hull
t = np.arange(7, dtype=f64)
point_sets.append(np.stack([t, 2 * t + 1], 1))  # all collinear
point_sets.append(np.array([[3.0, 4.0]] * 4))  # one repeated point
point_sets.append(np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0], [2.0, 0.0], [2.0, 2.0]]))
theta = np.linspace(0, 2 * np.pi, 13)[:-1]
point_sets.append(np.stack([10 * np.cos(theta), 4 * np.sin(theta)], 1) + rng.normal(0, 0.01, (12, 2)))

for k, p in enumerate(point_sets):
    p = p.astype(f32)
    hull = canon_hull(cv2.convexHull(p))
    (cx, cy), (w, h), ang = cv2.minAreaRect(p)
    box = cv2.boxPoints(((cx, cy), (w, h), ang))
    put(f"hull/{k}/points", p)
    put(f"hull/{k}/cv_hull", hull)
    put(f"hull/{k}/cv_rect", [cx, cy, w, h, ang])
    put(f"hull/{k}/cv_box", box)
    put(f"hull/{k}/area_f64", [brute_min_area(hull)])
meta["hull_cases"] = str(len(point_sets))


# ---------------------------------------------------------------- rotated IoU
def corners(r):
    (cx, cy), (w, h), deg = r
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    u = (c * w / 2, s * w / 2)
    v = (-s * h / 2, c * h / 2)
    return [(cx - u[0] + v[0], cy - u[1] + v[1]), (cx - u[0] - v[0], cy - u[1] - v[1]),
            (cx + u[0] - v[0], cy + u[1] - v[1]), (cx + u[0] + v[0], cy + u[1] + v[1])]


def inside(p, poly, eps=1e-12):
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < -eps:
            return False
    return True


def seg_cross(p, q, a, b):
    d = (q[0] - p[0]) * (b[1] - a[1]) - (q[1] - p[1]) * (b[0] - a[0])
    if d == 0:
        return None
    t = ((a[0] - p[0]) * (b[1] - a[1]) - (a[1] - p[1]) * (b[0] - a[0])) / d
    s = ((a[0] - p[0]) * (q[1] - p[1]) - (a[1] - p[1]) * (q[0] - p[0])) / d
    if 0 <= t <= 1 and 0 <= s <= 1:
        return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))
    return None


def inter_area_ref(r1, r2):
    """Vertex-in-polygon + edge crossings, angle sort, shoelace (pure Python float64)."""
    A, B = corners(r1), corners(r2)
    if r1[1][0] * r1[1][1] <= 0 or r2[1][0] * r2[1][1] <= 0:
        return 0.0
    pts = [p for p in A if inside(p, B)] + [p for p in B if inside(p, A)]
    for i in range(4):
        for j in range(4):
            x = seg_cross(A[i], A[(i + 1) % 4], B[j], B[(j + 1) % 4])
            if x is not None:
                pts.append(x)
    if len(pts) < 3:
        return 0.0
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    pts.sort(key=lambda p: math.atan2(p[1] - my, p[0] - mx))
    s = 0.0
    for i in range(len(pts)):
        a, b = pts[i], pts[(i + 1) % len(pts)]
        s += a[0] * b[1] - a[1] * b[0]
    return max(0.0, 0.5 * s)


def iou_ref(r1, r2):
    i = inter_area_ref(r1, r2)
    u = r1[1][0] * r1[1][1] + r2[1][0] * r2[1][1] - i
    return i / u if u > 0 else 0.0


def cv_inter(r1, r2):
    flag, pts = cv2.rotatedRectangleIntersection(r1, r2)
    if pts is None or len(pts) < 3:
        return 0.0
    return float(cv2.contourArea(cv2.convexHull(pts)))


def rr(cx, cy, w, h, deg):
    v = [float(f32(x)) for x in (cx, cy, w, h, deg)]
    return ((v[0], v[1]), (v[2], v[3]), v[4])


pairs, kinds = [], []
for _ in range(40):
    a = rr(*rng.uniform(-5, 5, 2), *rng.uniform(1, 6, 2), rng.uniform(-180, 180))
    b = rr(*(np.array(a[0]) + rng.uniform(-3, 3, 2)), *rng.uniform(1, 6, 2), rng.uniform(-180, 180))
    pairs.append((a, b)); kinds.append(0)  # random
for _ in range(4):
    a = rr(*rng.uniform(-5, 5, 2), *rng.uniform(1, 6, 2), rng.uniform(-90, 90))
    pairs.append((a, a)); kinds.append(1)  # identical
    b = rr(a[0][0] + 20, a[0][1] - 15, *a[1], a[2] + 30)
    pairs.append((a, b)); kinds.append(2)  # disjoint
    b = rr(*a[0], a[1][0] * 0.4, a[1][1] * 0.4, a[2] + 10)
    pairs.append((a, b)); kinds.append(3)  # nested (turned a little, well inside)
pairs.append((rr(0, 0, 2, 2, 0), rr(2, 0, 2, 2, 0))); kinds.append(4)  # touching along an edge
pairs.append((rr(0, 0, 2, 4, 90), rr(0, 3, 2, 4, 90))); kinds.append(4)  # touching, 90 degrees
pairs.append((rr(0, 0, 2, 2, 0), rr(2, 2, 2, 2, 0))); kinds.append(5)  # touching at a corner
pairs.append((rr(0, 0, 2, 2, 0), rr(0, 0, 2, 2, 45))); kinds.append(6)  # square and its 45-degree turn
pairs.append((rr(1, 1, 4, 2, 30), rr(1, 1, 2, 4, 120))); kinds.append(1)  # same set, other parametrisation
put("riou/a", [[*a[0], *a[1], a[2]] for a, _ in pairs])
put("riou/b", [[*b[0], *b[1], b[2]] for _, b in pairs])
put("riou/kind", kinds, np.int32)
put("riou/inter_cv", [cv_inter(a, b) for a, b in pairs])
put("riou/inter_ref", [inter_area_ref(a, b) for a, b in pairs])
put("riou/iou_ref", [iou_ref(a, b) for a, b in pairs])
put("riou/iou_cv", [(lambda i: i / (a[1][0] * a[1][1] + b[1][0] * b[1][1] - i))(cv_inter(a, b)) for a, b in pairs])
meta["riou_kinds"] = "0 random, 1 identical, 2 disjoint, 3 nested, 4 edge-touching, 5 corner-touching, 6 square vs 45 deg"

boxes = rng.uniform(0, 20, (30, 2, 2))
xywh_a = np.concatenate([boxes[:, 0], rng.uniform(0.5, 8, (30, 2))], 1)
xywh_b = np.concatenate([boxes[:, 1] * 0.3 + xywh_a[:, :2] * 0.7, rng.uniform(0.5, 8, (30, 2))], 1)
xywh_b[0] = xywh_a[0]
xywh_b[1] = [xywh_a[1, 0] + xywh_a[1, 2], xywh_a[1, 1], 3, 3]  # touching


def aiou(a, b):
    iw = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    i = iw * ih
    return i / (a[2] * a[3] + b[2] * b[3] - i)


put("aiou/a", xywh_a)
put("aiou/b", xywh_b)
put("aiou/iou", [aiou(a, b) for a, b in zip(xywh_a, xywh_b)])


# ---------------------------------------------------------------- association
def greedy(m, thr):
    cand = [(-m[i, j], i, j) for i in range(m.shape[0]) for j in range(m.shape[1]) if m[i, j] > thr]
    cand.sort()
    ua, ub, out = set(), set(), []
    for _, i, j in cand:
        if i not in ua and j not in ub:
            ua.add(i); ub.add(j); out.append((i, j))
    return sorted(out)


def optimum(m, thr):
    w = np.where(m > thr, m, 0.0)
    r, c = w.shape
    best, best_pairs = -1.0, []
    if r <= c:
        for perm in itertools.permutations(range(c), r):
            s = sum(w[i, perm[i]] for i in range(r))
            if s > best + 1e-12:
                best, best_pairs = s, [(i, perm[i]) for i in range(r) if w[i, perm[i]] > 0]
    else:
        for perm in itertools.permutations(range(r), c):
            s = sum(w[perm[j], j] for j in range(c))
            if s > best + 1e-12:
                best, best_pairs = s, [(perm[j], j) for j in range(c) if w[perm[j], j] > 0]
    return sorted(best_pairs), best


n_assoc, differ = 0, 0
for k, (m, n, thr) in enumerate([(4, 4, 0.1), (5, 6, 0.3), (6, 5, 0.0), (3, 6, 0.5), (6, 6, 0.2), (6, 6, 0.05), (1, 4, 0.3), (5, 5, 0.01)]):
    a = [rr(*rng.uniform(0, 8, 2), *rng.uniform(2, 5, 2), rng.uniform(-90, 90)) for _ in range(m)]
    b = []
    for j in range(n):
        if j < m and rng.random() < 0.8:
            s = a[(j * 3 + 1) % m]
            b.append(rr(s[0][0] + rng.normal(0, 0.7), s[0][1] + rng.normal(0, 0.7), s[1][0] * rng.uniform(0.7, 1.3), s[1][1] * rng.uniform(0.7, 1.3), s[2] + rng.normal(0, 10)))
        else:
            b.append(rr(*rng.uniform(0, 8, 2), *rng.uniform(2, 5, 2), rng.uniform(-90, 90)))
    mat = np.array([[iou_ref(x, y) for y in b] for x in a])
    g = greedy(mat, thr)
    h, total = optimum(mat, thr)
    differ += g != h
    put(f"assoc/{k}/a", [[*x[0], *x[1], x[2]] for x in a])
    put(f"assoc/{k}/b", [[*x[0], *x[1], x[2]] for x in b])
    put(f"assoc/{k}/threshold", [thr])
    put(f"assoc/{k}/iou", mat)
    put(f"assoc/{k}/greedy", np.array(g, np.int32).reshape(-1, 2), np.int32)
    put(f"assoc/{k}/optimal", np.array(h, np.int32).reshape(-1, 2), np.int32)
    put(f"assoc/{k}/optimal_total", [total])
    n_assoc += 1
meta["assoc_cases"] = str(n_assoc)
meta["assoc_greedy_differs"] = str(differ)

# ---------------------------------------------------------------- projection
cams = [
    (800.0, 780.0, 320.0, 240.0, [0, 0, 0, 0, 0]),
    (600.0, 600.0, 400.5, 300.25, [-0.28, 0.07, 0.001, -0.0005, 0.0]),
    (1200.0, 1150.0, 960.0, 540.0, [0.12, -0.25, -0.002, 0.003, 0.1]),
    (450.0, 470.0, 319.5, 239.5, [-0.4, 0.2, 0.0, 0.0, -0.05]),
]
for k, (fx, fy, cx, cy, dist) in enumerate(cams):
    rvec = rng.normal(0, 0.3, 3)
    tvec = rng.normal(0, 0.5, 3) + [0, 0, 0.0]
    R, _ = cv2.Rodrigues(rvec)
    # points in front of the camera, then moved to the source frame
    pc = np.stack([rng.uniform(-1.5, 1.5, 25), rng.uniform(-1, 1, 25), rng.uniform(2, 10, 25)], 1)
    pc[:, :2] *= pc[:, 2:] * 0.3
    pw = (pc - tvec) @ R  # R^T (pc - t)
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], f64)
    uv, _ = cv2.projectPoints(pw, rvec, tvec, K, np.array(dist, f64))
    put(f"proj/{k}/camera", [fx, fy, cx, cy, *dist])
    put(f"proj/{k}/rvec", rvec)
    put(f"proj/{k}/tvec", tvec)
    put(f"proj/{k}/R", R)
    put(f"proj/{k}/points", pw)
    put(f"proj/{k}/uv", uv.reshape(-1, 2))
meta["proj_cases"] = str(len(cams))

# LiDAR (x forward, y left, z up) -> camera (x right, y down, z forward), with a small tilt
base = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], f64)
tilt, _ = cv2.Rodrigues(np.array([0.02, -0.01, 0.015]))
T = np.eye(4)
T[:3, :3] = tilt @ base
T[:3, 3] = [0.05, -0.3, -0.1]
lidar = np.concatenate([rng.uniform([1, -5, -1], [30, 5, 2], (20, 3)), [[-3.0, 0.5, 0.2], [-10.0, -1.0, 0.0]]])
cam_pts = (T[:3, :3] @ lidar.T).T + T[:3, 3]
put("ext/T", T)
put("ext/T_inv", np.linalg.inv(T))
put("ext/lidar", lidar)
put("ext/camera", cam_pts)
put("ext/first_behind", [int(np.argmax(cam_pts[:, 2] <= 0))], np.int32)
put("ext/n_behind", [int(np.sum(cam_pts[:, 2] <= 0))], np.int32)


# ---------------------------------------------------------------- Kabsch / Umeyama
def umeyama_np(src, dst, with_scale):
    n = len(src)
    mx, my = src.mean(0), dst.mean(0)
    xs, ys = src - mx, dst - my
    cov = ys.T @ xs / n
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    c = np.trace(np.diag(D) @ S) / ((xs ** 2).sum() / n) if with_scale else 1.0
    t = my - c * R @ mx
    return c, R, t


align_cases = []
for n, noise, mirror, planar in [(10, 0.0, False, False), (30, 0.01, False, False), (100, 0.05, False, False),
                                 (3, 0.0, False, False), (12, 0.02, False, True), (15, 0.0, True, False), (20, 0.1, True, False)]:
    src = rng.normal(0, 2, (n, 3))
    if planar:
        src[:, 2] = 0.0
    Rt, _ = cv2.Rodrigues(rng.normal(0, 1.0, 3))
    s = rng.uniform(0.5, 3)
    t = rng.normal(0, 5, 3)
    M = Rt @ np.diag([1, 1, -1]) if mirror else Rt
    dst = s * src @ M.T + t + rng.normal(0, noise, (n, 3))
    align_cases.append((src, dst))
for k, (src, dst) in enumerate(align_cases):
    c, R, t = umeyama_np(src, dst, True)
    _, Rk, tk = umeyama_np(src, dst, False)
    put(f"align/{k}/src", src)
    put(f"align/{k}/dst", dst)
    put(f"align/{k}/umeyama", np.concatenate([[c], R.reshape(-1), t]))
    put(f"align/{k}/kabsch", np.concatenate([Rk.reshape(-1), tk]))
meta["align_cases"] = str(len(align_cases))

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "rect_camera.safetensors")
save_file(tensors, path, metadata=meta)
print(path, os.path.getsize(path), "bytes", meta)
