//! VoxelPoseNet's RGB-D stages around the network: root depth, voxelisation and keypoint
//! decoding (`rgbd.wgsl`).

use super::{dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Largest root-search radius [`Graph::root_depth`] takes: squared pixel distances stay exact in
/// 32 bits.
pub const ROOT_SEARCH_MAX_RADIUS: usize = 32_767;

/// Which stage an [`Op::Rgbd`] node runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RgbdStage {
    RootDepth,
    Voxelize,
    Decode,
}

/// Sizes and settings of the RGB-D stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RgbdSpec {
    pub stage: RgbdStage,
    pub height: usize,
    pub width: usize,
    pub people: usize,
    pub keypoints: usize,
    pub grid: usize,
    pub radius: usize,
    pub voxel: f32,
    pub sigma: f32,
    pub root_threshold: f32,
    pub root_joints: [usize; 3],
    pub root_count: usize,
}

impl RgbdSpec {
    fn new(stage: RgbdStage, [height, width]: [usize; 2], people: usize, keypoints: usize) -> Self {
        RgbdSpec {
            stage,
            height,
            width,
            people,
            keypoints,
            grid: 0,
            radius: 0,
            voxel: 0.0,
            sigma: 0.0,
            root_threshold: 0.0,
            root_joints: [0; 3],
            root_count: 0,
        }
    }
}

/// Voxelisation settings of [`Graph::voxelize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoxelGrid {
    /// Voxels per axis (S).
    pub size: usize,
    /// Voxel edge (metres).
    pub voxel: f32,
    /// σ of the keypoint Gaussians, in voxels.
    pub sigma: f32,
}

impl Graph {
    fn rgbd_common(
        &self,
        op: &str,
        depth: Value,
        keypoints: Value,
        intrinsics: Value,
    ) -> Result<(usize, usize, usize, usize), GraphError> {
        for (name, v) in [("depth", depth), ("keypoints", keypoints), ("intrinsics", intrinsics)] {
            self.require_f32(op, name, v)?;
        }
        let d = self.shape(depth).to_vec();
        if d.len() != 2 || d.contains(&0) {
            return Err(self.shape_err(op, "depth", "(H ≥ 1, W ≥ 1)", dims_string(&d)));
        }
        let k = self.shape(keypoints).to_vec();
        if k.len() != 3 || k[2] != 3 || k[0] == 0 || k[1] == 0 {
            return Err(self.shape_err(op, "keypoints", "(P ≥ 1, K ≥ 1, 3)", dims_string(&k)));
        }
        if self.shape(intrinsics) != [4] {
            return Err(self.shape_err(
                op,
                "intrinsics",
                "(4,) = fx, fy, cx, cy",
                dims_string(self.shape(intrinsics)),
            ));
        }
        Ok((d[0], d[1], k[0], k[1]))
    }

    fn check_roots(&self, op: &str, roots: Value, people: usize) -> Result<(), GraphError> {
        self.require_f32(op, "roots", roots)?;
        if self.shape(roots) != [people, 5] {
            return Err(self.shape_err(op, "roots", format!("({people}, 5)"), dims_string(self.shape(roots))));
        }
        Ok(())
    }

    /// Per person, the root joint and its depth (`radius` ≤ [`ROOT_SEARCH_MAX_RADIUS`]; the
    /// window is clamped to the image): the first of `root_joints` (up to three
    /// keypoint indices, e.g. neck, right hip, left hip) whose confidence is ≥
    /// `threshold`, and the depth of the nearest pixel with a valid depth (> 0, finite)
    /// within `radius` pixels (Euclidean) of its rounded 2-D location; ties go to the first
    /// pixel in row-major order. Row `[found (1 or 0), root depth, root x, y, z]`, the root
    /// being the keypoint's exact 2-D location back-projected at that depth. Non-finite
    /// keypoints count as confidence 0.
    ///
    /// # Shapes
    /// `depth (H, W)` (metres), `keypoints (P, K, 3)` (u, v, confidence), `intrinsics (4,)`
    /// (fx, fy, cx, cy) → `(P, 5)`.
    #[allow(clippy::too_many_arguments)]
    pub fn root_depth(
        &mut self,
        depth: Value,
        keypoints: Value,
        intrinsics: Value,
        root_joints: &[usize],
        threshold: f32,
        radius: usize,
    ) -> Result<Value, GraphError> {
        let op = "root_depth";
        let (h, w, p, k) = self.rgbd_common(op, depth, keypoints, intrinsics)?;
        if radius > ROOT_SEARCH_MAX_RADIUS {
            return Err(self.shape_err(
                op,
                "radius",
                format!("at most {ROOT_SEARCH_MAX_RADIUS} pixels"),
                radius.to_string(),
            ));
        }
        if root_joints.is_empty() || root_joints.len() > 3 {
            return Err(self.shape_err(op, "root_joints", "1 to 3 keypoint indices", format!("{root_joints:?}")));
        }
        let mut joints = [0; 3];
        joints[..root_joints.len()].copy_from_slice(root_joints);
        let spec = RgbdSpec {
            radius,
            root_threshold: threshold,
            root_joints: joints,
            root_count: root_joints.len(),
            ..RgbdSpec::new(RgbdStage::RootDepth, [h, w], p, k)
        };
        self.push_node(
            op,
            Op::Rgbd { spec },
            vec![depth, keypoints, intrinsics],
            vec![p, 5],
            DType::F32,
        )
    }

