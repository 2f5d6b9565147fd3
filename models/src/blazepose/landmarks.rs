//! The landmark model's host steps, as MediaPipe's `pose_landmark_by_roi_cpu.pbtxt` and
//! `tensors_to_pose_landmarks_and_segmentation.pbtxt` run them: decoding, the heatmap
//! refinement, and the projection from the crop back to the frame.

use super::detect::Roi;

/// Landmarks the model outputs: BlazePose's 33 and 6 auxiliary points (the ROI's).
pub const LANDMARKS: usize = 39;

/// Body landmarks (the first 33, MediaPipe's `PoseLandmark` order).
pub const BODY_LANDMARKS: usize = 33;

/// One landmark, normalised (x, y: fractions of the crop or the frame; z: the same scale as
/// x, relative to the hips).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Landmark {
    /// x.
    pub x: f32,
    /// y.
    pub y: f32,
    /// Depth, in x's units.
    pub z: f32,
    /// Probability that the point is visible (not occluded), after the sigmoid.
    pub visibility: f32,
    /// Probability that the point is in the image, after the sigmoid.
    pub presence: f32,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `Identity` `(195,)` of the landmark model: 39 × (x, y, z, visibility, presence) in crop
/// pixels of an `input` (W, H) crop, to normalised landmarks (`TensorsToLandmarksCalculator`:
/// x / W, y / H, z / W, sigmoid on visibility and presence).
pub fn decode(raw: &[f32], input: [usize; 2]) -> Vec<Landmark> {
    let (w, h) = (input[0] as f32, input[1] as f32);
    raw.chunks_exact(5)
        .take(LANDMARKS)
        .map(|r| Landmark {
            x: r[0] / w,
            y: r[1] / h,
            z: r[2] / w,
            visibility: sigmoid(r[3]),
            presence: sigmoid(r[4]),
        })
        .collect()
}

/// `RefineLandmarksFromHeatmapCalculator`: each landmark moves to the confidence-weighted
/// mean of its `kernel × kernel` heatmap window (confidence = sigmoid of the heatmap), when
/// the window's highest confidence reaches `min_confidence`. `heatmap` is `(H, W, L)`
/// channels-last; positions are cell indices over the heatmap size (no half-cell shift).
pub fn refine_from_heatmap(
    landmarks: &mut [Landmark],
    heatmap: &[f32],
    size: [usize; 2],
    kernel: usize,
    min_confidence: f32,
) {
    let [hh, hw] = size;
    let channels = landmarks.len();
    if heatmap.len() != hh * hw * channels {
        return;
    }
    let offset = (kernel.max(1) - 1) / 2;
    for (l, lm) in landmarks.iter_mut().enumerate() {
        // Truncation, as static_cast<int>.
        let col = (lm.x * hw as f32) as i64;
        let row = (lm.y * hh as f32) as i64;
        if col < 0 || row < 0 || col >= hw as i64 || row >= hh as i64 {
            continue;
        }
        let (col, row) = (col as usize, row as usize);
        let (c0, c1) = (col.saturating_sub(offset), (col + offset + 1).min(hw));
        let (r0, r1) = (row.saturating_sub(offset), (row + offset + 1).min(hh));
        let (mut sum, mut wc, mut wr, mut best) = (0f32, 0f32, 0f32, 0f32);
        for r in r0..r1 {
            for c in c0..c1 {
                let conf = sigmoid(heatmap[(r * hw + c) * channels + l]);
                sum += conf;
                best = best.max(conf);
                wc += c as f32 * conf;
                wr += r as f32 * conf;
            }
        }
        if best >= min_confidence && sum > 0.0 {
            lm.x = wc / hw as f32 / sum;
            lm.y = wr / hh as f32 / sum;
        }
    }
}

/// Landmarks normalised to the crop of `roi` back to the frame (`LandmarkProjectionCalculator`):
/// centred, rotated by the ROI's rotation, scaled by its size, moved to its centre; z scales
/// with the ROI's width.
pub fn project(landmarks: &[Landmark], roi: &Roi) -> Vec<Landmark> {
    let (s, c) = roi.rotation.sin_cos();
    landmarks
        .iter()
        .map(|lm| {
            let (x, y) = (lm.x - 0.5, lm.y - 0.5);
            Landmark {
                x: (c * x - s * y) * roi.width + roi.x_center,
                y: (s * x + c * y) * roi.height + roi.y_center,
                z: lm.z * roi.width,
                ..*lm
            }
        })
        .collect()
}

/// `Identity_4` `(117,)`: 39 world landmarks (metres, origin between the hips) rotated by the
/// ROI's rotation about z (`WorldLandmarkProjectionCalculator`).
pub fn world(raw: &[f32], roi: &Roi) -> Vec<[f32; 3]> {
    let (s, c) = roi.rotation.sin_cos();
    raw.chunks_exact(3)
        .take(LANDMARKS)
        .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])
        .collect()
}

/// MediaPipe's names of the 33 body landmarks (`PoseLandmark`), in order.
pub const NAMES: [&str; BODY_LANDMARKS] = [
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
];

/// MediaPipe's skeleton (`POSE_CONNECTIONS`): pairs of body landmarks.
pub const CONNECTIONS: [[usize; 2]; 35] = [
    [0, 1],
    [1, 2],
    [2, 3],
    [3, 7],
    [0, 4],
    [4, 5],
    [5, 6],
    [6, 8],
    [9, 10],
    [11, 12],
    [11, 13],
    [13, 15],
    [15, 17],
    [15, 19],
    [15, 21],
    [17, 19],
    [12, 14],
    [14, 16],
    [16, 18],
    [16, 20],
    [16, 22],
    [18, 20],
    [11, 23],
    [12, 24],
    [23, 24],
    [23, 25],
    [24, 26],
    [25, 27],
    [26, 28],
    [27, 29],
    [28, 30],
    [29, 31],
    [30, 32],
    [27, 31],
    [28, 32],
];

/// OpenPose's COCO-18 keypoints from BlazePose's (the order VoxelPoseNet-SE takes): each
/// entry the BlazePose landmark, the neck (entry 1) the midpoint of the shoulders (11, 12).
pub const COCO18_FROM_BLAZEPOSE: [usize; 18] = [
    0,
    usize::MAX,
    12,
    14,
    16,
    11,
    13,
    15,
    24,
    26,
    28,
    23,
    25,
    27,
    5,
    2,
    8,
    7,
];

/// COCO-18 `(x, y, confidence)` rows from landmarks in frame pixels `px` and their
/// visibilities: the neck is the shoulders' midpoint with the smaller of their visibilities.
pub fn coco18(px: &[[f32; 2]], visibility: &[f32]) -> Vec<[f32; 3]> {
    COCO18_FROM_BLAZEPOSE
        .iter()
        .map(|&i| {
            if i == usize::MAX {
                let (l, r) = (px[11], px[12]);
                [
                    (l[0] + r[0]) / 2.0,
                    (l[1] + r[1]) / 2.0,
                    visibility[11].min(visibility[12]),
                ]
            } else {
                [px[i][0], px[i][1], visibility[i]]
            }
        })
        .collect()
}
