//! Hostile base-map PNGs: a tiny file whose header declares a huge image, an oversized file, a corrupt one. Each
//! is refused with a typed error naming the limit before anything large is allocated.

use raster::{BaseMap, BevImage, Error, MAX_BASE_MAP_BYTES, MAX_BASE_MAP_PIXELS, MAX_BASE_MAP_SIDE_PX};

/// One PNG chunk: length, type, data, CRC of type and data.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut crc = crc32fast::Hasher::new();
    crc.update(kind);
    crc.update(data);
    let len = u32::try_from(data.len()).expect("small chunk");
    [&len.to_be_bytes()[..], kind, data, &crc.finalize().to_be_bytes()].concat()
}

/// A PNG of just a signature, an 8-bit RGB header declaring `w × h`, an empty data chunk and the end.
fn header_only(w: u32, h: u32) -> Vec<u8> {
    let ihdr = [&w.to_be_bytes()[..], &h.to_be_bytes(), &[8, 2, 0, 0, 0]].concat();
    [
        &b"\x89PNG\r\n\x1a\n"[..],
        &chunk(b"IHDR", &ihdr),
        &chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]),
        &chunk(b"IEND", &[]),
    ]
    .concat()
}

fn too_large(err: Error) -> (String, u64, u64) {
    match err {
        Error::TooLarge { what, got, limit } => (what, got, limit),
        other => panic!("expected TooLarge, got {other:?}"),
    }
}

#[test]
fn a_header_declaring_a_side_over_the_limit_is_refused_before_decoding() {
    let side = MAX_BASE_MAP_SIDE_PX + 1;
    let (what, got, limit) = too_large(BaseMap::from_png(&header_only(side, 1)).expect_err("too wide"));
    assert_eq!(
        (what.as_str(), got, limit),
        ("base map width (px)", u64::from(side), 16_384)
    );
    let (what, ..) = too_large(BaseMap::from_png(&header_only(1, side)).expect_err("too tall"));
    assert_eq!(what, "base map height (px)");
}

#[test]
fn a_header_declaring_too_many_pixels_is_refused() {
    // 16,384 × 4,096 = 2^26 pixels: each side is legal, the product is not (200 MB of RGB from a 60-byte file).
    let err = BaseMap::from_png(&header_only(MAX_BASE_MAP_SIDE_PX, 4096)).expect_err("too many pixels");
    let (what, got, limit) = too_large(err);
    assert_eq!(
        (what.as_str(), got, limit),
        ("base map pixels", 1 << 26, MAX_BASE_MAP_PIXELS)
    );
    assert!(
        Error::TooLarge { what, got, limit }
            .to_string()
            .contains("over the limit of 33554432"),
        "the message names the limit"
    );
}

#[test]
fn an_oversized_file_is_refused_by_its_length() {
    let bytes = vec![0u8; MAX_BASE_MAP_BYTES + 1];
    let (what, got, _) = too_large(BaseMap::from_png(&bytes).expect_err("too big"));
    assert_eq!(
        (what.as_str(), got),
        ("base map file size (bytes)", MAX_BASE_MAP_BYTES as u64 + 1)
    );
}

#[test]
fn a_legal_header_with_truncated_data_is_a_decode_error() {
    match BaseMap::from_png(&header_only(1400, 800)) {
        Err(Error::Png { what, .. }) => assert_eq!(what, "decode base map"),
        other => panic!("expected a PNG decode error, got {other:?}"),
    }
    assert!(matches!(BaseMap::from_png(b"not a png"), Err(Error::Png { .. })));
}

#[test]
fn a_legal_base_map_round_trips() {
    let data: Vec<u8> = (0..140 * 80 * 3).map(|i| (i % 251) as u8).collect();
    let image = BevImage::from_raw(140, 80, data).expect("image");
    let map = BaseMap::from_png(&image.to_png().expect("encode")).expect("decode");
    assert_eq!(map, BaseMap::from_image(image));
    assert_eq!(map.dimensions(), (140, 80));
}
