"""Golden fixture for Graph::project_points and Graph::depth_image: a LiDAR-like cloud moved
by a rigid extrinsic and projected by a pinhole camera (cv2.projectPoints without distortion
is the same formula), and the nearest-depth image (np.minimum.at over the rounded pixels),
in float64.

Writes tests/fixtures/projection.safetensors: `points` (1, N, 3), `camera` (20,) = fx, fy,
cx, cy, extrinsic row-major, `projected` (1, N, 3) = u, v, z (NaN u, v behind the near plane),
`depth` (1, H, W) (0 where no point lands).

Run: python tools/ref/gen_projection.py   (numpy, scipy, safetensors)
"""
import os

import numpy as np
from scipy.spatial.transform import Rotation
from safetensors.numpy import save_file

rng = np.random.default_rng(2)
N, H, W, NEAR = 3000, 48, 64, 0.1
pts = np.concatenate([rng.uniform([-3, -2, 0.5], [3, 2, 8], (N - 200, 3)), rng.uniform([-1, -1, -3], [1, 1, 0.05], (200, 3))])
pts = pts.astype(np.float32)
R = Rotation.from_rotvec([0.05, -0.1, 0.02]).as_matrix()
t = np.array([0.1, -0.05, 0.2])
E = np.eye(4)
E[:3, :3], E[:3, 3] = R, t
K = np.array([60.0, 58.0, 31.5, 23.5])
camera = np.concatenate([K, E.reshape(-1)]).astype(np.float32)
c = pts.astype(np.float64) @ camera[4:].reshape(4, 4)[:3, :3].astype(np.float64).T + camera[4:].reshape(4, 4)[:3, 3]
u = K[0] * c[:, 0] / c[:, 2] + K[2]
v = K[1] * c[:, 1] / c[:, 2] + K[3]
front = c[:, 2] > NEAR
proj = np.stack([np.where(front, u, np.nan), np.where(front, v, np.nan), c[:, 2]], 1)
depth = np.full((H, W), np.inf)
ix, iy = np.floor(u + 0.5), np.floor(v + 0.5)
ok = front & (ix >= 0) & (iy >= 0) & (ix < W) & (iy < H)
np.minimum.at(depth, (iy[ok].astype(int), ix[ok].astype(int)), c[ok, 2])
depth[np.isinf(depth)] = 0
tensors = {"points": pts[None], "camera": camera, "projected": proj[None].astype(np.float32),
           "depth": depth[None].astype(np.float32)}
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "projection.safetensors")
save_file(tensors, path, metadata={"near": str(NEAR)})
print(os.path.getsize(path), "bytes;", int((depth > 0).sum()), "pixels hit of", H * W)
