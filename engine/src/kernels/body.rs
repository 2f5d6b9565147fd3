//! Body-model kernels (`shaders/body_rotation.wgsl`, `shaders/body_skinning.wgsl`): rotation
//! parameterisations, the blend-shape input row, the kinematic chain and skinning.

use super::{
    groups_for, lanes, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_RRR_W, U_RR_W, U_R_W,
};
use crate::bounds::{looped, EPILOGUE_TRIPS};
use crate::graph::{Op, Rot6dLayout, RotationKind};

params! {
    /// `axis_angle_to_matrix`, `rot6d_to_matrix`: `count` rotations.
    RotationParams {
        count: u32,
        src_offset: u32,
        dst_offset: u32,
        _pad: u32,
    }
    /// `blend_shape_input`: `[β | pose feature]` rows.
    BlendInputParams {
        batch: u32,
        betas: u32,
        joints: u32,
        width: u32,
        betas_offset: u32,
        rotations_offset: u32,
        out_offset: u32,
        _pad: u32,
    }
    /// `rigid_transform`: the chain over `parents` for each (batch, joint).
    RigidParams {
        batch: u32,
        joints: u32,
        rotations_offset: u32,
        joints_offset: u32,
        parents_offset: u32,
        out_offset: u32,
        _pad0: u32,
        _pad1: u32,
    }
    /// `apply_blended_transforms`: each vertex by its blended transform, plus translation.
    ApplyParams {
        batch: u32,
        vertices: u32,
        has_translation: u32,
        groups_per_batch: u32,
        vertices_offset: u32,
        blended_offset: u32,
        translation_offset: u32,
        out_offset: u32,
    }
}

const fn rotation(entry: &'static str) -> Kernel {
    Kernel {
        file: "body_rotation.wgsl",
        entry,
        bindings: U_R_W,
        params: RotationParams::layout,
    }
}
pub(super) static AXIS_ANGLE_TO_MATRIX: Kernel = rotation("axis_angle_to_matrix");
pub(super) static ROT6D_TO_MATRIX: Kernel = rotation("rot6d_to_matrix");
pub(super) static BLEND_SHAPE_INPUT: Kernel = Kernel {
    file: "body_rotation.wgsl",
    entry: "blend_shape_input",
    bindings: U_RR_W,
    params: BlendInputParams::layout,
};
pub(super) static RIGID_TRANSFORM: Kernel = Kernel {
    file: "body_skinning.wgsl",
    entry: "rigid_transform",
    bindings: U_RRR_W,
    params: RigidParams::layout,
};
pub(super) static APPLY_BLENDED_TRANSFORMS: Kernel = Kernel {
    file: "body_skinning.wgsl",
    entry: "apply_blended_transforms",
    bindings: U_RRR_W,
    params: ApplyParams::layout,
};

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let out = cx.out();
    match op {
        Op::Rotation { kind, count } => {
            let x = cx.input(0);
            let key = match kind {
                RotationKind::AxisAngle => KernelKey::new(KernelId::AxisAngleToMatrix),
                RotationKind::Rot6d(layout) => {
                    KernelKey::new(KernelId::Rot6dToMatrix).with("LAYOUT", (*layout == Rot6dLayout::Spin) as u32)
                }
            };
            let params = RotationParams {
                count: cx.u(*count),
                src_offset: cx.off(x),
                dst_offset: cx.off(out),
                _pad: 0,
            };
            vec![cx.spec(
                key,
                params,
                vec![Bind::Value(x), Bind::Value(out)],
                groups_for(*count, KernelId::AxisAngleToMatrix),
                looped(3, looped(3, 0)),
            )]
        }
        Op::RigidTransform { batch, joints, output } => {
            let (rotations, rest, parents) = (cx.input(0), cx.input(1), cx.input(2));
            let params = RigidParams {
                batch: cx.u(*batch),
                joints: cx.u(*joints),
                rotations_offset: cx.off(rotations),
                joints_offset: cx.off(rest),
                parents_offset: cx.off(parents),
                out_offset: cx.off(out),
                ..Default::default()
            };
            // The walk to the root, then per level the walk to that ancestor (depth < J), then
            // the fixed epilogue once: about J² trips, so trees up to ~250 joints (the epilogue
            // was counted once per level, which refused trees of more than 61 joints).
            let j = *joints as u64;
            vec![cx.spec(
                KernelKey::new(KernelId::RigidTransform).with("MODE", output.code()),
                params,
                vec![
                    Bind::Value(rotations),
                    Bind::Value(rest),
                    Bind::Value(parents),
                    Bind::Value(out),
                ],
                groups_for(batch * joints, KernelId::RigidTransform),
                looped(j, 0) + looped(j, looped(j, 0)) + EPILOGUE_TRIPS,
            )]
        }
        Op::BlendShapeInput {
            batch,
            betas,
            joints,
            width,
        } => {
            let (bv, rv) = (cx.input(0), cx.input(1));
            let params = BlendInputParams {
                batch: cx.u(*batch),
                betas: cx.u(*betas),
                joints: cx.u(*joints),
                width: cx.u(*width),
                betas_offset: cx.off(bv),
                rotations_offset: cx.off(rv),
                out_offset: cx.off(out),
                _pad: 0,
            };
            vec![cx.spec(
                KernelKey::new(KernelId::BlendShapeInput),
                params,
                vec![Bind::Value(bv), Bind::Value(rv), Bind::Value(out)],
                groups_for(batch * width, KernelId::BlendShapeInput),
                0,
            )]
        }
        Op::ApplyBlendedTransforms {
            batch,
            vertices,
            translation,
        } => {
            let (posed, blended) = (cx.input(0), cx.input(1));
            let transl = translation.then(|| cx.input(2));
            let groups_per_batch = vertices.div_ceil(lanes(KernelId::ApplyBlendedTransforms));
            let params = ApplyParams {
                batch: cx.u(*batch),
                vertices: cx.u(*vertices),
                has_translation: *translation as u32,
                groups_per_batch: cx.u(groups_per_batch),
                vertices_offset: cx.off(posed),
                blended_offset: cx.off(blended),
                translation_offset: cx.off_or_zero(transl),
                out_offset: cx.off(out),
            };
            vec![cx.spec(
                KernelKey::new(KernelId::ApplyBlendedTransforms),
                params,
                vec![
                    Bind::Value(posed),
                    Bind::Value(blended),
                    transl.map_or(Bind::Dummy, Bind::Value),
                    Bind::Value(out),
                ],
                (batch * groups_per_batch) as u64,
                looped(3, 0),
            )]
        }
        other => misrouted("body", other),
    }
}
