"""Golden fixture for models::object_input: DenseFusion's LINEMOD input preparation
(j96w/DenseFusion datasets/linemod/dataset.py: `get_bbox`, the `choose` wrap padding, the
back-projection, torchvision's Normalize on 0-255 values), rewritten here from that code.

A synthetic 480 x 640 frame both sides compute from integer formulas (`frame()`): RGB
`(3 v + 5 u + 70 c) % 256`, depth in mm `500 + (7 v + 11 u) % 300` with holes where
`(v + u) % 13 == 0`, the object an ellipse. Writes tests/fixtures/object_input.safetensors:
`boxes` (K, 4) i32 [x, y, w, h] (edges, zero and exact-multiple sides) and `crops` (K, 4) i32
(rmin, rmax, cmin, cmax) from `get_bbox`; for the ellipse's box: `choose` (N = 500, i32: the
mask has fewer pixels, so wrap-padded), `cloud` (N, 3) and `image_crop` (3, h, w). Metadata:
`ellipse` (centre and radii), `num_points`, `intrinsics` (LINEMOD's).

Run: python tools/ref/gen_object_input.py
"""
import json
import os
import sys

import numpy as np
import torch
from torchvision import transforms

sys.path.insert(0, os.path.dirname(__file__))
from gen_densefusion import save  # noqa: E402

H, W = 480, 640
BORDERS = [-1, 40, 80, 120, 160, 200, 240, 280, 320, 360, 400, 440, 480, 520, 560, 600, 640, 680]
CAM = dict(cx=325.26110, cy=242.04899, fx=572.41140, fy=573.57043)
ELLIPSE = (300, 200, 9, 7)  # centre u, v; radii u, v (about 200 pixels: fewer than N)
NUM = 500
BOXES = [[290, 190, 21, 15], [0, 0, 10, 10], [630, 470, 30, 30], [-20, -5, 60, 100], [100, 100, 40, 80],
         [100, 100, 0, 0], [5, 400, 639, 79], [200, 50, 333, 377], [600, 10, 39, 41], [320, 240, 1, 1]]


def get_bbox(bbox):
    """dataset.py's get_bbox, as written there (480 x 640)."""
    bbx = [bbox[1], bbox[1] + bbox[3], bbox[0], bbox[0] + bbox[2]]
    bbx[0] = max(bbx[0], 0)
    bbx[1] = 479 if bbx[1] >= 480 else bbx[1]
    bbx[2] = max(bbx[2], 0)
    bbx[3] = 639 if bbx[3] >= 640 else bbx[3]
    rmin, rmax, cmin, cmax = bbx
    r_b = rmax - rmin
    for tt in range(len(BORDERS)):
        if BORDERS[tt] < r_b < BORDERS[tt + 1]:
            r_b = BORDERS[tt + 1]
            break
    c_b = cmax - cmin
    for tt in range(len(BORDERS)):
        if BORDERS[tt] < c_b < BORDERS[tt + 1]:
            c_b = BORDERS[tt + 1]
            break
    center = [int((rmin + rmax) / 2), int((cmin + cmax) / 2)]
    rmin, rmax = center[0] - int(r_b / 2), center[0] + int(r_b / 2)
    cmin, cmax = center[1] - int(c_b / 2), center[1] + int(c_b / 2)
    if rmin < 0:
        rmax, rmin = rmax - rmin, 0
    if cmin < 0:
        cmax, cmin = cmax - cmin, 0
    if rmax > 480:
        rmin, rmax = rmin - (rmax - 480), 480
    if cmax > 640:
        cmin, cmax = cmin - (cmax - 640), 640
    return rmin, rmax, cmin, cmax


def frame():
    v, u = np.mgrid[0:H, 0:W]
    rgb = np.stack([(3 * v + 5 * u + 70 * c) % 256 for c in range(3)], -1).astype(np.uint8)
    depth = (500 + (7 * v + 11 * u) % 300).astype(np.uint16)
    depth[(v + u) % 13 == 0] = 0
    cu, cv, ru, rv = ELLIPSE
    label = ((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2 <= 1.0
    return rgb, depth, label


def main():
    rgb, depth, label = frame()
    crops = [get_bbox(b) for b in BOXES]
    ys, xs = np.nonzero(label)
    box = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
    rmin, rmax, cmin, cmax = get_bbox(box)
    mask = label & (depth != 0)
    choose = mask[rmin:rmax, cmin:cmax].flatten().nonzero()[0]
    assert 0 < len(choose) < NUM, len(choose)
    choose = np.pad(choose, (0, NUM - len(choose)), "wrap")
    xmap = np.array([[j for _ in range(W)] for j in range(H)])
    ymap = np.array([[i for i in range(W)] for _ in range(H)])
    d = depth[rmin:rmax, cmin:cmax].flatten()[choose][:, np.newaxis].astype(np.float32)
    xm = xmap[rmin:rmax, cmin:cmax].flatten()[choose][:, np.newaxis].astype(np.float32)
    ym = ymap[rmin:rmax, cmin:cmax].flatten()[choose][:, np.newaxis].astype(np.float32)
    cloud = np.concatenate(((ym - CAM["cx"]) * d / CAM["fx"], (xm - CAM["cy"]) * d / CAM["fy"], d), 1) / 1000.0
    norm = transforms.Normalize(mean=[0.485, 0.456, 0.406], std=[0.229, 0.224, 0.225])
    img = np.transpose(rgb, (2, 0, 1))[:, rmin:rmax, cmin:cmax]
    image_crop = norm(torch.from_numpy(img.astype(np.float32)))
    t = {
        "boxes": torch.tensor(BOXES + [box], dtype=torch.int32),
        "crops": torch.tensor(crops + [(rmin, rmax, cmin, cmax)], dtype=torch.int32),
        "choose": torch.from_numpy(choose.astype(np.int32)),
        "cloud": torch.from_numpy(cloud.astype(np.float32)),
        "image_crop": image_crop.contiguous(),
    }
    meta = {"ellipse": json.dumps(ELLIPSE), "num_points": str(NUM),
            "intrinsics": json.dumps([CAM["fx"], CAM["fy"], CAM["cx"], CAM["cy"]])}
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "object_input.safetensors")
    save(t, path, meta)
    print("crops", crops, "ellipse box", box, "->", (rmin, rmax, cmin, cmax), "mask pixels", int(mask.sum()))
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
