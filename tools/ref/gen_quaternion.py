"""Golden fixture of posefuse-geometry's quaternion module (issue 17: VIFPE's pose as position +
log-quaternion), against SciPy's Rotation and MapNet's numpy `qlog` / `qexp`, in float64.

Cases: 64 seeded random rotations (scipy Rotation.random), half of them given on the w < 0
hemisphere, plus the identity, a 180-degree turn (w = 0), rotations of 1e-6 and 1e-9 rad, and
an unnormalised quaternion (x 3.7). For each: the quaternion as given (x, y, z, w), MapNet's
log of its w >= 0 form (`q[1:] * arccos(q[0]) / norm(q[1:])`), SciPy's rotation vector / 2
(the same map, exact near the identity where arccos cancels), `qexp` of that, the
rotation matrix; for consecutive pairs the angle between them in degrees
(`(Ra^-1 Rb).magnitude()`, SciPy).

Writes tests/fixtures/quaternion.safetensors (f64). Run: /work/venv/bin/python tools/ref/gen_quaternion.py
"""
import os

import numpy as np
from safetensors.numpy import save_file
from scipy.spatial.transform import Rotation

SEED = 17


def qlog(q_wxyz):
    q = q_wxyz / np.linalg.norm(q_wxyz)
    if q[0] < 0:
        q = -q
    n = np.linalg.norm(q[1:])
    return np.zeros(3) if n == 0 else q[1:] * np.arccos(np.clip(q[0], -1, 1)) / n


def qexp(w):
    n = np.linalg.norm(w)
    return np.concatenate([[np.cos(n)], np.sinc(n / np.pi) * w])


rots = Rotation.random(64, random_state=SEED).as_quat()  # (x, y, z, w)
rots[1::2] *= -1.0  # half on the w < 0 hemisphere
extra = [
    [0.0, 0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0, 0.0],
    Rotation.from_rotvec([1e-6, 0, 0]).as_quat(),
    Rotation.from_rotvec([0, -1e-9, 0]).as_quat(),
    3.7 * Rotation.from_rotvec([0.3, -0.2, 0.9]).as_quat(),
]
quats = np.vstack([rots, np.array(extra)])
logs = np.array([qlog(np.r_[q[3], q[:3]]) for q in quats])
# SciPy's rotation vector / 2: the log without arccos's cancellation near the identity.
half_rotvec = Rotation.from_quat(quats).as_rotvec() / 2
exps = np.array([qexp(w) for w in half_rotvec])  # (w, x, y, z): MapNet qexp of the exact log
mats = Rotation.from_quat(quats).as_matrix()
angles = np.array([
    (Rotation.from_quat(quats[i]).inv() * Rotation.from_quat(quats[i + 1])).magnitude()
    for i in range(len(quats) - 1)
])
t = {
    "quat_xyzw": quats,
    "log": logs,
    "half_rotvec": half_rotvec,
    "exp_wxyz": exps,
    "matrix": mats,
    "pair_angle_deg": np.degrees(angles),
}
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "quaternion.safetensors")
save_file({k: np.ascontiguousarray(v, dtype=np.float64) for k, v in t.items()}, path)
print(path, os.path.getsize(path), "bytes")
