"""Deterministic parameters shared with the engine (posefuse_engine::weights::seeded_tensor).

Element i of tensor `key`: splitmix64(fnv1a64(key) ^ seed, i) -> 24-bit uniform u -> r = 2u - 1,
scaled by role: 1-D *weight and *running_var -> 1 + 0.1 r; other 1-D -> 0.05 r; leading dim 1 -> 0.1 r;
otherwise r * sqrt(3 / fan_in). Keep the two implementations identical.
"""
import numpy as np

M64 = (1 << 64) - 1


def fnv1a64(key: str) -> int:
    h = 0xCBF29CE484222325
    for b in key.encode():
        h ^= b
        h = (h * 0x100000001B3) & M64
    return h


def seeded_tensor(key, shape, seed):
    shape = tuple(int(s) for s in shape)
    numel = int(np.prod(shape)) if shape else 1
    base = np.uint64(fnv1a64(key) ^ seed)
    with np.errstate(over="ignore"):
        i = np.arange(1, numel + 1, dtype=np.uint64)
        z = base + i * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    u = (z >> np.uint64(40)).astype(np.float32) / np.float32(1 << 24)
    r = np.float32(2.0) * u - np.float32(1.0)
    if len(shape) == 1:
        v = np.float32(1.0) + np.float32(0.1) * r if key.endswith(("weight", "running_var")) else np.float32(0.05) * r
    elif shape[0] == 1:
        v = np.float32(0.1) * r
    else:
        fan_in = max(numel // max(shape[0], 1), 1)
        v = r * np.float32(np.sqrt(np.float32(3.0) / np.float32(fan_in)))
    return v.astype(np.float32).reshape(shape)


SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


def synthetic_smpl(vertices, seed, shape_components=10, extra_joints=0):
    """A random body model in the SMPL file format (posefuse_models::smpl::synthetic_model
    builds the same tensors): the real SMPL kinematic tree, seeded template, blend shapes,
    regressors and sparse-ish skinning weights. Only elementwise f32 arithmetic on seeded
    tensors, so both implementations agree bit for bit."""
    v, j = vertices, len(SMPL_PARENTS)
    f32 = np.float32
    m = {
        "v_template": seeded_tensor("v_template", (v, 3), seed) * f32(0.5),
        "shapedirs": seeded_tensor("shapedirs", (v, 3, shape_components), seed) * f32(0.1),
        "posedirs": seeded_tensor("posedirs", (v, 3, 9 * (j - 1)), seed) * f32(0.1),
        "J_regressor": np.abs(seeded_tensor("J_regressor", (j, v), seed)) * (f32(2.0) / np.sqrt(f32(3 * v))),
        "weights": np.maximum(seeded_tensor("weights", (v, j), seed), f32(0.0)) * f32(0.5),
    }
    if extra_joints:
        m["J_regressor_extra"] = np.abs(seeded_tensor("J_regressor_extra", (extra_joints, v), seed)) * (
            f32(2.0) / np.sqrt(f32(3 * v)))
    return {k: x.astype(np.float32) for k, x in m.items()}, np.array(SMPL_PARENTS, dtype=np.int32)
