//! Point-cloud and body-model ops: PointNet++ sampling and grouping, rotation
//! parameterisations, kinematic chains and linear blend skinning.

use super::{dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Points up to which farthest-point sampling keeps its distances in workgroup memory
/// (`RESIDENT_CAP` in point_cloud.wgsl); larger clouds use a scratch buffer.
pub const FPS_RESIDENT_POINTS: usize = 3072;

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
    fn require_i32(&self, op: &str, operand: &str, v: Value) -> Result<(), GraphError> {
        let found = self.check(v)?.dtype;
        if found != DType::I32 {
            return Err(GraphError::DType {
                node: self.node_name(op),
                operand: operand.into(),
                expected: DType::I32,
                found,
            });
        }
        Ok(())
    }

    /// Checks `v` is f32 `(B, N, channels)` (any `B`, `N` when `None`) and returns its dims.
    fn require_rows(
        &self,
        op: &str,
        operand: &str,
        v: Value,
        batch: Option<usize>,
        channels: Option<usize>,
    ) -> Result<[usize; 3], GraphError> {
        self.require_f32(op, operand, v)?;
        let d = self.shape(v).to_vec();
        let ok = d.len() == 3 && batch.is_none_or(|b| d[0] == b) && channels.is_none_or(|c| d[2] == c);
        if !ok {
            let expected = format!(
                "({}, N, {})",
                batch.map_or("B".to_string(), |b| b.to_string()),
                channels.map_or("C".to_string(), |c| c.to_string())
            );
            return Err(self.shape_err(op, operand, expected, dims_string(&d)));
        }
        Ok([d[0], d[1], d[2]])
    }

    /// Farthest point sampling: starts at index 0 and repeatedly takes the point whose
    /// squared Euclidean distance to the chosen set is largest, ties to the lowest index.
    /// Unlike pointnet2_ops it does not skip points near the origin. Once every distinct
    /// point is chosen all distances are 0 and index 0 repeats (so `npoint > N` is allowed).
    /// A workgroup per batch element runs the steps, as many per dispatch as the loop bound
    /// allows ([`fps_steps_per_dispatch`](crate::bounds::fps_steps_per_dispatch)).
    ///
    /// # Shapes
    /// `points (B, N, 3)` → i32 `(B, npoint)`.
    pub fn farthest_point_sample(&mut self, points: Value, npoint: usize) -> Result<Value, GraphError> {
        let [batch, n, _] = self.require_rows("farthest_point_sample", "points", points, None, Some(3))?;
        if npoint == 0 {
            return Err(self.shape_err("farthest_point_sample", "npoint", "at least 1", "0"));
        }
        // Workgroup memory does not survive a dispatch: resident only where one dispatch runs
        // every step.
        let resident = n <= FPS_RESIDENT_POINTS && npoint - 1 <= crate::bounds::fps_steps_per_dispatch(n);
        let mut inputs = vec![points];
        if !resident {
            let scratch = self.push_node("fps_distances", Op::Scratch, vec![], vec![batch, n], DType::F32)?;
            inputs.push(scratch);
        }
        self.push_node(
            "farthest_point_sample",
            Op::FarthestPointSample {
                batch,
                n,
                npoint,
                resident,
            },
            inputs,
            vec![batch, npoint],
            DType::I32,
        )
    }

    /// Ball query: for each centroid, the first `nsample` point indices (in index order)
    /// with squared distance strictly below `radius²`; unfilled slots repeat the first hit,
    /// and a ball with no point at all is filled with 0 (pointnet2_ops' convention).
    ///
    /// # Shapes
    /// `points (B, N, 3)`, `centroids (B, S, 3)` → i32 `(B, S, nsample)`.
    pub fn ball_query(
        &mut self,
        points: Value,
        centroids: Value,
        radius: f32,
        nsample: usize,
    ) -> Result<Value, GraphError> {
        let [batch, n, _] = self.require_rows("ball_query", "points", points, None, Some(3))?;
        let [_, s, _] = self.require_rows("ball_query", "centroids", centroids, Some(batch), Some(3))?;
        if nsample == 0 || !(radius.is_finite() && radius > 0.0) {
            return Err(self.shape_err(
                "ball_query",
                "radius, nsample",
                "a finite radius > 0 and nsample ≥ 1",
                format!("{radius}, {nsample}"),
            ));
        }
        let mut inputs = vec![points, centroids];
        // Clouds past one dispatch's scan carry each ball's count between dispatches.
        if n > crate::bounds::BALL_QUERY_CHUNK {
            inputs.push(self.push_node("ball_found", Op::Scratch, vec![], vec![batch, s], DType::I32)?);
        }
        self.push_node(
            "ball_query",
            Op::BallQuery {
                n,
                npoint: s,
                nsample,
                radius_squared: radius * radius,
            },
            inputs,
            vec![batch, s, nsample],
            DType::I32,
        )
    }

    /// Gathers each neighbourhood as `[xyz − centroid, features]` (`xyz_first`, PointNet++
    /// SSG) or `[features, xyz − centroid]` (yanx27's MSG). Relative coordinates are not
    /// divided by the radius.
    ///
    /// # Shapes
    /// `points (B, N, 3)`, `centroids (B, S, 3)`, i32 `index (B, S, K)`, `features (B, N, C)`
    /// → `(B, S, K, 3 + C)` (`C = 0` without features).
    pub fn group_points(
        &mut self,
        points: Value,
        centroids: Value,
        index: Value,
        features: Option<Value>,
        xyz_first: bool,
    ) -> Result<Value, GraphError> {
        let [batch, n, _] = self.require_rows("group_points", "points", points, None, Some(3))?;
        let [_, s, _] = self.require_rows("group_points", "centroids", centroids, Some(batch), Some(3))?;
        self.require_i32("group_points", "index", index)?;
        let di = self.shape(index).to_vec();
        if di.len() != 3 || di[0] != batch || di[1] != s {
            return Err(self.shape_err("group_points", "index", format!("({batch}, {s}, K)"), dims_string(&di)));
        }
        let mut inputs = vec![points, centroids, index];
        let mut feature_channels = 0;
        if let Some(f) = features {
            let [_, fnum, c] = self.require_rows("group_points", "features", f, Some(batch), None)?;
            if fnum != n {
                return Err(self.shape_err(
                    "group_points",
                    "features",
                    format!("({batch}, {n}, C)"),
                    dims_string(self.shape(f)),
                ));
            }
            feature_channels = c;
            inputs.push(f);
        }
        self.push_node(
            "group_points",
            Op::GroupPoints {
                n,
                npoint: s,
                nsample: di[2],
                feature_channels,
                xyz_first,
            },
            inputs,
            vec![batch, s, di[2], 3 + feature_channels],
            DType::F32,
        )
    }

    /// A grouped first layer without the grouped tensor. Since `W·[p − c, f] = W·[p, f] −
    /// W_xyz·c`, a 1×1 conv over neighbourhoods equals `act(P[index] − C + bias)` with
    /// `P = W·[p, f]` per point and `C = W_xyz·c` per centroid: B·(N + S) rows of matmul
    /// instead of B·S·K. `relu` selects ReLU (else identity).
    ///
    /// # Shapes
    /// `projected_points (B, N, D)`, `projected_centroids (B, S, D)`, i32 `index (B, S, K)`,
    /// `bias (D,)` → `(B, S, K, D)`.
    pub fn group_projected(
        &mut self,
        projected_points: Value,
        projected_centroids: Value,
        index: Value,
        bias: Value,
        relu: bool,
    ) -> Result<Value, GraphError> {
        let op = "group_projected";
        let [batch, n, d] = self.require_rows(op, "projected_points", projected_points, None, None)?;
        let [_, s, _] = self.require_rows(op, "projected_centroids", projected_centroids, Some(batch), Some(d))?;
        self.require_i32(op, "index", index)?;
        let di = self.shape(index).to_vec();
        if di.len() != 3 || di[0] != batch || di[1] != s {
            return Err(self.shape_err(op, "index", format!("({batch}, {s}, K)"), dims_string(&di)));
        }
        self.require_f32(op, "bias", bias)?;
        if self.shape(bias) != [d] {
            return Err(self.shape_err(op, "bias", format!("({d},)"), dims_string(self.shape(bias))));
        }
        self.push_node(
            op,
            Op::GroupProjected {
                n,
                npoint: s,
                nsample: di[2],
                channels: d,
                relu,
            },
            vec![projected_points, projected_centroids, index, bias],
            vec![batch, s, di[2], d],
            DType::F32,
        )
    }

    /// OpenCV's `warpAffine(INTER_LINEAR, BORDER_CONSTANT 0)` of a float image (exact
    /// bilinear weights, as OpenCV 5 computes them for float images; OpenCV 4 rounds source
    /// positions to 1/32 pixel), then `(v − mean[c]) / std[c]`: an image crop such as HMR2's
    /// bounding-box patch, on the GPU. `inverse_transform` maps destination to source pixels
    /// ([`invert_affine`] of `cv2.getAffineTransform`'s matrix) and is an input, so a new box
    /// per frame only rewrites six numbers. Output column `x` is destination column
    /// `x + x_shift` (HMR2 keeps columns 32..224 of its 256 patch).
    ///
    /// # Shapes
    /// `image (H, W, C)`, `inverse_transform (6,)`, `mean_std (2C)` (means, then standard
    /// deviations) → `(C, out_h, out_w)`.
    pub fn warp_affine(
        &mut self,
        image: Value,
        inverse_transform: Value,
        mean_std: Value,
        out_size: [usize; 2],
        x_shift: usize,
    ) -> Result<Value, GraphError> {
        let op = "warp_affine";
        self.require_f32(op, "image", image)?;
        let di = self.shape(image).to_vec();
        if di.len() != 3 {
            return Err(self.shape_err(op, "image", "(H, W, C)", dims_string(&di)));
        }
        let (h, w, c) = (di[0], di[1], di[2]);
        self.require_f32(op, "inverse_transform", inverse_transform)?;
        if self.shape(inverse_transform) != [6] {
            return Err(self.shape_err(
                op,
                "inverse_transform",
                "(6,)",
                dims_string(self.shape(inverse_transform)),
            ));
        }
        self.require_f32(op, "mean_std", mean_std)?;
        if self.shape(mean_std) != [2 * c] {
            return Err(self.shape_err(
                op,
                "mean_std",
                format!("({},)", 2 * c),
                dims_string(self.shape(mean_std)),
            ));
        }
        let [out_h, out_w] = out_size;
        if out_h == 0 || out_w == 0 {
            return Err(self.shape_err(op, "out_size", "positive", format!("{out_size:?}")));
        }
        self.push_node(
            op,
            Op::WarpAffine {
                height: h,
                width: w,
                channels: c,
                out_h,
                out_w,
                x_shift,
            },
            vec![image, inverse_transform, mean_std],
            vec![c, out_h, out_w],
            DType::F32,
        )
    }

    /// A separable blur of a channels-last image, clamping at the border: rows first, then
    /// columns, each weighted by `taps` (tap `radius + d` for the neighbour at offset `d`).
    /// With Gaussian taps this is `scipy.ndimage.gaussian_filter(image, (σ, σ, 0),
    /// mode="nearest")`, the anti-alias blur skimage's `gaussian` applies (see
    /// [`gaussian_taps`]). Taps beyond the needed radius may be
    /// zero, so one graph serves every smaller σ.
    ///
    /// # Shapes
    /// `image (H, W, C)`, `taps (2R + 1,)` → `(H, W, C)`.
    pub fn gaussian_blur(&mut self, image: Value, taps: Value) -> Result<Value, GraphError> {
        let op = "gaussian_blur";
        self.require_f32(op, "image", image)?;
        self.require_f32(op, "taps", taps)?;
        let di = self.shape(image).to_vec();
        if di.len() != 3 || di.contains(&0) {
            return Err(self.shape_err(op, "image", "(H, W, C), all positive", dims_string(&di)));
        }
        let dt = self.shape(taps).to_vec();
        if dt.len() != 1 || dt[0].is_multiple_of(2) {
            return Err(self.shape_err(op, "taps", "(2R + 1,)", dims_string(&dt)));
        }
        let mut x = image;
        for axis in 0..2 {
            x = self.push_node(
                op,
                Op::BlurAxis {
                    height: di[0],
                    width: di[1],
                    channels: di[2],
                    radius: dt[0] / 2,
                    axis,
                },
                vec![x, taps],
                di.clone(),
                DType::F32,
            )?;
        }
        Ok(x)
    }

    /// Batched row gather (`index_points` in PointNet++ code): `out[b, s] = x[b, index[b, s]]`.
    /// Indices outside `[0, N)` yield zeros.
    ///
    /// # Shapes
    /// `x (B, N, C)`, i32 `index (B, S)` → `(B, S, C)`.
    pub fn gather_rows(&mut self, x: Value, index: Value) -> Result<Value, GraphError> {
        let [batch, n, c] = self.require_rows("gather_rows", "x", x, None, None)?;
        self.require_i32("gather_rows", "index", index)?;
        let di = self.shape(index).to_vec();
        if di.len() != 2 || di[0] != batch {
            return Err(self.shape_err("gather_rows", "index", format!("({batch}, S)"), dims_string(&di)));
        }
        self.push_node(
            "gather_rows",
            Op::GatherRows {
                n,
                rows: di[1],
                channels: c,
            },
            vec![x, index],
            vec![batch, di[1], c],
            DType::F32,
        )
    }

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
        mode: u32,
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
        let out = if mode == 1 {
            vec![batch, count, 3]
        } else {
            vec![count, batch, 12]
        };
        self.push_node(
            op,
            Op::RigidTransform {
                batch,
                joints: count,
                mode,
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
        self.chain("posed_joints", rotations, joints, parents, 1)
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
        self.chain("skinning_transforms", rotations, joints, parents, 0)
    }

    /// The input row of SMPL's fused blend-shape product: `[betas | (R_1 − I) … (R_{J−1} − I) |
    /// 0 …]`, the rotations flattened row-major without the root (smplx's pose feature), zero
    /// padded to a multiple of 4 columns (the padded width is returned with the value).
    ///
    /// # Shapes
    /// `betas (B, nb)`, `rotations (B, J, 3, 3)` → `(B, ⌈(nb + 9(J − 1)) / 4⌉·4)`.
    pub fn blend_shape_input(&mut self, betas: Value, rotations: Value) -> Result<(Value, usize), GraphError> {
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
        let width = (db[1] + 9 * (dr[1] - 1)).next_multiple_of(4);
        let v = self.push_node(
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
        )?;
        Ok((v, width))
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

/// Normalised Gaussian taps of σ as scipy's `gaussian_filter1d` makes them (radius
/// [`gaussian_radius`]), centred in a `2 radius + 1` array and zero beyond; σ ≤ 0 gives the
/// identity. A `radius` below the needed one folds the kernel's tails into the end taps: with
/// [`Graph::gaussian_blur`]'s nearest border that is exact once `radius` ≥ the image's longer
/// side − 1 (every tap that far out reads the border pixel), so a blur never needs more taps
/// than the image is long.
pub fn gaussian_taps(sigma: f64, radius: usize) -> Vec<f32> {
    let needed = gaussian_radius(sigma);
    let mut taps = vec![0f32; 2 * radius + 1];
    if sigma <= 0.0 || needed == 0 {
        taps[radius] = 1.0;
        return taps;
    }
    let r = needed as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|d| (-0.5 * (d * d) as f64 / (sigma * sigma)).exp())
        .collect();
    let total: f64 = w.iter().sum();
    let mut folded = vec![0f64; 2 * radius + 1];
    for (i, v) in w.iter().enumerate() {
        let d = (i as i64 - r).clamp(-(radius as i64), radius as i64);
        folded[(d + radius as i64) as usize] += v / total;
    }
    for (t, v) in taps.iter_mut().zip(folded) {
        *t = v as f32;
    }
    taps
}

/// scipy's Gaussian radius for σ: `int(4 σ + 0.5)` (truncate 4); 0 for σ ≤ 0 or not finite.
pub fn gaussian_radius(sigma: f64) -> usize {
    if sigma > 0.0 && sigma.is_finite() {
        (4.0 * sigma + 0.5) as usize
    } else {
        0
    }
}

/// The inverse of a 2×3 affine transform, as OpenCV's `invertAffineTransform` (in f64);
/// `None` when it is singular.
pub fn invert_affine(m: [f64; 6]) -> Option<[f64; 6]> {
    let det = m[0] * m[4] - m[1] * m[3];
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let d = 1.0 / det;
    let (a11, a22) = (m[4] * d, m[0] * d);
    let (a12, a21) = (-m[1] * d, -m[3] * d);
    Some([a11, a12, -a11 * m[2] - a12 * m[5], a21, a22, -a21 * m[2] - a22 * m[5]])
}
