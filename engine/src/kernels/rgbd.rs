//! VoxelPoseNet-SE's RGB-D steps around the network (`shaders/rgbd.wgsl`): root depth,
//! voxelisation (occupancy + tiled keypoint Gaussians) and keypoint decoding; mm-PVNet's depth
//! colourisation (`shaders/rgbd_colorize.wgsl`).

use super::{
    groups_for, lanes, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock,
    U_RRRR_W, U_RRR_W,
};
use crate::bounds::{ceil_div, looped};
use crate::graph::{ColorizeSpec, ColorizeStage, Op, RgbdStage, COLORIZE_TILE};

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
    if let Op::DepthColorize { spec } = op {
        return lower_colorize(cx, spec);
    }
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

params! {
    /// Every colourisation kernel (`shaders/rgbd_colorize.wgsl`).
    ColorizeParams {
        batch: u32,
        height: u32,
        width: u32,
        lists: u32,
        groups: u32,
        per_group: u32,
        neighbours: u32,
        opaque: u32,
        a_offset: u32,
        b_offset: u32,
        c_offset: u32,
        out_offset: u32,
        mask_threshold: f32,
        half: f32,
        diameter: f32,
        scale: f32,
    }
}

const fn colorize_kernel(entry: &'static str) -> Kernel {
    Kernel {
        file: "rgbd_colorize.wgsl",
        entry,
        bindings: U_RRR_W,
        params: ColorizeParams::layout,
    }
}
pub(super) static COLORIZE_SUMS: Kernel = colorize_kernel("colorize_sums");
pub(super) static COLORIZE_CENTROID: Kernel = colorize_kernel("colorize_centroid");
pub(super) static COLORIZE_CANDIDATES: Kernel = colorize_kernel("colorize_candidates");
pub(super) static COLORIZE_MERGE: Kernel = colorize_kernel("colorize_merge");
pub(super) static COLORIZE_REFERENCE: Kernel = colorize_kernel("colorize_reference");
pub(super) static COLORIZE_MAP: Kernel = colorize_kernel("colorize_map");

/// Slots per lane of the tile kernels (`SLOTS` in the WGSL).
const COLORIZE_SLOTS: usize = 16;

/// Loop iterations of the exact division (`quotient_rne`): 8 right shifts, 64 long-division
/// steps.
fn quotient_trips() -> u64 {
    looped(8, 0) + looped(64, 0)
}

fn lower_colorize(cx: &Lowering, spec: &ColorizeSpec) -> Vec<DispatchSpec> {
    let inputs = &cx.node.inputs;
    let input = |k: usize| inputs.get(k).copied();
    let out = cx.out();
    // s = fl(255 / fl(1.5·D)), the f32 evaluation the definition states.
    let span = 1.5f32 * spec.diameter;
    let params = ColorizeParams {
        batch: cx.u(spec.batch),
        height: cx.u(spec.height),
        width: cx.u(spec.width),
        lists: cx.u(spec.lists),
        groups: cx.u(spec.groups),
        per_group: cx.u(spec.per_group),
        neighbours: cx.u(spec.neighbours),
        opaque: 0,
        a_offset: cx.off_or_zero(input(0)),
        b_offset: cx.off_or_zero(input(1)),
        c_offset: cx.off_or_zero(input(2)),
        out_offset: cx.off(out),
        mask_threshold: spec.mask_threshold,
        half: spec.diameter / 2.0,
        diameter: spec.diameter,
        scale: 255f32 / span,
    };
    let binds = (0..3)
        .map(|k| input(k).map_or(Bind::Dummy, Bind::Value))
        .chain([Bind::Value(out)])
        .collect();
    let tile_lanes = lanes(KernelId::ColorizeCandidates);
    debug_assert_eq!(tile_lanes * COLORIZE_SLOTS, COLORIZE_TILE);
    let tile_groups = (spec.batch * spec.lists) as u64;
    let reduction = looped(tile_lanes.ilog2() as u64, 0);
    // The selection: per round a pass over the lane's slots and the workgroup reduction.
    let select = looped(spec.neighbours as u64, looped(COLORIZE_SLOTS as u64, 0) + reduction);
    let (kernel, groups, trips) = match spec.stage {
        ColorizeStage::Sums => (
            KernelId::ColorizeSums,
            tile_groups,
            looped(COLORIZE_SLOTS as u64, 0) + reduction,
        ),
        ColorizeStage::Centroid => (
            KernelId::ColorizeCentroid,
            spec.batch as u64,
            looped(ceil_div(spec.lists, lanes(KernelId::ColorizeCentroid)), 0) + reduction + 2 * quotient_trips(),
        ),
        ColorizeStage::Candidates => (
            KernelId::ColorizeCandidates,
            tile_groups,
            looped(COLORIZE_SLOTS as u64, 0) + select,
        ),
        ColorizeStage::Merge => (
            KernelId::ColorizeMerge,
            (spec.batch * spec.groups) as u64,
            looped(COLORIZE_SLOTS as u64, 0) + select,
        ),
        ColorizeStage::Reference => (
            KernelId::ColorizeReference,
            groups_for(spec.batch, KernelId::ColorizeReference),
            looped(spec.neighbours as u64, 0) + quotient_trips(),
        ),
        ColorizeStage::Map => {
            let pixels = spec.batch * spec.height * spec.width;
            (
                KernelId::ColorizeMap,
                groups_for(pixels, KernelId::ColorizeMap),
                looped(3, 0),
            )
        }
    };
    vec![cx.spec(KernelKey::new(kernel), params, binds, groups, trips)]
}
