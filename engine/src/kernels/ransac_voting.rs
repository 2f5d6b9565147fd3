//! RANSAC voting (`shaders/ransac_voting.wgsl`): foreground compaction, hypotheses, votes and
//! refinement of keypoints from a vector field.

use super::{
    groups_for, misrouted, params, Bind, DispatchSpec, Kernel, KernelId, KernelKey, Lowering, ParamBlock, U_RRRR_W,
};
use crate::bounds::{ceil_div, looped};
use crate::graph::{Op, RansacStage, MIN_FOREGROUND_PIXELS};

params! {
    /// Every voting kernel: sizes, the hash's seed, the vote chunking, the threshold.
    RansacParams {
        batch: u32,
        height: u32,
        width: u32,
        keypoints: u32,
        hypotheses: u32,
        seed: u32,
        chunk: u32,
        count: u32,
        a_offset: u32,
        b_offset: u32,
        c_offset: u32,
        d_offset: u32,
        out_offset: u32,
        chunks: u32,
        threshold: f32,
        min_foreground: u32,
        mask_threshold: f32,
        max_pixels: u32,
        h_offset: u32,
        _pad: u32,
    }
}

const fn kernel(entry: &'static str) -> Kernel {
    Kernel {
        file: "ransac_voting.wgsl",
        entry,
        bindings: U_RRRR_W,
        params: RansacParams::layout,
    }
}
pub(super) static RANSAC_COMPACT: Kernel = kernel("ransac_compact");
pub(super) static RANSAC_HYPOTHESES: Kernel = kernel("ransac_hypotheses");
pub(super) static RANSAC_CLEAR: Kernel = kernel("ransac_clear");
pub(super) static RANSAC_VOTE: Kernel = kernel("ransac_vote");
pub(super) static RANSAC_REFINE: Kernel = kernel("ransac_refine");
pub(super) static RANSAC_COVARIANCE: Kernel = kernel("ransac_covariance");
pub(super) static RANSAC_FLAGS: Kernel = kernel("ransac_flags");

/// Foreground pixels one vote invocation walks (a dispatch covers ⌈H·W / chunk⌉ chunks).
const VOTE_CHUNK: usize = 4096;

pub(super) fn lower(cx: &Lowering, op: &Op) -> Vec<DispatchSpec> {
    let Op::RansacVoting { spec } = op else {
        misrouted("ransac_voting", op)
    };
    let (i, out) = (&cx.node.inputs, cx.out());
    let hw = spec.height * spec.width;
    // The voting pixels: all foreground pixels, at most max_pixels of them.
    let voters = if spec.max_pixels > 0 {
        spec.max_pixels.min(hw)
    } else {
        hw
    };
    let chunks = voters.div_ceil(VOTE_CHUNK).max(1);
    let params = |count: usize| RansacParams {
        batch: cx.u(spec.batch),
        height: cx.u(spec.height),
        width: cx.u(spec.width),
        keypoints: cx.u(spec.keypoints),
        hypotheses: cx.u(spec.hypotheses),
        seed: spec.seed,
        chunk: cx.u(VOTE_CHUNK),
        count: cx.u(count),
        a_offset: cx.off(i[0]),
        b_offset: i.get(1).map_or(0, |&v| cx.off(v)),
        c_offset: i.get(2).map_or(0, |&v| cx.off(v)),
        d_offset: i.get(3).map_or(0, |&v| cx.off(v)),
        out_offset: cx.off(out),
        chunks: cx.u(chunks),
        threshold: spec.threshold,
        min_foreground: cx.u(MIN_FOREGROUND_PIXELS),
        mask_threshold: spec.mask_threshold,
        max_pixels: cx.u(spec.max_pixels),
        h_offset: cx.u(spec.h_offset),
        _pad: 0,
    };
    let binds = || {
        let mut b: Vec<Bind> = (0..4)
            .map(|k| i.get(k).map_or(Bind::Dummy, |&v| Bind::Value(v)))
            .collect();
        b.push(Bind::Value(out));
        b
    };
    let dispatch = |kernel: KernelId, count: usize, groups: u64, trips: u64| {
        cx.spec(KernelKey::new(kernel), params(count), binds(), groups, trips)
    };
    let bk = spec.batch * spec.keypoints;
    match spec.stage {
        RansacStage::Compact => {
            // Two walks over a lane's segment of H·W / 256 pixels, and the scan.
            let seg = ceil_div(hw, 256);
            let trips = 2 * looped(seg, 0) + looped(8, 0);
            vec![dispatch(KernelId::RansacCompact, spec.batch, spec.batch as u64, trips)]
        }
        RansacStage::Hypotheses => {
            let n = bk * spec.hypotheses;
            vec![dispatch(
                KernelId::RansacHypotheses,
                n,
                groups_for(n, KernelId::RansacHypotheses),
                0,
            )]
        }
        RansacStage::Vote => {
            let n = bk * spec.hypotheses;
            let groups = (spec.hypotheses.div_ceil(64) * chunks * bk) as u64;
            vec![
                dispatch(KernelId::RansacClear, n, groups_for(n, KernelId::RansacClear), 0),
                dispatch(KernelId::RansacVote, n, groups, looped(VOTE_CHUNK as u64, 0)),
            ]
        }
        RansacStage::Refine => {
            let trips = looped(ceil_div(spec.hypotheses, 256), 0) + looped(ceil_div(voters, 256), 0) + 2 * looped(8, 0);
            vec![dispatch(KernelId::RansacRefine, bk, bk as u64, trips)]
        }
        RansacStage::Flags => vec![dispatch(
            KernelId::RansacFlags,
            bk,
            groups_for(bk, KernelId::RansacFlags),
            0,
        )],
        RansacStage::Covariance => {
            let trips = 2 * looped(ceil_div(spec.hypotheses, 256), 0) + 2 * looped(8, 0);
            vec![dispatch(KernelId::RansacCovariance, bk, bk as u64, trips)]
        }
    }
}
