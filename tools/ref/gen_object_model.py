"""Golden fixture for posefuse::object_model: clean-pvnet's object keypoints, box corners and
diameter of small seeded meshes, computed here in NumPy from a reading of clean-pvnet's source
(github.com/zju3dv/clean-pvnet; nothing of it is imported or copied):

- farthest-point sampling with `init_center=True` (lib/csrc/fps/src/farthest_point_sampling.cpp,
  `sample_farthest_points_init_center`): in float32, the bounding-box centre (max + min) / 2 seeds
  every vertex's running squared distance; then K times: take the unchosen vertex with the largest
  running distance (the first one on ties, a strict `>` from 0), mark it, lower every unchosen
  vertex's running distance to its squared distance to it. Squared distances are
  (dx*dx + dy*dy) + dz*dz in float32;
- `kpt_3d = concat(fps_3d, [center_3d])`, `center_3d` the bounding-box centre of the scaled model
  (tools/handle_custom_dataset.py, lib/datasets/linemod/linemod_to_coco.py);
- `get_model_corners`' order of the 8 corners (x slowest, z fastest; min before max);
- the diameter as SIXD's `calc_pts_diameter` (lib/utils/pysixd/misc.py): the largest distance
  between two vertices, here in float64 on the float32 vertices, exactly.

posefuse samples on the coordinates as read and multiplies every output by `scale` in float64,
then rounds to float32; so does this script.

Writes tests/fixtures/object_model_ellipsoid.ply (binary little-endian, LINEMOD's layout:
x y z nx ny nz float, red green blue uchar, triangle faces), tests/fixtures/object_model_grid.ply
(ASCII, an integer grid: many exact ties) and tests/fixtures/object_model.safetensors:
per case `{case}.indices` (K,) int32, `{case}.keypoints3d` (K + 1, 3), `{case}.corners3d` (8, 3),
`{case}.diameter` (1,), and metadata `{case}` = JSON {"mesh", "scale", "num_keypoints"}.

Run: /work/venv/bin/python tools/ref/gen_object_model.py   (numpy, safetensors)
"""
import json
import os

import numpy as np
from safetensors.numpy import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURES = os.path.join(HERE, "..", "..", "tests", "fixtures")


def sq_dist(points, q):
    d = (points - q).astype(np.float32)
    return ((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]).astype(np.float32)


def fps_init_center(points, k):
    """clean-pvnet's FPS with init_center=True, as indices."""
    pts = np.ascontiguousarray(points, np.float32)
    center = ((pts.max(0) + pts.min(0)) * np.float32(0.5)).astype(np.float32)
    running = sq_dist(pts, center)
    chosen = np.zeros(len(pts), bool)
    ties = 0

    def farthest():
        nonlocal ties
        cand = np.where(chosen, np.float32(-1), running)
        best = cand.max()
        if not best > 0:
            return 0  # every unchosen distance is 0: the C++ returns its initial index 0
        hits = np.flatnonzero(cand == best)
        ties += len(hits) > 1
        return int(hits[0])  # the first strict maximum

    out = []
    cur = farthest()
    for i in range(k):
        chosen[cur] = True
        out.append(cur)
        if i < k - 1:
            d = sq_dist(pts, pts[cur])
            lower = (~chosen) & (d < running)
            running[lower] = d[lower]
            cur = farthest()
    return np.array(out, np.int32), ties


def diameter(points):
    p = points.astype(np.float64)
    best = 0.0
    for s in range(0, len(p), 512):
        d = p[s:s + 512, None, :] - p[None, :, :]
        best = max(best, float(((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]).max()))
    return np.sqrt(best)


def model(points, k, scale):
    idx, ties = fps_init_center(points, k)
    lo, hi = points.min(0).astype(np.float64), points.max(0).astype(np.float64)
    center = (lo * scale + hi * scale) / 2.0
    kpts = np.concatenate([points[idx].astype(np.float64) * scale, center[None]], 0).astype(np.float32)
    corners = np.array([[(hi if i & 4 else lo)[0], (hi if i & 2 else lo)[1], (hi if i & 1 else lo)[2]]
                        for i in range(8)]) * scale
    return idx, kpts, corners.astype(np.float32), np.float32(diameter(points) * scale), ties