    /// VoxelPoseNet's input volumes, one per person of `roots` (from [`Graph::root_depth`],
    /// all found): channel 0 the occupancy grid of the depth pixels around the root (voxel
    /// (k, j, i) covers `root + ((i, j, k) − S/2 + 0.5) · voxel`), channels 1..K each
    /// keypoint's 2-D Gaussian (peak 1, σ voxels) at the (x, y) voxel of its back-projection
    /// at the root depth, tiled along z.
    ///
    /// # Shapes
    /// `depth (H, W)`, `keypoints (F, K, 3)`, `roots (F, 5)`, `intrinsics (4,)` →
    /// `(F, 1 + K, S, S, S)`.
    pub fn voxelize(
        &mut self,
        depth: Value,
        keypoints: Value,
        roots: Value,
        intrinsics: Value,
        grid: VoxelGrid,
    ) -> Result<Value, GraphError> {
        let op = "voxelize";
        let (h, w, f, k) = self.rgbd_common(op, depth, keypoints, intrinsics)?;
        self.check_roots(op, roots, f)?;
        if grid.size == 0 || !(grid.voxel > 0.0 && grid.sigma > 0.0) {
            return Err(self.shape_err(op, "grid", "S ≥ 1, voxel > 0, σ > 0", format!("{grid:?}")));
        }
        let s = grid.size;
        let spec = RgbdSpec {
            grid: s,
            voxel: grid.voxel,
            sigma: grid.sigma,
            ..RgbdSpec::new(RgbdStage::Voxelize, [h, w], f, k)
        };
        self.push_node(
            op,
            Op::Rgbd { spec },
            vec![depth, keypoints, intrinsics, roots],
            vec![f, 1 + k, s, s, s],
            DType::F32,
        )
    }

    /// VoxelPoseNet's decoding: per keypoint the argmax voxel of its score volume (first on
    /// ties), C3D its score; the keypoint is the voxel centre when C3D ≥ the 2-D
    /// confidence, else the 2-D keypoint back-projected to the centre's depth.
    ///
    /// # Shapes
    /// `scoremaps (F, K, S, S, S)`, `keypoints (F, K, 3)`, `roots (F, 5)`, `intrinsics (4,)`
    /// → `(F, K, 4)`: x, y, z (metres, camera frame), C3D.
    pub fn decode_keypoints(
        &mut self,
        scoremaps: Value,
        keypoints: Value,
        roots: Value,
        intrinsics: Value,
        voxel: f32,
    ) -> Result<Value, GraphError> {
        let op = "decode_keypoints";
        self.require_f32(op, "scoremaps", scoremaps)?;
        let d = self.shape(scoremaps).to_vec();
        let kp = self.shape(keypoints).to_vec();
        if d.len() != 5 || d[2] != d[3] || d[3] != d[4] || kp.len() != 3 || kp[..2] != d[..2] || kp[2] != 3 {
            return Err(self.shape_err(
                op,
                "scoremaps and keypoints",
                "(F, K, S, S, S) and (F, K, 3)",
                format!("{} and {}", dims_string(&d), dims_string(&kp)),
            ));
        }
        self.check_roots(op, roots, d[0])?;
        let spec = RgbdSpec {
            grid: d[2],
            voxel,
            ..RgbdSpec::new(RgbdStage::Decode, [1, 1], d[0], d[1])
        };
        self.push_node(
            op,
            Op::Rgbd { spec },
            vec![scoremaps, keypoints, intrinsics, roots],
            vec![d[0], d[1], 4],
            DType::F32,
        )
    }
}

