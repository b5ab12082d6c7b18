//! Token → position maps. Tokens are 20-byte SHA-1 digests, but they are read from files, so a hostile file can
//! choose them: the hasher therefore mixes every byte of a token (a prefix-only hash let tokens sharing their
//! first bytes all collide and made index building quadratic), with a cheap fixed mixing step instead of SipHash.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// The hasher's starting state (the 64-bit golden ratio), so that an all-zero token does not hash to zero.
const SEED: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's finaliser: a bijection on `u64` in which every input bit affects every output bit.
#[inline]
fn mix(x: u64) -> u64 {
    let x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A hasher for token keys: every written byte is folded in, eight bytes (one little-endian word) at a time, each
/// word xored into the state and the state mixed by [`mix`] (three mixing steps for a 20-byte token).
/// Deterministic (no random state): tokens that differ in any byte hash apart, but someone who studies this code
/// can still construct colliding tokens on purpose, as with any unkeyed hash.
#[derive(Clone, Copy)]
pub struct TokenHasher(u64);

impl Default for TokenHasher {
    fn default() -> Self {
        TokenHasher(SEED)
    }
}

impl Hasher for TokenHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        let mut state = self.0;
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            state = mix(state ^ u64::from_le_bytes(word));
        }
        self.0 = state;
    }

    fn write_usize(&mut self, _len: usize) {
        // Length prefixes of fixed-size token arrays carry no information.
    }
}

/// A map from a token newtype to a record's position in its vector.
pub type TokenMap<K> = HashMap<K, u32, BuildHasherDefault<TokenHasher>>;

#[cfg(test)]
mod tests {
    use std::collections::HashSet;
    use std::hash::BuildHasher;

    use super::*;
    use crate::token::{FrameToken, Token};

    /// `n` tokens equal in their first `shared` bytes, differing in the bytes after them (a counter).
    fn tokens_sharing_prefix(n: u32, shared: usize) -> Vec<FrameToken> {
        (0..n)
            .map(|i| {
                let mut b = [0xA5u8; 20];
                let tail = 20 - shared;
                let counter = u64::from(i).to_be_bytes();
                for k in 0..tail.min(8) {
                    b[19 - k] = counter[7 - k];
                }
                FrameToken(Token(b))
            })
            .collect()
    }

    fn hashes(tokens: &[FrameToken]) -> Vec<u64> {
        let build = BuildHasherDefault::<TokenHasher>::default();
        tokens.iter().map(|t| build.hash_one(t)).collect()
    }

    #[test]
    fn tokens_sharing_a_prefix_hash_apart() {
        const N: u32 = 20_000;
        for shared in [8, 12] {
            let tokens = tokens_sharing_prefix(N, shared);
            let hs = hashes(&tokens);
            let distinct: HashSet<u64> = hs.iter().copied().collect();
            assert_eq!(distinct.len(), N as usize, "{shared} shared bytes: full hashes collide");
            // The map uses the low bits for the bucket and the top seven as a tag: both must spread. For random
            // hashes 20 000 keys fill about 17 200 of 65 536 buckets and all 128 tags.
            let buckets: HashSet<u64> = hs.iter().map(|h| h & 0xFFFF).collect();
            assert!(
                buckets.len() > 16_000,
                "{shared} shared bytes: {} buckets",
                buckets.len()
            );
            let tags: HashSet<u64> = hs.iter().map(|h| h >> 57).collect();
            assert_eq!(tags.len(), 128, "{shared} shared bytes");
            let map: TokenMap<FrameToken> = tokens.iter().zip(0u32..).map(|(&t, i)| (t, i)).collect();
            assert_eq!(map.len(), N as usize);
            assert!(tokens.iter().zip(0u32..).all(|(t, i)| map.get(t) == Some(&i)));
        }
    }

    #[test]
    fn every_byte_counts() {
        // Tokens differing in one byte only, at every position: 20 × 255 variants of one base token, all apart.
        let base = [0x5Au8; 20];
        let mut tokens = vec![FrameToken(Token(base))];
        for pos in 0..20 {
            for v in (0..=255u8).filter(|&v| v != 0x5A) {
                let mut b = base;
                b[pos] = v;
                tokens.push(FrameToken(Token(b)));
            }
        }
        let distinct: HashSet<u64> = hashes(&tokens).into_iter().collect();
        assert_eq!(distinct.len(), tokens.len());
    }

    #[test]
    fn deterministic() {
        let t = tokens_sharing_prefix(3, 12);
        assert_eq!(hashes(&t), hashes(&t));
        let mut a = TokenHasher::default();
        a.write(&[1, 2, 3]);
        let mut b = TokenHasher::default();
        b.write(&[1, 2, 3]);
        assert_eq!(a.finish(), b.finish());
        assert_ne!(TokenHasher::default().finish(), 0);
    }
}
