//! Token → position maps. Tokens are SHA-1 digests, already uniformly distributed, so the hasher takes their
//! first eight bytes instead of running SipHash over all twenty.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A hasher for token keys: the first eight bytes written, as a little-endian integer.
#[derive(Default, Clone, Copy)]
pub struct TokenHasher(u64);

impl Hasher for TokenHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        let mut word = [0u8; 8];
        let n = bytes.len().min(8);
        word[..n].copy_from_slice(&bytes[..n]);
        self.0 = self.0.rotate_left(5) ^ u64::from_le_bytes(word);
    }

    fn write_usize(&mut self, _len: usize) {
        // Length prefixes of fixed-size token arrays carry no information.
    }
}

/// A map from a token newtype to a record's position in its vector.
pub type TokenMap<K> = HashMap<K, u32, BuildHasherDefault<TokenHasher>>;
