//! Pillow exactness: polygon fill and NEAREST rotation against `fixtures/golden/raster/pillow_cases.json`
//! (made by `fixtures/tools/make_pillow_cases.py` with Pillow 13.0.0).

use raster::polygon::fill_polygon;
use raster::rotate::rotate_square_rgb;
use serde_json::Value;

fn fnv1a64(data: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn cases() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/golden/raster/pillow_cases.json"
    );
    let text = std::fs::read_to_string(path).expect("pillow_cases.json");
    serde_json::from_str(&text).expect("json")
}

#[test]
fn polygon_fill_matches_pillow() {
    let doc = cases();
    let w = doc["canvas"][0].as_i64().expect("w") as i32;
    let h = doc["canvas"][1].as_i64().expect("h") as i32;
    let polys = doc["polygons"].as_array().expect("polygons");
    assert!(polys.len() >= 500);
    let mut bad = Vec::new();
    for (k, case) in polys.iter().enumerate() {
        let pts: Vec<[i32; 2]> = case["points"]
            .as_array()
            .expect("points")
            .iter()
            .map(|p| [p[0].as_i64().expect("x") as i32, p[1].as_i64().expect("y") as i32])
            .collect();
        let mut mask = vec![0u8; (w * h) as usize];
        fill_polygon(&pts, w, h, |y, a, b| {
            for x in a..=b {
                mask[(y * w + x) as usize] = 1;
            }
        });
        let count: u64 = mask.iter().map(|&b| u64::from(b)).sum();
        if fnv1a64(&mask) != case["fnv1a64"].as_str().expect("hash") {
            bad.push(format!("case {k} {pts:?}: {count} px, Pillow {}", case["count"]));
        }
    }
    assert!(
        bad.is_empty(),
        "{} of {} polygons differ:\n{}",
        bad.len(),
        polys.len(),
        bad.join("\n")
    );
}

#[test]
fn rotation_matches_pillow() {
    let doc = cases();
    let n = doc["rotation_size"].as_u64().expect("size") as u32;
    let src: Vec<u8> = (0..n * n)
        .flat_map(|i| {
            let (x, y) = (i % n, i / n);
            [(x & 255) as u8, (y & 255) as u8, (4 + (x >> 8) + 2 * (y >> 8)) as u8]
        })
        .collect();
    let mut bad = Vec::new();
    for case in doc["rotations"].as_array().expect("rotations") {
        let angle = case["angle_deg"].as_f64().expect("angle");
        let out = rotate_square_rgb(&src, n, angle);
        let black = out.chunks_exact(3).filter(|p| *p == [0, 0, 0]).count();
        if fnv1a64(&out) != case["fnv1a64"].as_str().expect("hash") {
            bad.push(format!("angle {angle}: {black} black px, Pillow {}", case["black"]));
        }
    }
    assert!(bad.is_empty(), "rotations differ:\n{}", bad.join("\n"));
}
