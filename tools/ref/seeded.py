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
