//! Body-model ops: rotation parameterisations, the kinematic chain, the blend-shape input
//! and linear blend skinning (`kernels/body.rs`, `shaders/body_*.wgsl`).

use super::{dims_string, ChainOutput, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// How a 6-D rotation's six numbers map to the two Gram–Schmidt columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Rot6dLayout {
    /// `a1 = x[0..3]`, `a2 = x[3..6]`: 4D-Humans / HMR2's
    /// `reshape(-1, 2, 3).permute(0, 2, 1)`.
    #[default]
    Hmr2,
    /// `a1 = x[0, 2, 4]`, `a2 = x[1, 3, 5]`: SPIN's `reshape(-1, 3, 2)`.
    Spin,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RotationKind {
    AxisAngle,
    Rot6d(Rot6dLayout),
}

impl Graph {
    fn rotation(&mut self, op: &str, x: Value, kind: RotationKind, width: usize) -> Result<Value, GraphError> {
        self.require_f32(op, "x", x)?;
        let d = self.shape(x).to_vec();
        if d.last() != Some(&width) {
            return Err(self.shape_err(op, "x", format!("(..., {width})"), dims_string(&d)));
        }
        let count = d.iter().product::<usize>() / width;
        let mut out = d[..d.len() - 1].to_vec();
        out.extend([3, 3]);
        self.push_node(op, Op::Rotation { kind, count }, vec![x], out, DType::F32)
    }

    /// Axis-angle vectors to rotation matrices, exactly as smplx's `batch_rodrigues`
    /// (`angle = ‖r + 1e-8‖`, `R = I + sin θ K + (1 − cos θ) K²`).
    ///
    /// # Shapes
    /// `(..., 3)` → `(..., 3, 3)`, row-major.
    pub fn axis_angle_to_matrix(&mut self, x: Value) -> Result<Value, GraphError> {
        self.rotation("axis_angle_to_matrix", x, RotationKind::AxisAngle, 3)
    }

    /// 6-D rotations (Zhou et al.) to matrices by Gram–Schmidt: columns `b1`, `b2`, `b1 × b2`.
    ///
    /// # Shapes
    /// `(..., 6)` → `(..., 3, 3)`, row-major.
    pub fn rot6d_to_matrix(&mut self, x: Value, layout: Rot6dLayout) -> Result<Value, GraphError> {
        self.rotation("rot6d_to_matrix", x, RotationKind::Rot6d(layout), 6)
    }

    fn chain(
        &mut self,
        op: &str,
        rotations: Value,
        joints: Value,
        parents: Value,
        output: ChainOutput,
    ) -> Result<Value, GraphError> {
        self.require_f32(op, "rotations", rotations)?;
        let [batch, count, _] = self.require_rows(op, "joints", joints, None, Some(3))?;
        let dr = self.shape(rotations).to_vec();
        if dr != [batch, count, 3, 3] {
            return Err(self.shape_err(op, "rotations", format!("({batch}, {count}, 3, 3)"), dims_string(&dr)));
        }
        self.require_i32(op, "parents", parents)?;
        if self.shape(parents) != [count] {
            return Err(self.shape_err(op, "parents", format!("({count},)"), dims_string(self.shape(parents))));
        }
        let out = if output == ChainOutput::PosedJoints {
            vec![batch, count, 3]
        } else {
            vec![count, batch, 12]
        };
        self.push_node(
            op,
            Op::RigidTransform {
                batch,
                joints: count,
                output,
            },
            vec![rotations, joints, parents],
            out,
            DType::F32,
        )
    }

    /// The posed joint positions of a kinematic tree (smplx's `batch_rigid_transform`):
    /// the translations of `G_i = G_parent(i) · [R_i | J_i − J_parent(i)]`. `parents` holds −1
    /// for roots and must satisfy `parents[i] < i` (checked by the caller: the shader trusts it).
    ///
    /// # Shapes
    /// `rotations (B, J, 3, 3)`, `joints (B, J, 3)`, i32 `parents (J,)` → `(B, J, 3)`.
    pub fn posed_joints(&mut self, rotations: Value, joints: Value, parents: Value) -> Result<Value, GraphError> {
        self.chain("posed_joints", rotations, joints, parents, ChainOutput::PosedJoints)
    }

    /// The skinning transforms of the same chain, `A_i = [R_Gi | t_Gi − R_Gi J_i]`, as the input
    /// [`Graph::skin_vertices`] takes: the top three rows of each `A_i`, joint-major.
    ///
    /// # Shapes
    /// `rotations (B, J, 3, 3)`, `joints (B, J, 3)`, i32 `parents (J,)` → `(J, B, 12)`.
    pub fn skinning_transforms(
        &mut self,
        rotations: Value,
        joints: Value,
        parents: Value,
    ) -> Result<Value, GraphError> {
        self.chain(
            "skinning_transforms",
            rotations,
            joints,
            parents,
            ChainOutput::SkinningTransforms,
        )
    }

    /// The input row of SMPL's fused blend-shape product: `[betas | (R_1 − I) … (R_{J−1} − I)]`,
    /// the rotations flattened row-major without the root (smplx's pose feature).
    ///
    /// # Shapes
    /// `betas (B, nb)`, `rotations (B, J, 3, 3)` → `(B, nb + 9(J − 1))`.
    pub fn blend_shape_input(&mut self, betas: Value, rotations: Value) -> Result<Value, GraphError> {
        let op = "blend_shape_input";
        self.require_f32(op, "betas", betas)?;
        self.require_f32(op, "rotations", rotations)?;
        let db = self.shape(betas).to_vec();
        let dr = self.shape(rotations).to_vec();
        if db.len() != 2 || dr.len() != 4 || dr[0] != db[0] || dr[1] < 2 || dr[2..] != [3, 3] {
            return Err(self.shape_err(
                op,
                "betas, rotations",
                "(B, nb) and (B, J ≥ 2, 3, 3)",
                format!("{} and {}", dims_string(&db), dims_string(&dr)),
            ));
        }
        let width = db[1] + 9 * (dr[1] - 1);
        self.push_node(
            op,
            Op::BlendShapeInput {
                batch: db[0],
                betas: db[1],
                joints: dr[1],
                width,
            },
            vec![betas, rotations],
            vec![db[0], width],
            DType::F32,
        )
    }

    /// Linear blend skinning: `v' = (Σ_j w_vj A_j) · [v; 1] + translation`. The weighted sum
    /// of transforms for every vertex and batch element is one matmul (`W · A`, as smplx
    /// computes it), then one kernel applies them; any number of joints.
    ///
    /// # Shapes
    /// `vertices (B, V, 3)`, `weights (V, J)`, `transforms (J, B, 12)` (from
    /// [`Graph::skinning_transforms`]), `translation (B, 3)` → `(B, V, 3)`.
    pub fn skin_vertices(
        &mut self,
        vertices: Value,
        weights: Value,
        transforms: Value,
        translation: Option<Value>,
    ) -> Result<Value, GraphError> {
        let op = "skin_vertices";
        let [batch, v, _] = self.require_rows(op, "vertices", vertices, None, Some(3))?;
        self.require_f32(op, "weights", weights)?;
        self.require_f32(op, "transforms", transforms)?;
        let dw = self.shape(weights).to_vec();
        if dw.len() != 2 || dw[0] != v {
            return Err(self.shape_err(op, "weights", format!("({v}, J)"), dims_string(&dw)));
        }
        let joints = dw[1];
        let dt = self.shape(transforms).to_vec();
        if dt != [joints, batch, 12] {
            return Err(self.shape_err(op, "transforms", format!("({joints}, {batch}, 12)"), dims_string(&dt)));
        }
        if let Some(t) = translation {
            self.require_f32(op, "translation", t)?;
            if self.shape(t) != [batch, 3] {
                return Err(self.shape_err(op, "translation", format!("({batch}, 3)"), dims_string(self.shape(t))));
            }
        }
        let rows = self.reshape(transforms, &[joints as isize, (batch * 12) as isize])?;
        let blended = self.matmul(weights, rows)?;
        let mut inputs = vec![vertices, blended];
        inputs.extend(translation);
        self.push_node(
            op,
            Op::ApplyBlendedTransforms {
                batch,
                vertices: v,
                translation: translation.is_some(),
            },
            inputs,
            vec![batch, v, 3],
            DType::F32,
        )
    }
}
