//! Binary cache of a parsed scene (bincode), validated against its five source files.
//!
//! Layout: magic `DLPCACHE`, format version (u32 LE), for each of the five source files its length (u64) and
//! modification time (seconds u64 + nanoseconds u32), payload length (u64), payload checksum (u64), then the payload:
//! the bincode of the validated scene (records, frame chain, dangling links), so a valid cache is not
//! validated again, only indexed. A cache whose header, fingerprint, checksum or payload does not match is rebuilt.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use crate::atomic::write_atomic;
use crate::paths::ScenePaths;
use crate::scene::{CachedScene, Scene};
use crate::{Error, Result};

const MAGIC: &[u8; 8] = b"DLPCACHE";
/// Bumped whenever the payload's layout (the domain types) changes (2: the dangling links themselves, not their
/// count).
pub const CACHE_FORMAT_VERSION: u32 = 2;
const FILE_PRINT_LEN: usize = 8 + 8 + 4;
const HEADER_LEN: usize = 8 + 4 + 5 * FILE_PRINT_LEN + 8 + 8;

/// Where the binary cache of a scene lives.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum CachePolicy {
    /// No cache: always parse the JSON.
    #[default]
    Off,
    /// `{prefix}.dlpcache`, beside the JSON files.
    Beside,
    /// `{dir}/{file name of the prefix}.dlpcache`.
    Dir(PathBuf),
}

impl CachePolicy {
    /// The cache file for `prefix`, if caching is on.
    pub fn cache_path(&self, prefix: &Path) -> Option<PathBuf> {
        let name = {
            let mut n = prefix.file_name()?.to_os_string();
            n.push(".dlpcache");
            n
        };
        match self {
            CachePolicy::Off => None,
            CachePolicy::Beside => Some(prefix.with_file_name(name)),
            CachePolicy::Dir(dir) => Some(dir.join(name)),
        }
    }
}

/// What happened to the cache during a load.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheOutcome {
    /// Caching was off.
    Off,
    /// The cache was valid and used.
    Hit,
    /// The cache was missing, stale or corrupt (the reason) and was rebuilt from the JSON.
    Rebuilt(String),
    /// The JSON was parsed but the cache could not be written (the reason); the load itself succeeded.
    WriteFailed(String),
}

fn fingerprint(paths: &ScenePaths) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(5 * FILE_PRINT_LEN);
    for p in paths.all() {
        let meta = fs::metadata(p).map_err(|e| Error::io(e, p))?;
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .unwrap_or_default();
        out.extend_from_slice(&meta.len().to_le_bytes());
        out.extend_from_slice(&mtime.as_secs().to_le_bytes());
        out.extend_from_slice(&mtime.subsec_nanos().to_le_bytes());
    }
    Ok(out)
}

/// A fast 64-bit checksum (multiply-rotate over 8-byte words); detects truncation and bit flips, not tampering.
fn checksum(bytes: &[u8]) -> u64 {
    const K: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut h = bytes.len() as u64 ^ K;
    let mut chunks = bytes.chunks_exact(8);
    for c in &mut chunks {
        let mut w = [0u8; 8];
        w.copy_from_slice(c);
        h = (h ^ u64::from_le_bytes(w)).wrapping_mul(K).rotate_left(29);
    }
    for &b in chunks.remainder() {
        h = (h ^ u64::from(b)).wrapping_mul(K).rotate_left(29);
    }
    h
}

/// Reads a cache if it is valid for the current source files; `Err(reason)` otherwise.
pub(crate) fn read_cache(cache: &Path, paths: &ScenePaths) -> std::result::Result<Scene, String> {
    let bytes = fs::read(cache).map_err(|e| format!("cannot read {}: {e}", cache.display()))?;
    if bytes.len() < HEADER_LEN || &bytes[..8] != MAGIC {
        return Err("not a scene cache".into());
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().map_err(|_| "short header")?);
    if version != CACHE_FORMAT_VERSION {
        return Err(format!("cache format {version}, expected {CACHE_FORMAT_VERSION}"));
    }
    let print_end = 12 + 5 * FILE_PRINT_LEN;
    let current = fingerprint(paths).map_err(|e| e.to_string())?;
    if bytes[12..print_end] != current[..] {
        return Err("source files changed".into());
    }
    let len = u64::from_le_bytes(bytes[print_end..print_end + 8].try_into().map_err(|_| "short header")?);
    let sum = u64::from_le_bytes(
        bytes[print_end + 8..HEADER_LEN]
            .try_into()
            .map_err(|_| "short header")?,
    );
    let payload = &bytes[HEADER_LEN..];
    if payload.len() as u64 != len {
        return Err(format!("payload is {} bytes, header says {len}", payload.len()));
    }
    if checksum(payload) != sum {
        return Err("checksum mismatch".into());
    }
    let cached: CachedScene = bincode::deserialize(payload).map_err(|e| format!("corrupt payload: {e}"))?;
    Scene::from_cached(cached, paths.clone()).map_err(|e| format!("corrupt payload: {e}"))
}

/// Writes the cache of a validated scene atomically.
pub(crate) fn write_cache(cache: &Path, paths: &ScenePaths, scene: &Scene) -> Result<()> {
    let payload = bincode::serialize(&scene.cached()).map_err(|e| Error::io(std::io::Error::other(e), cache))?;
    let print = fingerprint(paths)?;
    if let Some(dir) = cache.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::io(e, dir))?;
    }
    write_atomic(cache, |w| {
        w.write_all(MAGIC)?;
        w.write_all(&CACHE_FORMAT_VERSION.to_le_bytes())?;
        w.write_all(&print)?;
        w.write_all(&(payload.len() as u64).to_le_bytes())?;
        w.write_all(&checksum(&payload).to_le_bytes())?;
        w.write_all(&payload)
    })
}

/// Rewrites the header of a cache file's `bytes` (magic, format version, the fingerprint of the source files
/// `paths` as they are now, the payload's length and checksum) to match its payload, so that a reader gets past
/// every check to the payload itself: how the fuzzer hands the cache reader corrupt payloads that are sealed as
/// valid ones. Bytes shorter than the header get one, with what follows as the payload.
pub fn reseal(bytes: &[u8], paths: &ScenePaths) -> Result<Vec<u8>> {
    let payload = bytes.get(HEADER_LEN..).unwrap_or_default();
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&CACHE_FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&fingerprint(paths)?);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&checksum(payload).to_le_bytes());
    out.extend_from_slice(payload);
    Ok(out)
}
