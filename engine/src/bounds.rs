//! Loop bounds: how many loop iterations one shader invocation may run.
//!
//! Mesa 22.3's llvmpipe (the lavapipe CI runs on) ends every loop of an invocation once that
//! invocation has run 65 535 loop iterations in total, summed over all of its loops (gallivm's
//! `LP_MAX_TGSI_LOOP_ITERATIONS`: one counter per function, and NIR inlines every function).
//! It does so silently: the kernel writes whatever it has. So no kernel lets one invocation's
//! iterations grow with the data: work that grows is split across lanes, workgroups or
//! successive dispatches, and each lowering computes its dispatch's worst case from the
//! dispatch's own parameters (`looped`). Compiling refuses any dispatch whose worst case
//! exceeds [`MAX_LOOP_TRIPS`] with [`ExecError::LoopBound`](crate::ExecError::LoopBound), on
//! every adapter, so a graph that compiles on a GPU also compiles (and is right) on lavapipe.
//!
//! The counts are conservative: every loop is counted as written (the compiler may unroll
//! constant-count loops), and each entry into a loop costs one more iteration (llvmpipe's loops
//! test their condition at the end, so an entered loop runs its masked body at least once).
//!
//! The per-kernel bounds (also in the README, "Kernel bounds"):
//!
//! | kernel | one invocation runs | split |
//! |---|---|---|
//! | farthest-point sampling | steps × (N / workgroup + log₂ workgroup) | steps over dispatches ([`fps_steps_per_dispatch`]) |
//! | ball query | [`BALL_QUERY_CHUNK`] points + `nsample` | points over dispatches |
//! | sum / mean / max / min / argmax | [`REDUCE_CHUNK`] elements | two passes over chunks |
//! | fused attention | [`flash_keys_per_dispatch`] keys × (d + dv) / 4 | keys over dispatches |
//! | softmax, one row per invocation | 3 × len, len ≤ [`SOFTMAX_ROW_MAX_LEN`] | else a workgroup per row |
//! | layer norm, one row per invocation | 3 × len, len ≤ [`LAYER_NORM_ROW_MAX_LEN`] | else a workgroup per row |
//! | strided copy | [`COPY_RUN`] elements | runs split |
//! | RGB-D root search | window pixels / 256 | the window clamped to the image |
//! | depth colourisation | 16 pixels + `neighbours` × (16 + 8) | 4096-pixel tiles, candidate lists merged in groups |
//! | Gaussian blur | 2 × radius + 1 taps, radius < the image side | taps past the border folded |
//! | kinematic chain (`rigid_transform`) | ≈ J² for J joints (a walk to each ancestor) | none: J ≤ 250 |

/// The most loop iterations any dispatch may run per invocation (llvmpipe's 65 535, less a
/// margin for the loops the counts below treat as constant: index decoding over at most 8
/// dimensions, tile epilogues).
pub const MAX_LOOP_TRIPS: u64 = 64_000;

/// Iterations of a loop that runs `iterations` times with `body` inner iterations per pass
/// (its own back-edges, the inner loops', and one for entering it).
pub(crate) fn looped(iterations: u64, body: u64) -> u64 {
    iterations.saturating_mul(body.saturating_add(1)).saturating_add(1)
}

/// `a / b` rounded up, as the u64 the counts are kept in.
pub(crate) fn ceil_div(a: usize, b: usize) -> u64 {
    a.div_ceil(b.max(1)) as u64
}

/// Iterations allowed for a kernel's fixed epilogue (tile stores, reductions over a
/// workgroup), on top of its main loop.
pub(crate) const EPILOGUE_TRIPS: u64 = 1024;

/// Points one ball-query invocation scans per dispatch; larger clouds take several dispatches
/// that carry each ball's count in a scratch buffer.
pub const BALL_QUERY_CHUNK: usize = 32_768;

/// Elements one reduction invocation combines; longer reductions first reduce chunks of this
/// length into a scratch tensor, then reduce the chunks.
pub const REDUCE_CHUNK: usize = 16_384;

/// Longest row the one-invocation-per-row softmax takes (three passes over the row); longer
/// rows use a workgroup per row.
pub const SOFTMAX_ROW_MAX_LEN: usize = 8_192;

/// Longest row the one-invocation-per-row layer norm takes (three passes over the row; a
/// long row is better shared by a workgroup's lanes).
pub const LAYER_NORM_ROW_MAX_LEN: usize = 1_024;

