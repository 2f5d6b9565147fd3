//! The 3-D view's inputs checked and its small line geometry built on the host: the grid and
//! axes, object boxes with their axes, the camera frustum and a skeleton's bone indices. The
//! engine's large buffers (points, vertices, joints) are only checked here, never copied.

use eframe::egui_wgpu::wgpu;
use glam::{DMat3, DVec3, Mat3, Vec3};

use crate::cloud::Intrinsics;

/// Why the 3-D view refused an input. Nothing refused reaches the GPU, so a bad buffer is this
/// error, never a wgpu validation error.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SceneError {
    /// An engine buffer does not fit what the view binds it as.
    #[error("{what}: expected {expected}, found {found}")]
    Buffer {
        /// The input (e.g. "mesh vertices").
        what: &'static str,
        /// What the view accepts.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A value on the host is out of range (non-finite, zero focal length, …).
    #[error("{what}: expected {expected}, found {found}")]
    Value {
        /// The input.
        what: &'static str,
        /// What the view accepts.
        expected: String,
        /// What was given.
        found: String,
    },
    /// [`View3d::install`](super::View3d::install) has not run on this render state.
    #[error("the 3-D view is not installed on this render state (call View3d::install first)")]
    NotInstalled,
}

fn buffer_error(what: &'static str, expected: impl Into<String>, found: impl Into<String>) -> SceneError {
    SceneError::Buffer {
        what,
        expected: expected.into(),
        found: found.into(),
    }
}

fn value_error(what: &'static str, expected: impl Into<String>, found: impl Into<String>) -> SceneError {
    SceneError::Value {
        what,
        expected: expected.into(),
        found: found.into(),
    }
}

/// A vertex of the view's host-built lines.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct LineVertex {
    pub position: [f32; 3],
    pub colour: [f32; 3],
}

fn line(v: &mut Vec<LineVertex>, a: Vec3, b: Vec3, colour: [f32; 3]) {
    v.push(LineVertex {
        position: a.to_array(),
        colour,
    });
    v.push(LineVertex {
        position: b.to_array(),
        colour,
    });
}

/// The axes' colours: x red, y green, z blue.
const AXIS_COLOURS: [[f32; 3]; 3] = [[1.0, 0.2, 0.2], [0.2, 1.0, 0.2], [0.3, 0.5, 1.0]];

/// Grid half-size in metres (lines every metre on z = 0); the axes are a metre long.
const GRID: i32 = 5;

/// The grid on z = 0 and the world axes.
pub(crate) fn grid_lines() -> Vec<LineVertex> {
    let mut v = Vec::new();
    let grey = [0.35, 0.35, 0.38];
    let g = GRID as f32;
    for i in -GRID..=GRID {
        let t = i as f32;
        line(&mut v, Vec3::new(t, -g, 0.0), Vec3::new(t, g, 0.0), grey);
        line(&mut v, Vec3::new(-g, t, 0.0), Vec3::new(g, t, 0.0), grey);
    }
    for (axis, colour) in [Vec3::X, Vec3::Y, Vec3::Z].into_iter().zip(AXIS_COLOURS) {
        line(&mut v, Vec3::ZERO, axis, colour);
    }
    v
}

/// An object's pose and box for the 3-D view, in the camera frame (x right, y down, z
/// forward, metres): drawn as the box's 12 edges and the object's axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectBox {
    /// Object → camera rotation.
    pub rotation: Mat3,
    /// Object → camera translation in metres.
    pub translation: Vec3,
    /// The box's corners in the object frame, metres, in clean-pvnet's order (corner `i`: max
    /// x if `i & 4`, max y if `i & 2`, max z if `i & 1`; [`posefuse::object_model::ObjectModel`]'s
    /// `corners3d`).
    pub corners: [Vec3; 8],
    /// Length of the drawn axes in metres (0: none).
    pub axis_length: f32,
}

impl ObjectBox {
    /// The box of `model` at a solved `pose` (its rotation and translation, in the model's
    /// metres), with axes half the model's diameter; `None` when no pose was found.
    pub fn from_pose(
        pose: &posefuse::object::ObjectPose,
        model: &posefuse::object_model::ObjectModel,
    ) -> Option<ObjectBox> {
        let (r, t): (DMat3, DVec3) = (pose.rotation?, pose.translation?);
        Some(ObjectBox {
            rotation: r.as_mat3(),
            translation: t.as_vec3(),
            corners: model.corners3d,
            axis_length: model.diameter / 2.0,
        })
    }