/// The most neighbours [`Graph::colorize_depth`] averages: each candidate list is chosen in
/// that many rounds of a workgroup minimum, and the rounds of one dispatch stay within
/// [`crate::bounds::MAX_LOOP_TRIPS`] (the kernels' workgroup memory, 3 KiB whatever the
/// count, is checked against the adapter's `max_compute_workgroup_storage_size` when their
/// pipelines are created, as every kernel's).
pub const COLORIZE_MAX_NEIGHBOURS: usize = 64;

/// Pixels one colourisation workgroup takes (`TILE` in `shaders/rgbd_colorize.wgsl`: 256
/// lanes × 16 slots); also the most candidate keys one merge workgroup takes.
pub(crate) const COLORIZE_TILE: usize = 4096;

/// Settings of [`Graph::colorize_depth`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorizeOptions {
    /// The object's diameter D in metres (finite, > 0): depths from D/2 in front of the
    /// reference to D behind it span the colour map. There is no universal value: set the
    /// object's; the default, 0.1 m, is a LINEMOD-sized placeholder.
    pub diameter: f32,
    /// A pixel is foreground where the mask exceeds this (finite; 0.5 for a 0/1 mask).
    pub mask_threshold: f32,
    /// How many valid foreground pixels nearest the centroid give the reference depth
    /// (1 to [`COLORIZE_MAX_NEIGHBOURS`]; mm-PVNet: 10).
    pub neighbours: usize,
}

impl Default for ColorizeOptions {
    fn default() -> Self {
        ColorizeOptions {
            diameter: 0.1,
            mask_threshold: 0.5,
            neighbours: 10,
        }
    }
}

/// The outputs of [`Graph::colorize_depth`].
#[derive(Clone, Copy, Debug)]
pub struct ColorizedDepth {
    /// `(B, 3, H, W)`: the jet colour of each pixel, RGB, each channel its `u8` value / 255
    /// (the f32 nearest it), ready to normalise like an RGB image.
    pub image: Value,
    /// `(B, 2)`: `[d_ref, found]` per image (found 1.0 or 0.0; d_ref 0 when not found).
    pub reference: Value,
}

/// Which stage an [`Op::DepthColorize`] node runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ColorizeStage {
    Sums,
    Centroid,
    Candidates,
    Merge,
    Reference,
    Map,
}

/// Sizes and settings of the colourisation stages.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ColorizeSpec {
    pub stage: ColorizeStage,
    pub batch: usize,
    pub height: usize,
    pub width: usize,
    /// Tiles (sums, centroid, candidates) or input lists (merge, reference) per image.
    pub lists: usize,
    /// Output lists per image (merge).
    pub groups: usize,
    /// Input lists per merge workgroup.
    pub per_group: usize,
    pub neighbours: usize,
    pub mask_threshold: f32,
    pub diameter: f32,
}

/// OpenCV's `COLORMAP_JET` as RGB rows: row u is the colour `cv2.applyColorMap` gives level u
/// (its BGR reversed).
///
/// Built as OpenCV's `modules/imgproc/src/colormap.cpp` builds it (OpenCV 4 and 5): the base
/// map is GNU Octave's jet at the 256 points x = i / 255,
/// r = clamp(min(4x − 1.5, 4.5 − 4x), 0, 1), g = clamp(min(4x − 0.5, 3.5 − 4x), 0, 1),
/// b = clamp(min(4x + 0.5, 2.5 − 4x), 0, 1) (OpenCV stores them as f32 literals, here the f32
/// nearest each exact value), linearly interpolated in f32 (`interp1`: breakpoints and sample
/// points both `linspace(0, 1, 256)` in f32, a binary search, then
/// y_lo + (x − x_lo)·(y_hi − y_lo)/(x_hi − x_lo)) and scaled to 8 bits by
/// `convertTo(CV_8U, 255)`: round half to even of the f32 product with 255, saturated.
/// The interpolation is not an identity in f32: level 159's blue is 2, not the 1 that
/// rounding b·255 directly gives.
pub fn jet_colormap() -> [[u8; 3]; 256] {
    const N: usize = 256;
    // linspace(0, 1, n) in f32: x0 + i·step with step = (x1 − x0) / (n − 1).
    let step = 1f32 / (N - 1) as f32;
    let x: Vec<f32> = (0..N).map(|i| i as f32 * step).collect();
    // Octave's jet at i / 255 exactly: 510·channel = clamp(min(8i + a, b − 8i), 0, 510).
    let base = |a: i64, b: i64| -> Vec<f32> {
        (0..N as i64)
            .map(|i| ((8 * i + a).min(b - 8 * i).clamp(0, 510) as f64 / 510.0) as f32)
            .collect()
    };
    let channels = [base(-765, 2295), base(-255, 1785), base(255, 1275)];
    let mut table = [[0u8; 3]; N];
    for (c, y) in channels.iter().enumerate() {
        for (k, &xi) in x.iter().enumerate() {
            // interp1_: bounds, then the binary search for x_lo < xi ≤ x_hi.
            let (mut low, mut high) = (0usize, N - 1);
            if xi < x[low] {
                high = 1;
            }
            if xi > x[high] {
                low = high - 1;
            }
            while high - low > 1 {
                let mid = low + ((high - low) >> 1);
                if xi > x[mid] {
                    low = mid;
                } else {
                    high = mid;
                }
            }
            let v = 0f32 + (y[low] + (xi - x[low]) * (y[high] - y[low]) / (x[high] - x[low]));
            table[k][c] = (v * 255f32).round_ties_even().clamp(0.0, 255.0) as u8;
        }
    }
    table
}

