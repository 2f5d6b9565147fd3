//! Point clouds onto camera images: per-point pinhole projection and a nearest-depth image
//! (CNN-LVI's LiDAR–camera projection, overlays). The camera is one `(20,)` tensor: fx, fy,
//! cx, cy, then the row-major 4 × 4 extrinsic (cloud → camera), so a new calibration per
//! frame rewrites 20 numbers.

use super::{dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Which kernel an [`Op::Projection`] node runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ProjectionStage {
    Points,
    Depth,
}

/// Sizes of a projection node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ProjectionSpec {
    pub stage: ProjectionStage,
    pub batch: usize,
    pub points: usize,
    pub height: usize,
    pub width: usize,
    pub near: f32,
}

impl Graph {
    fn projection_operands(&self, op: &str, points: Value, camera: Value) -> Result<(usize, usize), GraphError> {
        self.require_f32(op, "points", points)?;
        self.require_f32(op, "camera", camera)?;
        let p = self.shape(points).to_vec();
        if p.len() != 3 || p[2] != 3 || self.shape(camera) != [20] {
            return Err(self.shape_err(
                op,
                "points and camera",
                "(B, N, 3) and (20,): fx, fy, cx, cy, the 4 × 4 extrinsic row-major",
                format!("{} and {}", dims_string(&p), dims_string(self.shape(camera))),
            ));
        }
        Ok((p[0], p[1]))
    }

    /// Each point in the camera and projected: `(u, v, z)` with `(u, v) = (fx x / z + cx,
    /// fy y / z + cy)` after the extrinsic; points with `z ≤ near` get `(NaN, NaN, z)`.
    ///
    /// # Shapes
    /// `points (B, N, 3)`, `camera (20,)` → `(B, N, 3)`.
    pub fn project_points(&mut self, points: Value, camera: Value, near: f32) -> Result<Value, GraphError> {
        let (b, n) = self.projection_operands("project_points", points, camera)?;
        let spec = ProjectionSpec {
            stage: ProjectionStage::Points,
            batch: b,
            points: n,
            height: 0,
            width: 0,
            near,
        };
        self.push_node(
            "project_points",
            Op::Projection { spec },
            vec![points, camera],
            vec![b, n, 3],
            DType::F32,
        )
    }

    /// A depth image of the points: each pixel the smallest depth `z > near` of the points
    /// whose `(u, v)` rounds to it (pixel centres at integer coordinates), 0 where none does.
    ///
    /// # Shapes
    /// `points (B, N, 3)`, `camera (20,)` → `(B, H, W)` for `size = [H, W]`.
    pub fn depth_image(
        &mut self,
        points: Value,
        camera: Value,
        size: [usize; 2],
        near: f32,
    ) -> Result<Value, GraphError> {
        let (b, n) = self.projection_operands("depth_image", points, camera)?;
        if size.contains(&0) || !near.is_finite() {
            return Err(self.shape_err(
                "depth_image",
                "size and near",
                "a positive size, a finite near plane",
                format!("{size:?}, {near}"),
            ));
        }
        let spec = ProjectionSpec {
            stage: ProjectionStage::Depth,
            batch: b,
            points: n,
            height: size[0],
            width: size[1],
            near,
        };
        self.push_node(
            "depth_image",
            Op::Projection { spec },
            vec![points, camera],
            vec![b, size[0], size[1]],
            DType::F32,
        )
    }
}
