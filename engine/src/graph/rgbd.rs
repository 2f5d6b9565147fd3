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