    fn check(&self, i: usize) -> Result<(), SceneError> {
        let finite = self.rotation.is_finite()
            && self.translation.is_finite()
            && self.corners.iter().all(|c| c.is_finite())
            && self.axis_length.is_finite();
        if !finite || self.axis_length < 0.0 {
            return Err(value_error(
                "object box",
                "finite rotation, translation and corners, axis length ≥ 0",
                format!("object {i}: {self:?}"),
            ));
        }
        Ok(())
    }
}

/// The box edges' colour.
const BOX_COLOUR: [f32; 3] = [0.1, 0.95, 0.95];

/// The objects' boxes (12 edges: corners one bit apart) and axes, in the camera frame.
pub(crate) fn object_lines(objects: &[ObjectBox]) -> Result<Vec<LineVertex>, SceneError> {
    let mut v = Vec::with_capacity(objects.len() * 30);
    for (i, o) in objects.iter().enumerate() {
        o.check(i)?;
        let place = |p: Vec3| o.rotation * p + o.translation;
        for a in 0..8usize {
            for bit in [1, 2, 4] {
                if a & bit == 0 {
                    line(&mut v, place(o.corners[a]), place(o.corners[a | bit]), BOX_COLOUR);
                }
            }
        }
        if o.axis_length > 0.0 {
            for (axis, colour) in [Vec3::X, Vec3::Y, Vec3::Z].into_iter().zip(AXIS_COLOURS) {
                line(&mut v, o.translation, place(axis * o.axis_length), colour);
            }
        }
    }
    Ok(v)
}

/// The frustum's colour.
const FRUSTUM_COLOUR: [f32; 3] = [0.95, 0.95, 0.95];

/// The camera frustum in the camera frame: the rays through the image's four corners from the
/// origin to the rectangle at `depth_m`, and that rectangle.
pub(crate) fn frustum_lines(
    k: Intrinsics,
    width: usize,
    height: usize,
    depth_m: f32,
) -> Result<Vec<LineVertex>, SceneError> {
    let ok = [k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) && k.fx != 0.0 && k.fy != 0.0;
    if !ok {
        return Err(value_error(
            "frustum intrinsics",
            "finite fx, fy, cx, cy with fx, fy ≠ 0",
            format!("{k:?}"),
        ));
    }
    if width == 0 || height == 0 || !(depth_m.is_finite() && depth_m > 0.0) {
        return Err(value_error(
            "frustum",
            "width, height ≥ 1 and a finite depth > 0",
            format!("{width} × {height}, depth {depth_m}"),
        ));
    }
    let (w, h) = (width as f32, height as f32);
    let corner = |u: f32, v: f32| Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0) * depth_m;
    let far = [corner(0.0, 0.0), corner(w, 0.0), corner(w, h), corner(0.0, h)];
    let mut v = Vec::with_capacity(16);
    for i in 0..4 {
        line(&mut v, Vec3::ZERO, far[i], FRUSTUM_COLOUR);
        line(&mut v, far[i], far[(i + 1) % 4], FRUSTUM_COLOUR);
    }
    Ok(v)
}

/// A skeleton's bones as line-list indices (parent, child) from `parents` (−1: a root); a
/// parent must be an earlier joint, as in SMPL's kinematic tree.
pub(crate) fn bone_indices(parents: &[i32]) -> Result<Vec<u32>, SceneError> {
    let mut out = Vec::with_capacity(2 * parents.len());
    for (i, &p) in parents.iter().enumerate() {
        if p == -1 {
            continue;
        }
        if p < 0 || p as usize >= i {
            return Err(value_error(
                "parents",
                "−1 or an earlier joint's index",
                format!("parents[{i}] = {p}"),
            ));
        }
        out.extend_from_slice(&[p as u32, i as u32]);
    }
    Ok(out)
}

