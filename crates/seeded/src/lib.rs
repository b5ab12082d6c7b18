//! Seeded randomness, one home for the workspace: the SplitMix64 generator and hash, seeded Fisher-Yates
//! shuffles and seeded subsets. Every random draw of the models and trainers (initial weights, dropout masks,
//! epoch orders, data subsets) comes from here, so the same seed gives the same numbers on every machine, thread
//! count and run; nothing here reads a clock or the OS.
//!
//! SplitMix64 (Steele, Lea and Flood, 2014): a Weyl sequence with increment [`GOLDEN_GAMMA`] passed through a
//! 64-bit finaliser. [`mix`] is the same finaliser used as a stateless hash of `(seed, salt)`, for deriving
//! independent seeds (one per epoch, per purpose) from a config's seed.
//!
//! ```
//! let mut a: Vec<u32> = (0..10).collect();
//! let mut b = a.clone();
//! seeded::shuffle(&mut a, 7);
//! seeded::shuffle(&mut b, 7);
//! assert_eq!(a, b);
//! let keep = seeded::subset_indices(10, Some(3), 7);
//! assert_eq!(keep.len(), 3);
//! assert!(keep.windows(2).all(|w| w[0] < w[1]));
//! let mut rng = seeded::SplitMix64::new(1);
//! assert!((0.0..1.0).contains(&rng.unit_f64()));
//! ```

/// The SplitMix64 increment, ⌊2⁶⁴ / φ⌋ (odd).
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output finaliser (a bijection of `u64`).
#[inline]
pub fn finalize(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stateless hash of `(seed, salt)`: a seed for one purpose derived from a config seed (e.g.
/// `mix(seed, epoch)`), or one draw of a counter-based stream.
#[inline]
pub fn mix(seed: u64, salt: u64) -> u64 {
    finalize(seed ^ salt.wrapping_mul(GOLDEN_GAMMA))
}

/// A SplitMix64 stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// The stream of `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        finalize(self.state)
    }

    /// Uniform in [0, 1), from the top 53 bits.
    #[inline]
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit_f64()
    }
}

/// A seeded Fisher-Yates shuffle: the same `seed` gives the same permutation of a slice of a given length.
pub fn shuffle<T>(v: &mut [T], seed: u64) {
    let mut state = seed;
    for i in (1..v.len()).rev() {
        state = mix(state, i as u64 + 1);
        let j = (state % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

/// The indices of a seeded subset of at most `max` of `0..n`, ascending (all of them when `max` is `None` or at
/// least `n`).
pub fn subset_indices(n: usize, max: Option<usize>, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let Some(max) = max.filter(|&m| m < n) else {
        return idx;
    };
    shuffle(&mut idx, seed);
    idx.truncate(max);
    idx.sort_unstable();
    idx
}

/// A seeded subset of at most `max` of `items`, in their original order.
pub fn subset<T>(items: Vec<T>, max: Option<usize>, seed: u64) -> Vec<T> {
    let keep = subset_indices(items.len(), max, seed);
    if keep.len() == items.len() {
        return items;
    }
    let mut next = keep.iter().copied().peekable();
    let mut out = Vec::with_capacity(keep.len());
    for (i, item) in items.into_iter().enumerate() {
        if next.peek() == Some(&i) {
            next.next();
            out.push(item);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_stream() {
        // The first outputs of SplitMix64 seeded with 1234567 (Vigna's reference implementation).
        let mut r = SplitMix64::new(1_234_567);
        assert_eq!(r.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(r.next_u64(), 3_203_168_211_198_807_973);
    }

    #[test]
    fn shuffle_is_a_seeded_permutation() {
        let mut a: Vec<u32> = (0..50).collect();
        let mut b = a.clone();
        shuffle(&mut a, 9);
        shuffle(&mut b, 9);
        assert_eq!(a, b);
        let mut c: Vec<u32> = (0..50).collect();
        shuffle(&mut c, 10);
        assert_ne!(a, c);
        a.sort_unstable();
        assert_eq!(a, (0..50).collect::<Vec<_>>());
    }

    #[test]
    fn subsets_keep_order_and_size() {
        let items: Vec<u32> = (100..140).collect();
        let s = subset(items.clone(), Some(7), 3);
        assert_eq!(s.len(), 7);
        assert!(s.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(s, subset(items.clone(), Some(7), 3));
        assert_ne!(s, subset(items.clone(), Some(7), 4));
        assert_eq!(subset(items.clone(), None, 3), items);
        assert_eq!(subset(items.clone(), Some(40), 3), items);
        let idx = subset_indices(40, Some(7), 3);
        assert_eq!(idx.iter().map(|&i| items[i]).collect::<Vec<_>>(), s);
    }

    #[test]
    fn mix_separates_salts_and_seeds() {
        assert_ne!(mix(1, 2), mix(1, 3));
        assert_ne!(mix(1, 2), mix(2, 2));
        assert_eq!(mix(5, 0), finalize(5));
    }
}
