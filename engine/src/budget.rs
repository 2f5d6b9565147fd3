//! How many bytes one tensor may take on a device, and the one way work too large for that is
//! split into chunks (PointNet++'s grouped rows, SMPL's blended transforms, VoxelPoseNet-SE's
//! volumes).
//!
//! A model never assumes a GPU's numbers: its graph is built for a [`MemoryBudget`], which
//! comes from the device's queried `max_storage_buffer_binding_size` ([`MemoryBudget::of`])
//! or, without a device, is [`MemoryBudget::PORTABLE`], the binding size every WebGPU adapter
//! supports.

use std::ops::Range;

use crate::device::Gpu;

/// The most bytes one tensor (one storage binding) may take.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct MemoryBudget {
    bytes: u64,
}

impl MemoryBudget {
    /// 128 MiB: WebGPU's guaranteed minimum `max_storage_buffer_binding_size` (lavapipe
    /// reports exactly this), so a graph built for it binds on every adapter.
    pub const PORTABLE: MemoryBudget = MemoryBudget { bytes: 128 << 20 };

    /// A budget of `bytes` (a config's explicit `chunk_bytes`).
    pub const fn new(bytes: u64) -> Self {
        MemoryBudget { bytes }
    }

    /// What `gpu` binds at once: the smaller of its storage binding and buffer size limits.
    pub fn of(gpu: &Gpu) -> Self {
        Self::from_limits(&gpu.limits())
    }

    /// What a device with these limits binds at once.
    pub fn from_limits(limits: &wgpu::Limits) -> Self {
        MemoryBudget {
            bytes: limits.max_storage_buffer_binding_size.min(limits.max_buffer_size),
        }
    }

    /// The budget in bytes.
    pub const fn bytes(self) -> u64 {
        self.bytes
    }
}

impl Default for MemoryBudget {
    fn default() -> Self {
        Self::PORTABLE
    }
}

/// A block of work: outer items `outer` (batch elements), and of each of them the inner items
/// `inner` (centroids; `0..1` when the work has no inner axis).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Chunk {
    /// Outer items.
    pub outer: Range<usize>,
    /// Inner items of each outer item.
    pub inner: Range<usize>,
}

/// Why work could not be split within a budget.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChunkError {
    /// One inner item alone exceeds the budget.
    #[error("one item needs {item_bytes} bytes, more than the budget of {budget} bytes")]
    ItemTooLarge {
        /// Bytes of one inner item.
        item_bytes: u64,
        /// The budget.
        budget: u64,
    },
    /// More chunks than allowed.
    #[error("{outer} × {inner} items of {item_bytes} bytes need {chunks} chunks of at most {budget} bytes, more than {limit}")]
    TooMany {
        /// Outer items.
        outer: usize,
        /// Inner items of each.
        inner: usize,
        /// Bytes of one inner item.
        item_bytes: u64,
        /// The budget.
        budget: u64,
        /// Chunks it would take.
        chunks: u64,
        /// The most allowed.
        limit: u64,
    },
}

