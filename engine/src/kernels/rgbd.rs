//! VoxelPoseNet-SE's RGB-D steps around the network (`shaders/rgbd.wgsl`): root depth,
//! voxelisation (occupancy + tiled keypoint Gaussians) and keypoint decoding.

use super::{
    groups_for, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock, U_RRRR_W,
};
use crate::bounds::{ceil_div, looped};
use crate::graph::{Op, RgbdStage};

params! {
    /// Every RGB-D kernel: frame size, people, keypoints, grid and search settings.
    RgbdParams {
        height: u32,
        width: u32,
        people: u32,
        keypoints: u32,
        grid: u32,
        radius: u32,
        depth_offset: u32,
        keypoints_offset: u32,
        intrinsics_offset: u32,
        roots_offset: u32,
        out_offset: u32,
        count: u32,
        voxel: f32,
        sigma: f32,
        root_threshold: f32,
        _pad: u32,
        root_joints: [u32; 4],
    }
}

const fn kernel(entry: &'static str) -> Kernel {
    Kernel {
        file: "rgbd.wgsl",
        entry,
        bindings: U_RRRR_W,
        params: RgbdParams::layout,
    }
}
pub(super) static ROOT_DEPTH: Kernel = kernel("root_depth");
pub(super) static OCCUPANCY_CLEAR: Kernel = kernel("occupancy_clear");
pub(super) static OCCUPANCY_SCATTER: Kernel = kernel("occupancy_scatter");
pub(super) static KEYPOINT_SCOREMAPS: Kernel = kernel("keypoint_scoremaps");
pub(super) static DECODE_KEYPOINTS: Kernel = kernel("decode_keypoints");

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let Op::Rgbd { spec } = op else { misrouted("rgbd", op) };
    let (i, out) = (&cx.node.inputs, cx.out());
    let roots = i.get(3).copied();
    let params = |count: usize| RgbdParams {
        height: cx.u(spec.height),
        width: cx.u(spec.width),
        people: cx.u(spec.people),
        keypoints: cx.u(spec.keypoints),
        grid: cx.u(spec.grid),
        radius: cx.u(spec.radius),
        depth_offset: cx.off(i[0]),
        keypoints_offset: cx.off(i[1]),
        intrinsics_offset: cx.off(i[2]),
        roots_offset: cx.off_or_zero(roots),
        out_offset: cx.off(out),
        count: cx.u(count),
        voxel: spec.voxel,
        sigma: spec.sigma,
        root_threshold: spec.root_threshold,
        _pad: 0,
        root_joints: [
            cx.u(spec.root_joints[0]),
            cx.u(spec.root_joints[1]),
            cx.u(spec.root_joints[2]),
            cx.u(spec.root_count),
        ],
    };
    let binds = || {
        vec![
            Bind::Value(i[0]),
            Bind::Value(i[1]),
            Bind::Value(i[2]),
            roots.map_or(Bind::Dummy, Bind::Value),
            Bind::Value(out),
        ]
    };
    let dispatch = |kernel: KernelId, count: usize, groups: u64, trips: u64| {
        cx.spec(KernelKey::new(kernel), params(count), binds(), groups, trips)
    };
    let volume = spec.grid.pow(3);
    match spec.stage {
        RgbdStage::RootDepth => {
            // The search window, clamped to the image, shared by a workgroup's 256 lanes.
            let side = 2 * spec.radius + 1;
            let area = side.min(spec.width) * side.min(spec.height);
            let trips = looped(3, 0) + looped(ceil_div(area, 256), 0) + looped(8, 0) + 2 * looped(5, 0);
            vec![dispatch(KernelId::RootDepth, spec.people, spec.people as u64, trips)]
        }
        RgbdStage::Voxelize => {
            let clear = spec.people * volume;
            let scatter = spec.people * spec.height * spec.width;
            let maps = spec.people * spec.keypoints * volume;
            vec![
                dispatch(
                    KernelId::OccupancyClear,
                    clear,
                    groups_for(clear, KernelId::OccupancyClear),
                    0,
                ),
                dispatch(
                    KernelId::OccupancyScatter,
                    scatter,
                    groups_for(scatter, KernelId::OccupancyScatter),
                    0,
                ),
                dispatch(
                    KernelId::KeypointScoremaps,
                    maps,
                    groups_for(maps, KernelId::KeypointScoremaps),
                    0,
                ),
            ]
        }
        RgbdStage::Decode => {
            let rows = spec.people * spec.keypoints;
            let trips = looped(ceil_div(volume, 256), 0) + looped(8, 0);
            vec![dispatch(KernelId::DecodeKeypoints, rows, rows as u64, trips)]
        }
    }
}
