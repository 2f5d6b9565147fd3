"""NumPy reference for MediaPipe's legacy Pose pipeline (static-image mode, CPU graph), the spec that
posefuse's Rust/wgpu BlazePose pipeline is checked against. Only the two networks run in LiteRT
(built-in op resolver, no XNNPACK, as tools/ref/gen_tflite.py); everything around them is
NumPy, written from MediaPipe's public calculators and graphs (not copied) and verified against
the released `mediapipe` 0.10.21 wheel (see `compare` and tools/ref/mp_wheel_capture.py).

    python tools/ref/blazepose_ref.py [--xnnpack]    # runs the cases, compares with the wheel

Pipeline (pose_landmark_cpu.binarypb as expanded by the 0.10.21 wheel; each function below names
the calculator it reproduces):

  image u8 RGB (H, W)
   -> detector_input      ImageToTensorCalculator 224 x 224, keep aspect (letterbox), [-1, 1], zero border
   -> detector (LiteRT)   (1, 2254, 12) boxes, (1, 2254, 1) logits
   -> ssd_anchors         SsdAnchorsCalculator
   -> decode_detections   TensorsToDetectionsCalculator
   -> weighted_nms        NonMaxSuppressionCalculator (WEIGHTED, IoU 0.3)
   -> remove_letterbox    DetectionLetterboxRemovalCalculator; the first detection is used
   -> detection_to_roi    AlignmentPointsRectsCalculator + RectTransformationCalculator
   -> landmark_input      ImageToTensorCalculator 256 x 256, keep aspect, [0, 1], replicate border
   -> landmark model      (1, 195) landmarks, (1, 1) pose flag, (1, 256, 256, 1) segmentation
                          logits, (1, 64, 64, 39) heatmap logits, (1, 117) world landmarks
   -> decode_landmarks    TensorsToLandmarksCalculator (39 x 5)
   -> refine_landmarks    RefineLandmarksFromHeatmapCalculator (kernel 9, see KERNEL_SIZE)
   -> project_landmarks   LandmarkLetterboxRemovalCalculator + LandmarkProjectionCalculator
   -> project_world       WorldLandmarkProjectionCalculator
   -> segmentation_mask   TensorsToSegmentationCalculator (sigmoid) + InverseMatrixCalculator +
                          WarpAffineCalculator (to the frame size, zero border)

Floating point: MediaPipe computes the geometry in float32 (C++ `float`), OpenCV's geometry in
float64; the functions below keep those precisions (np.float32 / np.float64), so the results
reproduce MediaPipe to the last bit in most places (exceptions, measured: see compare()).

The image warps are OpenCV 4's (the wheel embeds OpenCV 4.10.0, built without IPP): see
`warp_perspective_u8` and `warp_affine_f32` for the exact fixed-point convention.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
F32 = np.float32
F64 = np.float64

# --- constants (from the wheel's expanded graph, see mp_wheel_capture.py / the report) ---------
DET_SIZE = 224                  # detector input, square
DET_RANGE = (-1.0, 1.0)
LM_SIZE = 256                   # landmark model input, square
LM_RANGE = (0.0, 1.0)
HM_SIZE = 64                    # heatmap side
NUM_LANDMARKS = 39              # 33 pose + 6 auxiliary
ANCHOR_OPTIONS = dict(num_layers=5, min_scale=0.1484375, max_scale=0.75, input_size=224,
                      anchor_offset=0.5, strides=(8, 16, 32, 32, 32), aspect_ratios=(1.0,),
                      fixed_anchor_size=True, interpolated_scale_aspect_ratio=1.0,
                      reduce_boxes_in_lowest_layer=False)
NUM_BOXES = 2254
BOX_SCALE = 224.0               # x_scale = y_scale = w_scale = h_scale
SCORE_CLIP = 100.0
MIN_SCORE = 0.5                 # posedetectioncpu__TensorsToDetectionsCalculator.min_score_thresh
                                # (Pose(min_detection_confidence=0.5); the .pbtxt default is 0.2)
NMS_IOU = 0.3
ROI_SCALE = 1.25
ROI_TARGET_ANGLE_DEG = 90.0
KERNEL_SIZE = 9                 # RefineLandmarksFromHeatmapCalculatorOptions default; the wheel's
                                # graph leaves the options empty (the .pbtxt on GitHub says 7)
MIN_CONFIDENCE_TO_REFINE = 0.5
PRESENCE_THRESHOLD = 0.5        # ThresholdingCalculator (Pose(min_tracking_confidence=0.5))

INTER_BITS = 5                  # OpenCV: sub-pixel positions in 1/32 pixel
INTER_TAB_SIZE = 1 << INTER_BITS
REMAP_COEF_BITS = 15            # OpenCV: fixed-point bilinear weights, sum 2^15
AB_BITS = 10                    # OpenCV warpAffine: coordinates in 1/1024 pixel first

MODEL_DIR = os.environ.get("BLAZEPOSE_DIR", os.path.join("/work/wt-tflite/target/blazepose"))


# =============================================================================================
# OpenCV 4 warps, bit-exact
# =============================================================================================

def _round_half_even_int(v):
    """saturate_cast<int>(double): cvRound, i.e. round half to even (lrint), then saturate."""
    return np.clip(np.rint(v), -2.0 ** 31, 2.0 ** 31 - 1).astype(np.int64)


def box_points(cx, cy, w, h, angle_deg):
    """cv::RotatedRect::points (cv::boxPoints): 4 corners, float32, in this order:
    0 = (-w/2, +h/2) rotated ("bottom-left" at angle 0), 1 = (-w/2, -h/2) (top-left),
    2 = 2c - p0 (top-right), 3 = 2c - p1 (bottom-right). b = f32(cos(deg * pi/180)) * 0.5,
    a = f32(sin(..)) * 0.5 (cos/sin in double, the angle float32 promoted), then
    p0 = (cx - a h - b w, cy + b h - a w), p1 = (cx + a h - b w, cy - b h - a w)."""
    cx, cy, w, h, angle_deg = F32(cx), F32(cy), F32(w), F32(h), F32(angle_deg)
    ang = F64(angle_deg) * np.pi / 180.0
    b = F32(np.cos(ang)) * F32(0.5)
    a = F32(np.sin(ang)) * F32(0.5)
    p0 = (cx - a * h - b * w, cy + b * h - a * w)
    p1 = (cx + a * h - b * w, cy - b * h - a * w)
    p2 = (F32(2) * cx - p0[0], F32(2) * cy - p0[1])
    p3 = (F32(2) * cx - p1[0], F32(2) * cy - p1[1])
    return np.array([p0, p1, p2, p3], dtype=F32)


def _lu_solve(a, b):
    """OpenCV's LUImpl (cv::solve with DECOMP_LU, n > 3): Gaussian elimination with partial
    pivoting (first row with the strictly largest |pivot|), row update A[j] += (A[j,i] * (-1/A[i,i]))
    * A[i], then back substitution s = b[i] - sum_k A[i,k] x[k] (k ascending), x[i] = s / A[i,i];
    all in float64, scalar by scalar (no fused multiply-add)."""
    a = [[F64(v) for v in row] for row in a]
    b = [F64(v) for v in b]
    m = len(b)
    for i in range(m):
        k = i
        for j in range(i + 1, m):
            if abs(a[j][i]) > abs(a[k][i]):
                k = j
        if k != i:
            a[i], a[k] = a[k], a[i]
            b[i], b[k] = b[k], b[i]
        d = F64(-1.0) / a[i][i]
        for j in range(i + 1, m):
            alpha = a[j][i] * d
            for kk in range(i + 1, m):
                a[j][kk] = a[j][kk] + alpha * a[i][kk]
            b[j] = b[j] + alpha * b[i]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for kk in range(i + 1, m):
            s = s - a[i][kk] * b[kk]
        b[i] = s / a[i][i]
    return b


def perspective_transform(src, dst):
    """cv::getPerspectiveTransform(src, dst, DECOMP_LU) for float32 points: the 8 x 8 system
    a[i] = (sx, sy, 1, 0, 0, 0, -sx*dx, -sy*dx), a[i+4] = (0, 0, 0, sx, sy, 1, -sx*dy, -sy*dy),
    b = (dx..., dy...), where the products -sx*dx are float32 products; solved by _lu_solve;
    M[2,2] = 1. Returns the 3 x 3 float64 matrix (src -> dst)."""
    src = np.asarray(src, F32)
    dst = np.asarray(dst, F32)
    a = np.zeros((8, 8), F64)
    bb = np.zeros(8, F64)
    for i in range(4):
        sx, sy, dx, dy = src[i, 0], src[i, 1], dst[i, 0], dst[i, 1]
        a[i, 0] = a[i + 4, 3] = sx
        a[i, 1] = a[i + 4, 4] = sy
        a[i, 2] = a[i + 4, 5] = 1.0
        a[i, 6] = -(sx * dx)
        a[i, 7] = -(sy * dx)
        a[i + 4, 6] = -(sx * dy)
        a[i + 4, 7] = -(sy * dy)
        bb[i] = dx
        bb[i + 4] = dy
    x = _lu_solve(a, bb)
    return np.array(x + [1.0], F64).reshape(3, 3)


def invert3x3(m):
    """cv::invert(DECOMP_LU) of a 3 x 3 double matrix: OpenCV's closed form, float64, scalar:
    d = m00 (m11 m22 - m12 m21) - m01 (m10 m22 - m12 m20) + m02 (m10 m21 - m11 m20), d = 1/d,
    t00 = (m11 m22 - m12 m21) d, t01 = (m02 m21 - m01 m22) d, t02 = (m01 m12 - m02 m11) d,
    t10 = (m12 m20 - m10 m22) d, t11 = (m00 m22 - m02 m20) d, t12 = (m02 m10 - m00 m12) d,
    t20 = (m10 m21 - m11 m20) d, t21 = (m01 m20 - m00 m21) d, t22 = (m00 m11 - m01 m10) d."""
    s = [[F64(v) for v in r] for r in m]
    d = (s[0][0] * (s[1][1] * s[2][2] - s[1][2] * s[2][1])
         - s[0][1] * (s[1][0] * s[2][2] - s[1][2] * s[2][0])
         + s[0][2] * (s[1][0] * s[2][1] - s[1][1] * s[2][0]))
    d = F64(1.0) / d
    t = [(s[1][1] * s[2][2] - s[1][2] * s[2][1]) * d, (s[0][2] * s[2][1] - s[0][1] * s[2][2]) * d,
         (s[0][1] * s[1][2] - s[0][2] * s[1][1]) * d, (s[1][2] * s[2][0] - s[1][0] * s[2][2]) * d,
         (s[0][0] * s[2][2] - s[0][2] * s[2][0]) * d, (s[0][2] * s[1][0] - s[0][0] * s[1][2]) * d,
         (s[1][0] * s[2][1] - s[1][1] * s[2][0]) * d, (s[0][1] * s[2][0] - s[0][0] * s[2][1]) * d,
         (s[0][0] * s[1][1] - s[0][1] * s[1][0]) * d]
    return np.array(t, F64).reshape(3, 3)


def _bilinear_fixed_u8(src, sx, sy, ax, ay, border):
    """OpenCV remap INTER_LINEAR for u8 with the 1/32 sub-pixel table: taps (sx, sy), (sx+1, sy),
    (sx, sy+1), (sx+1, sy+1); integer weights w = (32-ax)(32-ay)*32, ax(32-ay)*32, (32-ax)ay*32,
    ax*ay*32 (sum 2^15, exact); out = (sum w*v + 2^14) >> 15. Taps outside the image: border
    'replicate' clamps the coordinate, 'zero' reads 0."""
    hs, ws = src.shape[:2]
    out = np.zeros(sx.shape + src.shape[2:], np.int64)
    wts = [((32 - ax) * (32 - ay)) * 32, (ax * (32 - ay)) * 32, ((32 - ax) * ay) * 32, (ax * ay) * 32]
    for (dx, dy), w in zip(((0, 0), (1, 0), (0, 1), (1, 1)), wts):
        xx, yy = sx + dx, sy + dy
        inside = (xx >= 0) & (xx < ws) & (yy >= 0) & (yy < hs)
        v = src[np.clip(yy, 0, hs - 1), np.clip(xx, 0, ws - 1)].astype(np.int64)
        if border == "zero":
            v = np.where(inside[..., None] if v.ndim > inside.ndim else inside, v, 0)
        out += (w[..., None] if v.ndim > w.ndim else w) * v
    return ((out + (1 << (REMAP_COEF_BITS - 1))) >> REMAP_COEF_BITS).clip(0, 255).astype(np.uint8)


def warp_perspective_u8(src, m_fwd, size, border):
    """cv::warpPerspective(src, dst, M, (size, size), INTER_LINEAR, border) on a u8 H x W x C image,
    OpenCV 4 (<= 4.10) fixed-point path:
      Minv = invert3x3(M) (M maps source pixels to destination pixels);
      destination processed in blocks of 64 columns x 16 rows; for dst pixel (x, y) in the block
      starting at column x0:  X0 = Minv00 x0 + Minv01 y + Minv02, Y0 = ..., W0 = Minv20 x0 + Minv21 y + Minv22,
      W = W0 + Minv20 (x - x0), W = 32 / W (0 if W == 0),
      X = rint((X0 + Minv00 (x - x0)) * W), Y = rint((Y0 + Minv10 (x - x0)) * W)  [float64, half-even],
      sx = X >> 5, ax = X & 31 (floor division: sx is the tap left of the point), same for y;
    then the fixed-point bilinear of _bilinear_fixed_u8. Pixel centres are at integer coordinates
    (no half-pixel shift): the source point of dst pixel (x, y) is Minv (x, y, 1)."""
    minv = invert3x3(m_fwd)
    ys, xs = np.mgrid[0:size, 0:size]
    xb = (xs // 64) * 64
    x1 = (xs - xb).astype(F64)
    xb = xb.astype(F64)
    yy = ys.astype(F64)
    m = minv.reshape(-1)
    x0 = m[0] * xb + m[1] * yy + m[2]
    y0 = m[3] * xb + m[4] * yy + m[5]
    w0 = m[6] * xb + m[7] * yy + m[8]
    w = w0 + m[6] * x1
    w = np.where(w != 0, INTER_TAB_SIZE / np.where(w != 0, w, 1.0), 0.0)
    X = _round_half_even_int((x0 + m[0] * x1) * w)
    Y = _round_half_even_int((y0 + m[3] * x1) * w)
    return _bilinear_fixed_u8(src, X >> INTER_BITS, Y >> INTER_BITS, X & (INTER_TAB_SIZE - 1),
                              Y & (INTER_TAB_SIZE - 1), border)


def warp_affine_f32(src, a, out_w, out_h):
    """cv::warpAffine(src, dst, A, (out_w, out_h), INTER_LINEAR | WARP_INVERSE_MAP, BORDER_CONSTANT 0)
    on a float32 H x W image; A (2 x 3, float32 values, used as float64) maps dst -> src pixels.
    OpenCV 4 fixed-point coordinates: adelta[x] = rint(A00 x 1024), bdelta[x] = rint(A10 x 1024),
    X0 = rint((A01 y + A02) 1024) + 16, Y0 = rint((A11 y + A12) 1024) + 16,
    X = (X0 + adelta[x]) >> 5, Y = (Y0 + bdelta[x]) >> 5 (1/32 pixel), sx = X >> 5, ax = X & 31;
    float weights (1-ax/32)(1-ay/32), ... (exact in float32) and the float32 sum
    ((v00 w00 + v01 w01) + v10 w10) + v11 w11, taps outside the source reading 0."""
    a = np.asarray(a, F32).astype(F64).reshape(-1)
    scale = float(1 << AB_BITS)
    xs = np.arange(out_w, dtype=F64)
    ys = np.arange(out_h, dtype=F64)
    adelta = _round_half_even_int(a[0] * xs * scale)
    bdelta = _round_half_even_int(a[3] * xs * scale)
    rd = (1 << AB_BITS) // INTER_TAB_SIZE // 2
    X0 = _round_half_even_int((a[1] * ys + a[2]) * scale) + rd
    Y0 = _round_half_even_int((a[4] * ys + a[5]) * scale) + rd
    X = (X0[:, None] + adelta[None, :]) >> (AB_BITS - INTER_BITS)
    Y = (Y0[:, None] + bdelta[None, :]) >> (AB_BITS - INTER_BITS)
    sx, sy = X >> INTER_BITS, Y >> INTER_BITS
    ax = (X & (INTER_TAB_SIZE - 1)).astype(F32) / F32(INTER_TAB_SIZE)
    ay = (Y & (INTER_TAB_SIZE - 1)).astype(F32) / F32(INTER_TAB_SIZE)
    hs, ws = src.shape
    def tap(dx, dy):
        xx, yy = sx + dx, sy + dy
        inside = (xx >= 0) & (xx < ws) & (yy >= 0) & (yy < hs)
        return np.where(inside, src[np.clip(yy, 0, hs - 1), np.clip(xx, 0, ws - 1)], F32(0)).astype(F32)
    w00 = (F32(1) - ay) * (F32(1) - ax)
    w01 = (F32(1) - ay) * ax
    w10 = ay * (F32(1) - ax)
    w11 = ay * ax
    return (((tap(0, 0) * w00 + tap(1, 0) * w01) + tap(0, 1) * w10) + tap(1, 1) * w11).astype(F32)


# =============================================================================================
# ImageToTensorCalculator
# =============================================================================================

def image_roi(width, height, rect=None):
    """GetRoi: the ROI in pixels, float32: (x_center*W, y_center*H, width*W, height*H, rotation);
    without a rect the whole image (0.5 W, 0.5 H, W, H, 0)."""
    W, H = F32(width), F32(height)
    if rect is None:
        return [F32(0.5) * W, F32(0.5) * H, W, H, F32(0)]
    xc, yc, w, h, r = (F32(v) for v in rect)
    return [xc * W, yc * H, w * W, h * H, r]


def pad_roi(roi, tensor_w, tensor_h):
    """PadRoi (keep_aspect_ratio): grows the ROI to the tensor's aspect ratio, centred (the letterbox),
    float32: ta = th/tw, ra = h/w; if ta > ra: h = w ta, vertical pad (1 - ra/ta)/2; else
    w = h / ta, horizontal pad (1 - ta/ra)/2. Returns (roi, padding [left, top, right, bottom]) with
    the padding normalised by the padded ROI."""
    xc, yc, w, h, r = roi
    ta = F32(tensor_h) / F32(tensor_w)
    ra = h / w
    hp = vp = F32(0)
    if ta > ra:
        nw, nh = w, w * ta
        vp = (F32(1) - ra / ta) / F32(2)
    else:
        nw, nh = h / ta, h
        hp = (F32(1) - ta / ra) / F32(2)
    return [xc, yc, nw, nh, r], [hp, vp, hp, vp]


def crop_u8(image, roi, size, border):
    """The u8 crop ImageToTensorCalculator's OpenCV converter makes before its float conversion:
    RotatedRect(centre, size, rotation * 180 / pi degrees) -> boxPoints -> getPerspectiveTransform
    onto the tensor's pixel corners (0, size), (0, 0), (size, 0), (size, size) (box points 0..3: so
    the ROI's top-left corner goes to (0, 0) and its bottom-right to (size, size), no half-pixel
    shift) -> warpPerspective INTER_LINEAR into a u8 image (the re-quantisation)."""
    xc, yc, w, h, r = roi
    deg = F32(F64(F32(r) * F32(180.0)) / np.pi)
    src = box_points(xc, yc, w, h, deg)
    s = F32(size)
    dst = np.array([[0, s], [0, 0], [s, 0], [s, s]], F32)
    return warp_perspective_u8(image, perspective_transform(src, dst), size, border)


def to_float_range(u8, lo, hi):
    """ImageToTensorCalculator's value transform: scale = (hi - lo)/255, offset = lo (float32), and
    cv::Mat::convertTo(CV_32F, scale, offset), which on AVX2 machines is one fused multiply-add
    per value (v_fma): f32(q * scale + offset) rounded once."""
    scale = (F32(hi) - F32(lo)) / (F32(255) - F32(0))
    offset = F32(lo) - F32(0) * scale
    return (u8.astype(F64) * F64(scale) + F64(offset)).astype(F32)


def transform_matrix(roi, width, height):
    """GetRotatedSubRectToRectTransformMatrix (no flip), float32: the 4 x 4 row-major matrix taking
    tensor-normalised (u, v) to image-normalised coordinates: with a, b = ROI w, h, c, d = cos, sin
    of the rotation, e, f = centre, g = 1/W, h' = 1/H:
    row0 = (a c g, -b d g, 0, (-a c/2 + b d/2 + e) g), row1 = (a d h', b c h', 0, (-b c/2 - a d/2 + f) h'),
    row2 = (0, 0, a g, 0), row3 = (0, 0, 0, 1)."""
    a, b = F32(roi[2]), F32(roi[3])
    c, d = F32(np.cos(F32(roi[4]))), F32(np.sin(F32(roi[4])))
    e, f = F32(roi[0]), F32(roi[1])
    g, h = F32(1) / F32(width), F32(1) / F32(height)
    half = F32(0.5)
    m = np.zeros((4, 4), F32)
    m[0, 0] = a * c * g
    m[0, 1] = -b * d * g
    m[0, 3] = (-half * a * c + half * b * d + e) * g
    m[1, 0] = a * d * h
    m[1, 1] = b * c * h
    m[1, 3] = (-half * b * c - half * a * d + f) * h
    m[2, 2] = a * g
    m[3, 3] = F32(1)
    return m


def detector_input(image):
    """Detector input: the whole image letterboxed into 224 x 224 (keep aspect ratio, the image
    centred, zero border: the border is u8 0, i.e. -1.0 after the value transform), values in
    [-1, 1]. Returns (u8 crop, float32 tensor 1 x 224 x 224 x 3, letterbox padding)."""
    h, w = image.shape[:2]
    roi, pad = pad_roi(image_roi(w, h), DET_SIZE, DET_SIZE)
    u8 = crop_u8(image, roi, DET_SIZE, "zero")
    return u8, to_float_range(u8, *DET_RANGE)[None], pad


def landmark_input(image, rect):
    """Landmark model input: the rotated ROI (rect normalised) cropped into 256 x 256 (keep aspect,
    replicate border: BORDER_UNSPECIFIED in the graph), values in [0, 1]. Returns
    (u8 crop, float32 tensor, padding, padded ROI in pixels, 4 x 4 MATRIX)."""
    h, w = image.shape[:2]
    roi, pad = pad_roi(image_roi(w, h, rect), LM_SIZE, LM_SIZE)
    u8 = crop_u8(image, roi, LM_SIZE, "replicate")
    return u8, to_float_range(u8, *LM_RANGE)[None], pad, roi, transform_matrix(roi, w, h)


# =============================================================================================
# Detector post-processing
# =============================================================================================

def ssd_anchors(opt=ANCHOR_OPTIONS):
    """SsdAnchorsCalculator (non-multiscale path): consecutive layers with equal strides merge;
    per layer l of L: scale(l) = min + (max - min) l / (L - 1); per merged layer, for each of its
    layers one anchor per aspect ratio (1.0) plus, as interpolated_scale_aspect_ratio = 1.0 > 0, one
    more (scale sqrt(s(l) s(l+1)), 1.0 after the last layer) -> 2 per layer: strides 8 / 16 / 32x3 give
    28x28x2 + 14x14x2 + 7x7x6 = 2254 anchors, ordered layer, row y, column x, anchor. Centres
    ((x + 0.5) / fw, (y + 0.5) / fh) with fw = ceil(224 / stride) (float32); fixed_anchor_size: w = h = 1.
    Returns (2254, 4) float32 [x_center, y_center, w, h]."""
    out = []
    strides = opt["strides"]
    layer = 0
    while layer < opt["num_layers"]:
        n_per_cell = 0
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            n_per_cell += len(opt["aspect_ratios"]) + (1 if opt["interpolated_scale_aspect_ratio"] > 0 else 0)
            last += 1
        fm = int(np.ceil(F32(opt["input_size"]) / F32(strides[layer])))
        for y in range(fm):
            for x in range(fm):
                xc = (F32(x) + F32(opt["anchor_offset"])) * F32(1) / F32(fm)
                yc = (F32(y) + F32(opt["anchor_offset"])) * F32(1) / F32(fm)
                out.extend([[xc, yc, F32(1), F32(1)]] * n_per_cell)
        layer = last
    a = np.array(out, F32)
    assert a.shape == (NUM_BOXES, 4)
    return a


def decode_detections(raw_boxes, raw_scores, anchors):
    """TensorsToDetectionsCalculator (reverse_output_order, 4 keypoints, scales 224), float32:
    per anchor (axc, ayc, aw, ah) and raw r[0..11]:  xc = r0/224 aw + axc, yc = r1/224 ah + ayc,
    w = r2/224 aw, h = r3/224 ah; xmin = xc - w/2, ymin = yc - h/2, xmax = xc + w/2, ymax = yc + h/2;
    box = (xmin, ymin, xmax - xmin, ymax - ymin); keypoint k = (r[4+2k]/224 aw + axc, r[5+2k]/224 ah + ayc).
    Score = sigmoid(clip(logit, -100, 100)) = 1/(1 + exp(-s)); kept if score >= 0.5 (skipped if
    below) and the box width / height are not negative or NaN. Returns a list of dicts in anchor
    order: score, box [xmin, ymin, w, h], keypoints (4, 2), anchor index."""
    r = raw_boxes.reshape(NUM_BOXES, 12).astype(F32)
    s = F32(BOX_SCALE)
    axc, ayc, aw, ah = (anchors[:, i] for i in range(4))
    xc = r[:, 0] / s * aw + axc
    yc = r[:, 1] / s * ah + ayc
    w = r[:, 2] / s * aw
    h = r[:, 3] / s * ah
    xmin, ymin = xc - w / F32(2), yc - h / F32(2)
    xmax, ymax = xc + w / F32(2), yc + h / F32(2)
    kx = r[:, 4::2] / s * aw[:, None] + axc[:, None]
    ky = r[:, 5::2] / s * ah[:, None] + ayc[:, None]
    logit = np.clip(raw_scores.reshape(NUM_BOXES).astype(F32), F32(-SCORE_CLIP), F32(SCORE_CLIP))
    score = F32(1) / (F32(1) + np.exp(-logit))
    dets = []
    for i in range(NUM_BOXES):
        if score[i] < F32(MIN_SCORE):
            continue
        bw, bh = xmax[i] - xmin[i], ymax[i] - ymin[i]
        if bw < 0 or bh < 0 or np.isnan(bw) or np.isnan(bh):
            continue
        dets.append({"score": F32(score[i]), "box": np.array([xmin[i], ymin[i], bw, bh], F32),
                     "keypoints": np.stack([kx[i], ky[i]], 1).astype(F32), "anchor": i})
    return dets


def iou(b1, b2):
    """OverlapSimilarity(INTERSECTION_OVER_UNION) on Rectangle_f (xmin, ymin, xmin + w, ymin + h),
    float32: 0 when they do not intersect, else inter / (area1 + area2 - inter) (0 if that is <= 0)."""
    x1, y1, x2, y2 = b1[0], b1[1], b1[0] + b1[2], b1[1] + b1[3]
    u1, v1, u2, v2 = b2[0], b2[1], b2[0] + b2[2], b2[1] + b2[3]
    if u1 > x2 or u2 < x1 or v1 > y2 or v2 < y1:  # Rectangle::Intersects (touching counts)
        return F32(0)
    iw = min(x2, u2) - max(x1, u1)
    ih = min(y2, v2) - max(y1, v1)
    inter = F32(max(iw, F32(0)) * max(ih, F32(0)))
    norm = F32(b1[2] * b1[3]) + F32(b2[2] * b2[3]) - inter
    return F32(inter / norm) if norm > 0 else F32(0)


def weighted_nms(dets, threshold=NMS_IOU):
    """NonMaxSuppressionCalculator, algorithm WEIGHTED: sort by score, descending; repeat: the
    first remaining detection is the seed; every remaining detection (the seed included) whose
    IoU with the seed is > 0.3 joins its cluster, the rest remain; the output keeps the seed's
    score and replaces its box and keypoints by the score-weighted means over the cluster
    (float32, cluster in score order): xmin = sum(s xmin)/S, ymin likewise, xmax = sum(s (xmin + w))/S,
    w = xmax - xmin (same for y), keypoints sum(s k)/S, S = sum(s). Output in seed order."""
    order = sorted(range(len(dets)), key=lambda i: -float(dets[i]["score"]))
    remaining = [dets[i] for i in order]
    out = []
    while remaining:
        seed = remaining[0]
        cand, rest = [], []
        for d in remaining:
            (cand if iou(d["box"], seed["box"]) > F32(threshold) else rest).append(d)
        res = dict(seed)
        if cand:
            tot = F32(0)
            wb = np.zeros(4, F32)
            wk = np.zeros((len(seed["keypoints"]), 2), F32)
            for c in cand:
                s = c["score"]
                tot = F32(tot + s)
                b = c["box"]
                wb = wb + np.array([b[0] * s, b[1] * s, (b[0] + b[2]) * s, (b[1] + b[3]) * s], F32)
                wk = wk + c["keypoints"] * s
            xmin, ymin = wb[0] / tot, wb[1] / tot
            res["box"] = np.array([xmin, ymin, wb[2] / tot - xmin, wb[3] / tot - ymin], F32)
            res["keypoints"] = (wk / tot).astype(F32)
            res["cluster"] = [c["anchor"] for c in cand]
        out.append(res)
        remaining = rest
    return out


def remove_letterbox(dets, pad):
    """DetectionLetterboxRemovalCalculator, float32: with pad = [left, top, right, bottom],
    x' = (x - left) / (1 - left - right), y' = (y - top) / (1 - top - bottom) for xmin, ymin and the
    keypoints; w' = w / (1 - left - right), h' = h / (1 - top - bottom)."""
    l, t = F32(pad[0]), F32(pad[1])
    lr, tb = F32(pad[0] + pad[2]), F32(pad[1] + pad[3])
    sx, sy = F32(1) - lr, F32(1) - tb
    out = []
    for d in dets:
        b = d["box"]
        nd = dict(d)
        nd["box"] = np.array([(b[0] - l) / sx, (b[1] - t) / sy, b[2] / sx, b[3] / sy], F32)
        k = d["keypoints"]
        nd["keypoints"] = np.stack([(k[:, 0] - l) / sx, (k[:, 1] - t) / sy], 1).astype(F32)
        out.append(nd)
    return out


def normalize_radians(a):
    """NormalizeRadians: a - 2 pi floor((a + pi) / (2 pi)) (in double, returned as float32)."""
    a = F64(F32(a))
    return F32(a - 2 * np.pi * np.floor((a - (-np.pi)) / (2 * np.pi)))


def detection_to_roi(det, width, height):
    """AlignmentPointsRectsCalculator (keypoints 0 -> 1, target 90 deg) then RectTransformationCalculator
    (scale 1.25, square_long), float32 with the image size (W, H):
      c = kp0 (W, H) scaled, p = kp1 scaled; size = sqrt(|p - c|^2) * 2;
      rotation = NormalizeRadians(pi/2 - atan2(-(p.y - c.y), p.x - c.x));
      rect = (c.x / W, c.y / H, size / W, size / H, rotation);
      long = max(w W, h H); w = long / W * 1.25, h = long / H * 1.25 (no shift, rotation kept).
    Returns [x_center, y_center, width, height, rotation] (normalised, radians)."""
    W, H = F32(width), F32(height)
    k = det["keypoints"]
    x0, y0 = k[0, 0] * W, k[0, 1] * H
    x1, y1 = k[1, 0] * W, k[1, 1] * H
    size = F32(F64(np.sqrt(F32((x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0)))) * 2.0)
    target = F32(np.pi * F64(F32(ROI_TARGET_ANGLE_DEG)) / F64(F32(180)))
    rot = normalize_radians(F64(target) - np.arctan2(-F64(F32(y1 - y0)), F64(F32(x1 - x0))))
    xc, yc, w, h = x0 / W, y0 / H, size / W, size / H
    long = max(w * W, h * H)
    w, h = long / W, long / H
    return [F32(xc), F32(yc), F32(w * F32(ROI_SCALE)), F32(h * F32(ROI_SCALE)), F32(rot)]


# =============================================================================================
# Landmark post-processing
# =============================================================================================

def sigmoid32(x):
    return (F32(1) / (F32(1) + np.exp(-np.asarray(x, F32)))).astype(F32)


def decode_landmarks(raw):
    """TensorsToLandmarksCalculator (39 landmarks x 5 values, input 256 x 256), float32:
    x/256, y/256, z/256 (normalize_z 1), visibility = sigmoid(v), presence = sigmoid(p).
    Returns (39, 5) normalised to the 256 x 256 crop."""
    r = raw.reshape(NUM_LANDMARKS, 5).astype(F32)
    s = F32(LM_SIZE)
    return np.stack([r[:, 0] / s, r[:, 1] / s, r[:, 2] / s, sigmoid32(r[:, 3]), sigmoid32(r[:, 4])], 1)


def refine_landmarks(lms, heatmap, kernel=KERNEL_SIZE, min_conf=MIN_CONFIDENCE_TO_REFINE):
    """RefineLandmarksFromHeatmapCalculator: for landmark i, (col, row) = (int(x 64), int(y 64))
    (truncation toward zero); left unchanged when outside [0, 64); else over the window
    [col - 4, col + 4] x [row - 4, row + 4] (kernel 9) clipped to the heatmap, with
    c = sigmoid(heatmap[row, col, i]) (float32, rows then columns): S = sum c, max c,
    sum col c, sum row c; if max >= 0.5 and S > 0: x = (sum col c / 64) / S, y = (sum row c / 64) / S.
    z, visibility and presence are kept (refine_presence / refine_visibility false)."""
    hm = heatmap.reshape(HM_SIZE, HM_SIZE, NUM_LANDMARKS).astype(F32)
    out = lms.copy()
    off = (kernel - 1) // 2
    for i in range(NUM_LANDMARKS):
        col = int(F32(lms[i, 0] * F32(HM_SIZE)))
        row = int(F32(lms[i, 1] * F32(HM_SIZE)))
        if col < 0 or col >= HM_SIZE or row < 0 or row >= HM_SIZE:
            continue
        s = wc = wr = mx = F32(0)
        for r in range(max(0, row - off), min(HM_SIZE, row + off + 1)):
            for c in range(max(0, col - off), min(HM_SIZE, col + off + 1)):
                conf = sigmoid32(hm[r, c, i])
                s = F32(s + conf)
                mx = max(mx, conf)
                wc = F32(wc + F32(c) * conf)
                wr = F32(wr + F32(r) * conf)
        if mx >= F32(min_conf) and s > 0:
            out[i, 0] = wc / F32(HM_SIZE) / s
            out[i, 1] = wr / F32(HM_SIZE) / s
    return out


def project_landmarks(lms, pad, rect):
    """LandmarkLetterboxRemovalCalculator then LandmarkProjectionCalculator (NORM_RECT, no image
    size), float32: x = (x - left)/(1 - left - right), y likewise (z kept); then with the ROI
    rect (xc, yc, w, h, r): u = x - 0.5, v = y - 0.5, x' = cos r u - sin r v, y' = sin r u + cos r v,
    X = x' w + xc, Y = y' h + yc, Z = z w. Visibility / presence are carried over. Returns (39, 5)
    image-normalised."""
    l, t = F32(pad[0]), F32(pad[1])
    sx, sy = F32(1) - F32(pad[0] + pad[2]), F32(1) - F32(pad[1] + pad[3])
    x = (lms[:, 0] - l) / sx
    y = (lms[:, 1] - t) / sy
    xc, yc, w, h, r = (F32(v) for v in rect)
    u, v = x - F32(0.5), y - F32(0.5)
    c, s = F32(np.cos(r)), F32(np.sin(r))
    nx = c * u - s * v
    ny = s * u + c * v
    out = lms.copy()
    out[:, 0] = nx * w + xc
    out[:, 1] = ny * h + yc
    out[:, 2] = lms[:, 2] * w
    return out


def project_world(world, rect):
    """WorldLandmarkProjectionCalculator: rotates (x, y) by the ROI rotation r (float32 cos/sin):
    x' = cos r x - sin r y, y' = sin r x + cos r y; z kept (metres, origin between the hips)."""
    wl = world.reshape(NUM_LANDMARKS, 3).astype(F32)
    r = F32(rect[4])
    c, s = F32(np.cos(r)), F32(np.sin(r))
    out = wl.copy()
    out[:, 0] = c * wl[:, 0] - s * wl[:, 1]
    out[:, 1] = s * wl[:, 0] + c * wl[:, 1]
    return out


def roi_mask(seg_logits):
    """TensorsToSegmentationCalculator (SIGMOID, CPU/OpenCV path, no OUTPUT_SIZE: tensor size):
    m = 1 / (exp(-x) + 1), 256 x 256 float32, in crop coordinates."""
    x = seg_logits.reshape(LM_SIZE, LM_SIZE).astype(F32)
    return (1.0 / (np.exp(-x).astype(F64) + 1.0)).astype(F32)


def invert4x4_f32(m):
    """InverseMatrixCalculator (Eigen float inverse): computed here in float64 and rounded to float32
    (Eigen's operation order is not reproduced: differences of an ulp)."""
    return np.linalg.inv(m.astype(F64)).astype(F32)


def frame_mask(mask256, matrix, width, height):
    """InverseMatrixCalculator + WarpAffineCalculator (CPU/OpenCV runner, BORDER_ZERO): the inverse
    MATRIX takes image-normalised to crop-normalised coordinates; the runner makes the absolute
    affine A = diag(256, 256, 1, 1) * inv * diag(1/W, 1/H, 1, 1) (float32 Matx products: A00 = (256 i00)(1/W),
    A01 = (256 i01)(1/H), A02 = 256 i03, likewise row 1) and calls warpAffine(INTER_LINEAR |
    WARP_INVERSE_MAP, zero border) into W x H (warp_affine_f32). Returns H x W float32."""
    inv = invert4x4_f32(matrix)
    s = F32(LM_SIZE)
    gx, gy = F32(1) / F32(width), F32(1) / F32(height)
    a = np.array([[(s * inv[0, 0]) * gx, (s * inv[0, 1]) * gy, s * inv[0, 3]],
                  [(s * inv[1, 0]) * gx, (s * inv[1, 1]) * gy, s * inv[1, 3]]], F32)
    return warp_affine_f32(mask256, a, width, height)


# =============================================================================================
# The pipeline
# =============================================================================================

class Models:
    """The two networks in LiteRT: built-in op resolver without default delegates (TFLite's own
    kernels; `xnnpack=True` uses the default resolver, i.e. the XNNPACK delegate as the wheel does)."""

    def __init__(self, model_dir=MODEL_DIR, xnnpack=False, threads=2):
        from ai_edge_litert.interpreter import Interpreter, OpResolverType
        kw = {} if xnnpack else {"experimental_op_resolver_type": OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES}
        self.det = Interpreter(model_path=os.path.join(model_dir, "pose_detection.tflite"), num_threads=threads, **kw)
        self.lm = Interpreter(model_path=os.path.join(model_dir, "pose_landmark_lite.tflite"), num_threads=threads, **kw)
        self.det.allocate_tensors()
        self.lm.allocate_tensors()

    @staticmethod
    def _run(it, x):
        it.set_tensor(it.get_input_details()[0]["index"], x)
        it.invoke()
        return [it.get_tensor(d["index"]).copy() for d in it.get_output_details()]

    def detector(self, x):
        boxes, scores = self._run(self.det, x)
        return boxes, scores

    def landmarks(self, x):
        return self._run(self.lm, x)  # landmarks, flag, segmentation, heatmap, world


def run_pipeline(image, models, anchors=None):
    """The whole static-image pipeline on one u8 RGB image. Returns a dict of every intermediate."""
    anchors = ssd_anchors() if anchors is None else anchors
    h, w = image.shape[:2]
    out = {}
    det_u8, det_x, det_pad = detector_input(image)
    out.update(det_u8=det_u8, det_pad=np.array(det_pad, F32))
    boxes, scores = models.detector(det_x)
    raw = decode_detections(boxes, scores, anchors)
    nms = weighted_nms(raw)
    dets = remove_letterbox(nms, det_pad)
    out.update(raw_detections=raw, nms_detections=nms, detections=dets)
    if not dets:
        return out
    rect = detection_to_roi(dets[0], w, h)
    lm_u8, lm_x, lm_pad, lm_roi, matrix = landmark_input(image, rect)
    out.update(roi=np.array(rect, F32), lm_u8=lm_u8, lm_pad=np.array(lm_pad, F32),
               lm_roi_px=np.array(lm_roi, F32), matrix=matrix)
    raw_lm, flag, seg, heat, world = models.landmarks(lm_x)
    presence = F32(flag.reshape(-1)[0])
    out.update(model_landmarks=raw_lm.reshape(NUM_LANDMARKS, 5).astype(F32), presence=presence,
               pose_present=bool(presence >= F32(PRESENCE_THRESHOLD)))
    if not out["pose_present"]:
        return out
    lms = decode_landmarks(raw_lm)
    ref = refine_landmarks(lms, heat)
    proj = project_landmarks(ref, lm_pad, rect)
    wl = project_world(world, rect)
    m256 = roi_mask(seg)
    out.update(heatmap=heat, roi_landmarks=lms, refined_landmarks=ref, landmarks=proj, world_landmarks=wl,
               roi_mask=m256, mask=frame_mask(m256, matrix, w, h))
    return out


# =============================================================================================
# Cases and the comparison with the wheel
# =============================================================================================

def load_astronaut():
    import cv2
    img = cv2.imread(os.path.join(ROOT, "assets", "astronaut.png"), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(img[:, :, ::-1])


# Each case: name -> (derivation text, function of the 512 x 512 RGB astronaut image).
CASES = {
    "upright": ("img (assets/astronaut.png as decoded, 512 x 512 RGB)", lambda a: a),
    "rot90": ("np.rot90(img, k=1) (counter-clockwise quarter turn: out[i, j] = img[j, 511 - i]); the person lies",
              lambda a: np.rot90(a, k=1)),
    "crop": ("img[40:500, 0:330] (rows 40..499, columns 0..329: 460 x 330, portrait: letterboxed left/right)",
             lambda a: a[40:500, 0:330]),
    "grey": ("np.full((300, 400, 3), 128, np.uint8) (flat grey, landscape: letterboxed top/bottom; no person)",
             lambda a: np.full((300, 400, 3), 128, np.uint8)),
}


def case_images():
    a = load_astronaut()
    return {k: np.ascontiguousarray(f(a)) for k, (_, f) in CASES.items()}


def wheel_env():
    """A copy of the wheel's package with pose_landmark_lite.tflite added (the wheel would download
    it): /tmp/posefuse_mpwheel/{mediapipe, mediapipe.libs}. Returns (python, env)."""
    venv = os.environ.get("MP_VENV", "/work/venv-mp")
    py = os.path.join(venv, "bin", "python")
    site = subprocess.check_output([py, "-c", "import site; print(site.getsitepackages()[0])"], text=True).strip()
    dst = os.environ.get("MP_WHEEL_COPY", "/tmp/posefuse_mpwheel")
    lite = os.path.join(dst, "mediapipe", "modules", "pose_landmark", "pose_landmark_lite.tflite")
    if not os.path.exists(lite):
        import shutil
        os.makedirs(dst, exist_ok=True)
        for name in ("mediapipe", "mediapipe.libs"):
            if not os.path.exists(os.path.join(dst, name)):
                shutil.copytree(os.path.join(site, name), os.path.join(dst, name))
        shutil.copy(os.path.join(MODEL_DIR, "pose_landmark_lite.tflite"), lite)
    env = dict(os.environ, PYTHONPATH=dst)
    return py, env


def run_wheel(images, crops=()):
    """Runs tools/ref/mp_wheel_capture.py in the mediapipe venv. Returns (per-case dicts, crops, versions)."""
    py, env = wheel_env()
    with tempfile.TemporaryDirectory() as tin, tempfile.TemporaryDirectory() as tout:
        for k, v in images.items():
            np.save(os.path.join(tin, f"{k}.npy"), v)
        with open(os.path.join(tin, "crops.json"), "w") as f:
            json.dump(list(crops), f)
        subprocess.run([py, os.path.join(HERE, "mp_wheel_capture.py"), tin, tout], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        res = {}
        for k in images:
            with open(os.path.join(tout, f"{k}.json")) as f:
                res[k] = json.load(f)
            for extra in ("mask", "roi_mask"):
                p = os.path.join(tout, f"{k}.{extra}.npy")
                res[k][extra] = np.load(p) if os.path.exists(p) else None
        got = {c["name"]: np.load(os.path.join(tout, f"{c['name']}.crop.npy")) for c in crops}
        with open(os.path.join(tout, "versions.json")) as f:
            versions = json.load(f)
    return res, got, versions


def _arr(lst, cols):
    return np.array([row[:cols] for row in lst], F32)


def compare(xnnpack=False, verbose=True):
    """Runs the cases here and in the wheel; returns a dict of max |diff| per quantity and case.
    Landmarks in pixels of the frame (x by W, y by H), world landmarks in metres, masks in [0, 1]."""
    images = case_images()
    models = Models(xnnpack=xnnpack)
    ours = {k: run_pipeline(v, models) for k, v in images.items()}
    crops = []
    for k, o in ours.items():
        crops.append({"name": f"{k}.det", "image": k, "size": DET_SIZE, "range": list(DET_RANGE),
                      "border": "zero", "rect": None})
        if "roi" in o:
            crops.append({"name": f"{k}.lm", "image": k, "size": LM_SIZE, "range": list(LM_RANGE),
                          "border": "replicate", "rect": [float(v) for v in o["roi"]]})
    wheel, wcrops, versions = run_wheel(images, crops)
    rep = {"versions": versions, "backend": "LiteRT XNNPACK" if xnnpack else "LiteRT built-in kernels"}
    for k, o in ours.items():
        wv = wheel[k]
        h, w = images[k].shape[:2]
        r = {}
        # crops: the wheel's own ImageToTensorCalculator output vs ours (floats)
        r["det_input_max_abs"] = float(np.abs(wcrops[f"{k}.det"] - to_float_range(o["det_u8"], *DET_RANGE)).max())
        if f"{k}.lm" in wcrops:
            r["lm_input_max_abs"] = float(np.abs(wcrops[f"{k}.lm"] - to_float_range(o["lm_u8"], *LM_RANGE)).max())
        wd = wv.get("detections", [])
        r["n_detections"] = [len(o["detections"]), len(wd)]
        r["n_raw_detections"] = [len(o["raw_detections"]), len(wv.get("unfiltered_detections", []))]
        if o["detections"] and wd:
            d0, e0 = o["detections"][0], wd[0]
            r["det_score_abs"] = abs(float(d0["score"]) - e0["score"][0])
            r["det_box_max_abs"] = float(np.abs(d0["box"] - np.array(e0["box"], F32)).max())
            r["det_kp_max_abs"] = float(np.abs(d0["keypoints"] - np.array(e0["keypoints"], F32)).max())
        if "roi" in o and wv.get("roi") is not None:
            r["roi_max_abs"] = float(np.abs(o["roi"] - np.array(wv["roi"], F32)).max())
        if o.get("pose_present") and wv.get("pose_landmarks"):
            r["presence_abs"] = abs(float(o["presence"]) - wv["presence_score"])
            scale = np.array([w, h], F32)
            raw_w = _arr(wv["raw_landmarks"], 5)
            r["roi_landmarks_px256_max"] = float(np.abs(o["roi_landmarks"][:, :2] - raw_w[:, :2]).max() * LM_SIZE)
            ref_w = _arr(wv["refined_landmarks"], 5)
            r["refined_px256_max"] = float(np.abs(o["refined_landmarks"][:, :2] - ref_w[:, :2]).max() * LM_SIZE)
            # the same refinement on the wheel's own raw landmarks and our heatmap, kernel 9 vs 7:
            # isolates the kernel size from the network backend
            for ks in (9, 7):
                alt = refine_landmarks(raw_w, o["heatmap"], kernel=ks)
                r[f"refine_k{ks}_on_wheel_raw_px256_max"] = float(np.abs(alt[:, :2] - ref_w[:, :2]).max() * LM_SIZE)
            pl = _arr(wv["pose_landmarks"], 4)
            r["landmarks_px_max"] = float((np.abs(o["landmarks"][:33, :2] - pl[:, :2]) * scale).max())
            r["landmarks_z_max"] = float(np.abs(o["landmarks"][:33, 2] - pl[:, 2]).max())
            r["visibility_max"] = float(np.abs(o["landmarks"][:33, 3] - pl[:, 3]).max())
            aux = _arr(wv["aux_landmarks"], 2)
            r["aux_px_max"] = float((np.abs(o["landmarks"][33:35, :2] - aux) * scale).max())
            wl = _arr(wv["pose_world_landmarks"], 3)
            r["world_m_max"] = float(np.abs(o["world_landmarks"][:33] - wl).max())
            if wv.get("mask") is not None:
                r["mask_max_abs"] = float(np.abs(o["mask"] - wv["mask"]).max())
                r["roi_mask_max_abs"] = float(np.abs(o["roi_mask"] - wv["roi_mask"]).max())
        else:
            r["pose_present"] = [bool(o.get("pose_present")), bool(wv.get("pose_landmarks"))]
        rep[k] = r
    if verbose:
        print(json.dumps(rep, indent=1))
    return rep, ours, wheel


def stress_crops(n=24, seed=0):
    """Random ROIs (centre, size, rotation, both borders, both value ranges) on the astronaut and the
    crop case: our u8 crop + value transform vs the wheel's ImageToTensorCalculator tensor. Returns
    (number of crops, number not bit-exact, max |diff|)."""
    rng = np.random.default_rng(seed)
    images = {k: v for k, v in case_images().items() if k in ("upright", "crop")}
    crops, ours = [], {}
    for i in range(n):
        k = ("upright", "crop")[i % 2]
        h, w = images[k].shape[:2]
        rect = [float(rng.uniform(0.1, 0.9)), float(rng.uniform(0.1, 0.9)), float(rng.uniform(0.2, 2.5)),
                float(rng.uniform(0.2, 2.5)), float(rng.uniform(-np.pi, np.pi)) if i % 3 else 0.0]
        size, rng_v, border = (256, LM_RANGE, "replicate") if i % 4 < 2 else (224, DET_RANGE, "zero")
        roi, _ = pad_roi(image_roi(w, h, rect), size, size)
        ours[f"s{i}"] = to_float_range(crop_u8(images[k], roi, size, border), *rng_v)
        crops.append({"name": f"s{i}", "image": k, "size": size, "range": list(rng_v), "border": border,
                      "rect": rect})
    _, got, _ = run_wheel(images, crops)
    diffs = [float(np.abs(got[c] - ours[c]).max()) for c in ours]
    return len(diffs), sum(d > 0 for d in diffs), max(diffs)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--xnnpack", action="store_true", help="run the networks with LiteRT's XNNPACK delegate")
    ap.add_argument("--stress", type=int, default=0, help="also compare N random ROI crops with the wheel's")
    args = ap.parse_args()
    compare(xnnpack=args.xnnpack)
    if args.stress:
        print("stress crops (n, not bit-exact, max |diff|):", stress_crops(args.stress))