def ellipsoid(rng):
    """A deformed ellipsoid in millimetres (LINEMOD-sized), UV grid with poles."""
    nu, nv = 48, 48
    verts = [[0.0, 0.0, 1.0]]
    for j in range(1, nv + 1):
        theta = np.pi * j / (nv + 1)
        for i in range(nu):
            phi = 2 * np.pi * i / nu
            verts.append([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    verts.append([0.0, 0.0, -1.0])
    u = np.array(verts)
    theta = np.arccos(np.clip(u[:, 2], -1, 1))
    phi = np.arctan2(u[:, 1], u[:, 0])
    r = 1.0 + 0.18 * np.sin(3 * theta) * np.cos(2 * phi) + 0.07 * np.cos(5 * phi) + rng.normal(0, 0.004, len(u))
    xyz = (u * r[:, None] * [46.0, 31.0, 22.0] + [3.0, -2.0, 5.0]).astype(np.float32)
    normals = (u / np.linalg.norm(u, axis=1, keepdims=True)).astype(np.float32)
    colors = rng.integers(0, 256, (len(u), 3)).astype(np.uint8)
    faces = []
    ring = lambda j, i: 1 + (j - 1) * nu + (i % nu)
    for i in range(nu):
        faces.append([0, ring(1, i), ring(1, i + 1)])
        faces.append([len(u) - 1, ring(nv, i + 1), ring(nv, i)])
    for j in range(1, nv):
        for i in range(nu):
            a, b, c, d = ring(j, i), ring(j, i + 1), ring(j + 1, i), ring(j + 1, i + 1)
            faces += [[a, c, b], [b, c, d]]
    return xyz, normals, colors, np.array(faces, np.int32)


def write_binary_ply(path, xyz, normals, colors, faces):
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment posefuse tools/ref/gen_object_model.py\n"
        f"element vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    vt = np.dtype([("p", "<f4", 3), ("n", "<f4", 3), ("c", "u1", 3)])
    v = np.zeros(len(xyz), vt)
    v["p"], v["n"], v["c"] = xyz, normals, colors
    ft = np.dtype([("k", "u1"), ("i", "<i4", 3)])
    f = np.zeros(len(faces), ft)
    f["k"], f["i"] = 3, faces
    with open(path, "wb") as out:
        out.write(header.encode("ascii"))
        out.write(v.tobytes())
        out.write(f.tobytes())


def write_ascii_ply(path, xyz):
    with open(path, "w") as out:
        out.write(f"ply\nformat ascii 1.0\nelement vertex {len(xyz)}\n"
                  "property float x\nproperty float y\nproperty float z\nend_header\n")
        for p in xyz:
            out.write(f"{p[0]:g} {p[1]:g} {p[2]:g}\n")


def main():
    rng = np.random.default_rng(20)
    xyz, normals, colors, faces = ellipsoid(rng)
    write_binary_ply(os.path.join(FIXTURES, "object_model_ellipsoid.ply"), xyz, normals, colors, faces)
    # An integer grid (6 x 5 x 4), shuffled: the centre and many vertices tie exactly.
    grid = np.stack(np.meshgrid(np.arange(6), np.arange(5), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    grid = grid[rng.permutation(len(grid))].astype(np.float32)
    write_ascii_ply(os.path.join(FIXTURES, "object_model_grid.ply"), grid)

    tensors, meta = {}, {}
    cases = [
        ("ellipsoid", "object_model_ellipsoid.ply", xyz, 8, 0.001),
        ("ellipsoid_k12", "object_model_ellipsoid.ply", xyz, 12, 1.0),
        ("grid", "object_model_grid.ply", grid, 8, 0.01),
    ]
    for name, mesh, pts, k, scale in cases:
        idx, kpts, corners, diam, ties = model(pts, k, scale)
        if name == "grid":
            assert ties >= 3, ties  # the tie rule decides most steps here
        print(f"{name}: indices {idx.tolist()}, diameter {diam}, steps with ties {ties}")
        tensors[f"{name}.indices"] = idx
        tensors[f"{name}.keypoints3d"] = kpts
        tensors[f"{name}.corners3d"] = corners
        tensors[f"{name}.diameter"] = np.array([diam], np.float32)
        meta[name] = json.dumps({"mesh": mesh, "scale": scale, "num_keypoints": k})
    save_file(tensors, os.path.join(FIXTURES, "object_model.safetensors"), metadata=meta)


if __name__ == "__main__":
    main()
