//! Entry-by-entry parsing of keyed DLP files straight into validated records.

use std::fmt;
use std::marker::PhantomData;
use std::path::Path;

use serde::de::{self, DeserializeSeed, MapAccess, Visitor};
use serde::Deserialize;

use super::raw::{RawScene, RawToken};
use crate::{Error, Result};

/// Parses one keyed file (`{token: record, ...}`), validating each record with `validate` as soon as it is read.
/// The records come back in file order.
pub(crate) fn read_keyed<R, T>(
    path: &Path,
    bytes: &[u8],
    validate: impl FnMut(RawToken, R) -> Result<T>,
) -> Result<Vec<T>>
where
    R: for<'de> Deserialize<'de>,
{
    read_keyed_from(
        path,
        serde_json::Deserializer::from_slice(bytes),
        || Ok(bytes.to_vec()),
        validate,
    )
}

/// [`read_keyed`] streaming from `reader` (the file `path`), so the file's bytes are never all in memory at once
/// (a 240 MB instance file costs its records, not its text as well). A parse error gets the file's bytes from
/// `reread` to name the record and field.
pub(crate) fn read_keyed_reader<R, T>(
    path: &Path,
    reader: impl std::io::Read,
    reread: impl FnOnce() -> Result<Vec<u8>>,
    validate: impl FnMut(RawToken, R) -> Result<T>,
) -> Result<Vec<T>>
where
    R: for<'de> Deserialize<'de>,
{
    let buffered = std::io::BufReader::with_capacity(1 << 20, reader);
    read_keyed_from(path, serde_json::Deserializer::from_reader(buffered), reread, validate)
}

/// The keyed parse on any serde_json source; on a syntax or type error, the bytes from `reread` are parsed again
/// to locate it.
fn read_keyed_from<'de, S, R, T>(
    path: &Path,
    mut de: serde_json::Deserializer<S>,
    reread: impl FnOnce() -> Result<Vec<u8>>,
    validate: impl FnMut(RawToken, R) -> Result<T>,
) -> Result<Vec<T>>
where
    S: serde_json::de::Read<'de>,
    R: for<'a> Deserialize<'a>,
{
    let mut out = Vec::new();
    let mut failure = None;
    let seed = KeyedSeed {
        validate,
        out: &mut out,
        failure: &mut failure,
        raw: PhantomData,
    };
    let parsed = seed.deserialize(&mut de).and_then(|()| de.end());
    match (parsed, failure) {
        (_, Some(err)) => Err(err),
        (Ok(()), None) => Ok(out),
        (Err(err), None) if err.is_io() => Err(Error::io(std::io::Error::other(err.to_string()), path)),
        (Err(err), None) => {
            drop(out);
            Err(locate_error::<R>(path, &reread()?, err))
        }
    }
}

/// Parses the unkeyed `_scene.json` object.
pub(crate) fn read_scene(path: &Path, bytes: &[u8]) -> Result<RawScene> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    match RawScene::deserialize(&mut de).and_then(|s| de.end().map(|()| s)) {
        Ok(s) => Ok(s),
        Err(err) => {
            let mut de = serde_json::Deserializer::from_slice(bytes);
            let located = serde_path_to_error::deserialize::<_, RawScene>(&mut de);
            let at = match located {
                Err(e) if !e.path().to_string().is_empty() && e.path().to_string() != "." => e.path().to_string(),
                _ => format!("line {} column {}", err.line(), err.column()),
            };
            Err(Error::Json {
                at,
                message: err.to_string(),
                path: path.to_path_buf(),
            })
        }
    }
}

/// Re-parses a document that failed, tracking the path, so the error names the record and field.
fn locate_error<R>(path: &Path, bytes: &[u8], err: serde_json::Error) -> Error
where
    R: for<'de> Deserialize<'de>,
{
    let mut track = serde_path_to_error::Track::new();
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let mut sink = None;
    let seed = KeyedSeed {
        validate: |_: RawToken, _: R| Ok(()),
        out: &mut Vec::new(),
        failure: &mut sink,
        raw: PhantomData,
    };
    let _ = seed.deserialize(serde_path_to_error::Deserializer::new(&mut de, &mut track));
    let tracked = track.path().to_string();
    let at = if tracked.is_empty() || tracked == "." {
        format!("line {} column {}", err.line(), err.column())
    } else {
        format!("{tracked} (line {} column {})", err.line(), err.column())
    };
    Error::Json {
        at,
        message: err.to_string(),
        path: path.to_path_buf(),
    }
}

struct KeyedSeed<'o, R, T, F> {
    validate: F,
    out: &'o mut Vec<T>,
    failure: &'o mut Option<Error>,
    raw: PhantomData<fn() -> R>,
}

impl<'de, R, T, F> DeserializeSeed<'de> for KeyedSeed<'_, R, T, F>
where
    R: Deserialize<'de>,
    F: FnMut(RawToken, R) -> Result<T>,
{
    type Value = ();

    fn deserialize<D: de::Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_map(self)
    }
}

impl<'de, R, T, F> Visitor<'de> for KeyedSeed<'_, R, T, F>
where
    R: Deserialize<'de>,
    F: FnMut(RawToken, R) -> Result<T>,
{
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an object of records keyed by token")
    }

    fn visit_map<A: MapAccess<'de>>(mut self, mut map: A) -> Result<(), A::Error> {
        if let Some(n) = map.size_hint() {
            self.out.reserve(n);
        }
        while let Some(key) = map.next_key::<RawToken>()? {
            let raw: R = map.next_value()?;
            match (self.validate)(key, raw) {
                Ok(record) => self.out.push(record),
                Err(err) => {
                    *self.failure = Some(err);
                    return Err(de::Error::custom("invalid record"));
                }
            }
        }
        Ok(())
    }
}