/// Checks that `t` is f32 points `(…, N, 3)` in a buffer with `VERTEX` usage, stride 12, and
/// returns N (at least `min` unless `min` is 0).
pub(crate) fn vec3_count(what: &'static str, t: &posefuse::engine::Tensor, min: u64) -> Result<u32, SceneError> {
    let dims = t.shape().dims();
    if t.dtype() != posefuse::engine::DType::F32 || dims.last() != Some(&3) {
        return Err(buffer_error(
            what,
            "f32 points (…, N, 3)",
            format!("{:?} {:?}", t.dtype(), dims),
        ));
    }
    let usage = t.buffer().usage();
    if !usage.contains(wgpu::BufferUsages::VERTEX) {
        return Err(buffer_error(what, "a buffer with VERTEX usage", format!("{usage:?}")));
    }
    let end = t.offset().checked_add(t.size());
    if !t.offset().is_multiple_of(4) || end.is_none_or(|e| e > t.buffer().size()) {
        return Err(buffer_error(
            what,
            format!("{} bytes from offset {} inside the buffer", t.size(), t.offset()),
            format!("a buffer of {} bytes", t.buffer().size()),
        ));
    }
    let n = t.size() / 12;
    if n < min || n > u64::from(u32::MAX) {
        return Err(buffer_error(what, format!("at least {min} points"), n.to_string()));
    }
    Ok(n as u32)
}

/// Checks an index buffer of `count` u32 indices in groups of `group` (3: triangles, 2: lines).
pub(crate) fn check_indices(
    what: &'static str,
    buffer: &wgpu::Buffer,
    count: u32,
    group: u32,
) -> Result<(), SceneError> {
    if !buffer.usage().contains(wgpu::BufferUsages::INDEX) {
        return Err(buffer_error(
            what,
            "a buffer with INDEX usage",
            format!("{:?}", buffer.usage()),
        ));
    }
    if count == 0 || !count.is_multiple_of(group) || u64::from(count) * 4 > buffer.size() {
        return Err(buffer_error(
            what,
            format!("a non-zero multiple of {group} u32 indices within the buffer"),
            format!("{count} indices in a buffer of {} bytes", buffer.size()),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_has_twelve_edges_and_three_axes() {
        let lo = Vec3::splat(-0.1);
        let hi = Vec3::splat(0.1);
        let corners = std::array::from_fn(|i| {
            Vec3::new(
                if i & 4 != 0 { hi.x } else { lo.x },
                if i & 2 != 0 { hi.y } else { lo.y },
                if i & 1 != 0 { hi.z } else { lo.z },
            )
        });
        let b = ObjectBox {
            rotation: Mat3::IDENTITY,
            translation: Vec3::new(0.0, 0.0, 2.0),
            corners,
            axis_length: 0.05,
        };
        let v = object_lines(&[b]).unwrap();
        assert_eq!(v.len(), 2 * (12 + 3));
        // Every edge is 0.2 m long: corners one bit apart.
        for e in v[..24].chunks(2) {
            let d = Vec3::from_array(e[0].position).distance(Vec3::from_array(e[1].position));
            assert!((d - 0.2).abs() < 1e-6, "{d}");
        }
        let mut bad = b;
        bad.translation.x = f32::NAN;
        assert!(matches!(object_lines(&[b, bad]), Err(SceneError::Value { .. })));
    }

    #[test]
    fn the_frustum_reaches_the_image_corners_at_the_depth() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 50.0,
            cy: 40.0,
        };
        let v = frustum_lines(k, 100, 80, 2.0).unwrap();
        assert_eq!(v.len(), 16);
        assert_eq!(v[0].position, [0.0; 3]);
        assert_eq!(v[1].position, [-1.0, -0.8, 2.0]);
        assert_eq!(v[5].position, [1.0, -0.8, 2.0]);
        assert!(frustum_lines(k, 100, 80, 0.0).is_err());
        assert!(frustum_lines(Intrinsics { fx: 0.0, ..k }, 100, 80, 1.0).is_err());
    }

    #[test]
    fn bones_come_from_the_parents() {
        assert_eq!(bone_indices(&[-1, 0, 1, 0]).unwrap(), vec![0, 1, 1, 2, 0, 3]);
        assert!(bone_indices(&[-1, 2, 0]).is_err());
        assert!(bone_indices(&[-1, -3]).is_err());
        let smpl = bone_indices(&posefuse::models::smpl::SMPL_PARENTS).unwrap();
        assert_eq!(smpl.len(), 2 * 23);
    }
}
