"""HMR2.0's person crop, transcribed from 4D-Humans' ViTDetDataset.__getitem__ (box centre,
expand_to_aspect_ratio to 192:256, square of the larger side, skimage gaussian anti-alias
blur when size / 256 / 2 > 1.1, gen_trans_from_patch_cv, cv2.warpAffine INTER_LINEAR with a
zero border, ImageNet normalisation) and HMR2's forward cut to columns 32:-32.

The frame is RGB (HMR2 reads BGR and flips the patch; the same numbers). `float_frame=True`
warps the frame as float32, as posefuse does; `False` warps the uint8 frame as HMR2 does
when it does not blur (OpenCV's fixed-point path), to measure that difference.

Also the synthetic test frame the Rust tests rebuild from the same integer formula.
"""
import cv2
import numpy as np
from skimage.filters import gaussian

MEAN = 255.0 * np.array([0.485, 0.456, 0.406])
STD = 255.0 * np.array([0.229, 0.224, 0.225])


def synthetic_frame(h, w):
    """uint8 (h, w, 3): ((5x + 3y + 70c) xor (xy >> 4)) & 255 (tests/common: synthetic_frame)."""
    y, x, c = np.meshgrid(np.arange(h), np.arange(w), np.arange(3), indexing="ij")
    return (((5 * x + 3 * y + 70 * c) ^ ((x * y) >> 4)) & 255).astype(np.uint8)


def box_geometry(bbox):
    x0, y0, x1, y1 = [float(v) for v in bbox]
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    w, h = x1 - x0, y1 - y0
    if h / w < 256 / 192:  # expand_to_aspect_ratio(.., [192, 256])
        h = max(w * 256 / 192, h)
    else:
        w = max(h * 192 / 256, w)
    return cx, cy, max(w, h)


def box_transform(cx, cy, size, patch=256):
    src = np.float32([[cx, cy], [cx, cy + size * 0.5], [cx + size * 0.5, cy]])
    dst = np.float32([[patch * 0.5, patch * 0.5], [patch * 0.5, patch], [patch, patch * 0.5]])
    return cv2.getAffineTransform(src, dst)


def hmr2_crop(frame, bbox, float_frame=True):
    """(3, 256, 192) float32 backbone input and a dict of the crop's numbers."""
    cx, cy, size = box_geometry(bbox)
    img = frame.astype(np.float32) if float_frame else frame.copy()
    down = size / 256 / 2.0
    sigma = 0.0
    if down > 1.1:
        sigma = (down - 1) / 2
        img = gaussian(img, sigma=sigma, channel_axis=2, preserve_range=True)
    m = box_transform(cx, cy, size)
    patch = cv2.warpAffine(img, m, (256, 256), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out = (patch.transpose(2, 0, 1).astype(np.float64) - MEAN[:, None, None]) / STD[:, None, None]
    info = {"center": [cx, cy], "size": size, "sigma": sigma, "m": [float(v) for v in m.reshape(-1)]}
    return np.ascontiguousarray(out[:, :, 32:-32]).astype(np.float32), info


def cam_crop_to_full(cam, cx, cy, size, img_w, img_h, focal):
    bs = size * cam[..., 0] + 1e-9
    return np.stack([2 * (cx - img_w / 2.0) / bs + cam[..., 1], 2 * (cy - img_h / 2.0) / bs + cam[..., 2],
                     2 * focal / bs], -1)
