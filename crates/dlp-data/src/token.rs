//! 40-hex SHA-1 tokens, one newtype per record kind, and the official token scheme.
//!
//! DLP links records by the lowercase hex SHA-1 of a string built from the scene's `hash_base`
//! (`"{filename}_{timestamp}"`, e.g. `"DJI_0012_2020-08-08 10:08:03"`). A token is stored as its 20 raw bytes and
//! printed as 40 lowercase hex digits; the empty string `""` of the files is `None` in this crate.

use std::fmt;

use serde::{de, Deserialize, Deserializer, Serialize, Serializer};
use sha1::{Digest, Sha1};

/// The 20 bytes of a SHA-1 token. Displayed and serialized to JSON as 40 lowercase hex digits.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Token(pub [u8; 20]);

impl Token {
    /// Parses 40 hex digits (either case). Returns `None` for anything else, including `""`.
    pub fn parse_hex(s: &str) -> Option<Token> {
        let mut out = [0u8; 20];
        if s.len() != 40 {
            return None;
        }
        hex::decode_to_slice(s, &mut out).ok()?;
        Some(Token(out))
    }

    /// The SHA-1 of a UTF-8 string, as the official `generate_tokens.py` computes it.
    pub fn sha1_of(text: &str) -> Token {
        Token(Sha1::digest(text.as_bytes()).into())
    }

    /// Writes the 40 lowercase hex digits into `buf`.
    pub fn write_hex<'b>(&self, buf: &'b mut [u8; 40]) -> &'b str {
        const DIGITS: &[u8; 16] = b"0123456789abcdef";
        for (i, byte) in self.0.iter().enumerate() {
            buf[2 * i] = DIGITS[usize::from(byte >> 4)];
            buf[2 * i + 1] = DIGITS[usize::from(byte & 0x0f)];
        }
        // Only ASCII hex digits were written.
        std::str::from_utf8(buf).unwrap_or_default()
    }
}

impl Serialize for Token {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if serializer.is_human_readable() {
            let mut buf = [0u8; 40];
            serializer.serialize_str(self.write_hex(&mut buf))
        } else {
            serializer.serialize_bytes(&self.0)
        }
    }
}

impl<'de> Deserialize<'de> for Token {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        if deserializer.is_human_readable() {
            struct HexVisitor;
            impl de::Visitor<'_> for HexVisitor {
                type Value = Token;
                fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                    f.write_str("a 40-hex-digit token")
                }
                fn visit_str<E: de::Error>(self, v: &str) -> Result<Token, E> {
                    Token::parse_hex(v).ok_or_else(|| E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
            deserializer.deserialize_str(HexVisitor)
        } else {
            struct BytesVisitor;
            impl de::Visitor<'_> for BytesVisitor {
                type Value = Token;
                fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                    f.write_str("20 token bytes")
                }
                fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Token, E> {
                    <[u8; 20]>::try_from(v)
                        .map(Token)
                        .map_err(|_| E::invalid_length(v.len(), &self))
                }
            }
            deserializer.deserialize_bytes(BytesVisitor)
        }
    }
}

impl fmt::Display for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut buf = [0u8; 40];
        f.write_str(self.write_hex(&mut buf))
    }
}

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

macro_rules! token_kind {
    ($(#[$doc:meta])* $name:ident, $kind:literal) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub struct $name(pub Token);

        impl $name {
            /// The record kind's name as the toolkit's `get(obj_type, ...)` spells it.
            pub const KIND: &'static str = $kind;

            /// Parses 40 hex digits; `None` for anything else.
            pub fn parse_hex(s: &str) -> Option<Self> {
                Token::parse_hex(s).map(Self)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                fmt::Display::fmt(&self.0, f)
            }
        }

        impl fmt::Debug for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, concat!($kind, ":{}"), self.0)
            }
        }

        impl std::str::FromStr for $name {
            type Err = crate::Error;
            fn from_str(s: &str) -> crate::Result<Self> {
                Self::parse_hex(s).ok_or_else(|| crate::Error::UnknownToken { kind: $kind, token: s.to_owned() })
            }
        }
    };
}

token_kind!(
    /// Token of a scene (one drone video).
    SceneToken,
    "scene"
);
token_kind!(
    /// Token of a frame (one time step of a scene).
    FrameToken,
    "frame"
);
token_kind!(
    /// Token of an agent (a track that moves at some point).
    AgentToken,
    "agent"
);
token_kind!(
    /// Token of an instance (one agent at one frame).
    InstanceToken,
    "instance"
);
token_kind!(
    /// Token of an obstacle (a track that never moves).
    ObstacleToken,
    "obstacle"
);

/// The official token scheme for one scene: every token is the SHA-1 of `hash_base` plus a suffix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TokenScheme {
    hash_base: String,
}

impl TokenScheme {
    /// The scheme of the scene recorded as `filename` (e.g. `DJI_0012`) starting at `timestamp`
    /// (e.g. `2020-08-08 10:08:03`).
    pub fn new(filename: &str, timestamp: &str) -> Self {
        TokenScheme {
            hash_base: format!("{filename}_{timestamp}"),
        }
    }

    /// `"{filename}_{timestamp}"`.
    pub fn hash_base(&self) -> &str {
        &self.hash_base
    }

    /// sha1(hash_base).
    pub fn scene(&self) -> SceneToken {
        SceneToken(Token::sha1_of(&self.hash_base))
    }

    /// sha1(hash_base + "_frame_{k}") for the 0-based frame index `k`.
    pub fn frame(&self, k: u64) -> FrameToken {
        FrameToken(Token::sha1_of(&format!("{}_frame_{k}", self.hash_base)))
    }

    /// sha1(hash_base + "_agent_{id}") for the raw track id.
    pub fn agent(&self, id: u64) -> AgentToken {
        AgentToken(Token::sha1_of(&format!("{}_agent_{id}", self.hash_base)))
    }

    /// sha1(hash_base + "_obstacle_{id}") for the raw track id.
    pub fn obstacle(&self, id: u64) -> ObstacleToken {
        ObstacleToken(Token::sha1_of(&format!("{}_obstacle_{id}", self.hash_base)))
    }

    /// sha1(hash_base + "_instance_{k}_{id}") for frame index `k` and raw track id.
    pub fn instance(&self, k: u64, id: u64) -> InstanceToken {
        InstanceToken(Token::sha1_of(&format!("{}_instance_{k}_{id}", self.hash_base)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trip_and_rejects() {
        let t = Token::sha1_of("abc");
        assert_eq!(t.to_string(), "a9993e364706816aba3e25717850c26c9cd0d89d");
        assert_eq!(Token::parse_hex(&t.to_string()), Some(t));
        assert_eq!(Token::parse_hex("A9993E364706816ABA3E25717850C26C9CD0D89D"), Some(t));
        assert_eq!(Token::parse_hex(""), None);
        assert_eq!(Token::parse_hex("a9993e364706816aba3e25717850c26c9cd0d89"), None);
        assert_eq!(Token::parse_hex("g9993e364706816aba3e25717850c26c9cd0d89d"), None);
    }

    #[test]
    fn scheme_matches_official_prefixes() {
        // The tutorial's DJI_0012 scene token and first frame token start with these digits (dlp-format.md §1.2).
        let s = TokenScheme::new("DJI_0012", "2020-08-08 10:08:03");
        assert!(s.scene().to_string().starts_with("66045def"), "{}", s.scene());
        assert!(s.frame(0).to_string().starts_with("840d7356"), "{}", s.frame(0));
    }
}
