//! The person detector's host steps, as MediaPipe's pose detection graph runs them
//! (`pose_detection_cpu.pbtxt`): SSD anchors, box and keypoint decoding, weighted
//! non-maximum suppression, letterbox removal, and the rotated region of interest the
//! landmark model crops (`pose_detection_to_roi.pbtxt`).

/// One SSD anchor (normalised to the detector's input).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anchor {
    /// Centre x.
    pub x: f32,
    /// Centre y.
    pub y: f32,
    /// Width (1 with fixed anchor sizes).
    pub w: f32,
    /// Height.
    pub h: f32,
}

/// `SsdAnchorsCalculatorOptions` as the pose detector uses them.
#[derive(Clone, Debug, PartialEq)]
pub struct AnchorOptions {
    /// The detector's input size (height, width).
    pub input_size: [usize; 2],
    /// Strides of the feature maps, one per layer.
    pub strides: Vec<usize>,
    /// Anchor offset within a cell (x, y).
    pub offset: [f32; 2],
    /// Anchors per location per layer: the aspect ratios plus the interpolated one.
    pub per_layer: usize,
}

impl AnchorOptions {
    /// The pose detector's: 224 × 224, strides 8, 16, 32, 32, 32, offset 0.5, aspect ratio 1
    /// plus the interpolated scale (`interpolated_scale_aspect_ratio` 1.0, the proto default):
    /// 2254 anchors. With `fixed_anchor_size` the scales (0.1484375 to 0.75) do not enter.
    pub fn pose_detector() -> Self {
        AnchorOptions {
            input_size: [224, 224],
            strides: vec![8, 16, 32, 32, 32],
            offset: [0.5, 0.5],
            per_layer: 2,
        }
    }
}

/// SSD anchors in MediaPipe's order: layers with the same stride share their locations, each
/// location holding every such layer's anchors; rows, then columns.
pub fn ssd_anchors(o: &AnchorOptions) -> Vec<Anchor> {
    let mut anchors = Vec::new();
    let mut layer = 0;
    while layer < o.strides.len() {
        let stride = o.strides[layer];
        let mut same = 0;
        while layer + same < o.strides.len() && o.strides[layer + same] == stride {
            same += 1;
        }
        let rows = o.input_size[0].div_ceil(stride);
        let cols = o.input_size[1].div_ceil(stride);
        for y in 0..rows {
            for x in 0..cols {
                for _ in 0..same * o.per_layer {
                    anchors.push(Anchor {
                        x: (x as f32 + o.offset[0]) / cols as f32,
                        y: (y as f32 + o.offset[1]) / rows as f32,
                        w: 1.0,
                        h: 1.0,
                    });
                }
            }
        }
        layer += same;
    }
    anchors
}

/// One detection, normalised to the image the detector saw (or, after
/// [`remove_letterbox`], to the frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Confidence (sigmoid of the clipped logit).
    pub score: f32,
    /// Box: left, top, width, height.
    pub xmin: f32,
    /// Top.
    pub ymin: f32,
    /// Width.
    pub width: f32,
    /// Height.
    pub height: f32,
    /// The four keypoints (x, y): hip centre, full-body circle edge, shoulder centre, upper
    /// body circle edge.
    pub keypoints: [[f32; 2]; 4],
}

/// `TensorsToDetectionsCalculatorOptions` for the pose detector.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodeOptions {
    /// Scales of x, y, w, h (the input size).
    pub scale: [f32; 4],
    /// Logits are clipped to ±this before the sigmoid.
    pub score_clipping: f32,
    /// Detections below this score are dropped.
    pub min_score: f32,
}

impl DecodeOptions {
    /// The pose detector's: scales 224, clipping 100, minimum score 0.5.
    pub fn pose_detector() -> Self {
        DecodeOptions {
            scale: [224.0; 4],
            score_clipping: 100.0,
            min_score: 0.5,
        }
    }
}

/// Boxes `(N, 12)` (x, y, w, h, then 4 keypoints × (x, y), relative to the anchor) and score
/// logits `(N,)` into the detections at or above the minimum score, in anchor order.
pub fn decode(boxes: &[f32], scores: &[f32], anchors: &[Anchor], o: &DecodeOptions) -> Vec<Detection> {
    let mut out = Vec::new();
    for (i, a) in anchors.iter().enumerate() {
        let (Some(raw), Some(&logit)) = (boxes.get(i * 12..i * 12 + 12), scores.get(i)) else {
            break;
        };
        let logit = logit.clamp(-o.score_clipping, o.score_clipping);
        let score = 1.0 / (1.0 + (-logit).exp());
        if score.is_nan() || score < o.min_score {
            continue;
        }
        let xc = raw[0] / o.scale[0] * a.w + a.x;
        let yc = raw[1] / o.scale[1] * a.h + a.y;
        let w = raw[2] / o.scale[2] * a.w;
        let h = raw[3] / o.scale[3] * a.h;
        let mut keypoints = [[0.0; 2]; 4];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            kp[0] = raw[4 + 2 * k] / o.scale[0] * a.w + a.x;
            kp[1] = raw[5 + 2 * k] / o.scale[1] * a.h + a.y;
        }
        // MediaPipe keeps (xmin, ymin, xmax, ymax) and derives the size from them; a box of
        // negative or NaN size is dropped.
        let (xmin, ymin) = (xc - w / 2.0, yc - h / 2.0);
        let (width, height) = ((xc + w / 2.0) - xmin, (yc + h / 2.0) - ymin);
        if width.is_nan() || height.is_nan() || width < 0.0 || height < 0.0 {
            continue;
        }
        out.push(Detection {
            score,
            xmin,
            ymin,
            width,
            height,
            keypoints,
        });
    }
    out
}

