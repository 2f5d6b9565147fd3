"""Golden fixture for Graph::colorize_depth (mm-PVNet's depth colourisation): a NumPy
implementation of the definition in float32, every step in the engine's order and rounding,
and OpenCV's own cv2.applyColorMap(u, cv2.COLORMAP_JET) for the colours.

Definition (rustdoc of Graph::colorize_depth):
1. n, Σx, Σy of the foreground (mask > threshold) as exact integers; cx = f32(Σx) / f32(n)
   (IEEE float32 conversion and division, to nearest, ties to even).
2. Among foreground pixels with a valid depth (finite, > 0) the K nearest the centroid by
   fl(fl(dx²) + fl(dy²)) in float32, ties to the smaller row-major index; d_ref = their depths
   summed in float32 in that order, / f32(count); found = count > 0 (d_ref = 0 otherwise).
3. d = depth where valid, else 0; rel = clip(d − d_ref, −D/2, D); u = rint((rel + D/2) · s)
   (ties to even, as OpenCV's saturate_cast), s = f32(255 / f32(1.5 D)); jet(u), RGB.

Cases (B = 4 at 96 × 128): 0 a blob symmetric about a half-integer centroid (distances tie in
fours; K = 10 cuts a tie) with realistic depths, zero-depth holes near the centroid, NaN, Inf
and negative depths around it, a soft mask with values at exactly the threshold; 1 an empty
mask; 2 a mask whose pixels all lack depth; 3 an off-centre mask with only 7 valid depths.

Writes tests/fixtures/depth_colorize.safetensors: `mask`, `depth` (B, H, W) f32, `level`
(B, H, W) u8 (u), `image` (B, 3, H, W) u8 (RGB), `reference` (B, 2) f32 ([d_ref, found]),
`jet` (256, 3) u8 (cv2's COLORMAP_JET, RGB); metadata `options` (diameter, mask_threshold,
neighbours).

Run: python tools/ref/gen_depth_colorize.py   (numpy, opencv-python, safetensors)
"""
import json
import os

import cv2
import numpy as np
from safetensors.numpy import save_file

f32 = np.float32
B, H, W = 4, 96, 128
D, THR, K = f32(0.15), f32(0.5), 10
rng = np.random.default_rng(5)


def colorize(mask, depth):
    h, w = mask.shape
    fg = mask > THR
    ys, xs = np.nonzero(fg)
    n = len(xs)
    cx = cy = f32(0)
    if n:
        sx, sy = int(xs.sum()), int(ys.sum())
        assert sx < 2**32 and sy < 2**32
        cx = f32(f32(sx) / f32(n))
        cy = f32(f32(sy) / f32(n))
    valid = np.isfinite(depth) & (depth > 0)
    ys2, xs2 = np.nonzero(fg & valid)
    dx = xs2.astype(f32) - cx
    dy = ys2.astype(f32) - cy
    d2 = (dx * dx) + (dy * dy)
    assert d2.dtype == f32
    index = ys2 * w + xs2
    chosen = index[np.lexsort((index, d2))][:K]
    s = f32(0)
    for i in chosen:
        s = f32(s + depth.flat[i])
    d_ref = f32(s / f32(len(chosen))) if len(chosen) else f32(0)
    d = np.where(valid, depth, f32(0)).astype(f32)
    half = f32(D / f32(2))
    scale = f32(f32(255) / f32(f32(1.5) * D))
    rel = np.clip(d - d_ref, -half, D).astype(f32)
    t = (rel + half).astype(f32)
    level = np.clip(np.rint((t * scale).astype(f32)), 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(level, cv2.COLORMAP_JET)
    rgb = bgr[..., ::-1].transpose(2, 0, 1)
    return level, np.ascontiguousarray(rgb), np.array([d_ref, f32(len(chosen) > 0)], f32), len(chosen)


yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
mask = np.zeros((B, H, W), f32)
depth = np.zeros((B, H, W), f32)
for b in range(B):
    # A table plane 1.1 m away, tilted, with sensor noise and dropouts.
    plane = 1.1 + 0.002 * (yy - H / 2) + rng.normal(0, 0.003, (H, W))
    plane[rng.random((H, W)) < 0.03] = 0
    depth[b] = plane.astype(f32)

# 0: an ellipse symmetric about (63.5, 47.5) with an object bump; holes at the centre.
e = ((xx - 63.5) / 30) ** 2 + ((yy - 47.5) / 20) ** 2
soft = np.clip(1.5 - e, 0, 1)
mask[0] = np.where(e <= 1, np.maximum(soft, 0.75), 0).astype(f32)
# Exactly the threshold: background. Mirrored in x only, so counting them (>= instead of >)
# would move cy off 47.5 and change the nearest pixels.
mask[0, 2, 40:48] = 0.5
mask[0, 2, 80:88] = 0.5
bump = 0.95 - 0.06 * np.sqrt(np.clip(1 - e, 0, 1)) + rng.normal(0, 0.002, (H, W))
depth[0] = np.where(e <= 1, bump, depth[0]).astype(f32)
# Nearest the centroid: 4 pixels at d² = 0.5, one without depth; then 8 at d² = 2.5, of
# which K = 10 takes the 7 with the smallest indices.
depth[0, 47, 63] = 0
depth[0, 46, 62] = 0  # in the d² = 4.5 ring
depth[0, 5, 5], depth[0, 5, 6], depth[0, 6, 5] = np.nan, np.inf, -0.4
depth[0, 50, 70] = np.nan  # inside the mask: invalid, drawn as d = 0
# 1: empty mask.
# 2: a mask with no valid depth under it.
r2 = ((xx - 90) / 12) ** 2 + ((yy - 30) / 9) ** 2 <= 1
mask[2] = r2.astype(f32)
depth[2][r2] = 0
# 3: an off-centre blob with 7 valid depths.
r3 = ((xx - 20.3) / 9) ** 2 + ((yy - 70.6) / 14) ** 2 <= 1
mask[3] = r3.astype(f32)
depth[3][r3] = 0
ys3, xs3 = np.nonzero(r3)
pick = rng.choice(len(xs3), 7, replace=False)
depth[3][ys3[pick], xs3[pick]] = rng.uniform(0.6, 0.7, 7).astype(f32)

levels, images, refs = [], [], []
for b in range(B):
    level, rgb, ref, count = colorize(mask[b], depth[b])
    print(f"case {b}: d_ref {ref[0]:.6f}, found {int(ref[1])}, {count} neighbours")
    levels.append(level)
    images.append(rgb)
    refs.append(ref)
assert refs[1][1] == 0 and refs[2][1] == 0 and refs[0][1] == 1 and refs[3][1] == 1

jet = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(256, 1), cv2.COLORMAP_JET)[:, 0, ::-1]
tensors = {
    "mask": mask,
    "depth": depth,
    "level": np.stack(levels),
    "image": np.stack(images),
    "reference": np.stack(refs),
    "jet": np.ascontiguousarray(jet),
}
meta = {"options": json.dumps({"diameter": float(D), "mask_threshold": float(THR), "neighbours": K})}
path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "depth_colorize.safetensors")
save_file(tensors, path, metadata=meta)
print(path, os.path.getsize(path), "bytes")
