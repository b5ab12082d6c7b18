//! Structure-aware mutation of PNG files. A byte flip in a PNG almost always breaks a chunk's CRC, and a decoder
//! stops at the first bad CRC, so plain byte mutations never reach the header logic or the inflater. Here a file
//! is split into chunks, one chunk is changed (its header fields set to extreme values, its data mutated, chunks
//! dropped, repeated or reordered, a chunk added whose length lies) and the file is rebuilt with correct lengths
//! and CRCs, so the decoder sees the mutation.

use seeded::SplitMix64;

use crate::mutate::{below, mutate};

/// The 8-byte PNG signature.
const SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";

/// One chunk: its type and data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chunk {
    /// The four-letter type.
    pub kind: [u8; 4],
    /// The data.
    pub data: Vec<u8>,
}

/// The chunks of `bytes`, or `None` when it is not a well-formed PNG chunk sequence.
pub fn chunks(bytes: &[u8]) -> Option<Vec<Chunk>> {
    let mut rest = bytes.strip_prefix(SIGNATURE)?;
    let mut out = Vec::new();
    while !rest.is_empty() {
        let len = u32::from_be_bytes(rest.get(..4)?.try_into().ok()?) as usize;
        let kind: [u8; 4] = rest.get(4..8)?.try_into().ok()?;
        let data = rest.get(8..8 + len)?.to_vec();
        rest = rest.get(12 + len..)?;
        out.push(Chunk { kind, data });
    }
    Some(out)
}

/// The file of `chunks`, each with its true length and CRC.
pub fn assemble(chunks: &[Chunk]) -> Vec<u8> {
    let mut out = SIGNATURE.to_vec();
    for c in chunks {
        out.extend_from_slice(&(c.data.len() as u32).to_be_bytes());
        out.extend_from_slice(&c.kind);
        out.extend_from_slice(&c.data);
        let mut crc = crc32fast::Hasher::new();
        crc.update(&c.kind);
        crc.update(&c.data);
        out.extend_from_slice(&crc.finalize().to_be_bytes());
    }
    out
}

/// Values that stress a header field: zero, one, the limits of the reader and of `u32`.
const SIDES: [u32; 9] = [0, 1, 2, 7, 16_384, 16_385, 1 << 20, i32::MAX as u32, u32::MAX];

/// A mutated copy of the PNG `input`, rebuilt with valid CRCs (one chunk in five also keeps a lying length).
/// Inputs that are not PNG chunk sequences are mutated as bytes.
pub fn mutate_png(input: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let Some(mut cs) = chunks(input) else {
        return mutate(input, rng);
    };
    if cs.is_empty() {
        return assemble(&cs);
    }
    let i = below(rng, cs.len());
    match below(rng, 6) {
        0 => {
            // A header field (width, height, bit depth, colour type, compression, filter, interlace).
            if let Some(h) = cs.iter_mut().find(|c| &c.kind == b"IHDR" && c.data.len() == 13) {
                match below(rng, 3) {
                    0 => h.data[0..4].copy_from_slice(&SIDES[below(rng, SIDES.len())].to_be_bytes()),
                    1 => h.data[4..8].copy_from_slice(&SIDES[below(rng, SIDES.len())].to_be_bytes()),
                    _ => h.data[8 + below(rng, 5)] = [0u8, 1, 2, 3, 4, 6, 8, 16, 255][below(rng, 9)],
                }
            }
        }
        1 => cs[i].data = mutate(&cs[i].data, rng),
        2 => {
            cs.remove(i);
        }
        3 => {
            let c = cs[i].clone();
            cs.insert(below(rng, cs.len() + 1), c);
        }
        4 => {
            let j = below(rng, cs.len());
            cs.swap(i, j);
        }
        _ => {
            // A chunk whose declared length runs past the end of the file.
            let mut out = assemble(&cs[..i]);
            out.extend_from_slice(&u32::MAX.to_be_bytes());
            out.extend_from_slice(&cs[i].kind);
            out.extend_from_slice(&cs[i].data);
            return out;
        }
    }
    assemble(&cs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_and_assemble_round_trip_a_real_png() {
        let img = raster::BevImage::from_raw(3, 2, vec![7; 18]).expect("image");
        let bytes = img.to_png().expect("encode");
        let cs = chunks(&bytes).expect("chunks");
        assert_eq!(cs.first().map(|c| &c.kind), Some(b"IHDR"));
        assert_eq!(assemble(&cs), bytes, "lengths and CRCs are rebuilt exactly");
    }

    #[test]
    fn mutations_keep_crcs_valid_so_the_decoder_reads_past_them() {
        let img = raster::BevImage::from_raw(16, 8, (0..384).map(|i| i as u8).collect()).expect("image");
        let bytes = img.to_png().expect("encode");
        let mut rng = SplitMix64::new(5);
        let (mut valid_chunks, mut crc_errors) = (0, 0);
        for _ in 0..200 {
            let m = mutate_png(&bytes, &mut rng);
            if chunks(&m).is_some() {
                valid_chunks += 1;
            }
            if let Err(raster::Error::Png { message, .. }) = raster::BaseMap::from_png(&m) {
                crc_errors += usize::from(message.to_lowercase().contains("crc"));
            }
        }
        assert!(valid_chunks > 120, "most mutants stay chunk sequences: {valid_chunks}");
        assert_eq!(crc_errors, 0, "no mutant is stopped by a CRC");
    }
}