/// Splits `outer × inner` items of `item_bytes` each into chunks whose bytes fit `budget`:
/// whole outer items per chunk when one outer item fits, else runs of inner items of one outer
/// item (so a chunk never straddles two outer items). At most `max_chunks` chunks; the count is
/// checked before any is allocated.
///
/// # Errors
/// [`ChunkError::ItemTooLarge`] when one inner item exceeds the budget,
/// [`ChunkError::TooMany`] past `max_chunks`.
pub fn chunks(
    outer: usize,
    inner: usize,
    item_bytes: u64,
    budget: MemoryBudget,
    max_chunks: u64,
) -> Result<Vec<Chunk>, ChunkError> {
    let budget = budget.bytes();
    if item_bytes > budget {
        return Err(ChunkError::ItemTooLarge { item_bytes, budget });
    }
    let per_outer = item_bytes.saturating_mul(inner as u64);
    // Outer items per chunk, or (when one does not fit) inner items per chunk.
    let (whole, step) = if per_outer <= budget {
        (true, (budget / per_outer.max(1)).clamp(1, outer.max(1) as u64))
    } else {
        (false, (budget / item_bytes.max(1)).max(1))
    };
    let count = if whole {
        (outer as u64).div_ceil(step)
    } else {
        (outer as u64).saturating_mul((inner as u64).div_ceil(step))
    };
    if count > max_chunks {
        return Err(ChunkError::TooMany {
            outer,
            inner,
            item_bytes,
            budget,
            chunks: count,
            limit: max_chunks,
        });
    }
    let step = usize::try_from(step).unwrap_or(usize::MAX);
    let out = if whole {
        (0..outer)
            .step_by(step)
            .map(|o| Chunk {
                outer: o..(o + step).min(outer),
                inner: 0..inner,
            })
            .collect()
    } else {
        (0..outer)
            .flat_map(|o| {
                (0..inner).step_by(step).map(move |i| Chunk {
                    outer: o..o + 1,
                    inner: i..(i + step).min(inner),
                })
            })
            .collect()
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn budget(bytes: u64) -> MemoryBudget {
        MemoryBudget::new(bytes)
    }

    #[test]
    fn whole_outer_items_when_one_fits() {
        // 5 clouds of 4 centroids × 10 bytes, 100 bytes: two clouds (80 bytes) per chunk.
        let c = chunks(5, 4, 10, budget(100), 16).unwrap();
        let outer: Vec<_> = c.iter().map(|c| c.outer.clone()).collect();
        assert_eq!(outer, [0..2, 2..4, 4..5]);
        assert!(c.iter().all(|c| c.inner == (0..4)));
    }

    #[test]
    fn runs_of_inner_items_when_one_outer_item_does_not_fit() {
        // 2 clouds of 5 centroids × 10 bytes, 20 bytes: runs of 2 centroids per cloud.
        let c = chunks(2, 5, 10, budget(20), 16).unwrap();
        let got: Vec<_> = c.iter().map(|c| (c.outer.clone(), c.inner.clone())).collect();
        assert_eq!(
            got,
            [
                (0..1, 0..2),
                (0..1, 2..4),
                (0..1, 4..5),
                (1..2, 0..2),
                (1..2, 2..4),
                (1..2, 4..5)
            ]
        );
    }

    #[test]
    fn every_item_is_covered_exactly_once() {
        for (outer, inner, item, b) in [(7, 3, 4, 13), (1, 100, 1, 7), (9, 1, 48, 48 * 4), (3, 3, 1, 1000)] {
            let mut seen = vec![0u32; outer * inner];
            for c in chunks(outer, inner, item, budget(b), 1 << 20).unwrap() {
                assert!((c.outer.len() * c.inner.len()) as u64 * item <= b);
                for o in c.outer.clone() {
                    for i in c.inner.clone() {
                        seen[o * inner + i] += 1;
                    }
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{outer} × {inner}: {seen:?}");
        }
    }

    #[test]
    fn refusals_name_their_numbers() {
        assert_eq!(
            chunks(2, 2, 11, budget(10), 16),
            Err(ChunkError::ItemTooLarge {
                item_bytes: 11,
                budget: 10
            })
        );
        // 2^40 centroids of one byte in 1-byte chunks: counted, never allocated.
        match chunks(1, 1 << 40, 1, budget(1), 4096) {
            Err(ChunkError::TooMany { chunks, limit, .. }) => assert_eq!((chunks, limit), (1 << 40, 4096)),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn budget_from_limits_takes_the_smaller_limit() {
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: 1 << 30,
            max_buffer_size: 1 << 28,
            ..wgpu::Limits::default()
        };
        assert_eq!(MemoryBudget::from_limits(&limits).bytes(), 1 << 28);
        assert_eq!(MemoryBudget::default(), MemoryBudget::PORTABLE);
        assert_eq!(
            MemoryBudget::from_limits(&wgpu::Limits::default()).bytes(),
            MemoryBudget::PORTABLE.bytes()
        );
    }
}