impl Graph {
    /// mm-PVNet's depth colourisation (our reading of the deliverable), per image:
    ///
    /// 1. **Centroid** of the foreground (mask > `mask_threshold`): the count n and the sums
    ///    Σx, Σy of the foreground pixels' columns x and rows y as exact u32 integers, then
    ///    cx = f32(Σx) / f32(n), cy = f32(Σy) / f32(n), each conversion and the division
    ///    rounded as IEEE float32 does (to nearest, ties to even: NumPy's
    ///    `np.float32(sx) / np.float32(n)`); the kernels compute them with integers, so no
    ///    device's division error enters.
    /// 2. **Reference depth**: among foreground pixels with a valid depth (finite and > 0;
    ///    0 means no depth), the `neighbours` nearest the centroid by the f32 squared distance
    ///    `fl(fl((x − cx)²) + fl((y − cy)²))` (every operation rounded to f32, no fused
    ///    multiply-add), ties to the smaller row-major index y·W + x. d_ref is their depths
    ///    summed in f32 in ascending (distance, index) order, divided by their count
    ///    (correctly rounded); fewer than `neighbours` such pixels give the mean of those.
    ///    `found` is 1 when at least one exists, else 0 (an empty mask or one without valid
    ///    depth is no error: d_ref = 0).
    /// 3. **Colour** of every pixel: d its depth, or 0 where it is not valid;
    ///    d_rel = clamp(d − d_ref, −D/2, D), u = round_half_even(fl(fl(d_rel + D/2) · s)),
    ///    saturated to 0..=255, with s = fl(255 / fl(1.5·D)) computed once in f32: v·255 for
    ///    v = (d_rel + D/2) / (3D/2). Ties to even as OpenCV's `saturate_cast<uchar>`
    ///    rounds. The pixel's colour is row u of [`jet_colormap`] (OpenCV's
    ///    `applyColorMap(u, COLORMAP_JET)` in RGB order), each channel's u8 / 255.
    ///
    /// The work is split so no invocation's loops grow with the image: tiles of 4096 pixels
    /// give partial sums and their `neighbours` nearest candidates, merged by groups of lists
    /// until one is left. Images up to H·W·(max(H, W) − 1)/2 ≤ 2³² − 1 (the sums stay exact
    /// in u32: 1080 × 1920 fits) are accepted. Devices that flush subnormal floats to zero
    /// may treat depths below f32's smallest normal (≈ 1.2e-38 m) as missing.
    ///
    /// Errors: [`GraphError::DType`] for a non-f32 operand; [`GraphError::Shape`] when mask
    /// and depth are not the same `(B, H, W)` or the image is too large for exact sums;
    /// [`GraphError::Value`] for a diameter that is not finite and > 0, a non-finite mask
    /// threshold, or `neighbours` outside 1 to [`COLORIZE_MAX_NEIGHBOURS`].
    ///
    /// # Shapes
    /// `mask (B, H, W)`, `depth (B, H, W)` (metres) → `image (B, 3, H, W)` (RGB / 255),
    /// `reference (B, 2)` (`[d_ref, found]`).
    pub fn colorize_depth(
        &mut self,
        mask: Value,
        depth: Value,
        options: ColorizeOptions,
    ) -> Result<ColorizedDepth, GraphError> {
        let op = "colorize_depth";
        self.require_f32(op, "mask", mask)?;
        self.require_f32(op, "depth", depth)?;
        let m = self.shape(mask).to_vec();
        let d = self.shape(depth).to_vec();
        if m.len() != 3 || m != d {
            return Err(self.shape_err(
                op,
                "mask and depth",
                "the same (B, H, W)",
                format!("{} and {}", dims_string(&m), dims_string(&d)),
            ));
        }
        let (b, h, w) = (m[0], m[1], m[2]);
        // Σx ≤ H·W·(W − 1)/2 and Σy ≤ W·H·(H − 1)/2.
        let sum_bound = (h as u128) * (w as u128) * (h.max(w) as u128 - 1) / 2;
        if sum_bound > u32::MAX as u128 {
            return Err(self.shape_err(
                op,
                "image",
                "H·W·(max(H, W) − 1)/2 ≤ 2³² − 1 (exact u32 centroid sums)",
                dims_string(&m),
            ));
        }
        let value_err = |g: &Self, what: &str, expected: String, found: String| GraphError::Value {
            node: g.node_name(op),
            what: what.into(),
            expected,
            found,
        };
        if !(options.diameter.is_finite() && options.diameter > 0.0) {
            return Err(value_err(
                self,
                "diameter",
                "a finite number > 0 (metres)".into(),
                options.diameter.to_string(),
            ));
        }
        if !options.mask_threshold.is_finite() {
            return Err(value_err(
                self,
                "mask_threshold",
                "a finite number".into(),
                options.mask_threshold.to_string(),
            ));
        }
        let k = options.neighbours;
        if !(1..=COLORIZE_MAX_NEIGHBOURS).contains(&k) {
            return Err(value_err(
                self,
                "neighbours",
                format!("1 to {COLORIZE_MAX_NEIGHBOURS}"),
                k.to_string(),
            ));
        }
        let tiles = (h * w).div_ceil(COLORIZE_TILE);
        let spec = |stage, lists| ColorizeSpec {
            stage,
            batch: b,
            height: h,
            width: w,
            lists,
            groups: 0,
            per_group: 0,
            neighbours: k,
            mask_threshold: options.mask_threshold,
            diameter: options.diameter,
        };
        let node = |g: &mut Self, name: &str, spec: ColorizeSpec, inputs: Vec<Value>, shape: Vec<usize>, dtype| {
            g.push_node(name, Op::DepthColorize { spec }, inputs, shape, dtype)
        };
        let sums = node(
            self,
            "colorize_sums",
            spec(ColorizeStage::Sums, tiles),
            vec![mask],
            vec![b, tiles, 3],
            DType::I32,
        )?;
        let centroid = node(
            self,
            "colorize_centroid",
            spec(ColorizeStage::Centroid, tiles),
            vec![sums],
            vec![b, 4],
            DType::I32,
        )?;
        let mut lists = node(
            self,
            "colorize_candidates",
            spec(ColorizeStage::Candidates, tiles),
            vec![mask, depth, centroid],
            vec![b, tiles, k, 2],
            DType::I32,
        )?;
        let mut count = tiles;
        let per_group = COLORIZE_TILE / k;
        while count > 1 {
            let groups = count.div_ceil(per_group);
            let merge = ColorizeSpec {
                groups,
                per_group,
                ..spec(ColorizeStage::Merge, count)
            };
            lists = node(
                self,
                "colorize_merge",
                merge,
                vec![lists],
                vec![b, groups, k, 2],
                DType::I32,
            )?;
            count = groups;
        }
        let reference = node(
            self,
            "colorize_reference",
            spec(ColorizeStage::Reference, 1),
            vec![lists, depth],
            vec![b, 2],
            DType::F32,
        )?;
        let table: Vec<f32> = jet_colormap()
            .iter()
            .flat_map(|rgb| rgb.map(|c| f32::from(c) / 255.0))
            .collect();
        let table = self.weight("colorize_depth.jet_colormap", &[256, 3], table)?;
        let image = node(
            self,
            "colorize_map",
            spec(ColorizeStage::Map, tiles),
            vec![table, depth, reference],
            vec![b, 3, h, w],
            DType::F32,
        )?;
        Ok(ColorizedDepth { image, reference })
    }
}