/// Intersection over union of two boxes (0 when either is empty).
pub fn iou(a: &Detection, b: &Detection) -> f32 {
    let (ax1, ay1) = (a.xmin + a.width, a.ymin + a.height);
    let (bx1, by1) = (b.xmin + b.width, b.ymin + b.height);
    let iw = ax1.min(bx1) - a.xmin.max(b.xmin);
    let ih = ay1.min(by1) - a.ymin.max(b.ymin);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let union = a.width * a.height + b.width * b.height - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// MediaPipe's weighted non-maximum suppression: by descending score, each remaining
/// detection gathers those overlapping it by more than `threshold` (itself included); its
/// box and keypoints become their score-weighted mean, its score stays its own.
pub fn weighted_nms(detections: Vec<Detection>, threshold: f32) -> Vec<Detection> {
    // Stable: equal scores keep anchor order.
    let mut remaining = detections;
    remaining.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    while let Some((&seed, others)) = remaining.split_first() {
        // The seed is always in its own cluster (its IoU with itself is 1 unless its box is
        // empty, where MediaPipe would loop).
        let mut cluster = vec![seed];
        let mut rest = Vec::new();
        for d in others {
            if iou(&seed, d) > threshold {
                cluster.push(*d);
            } else {
                rest.push(*d);
            }
        }
        let total: f32 = cluster.iter().map(|d| d.score).sum();
        let mut merged = seed;
        if cluster.len() > 1 && total > 0.0 {
            let mean = |f: &dyn Fn(&Detection) -> f32| cluster.iter().map(|d| f(d) * d.score).sum::<f32>() / total;
            let (x0, y0) = (mean(&|d| d.xmin), mean(&|d| d.ymin));
            let (x1, y1) = (mean(&|d| d.xmin + d.width), mean(&|d| d.ymin + d.height));
            merged.xmin = x0;
            merged.ymin = y0;
            merged.width = x1 - x0;
            merged.height = y1 - y0;
            for k in 0..4 {
                merged.keypoints[k] = [mean(&|d| d.keypoints[k][0]), mean(&|d| d.keypoints[k][1])];
            }
        }
        out.push(merged);
        remaining = rest;
    }
    out
}

/// Letterbox padding of a frame fitted into a square: (left, top, right, bottom) as
/// fractions of the square.
pub fn letterbox_padding(frame: [usize; 2], target: [usize; 2]) -> [f32; 4] {
    let [w, h] = frame.map(|v| v as f32);
    let target_aspect = target[1] as f32 / target[0] as f32;
    let aspect = h / w;
    if aspect > target_aspect {
        // Taller than the target: bars left and right.
        let pad = (1.0 - target_aspect / aspect) / 2.0;
        [pad, 0.0, pad, 0.0]
    } else {
        let pad = (1.0 - aspect / target_aspect) / 2.0;
        [0.0, pad, 0.0, pad]
    }
}

/// A detection from the letterboxed square back to the frame (normalised to it).
pub fn remove_letterbox(d: &Detection, padding: [f32; 4]) -> Detection {
    let [left, top, right, bottom] = padding;
    let (sx, sy) = (1.0 - left - right, 1.0 - top - bottom);
    let mut out = *d;
    out.xmin = (d.xmin - left) / sx;
    out.ymin = (d.ymin - top) / sy;
    out.width = d.width / sx;
    out.height = d.height / sy;
    for (k, kp) in d.keypoints.iter().enumerate() {
        out.keypoints[k] = [(kp[0] - left) / sx, (kp[1] - top) / sy];
    }
    out
}

/// A rotated rectangle, normalised to the frame: what the landmark model crops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Roi {
    /// Centre x (fraction of the frame width).
    pub x_center: f32,
    /// Centre y.
    pub y_center: f32,
    /// Width (fraction of the frame width).
    pub width: f32,
    /// Height (fraction of the frame height).
    pub height: f32,
    /// Rotation in radians (clockwise in image coordinates, y down).
    pub rotation: f32,
}

/// `angle` in [−π, π).
pub fn normalize_radians(angle: f32) -> f32 {
    use std::f32::consts::PI;
    angle - 2.0 * PI * ((angle + PI) / (2.0 * PI)).floor()
}

/// The landmark ROI of a detection on a `frame` (W, H): centred on keypoint 0 (the hip
/// centre), a square of twice its distance to keypoint 1 in pixels, rotated so that the
/// 0 → 1 direction points up (target 90°), then squared on its long side and scaled by 1.25
/// (`AlignmentPointsRectsCalculator` + `RectTransformationCalculator`).
pub fn roi_from_detection(d: &Detection, frame: [usize; 2]) -> Roi {
    let [w, h] = frame.map(|v| v as f32);
    let (x0, y0) = (d.keypoints[0][0] * w, d.keypoints[0][1] * h);
    let (x1, y1) = (d.keypoints[1][0] * w, d.keypoints[1][1] * h);
    let size = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt() * 2.0;
    let rotation = normalize_radians(std::f32::consts::FRAC_PI_2 - (-(y1 - y0)).atan2(x1 - x0));
    let (rw, rh) = (size / w, size / h);
    let long = (rw * w).max(rh * h);
    Roi {
        x_center: x0 / w,
        y_center: y0 / h,
        width: long / w * 1.25,
        height: long / h * 1.25,
        rotation,
    }
}