/// Longest innermost run one strided-copy invocation copies; longer runs are split.
pub const COPY_RUN: usize = 4_096;

/// Workgroup size of farthest-point sampling for a cloud of `n` points: small clouds use fewer
/// lanes, so each step pays for fewer barrier rounds.
pub(crate) fn fps_workgroup(n: usize) -> u32 {
    if n <= 1024 {
        64
    } else {
        256
    }
}

/// Iterations of one farthest-point-sampling step: the scan over the lane's points, the
/// workgroup's tree reduction and the step loop's own.
fn fps_step_trips(n: usize) -> u64 {
    let wg = fps_workgroup(n);
    looped(ceil_div(n, wg as usize), 0) + looped(wg.ilog2() as u64, 0) + 1
}

/// Sampling steps one dispatch of farthest-point sampling over `n` points runs (0 when not even
/// one step fits: such a cloud is refused).
pub fn fps_steps_per_dispatch(n: usize) -> usize {
    let init = looped(ceil_div(n, fps_workgroup(n) as usize), 0);
    let budget = MAX_LOOP_TRIPS.saturating_sub(init + EPILOGUE_TRIPS);
    (budget / fps_step_trips(n)) as usize
}

/// Worst-case iterations of a farthest-point-sampling dispatch running `steps` steps.
pub(crate) fn fps_trips(n: usize, steps: usize) -> u64 {
    looped(ceil_div(n, fps_workgroup(n) as usize), 0) + (steps as u64).saturating_mul(fps_step_trips(n))
}

/// Iterations fused attention spends on one key: its score over `head_dim` and its share of the
/// accumulator update over `value_dim` (keys go in blocks of 4; attention.wgsl).
fn flash_key_trips(head_dim: usize, value_dim: usize) -> u64 {
    let score = looped((head_dim / 4) as u64, 0) + looped((head_dim % 4) as u64, 0);
    // Per block of 4 keys: the score loop, the exponentials, and per value vec4 the keys' loop
    // with its 4 lanes.
    let block = 1 + looped(4, score) + looped(4, 0) + looped(value_dim.div_ceil(4) as u64, looped(4, looped(4, 0)));
    block.div_ceil(4)
}

/// Iterations fused attention spends outside its key loop (loading the query, clearing and
/// storing the accumulator).
fn flash_fixed_trips(head_dim: usize, value_dim: usize) -> u64 {
    looped(head_dim.div_ceil(4) as u64, looped(4, 0)) + 2 * looped(value_dim as u64, 0)
}

/// Keys one fused-attention dispatch processes per query row (a multiple of the 4-key block;
/// 0 when the head dimensions leave no room); more keys take more dispatches that carry the
/// running maximum, sum and accumulator.
pub fn flash_keys_per_dispatch(head_dim: usize, value_dim: usize) -> usize {
    let budget = MAX_LOOP_TRIPS.saturating_sub(flash_fixed_trips(head_dim, value_dim) + EPILOGUE_TRIPS);
    ((budget / flash_key_trips(head_dim, value_dim)) as usize) / 4 * 4
}

/// Worst-case iterations of a fused-attention dispatch over `keys` keys.
pub(crate) fn flash_trips(head_dim: usize, value_dim: usize, keys: usize) -> u64 {
    flash_fixed_trips(head_dim, value_dim) + (keys as u64).saturating_mul(flash_key_trips(head_dim, value_dim))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_fit_the_bound() {
        for n in [1, 1000, 3072, 30_000, 100_000, 1_000_000] {
            let s = fps_steps_per_dispatch(n);
            assert!(s >= 1, "n = {n}");
            assert!(fps_trips(n, s) + EPILOGUE_TRIPS <= MAX_LOOP_TRIPS, "n = {n}");
        }
        // A cloud whose single step exceeds the bound gets no step.
        assert_eq!(fps_steps_per_dispatch(usize::MAX / 4), 0);
        for (d, dv) in [(1, 1), (32, 32), (64, 64), (256, 256), (3, 7)] {
            let k = flash_keys_per_dispatch(d, dv);
            assert!(k >= 4 && k.is_multiple_of(4), "d = {d}");
            assert!(flash_trips(d, dv, k) + EPILOGUE_TRIPS <= MAX_LOOP_TRIPS, "d = {d}");
        }
        assert_eq!(looped(u64::MAX, 3), u64::MAX);
    }
}
