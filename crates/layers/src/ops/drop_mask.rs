//! The deterministic dropout mask that every op with dropout shares (the conv tail, GELU + dropout, attention):
//! element `i` of a call with seed `s` draws the 16 bits `16·(i mod 4) ..` of one SplitMix64 hash of
//! `(s, i / 4)` ([`seeded::mix`]) and is dropped iff that draw is below `round(p · 65536)`; a kept element is
//! multiplied by `1 / (1 − p)`. A backward regenerates its forward's mask from the seed, and a run is
//! reproducible from its seed.
//!
//! The fill hashes eight groups at a time in plain integer code under [`crate::simd`]'s dispatch, which the
//! compiler turns into 64-bit vector multiplies and selects (AVX2 here); the scalar loop it replaced branched on
//! every draw.

use candle_core::{Result, Shape, Tensor};
use pulp::{Simd, WithSimd};

/// Groups of four elements hashed per step of the vector fill.
const GROUPS_PER_STEP: usize = 8;

/// The dropout mask of one call, its threshold and scale worked out once.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DropMask {
    seed: u64,
    /// Draws below it are dropped; 0 keeps everything.
    threshold: u32,
    /// The multiplier of a kept element.
    kept: f32,
}

impl DropMask {
    /// The mask of a dropout call with probability `dropout` and seed `seed` (none unless `train` and
    /// `dropout > 0`).
    pub(crate) fn of(dropout: f32, seed: u64, train: bool) -> DropMask {
        let threshold = if !train || dropout <= 0.0 {
            0
        } else {
            (f64::from(dropout.min(1.0)) * 65536.0).round() as u32
        };
        let kept = if threshold == 0 { 1.0 } else { 1.0 / (1.0 - dropout) };
        DropMask { seed, threshold, kept }
    }

    /// The multiplier of a kept element, `1 / (1 − p)` (1 when nothing is dropped).
    pub(crate) fn kept(&self) -> f32 {
        self.kept
    }

    /// The multipliers of a whole tensor of `shape` (element `i` of the row-major order), on the CPU.
    pub(crate) fn tensor(&self, shape: &Shape) -> Result<Tensor> {
        let mut v = vec![0f32; shape.elem_count()];
        self.fill(0, &mut v);
        Tensor::from_vec(v, shape, &candle_core::Device::Cpu)
    }

    /// Whether every multiplier is 1.
    pub(crate) fn is_identity(&self) -> bool {
        self.threshold == 0
    }

    /// The multiplier of one element from its 16-bit draw, without a branch.
    #[inline(always)]
    fn multiplier(&self, draw: u32) -> f32 {
        f32::from_bits(self.kept.to_bits() & u32::from(draw >= self.threshold).wrapping_neg())
    }

    /// The multipliers of elements `start .. start + out.len()` into `out`.
    pub(crate) fn fill(&self, start: u64, out: &mut [f32]) {
        if self.is_identity() {
            out.fill(1.0);
            return;
        }
        // The elements before the first whole group, then whole groups eight at a time, then the rest.
        let head = ((4 - start % 4) % 4).min(out.len() as u64) as usize;
        let (first, rest) = out.split_at_mut(head);
        self.fill_scalar(start, first);
        let start = start + head as u64;
        let steps = rest.len() / (4 * GROUPS_PER_STEP);
        let (body, tail) = rest.split_at_mut(steps * 4 * GROUPS_PER_STEP);
        crate::simd::dispatch(VectorFill {
            mask: self,
            first_group: start / 4,
            out: body,
        });
        self.fill_scalar(start + body.len() as u64, tail);
    }

    /// [`DropMask::fill`] one element at a time, one hash per group.
    fn fill_scalar(&self, start: u64, out: &mut [f32]) {
        let (mut group, mut hash) = (start >> 2, seeded::mix(self.seed, start >> 2));
        for (index, m) in (start..).zip(out.iter_mut()) {
            if index >> 2 != group {
                group = index >> 2;
                hash = seeded::mix(self.seed, group);
            }
            *m = self.multiplier(((hash >> (16 * (index & 3))) & 0xFFFF) as u32);
        }
    }
}

/// Whole steps of [`GROUPS_PER_STEP`] groups from group `first_group` into `out` (a multiple of a step long).
struct VectorFill<'a, 'b> {
    mask: &'a DropMask,
    first_group: u64,
    out: &'b mut [f32],
}

impl WithSimd for VectorFill<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) {
        let VectorFill { mask, first_group, out } = self;
        for (step, chunk) in (0u64..).zip(out.chunks_exact_mut(4 * GROUPS_PER_STEP)) {
            let g0 = first_group + step * GROUPS_PER_STEP as u64;
            let hashes: [u64; GROUPS_PER_STEP] = std::array::from_fn(|j| seeded::mix(mask.seed, g0 + j as u64));
            for (m, hash) in chunk.chunks_exact_mut(4).zip(hashes) {
                for (lane, m) in m.iter_mut().enumerate() {
                    *m = mask.multiplier(((hash >> (16 * lane)) & 0xFFFF) as u32);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::DropMask;

    /// Element `i`'s multiplier straight from the definition.
    fn by_definition(m: &DropMask, i: u64) -> f32 {
        let draw = (seeded::mix(m.seed, i / 4) >> (16 * (i % 4))) & 0xFFFF;
        if (draw as u32) < m.threshold {
            0.0
        } else {
            m.kept
        }
    }

    #[test]
    fn every_start_and_length_gives_the_definition_bit_for_bit() {
        let m = DropMask::of(0.3, 11, true);
        for start in [0u64, 1, 2, 3, 4, 5, 31, 32, 33, 1_000_003] {
            for len in [0usize, 1, 3, 4, 7, 31, 32, 33, 64, 65, 200] {
                let mut out = vec![f32::NAN; len];
                m.fill(start, &mut out);
                for (k, v) in out.iter().enumerate() {
                    let want = by_definition(&m, start + k as u64);
                    assert_eq!(v.to_bits(), want.to_bits(), "start {start} len {len} element {k}");
                }
            }
        }
    }

    #[test]
    fn a_draw_equal_to_the_threshold_is_kept() {
        // Over 2^21 elements some draw equals the threshold (about 32 expected): the boundary is exercised.
        let m = DropMask::of(0.3, 5, true);
        let mut out = vec![0f32; 1 << 21];
        m.fill(0, &mut out);
        let mut at_threshold = 0;
        for (i, v) in out.iter().enumerate() {
            let draw = (seeded::mix(m.seed, i as u64 / 4) >> (16 * (i % 4))) & 0xFFFF;
            if draw as u32 == m.threshold {
                at_threshold += 1;
                assert_eq!(*v, m.kept, "element {i}");
            }
            assert_eq!(v.to_bits(), by_definition(&m, i as u64).to_bits(), "element {i}");
        }
        assert!(at_threshold > 0);
    }

    #[test]
    fn the_rate_and_scale_follow_p_and_nothing_drops_outside_training() {
        let m = DropMask::of(0.25, 3, true);
        let mut out = vec![0f32; 40_000];
        m.fill(0, &mut out);
        let dropped = out.iter().filter(|&&v| v == 0.0).count() as f64 / out.len() as f64;
        assert!((dropped - 0.25).abs() < 0.01, "dropped {dropped}");
        assert!(out.iter().all(|&v| v == 0.0 || v == 1.0 / 0.75));
        for m in [DropMask::of(0.25, 3, false), DropMask::of(0.0, 3, true)] {
            let mut out = vec![0f32; 100];
            m.fill(5, &mut out);
            assert!(m.is_identity() && out.iter().all(|&v| v == 1.0));
        }
    }
}
