//! The size limits of a lot file (`dlp_data::lot::MAX_*` and `dlp_data::MAX_ABS_COORD_M`): far coordinates, too
//! many spots, waypoints, links or drivable vertices, oversized files and YAML alias or nesting bombs are refused
//! with a typed error naming the field and the limit, before the loader spends time or memory on them.

use std::fmt::Write as _;
use std::path::Path;

use dlp_data::lot::{
    Lot, MAX_DRIVABLE_VERTICES, MAX_LANE_LINKS, MAX_LOT_FILE_BYTES, MAX_LOT_YAML_VALUES, MAX_SPOTS, MAX_WAYPOINTS,
    MAX_WAYPOINTS_PER_SEGMENT,
};
use dlp_data::{Error, MAX_ABS_COORD_M};

/// A small valid lot: one area of 4 spots, two waypoint segments.
const BASE: &str = r#"
MAP_SIZE: {'x': 40, 'y': 20}
PARKING_AREAS: {
    'Z': {'bounds': [[0, 20], [10, 20], [10, 15], [0, 15]], 'areas': [{'shape': [1, 4], 'coords': null}]},
}
WAYPOINTS: {
    'ROW': {'bounds': [[0, 12], [40, 12]], 'nums': 7},
    'COL': {'bounds': [[33, 12], [33, 2]], 'nums': 3},
}
"#;

fn parse(text: &str) -> Result<Lot, Error> {
    Lot::from_yaml_str(text, Path::new("test.yml"))
}

/// Asserts an [`Error::InvalidMap`] at `field` whose reason names `limit`.
fn expect_limit(text: &str, field: &str, limit: &str) {
    match parse(text) {
        Err(Error::InvalidMap {
            field: f, reason, path, ..
        }) => {
            assert_eq!(f, field, "{reason}");
            assert!(reason.contains(limit), "the reason names {limit}: {reason}");
            assert_eq!(path, Path::new("test.yml"));
        }
        other => panic!("expected InvalidMap at {field} naming {limit}, got {other:?}"),
    }
}

/// Asserts an [`Error::Yaml`] whose message contains `needle`.
fn expect_yaml(result: Result<Lot, Error>, needle: &str) {
    match result {
        Err(Error::Yaml { message, .. }) => assert!(message.contains(needle), "{message}"),
        other => panic!("expected Yaml naming {needle:?}, got {other:?}"),
    }
}

/// `BASE` with its `WAYPOINTS` replaced by `segments`.
fn with_waypoints(segments: &str) -> String {
    let start = BASE.find("WAYPOINTS").expect("BASE has WAYPOINTS");
    format!("{}WAYPOINTS: {{\n{segments}}}\n", &BASE[..start])
}

#[test]
fn base_lot_is_valid() {
    let lot = parse(BASE).expect("valid");
    assert_eq!((lot.spots().len(), lot.waypoints().len()), (4, 10));
}

#[test]
fn far_coordinates_are_refused() {
    expect_limit(
        &BASE.replace("[10, 20], [10, 15]", "[1e12, 20], [10, 15]"),
        "PARKING_AREAS.Z.bounds[1][0]",
        "MAX_ABS_COORD_M",
    );
    expect_limit(
        &BASE.replace(
            "'shape': [1, 4], 'coords': null",
            "'shape': [1, 4], 'coords': [[0, 20], [10, 20], [10, -1e12], [0, 15]]",
        ),
        "PARKING_AREAS.Z.areas[0].coords[2][1]",
        "MAX_ABS_COORD_M",
    );
    expect_limit(
        &BASE.replace("[[33, 12], [33, 2]]", "[[33, 12], [1e12, 2]]"),
        "WAYPOINTS.COL.bounds[1][0]",
        "MAX_ABS_COORD_M",
    );
    expect_limit(&BASE.replace("'x': 40", "'x': 1e12"), "MAP_SIZE.x", "MAX_ABS_COORD_M");
    expect_limit(
        &format!("{BASE}ENTRANCE_AREA: {{'min': [0, 0], 'max': [1e12, 9]}}\n"),
        "ENTRANCE_AREA.max[0]",
        "MAX_ABS_COORD_M",
    );
    expect_limit(
        &format!("{BASE}DRIVABLE_AREA: {{'X': {{'polygon': [[0, 0], [1, 1], [0, -1e12]]}}}}\n"),
        "DRIVABLE_AREA.X.polygon[2][1]",
        "MAX_ABS_COORD_M",
    );
    // The bound itself is accepted.
    let edge = BASE.replace("[[33, 12], [33, 2]]", &format!("[[33, 12], [{MAX_ABS_COORD_M}, 2]]"));
    assert!(parse(&edge).is_ok());
}

#[test]
fn too_many_spots_are_refused() {
    // One sub-area over the limit, refused before a spot is cut.
    let over = MAX_SPOTS / 1000 + 1;
    expect_limit(
        &BASE.replace("'shape': [1, 4]", &format!("'shape': [1000, {over}]")),
        "PARKING_AREAS.Z.areas[0].shape",
        "MAX_SPOTS",
    );
    // A side longer than the limit.
    expect_limit(
        &BASE.replace("'shape': [1, 4]", &format!("'shape': [1, {}]", MAX_SPOTS + 1)),
        "PARKING_AREAS.Z.areas[0].shape",
        "MAX_SPOTS",
    );
    // Sub-areas that pass alone but not together: the total is refused at the one that crosses it.
    let half = MAX_SPOTS / 2;
    let two = BASE.replace(
        "'areas': [{'shape': [1, 4], 'coords': null}]",
        &format!(
            "'areas': [{{'shape': [1, {half}], 'coords': null}}, {{'shape': [1, {}], 'coords': null}}]",
            half + 1
        ),
    );
    expect_limit(&two, "PARKING_AREAS.Z.areas[1].shape", "MAX_SPOTS");
    // Exactly the limit loads.
    let full = BASE.replace(
        "'areas': [{'shape': [1, 4], 'coords': null}]",
        &format!("'areas': [{{'shape': [1, {half}], 'coords': null}}, {{'shape': [1, {half}], 'coords': null}}]"),
    );
    assert_eq!(parse(&full).expect("at the limit").spots().len(), MAX_SPOTS);
}

#[test]
fn too_many_waypoints_are_refused() {
    expect_limit(
        &BASE.replace("'nums': 7", &format!("'nums': {}", MAX_WAYPOINTS_PER_SEGMENT + 1)),
        "WAYPOINTS.ROW.nums",
        "MAX_WAYPOINTS_PER_SEGMENT",
    );
    let full = BASE.replace("'nums': 7", &format!("'nums': {MAX_WAYPOINTS_PER_SEGMENT}"));
    assert!(parse(&full).is_ok());
    // Full segments up to the total, then one point more.
    let n = MAX_WAYPOINTS / MAX_WAYPOINTS_PER_SEGMENT;
    let mut segments = String::new();
    for k in 0..n {
        let y = k as f64;
        writeln!(
            segments,
            "    'S{k}': {{'bounds': [[0, {y}], [40, {y}]], 'nums': {MAX_WAYPOINTS_PER_SEGMENT}}},"
        )
        .expect("writing to a String");
    }
    let at_limit = with_waypoints(&segments);
    assert_eq!(parse(&at_limit).expect("at the limit").waypoints().len(), MAX_WAYPOINTS);
    segments.push_str("    'LAST': {'bounds': [[0, 0], [0, 0]], 'nums': 1},\n");
    expect_limit(&with_waypoints(&segments), "WAYPOINTS.LAST.nums", "MAX_WAYPOINTS");
}

#[test]
fn too_many_lane_links_are_refused() {
    let links = |n: usize| {
        let mut t = format!("{BASE}LANE_LINKS: [\n");
        for _ in 0..n {
            t.push_str("['ROW', 'COL'],\n");
        }
        t.push_str("]\n");
        t
    };
    expect_limit(&links(MAX_LANE_LINKS + 1), "LANE_LINKS", "MAX_LANE_LINKS");
    // At the limit it loads; the repeated link joins the same two points once.
    let lot = parse(&links(MAX_LANE_LINKS)).expect("at the limit");
    let once = parse(&links(1)).expect("one link");
    assert_eq!(lot.lane_graph(), once.lane_graph());
}

#[test]
fn too_many_drivable_vertices_are_refused() {
    let mut poly = String::from("[[0, 0], [1, 1]");
    for _ in 2..=MAX_DRIVABLE_VERTICES {
        poly.push_str(", [0, 1]");
    }
    poly.push(']');
    let text = format!("{BASE}DRIVABLE_AREA: {{'A': {{'min': [0, 0], 'max': [1, 1]}}, 'X': {{'polygon': {poly}}}}}\n");
    assert!(text.len() <= MAX_LOT_FILE_BYTES);
    expect_limit(&text, "DRIVABLE_AREA.X", "MAX_DRIVABLE_VERTICES");
}

#[test]
fn oversized_files_are_refused_before_parsing() {
    let mut text = BASE.to_owned();
    while text.len() <= MAX_LOT_FILE_BYTES {
        text.push_str("# padding padding padding padding padding padding padding padding padding padding\n");
    }
    expect_yaml(parse(&text), "MAX_LOT_FILE_BYTES");
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("big.yml");
    std::fs::write(&path, &text).expect("write");
    match Lot::load(&path) {
        Err(Error::Yaml { message, path: p }) => {
            assert!(message.contains("MAX_LOT_FILE_BYTES"), "{message}");
            assert_eq!(p, path);
        }
        other => panic!("expected Yaml, got {other:?}"),
    }
    // A file just under the limit still loads.
    let small = dir.path().join("ok.yml");
    std::fs::write(&small, BASE).expect("write");
    assert!(Lot::load(&small).is_ok());
}

#[test]
fn alias_expansion_in_a_known_field_is_bounded() {
    // 2 000 links, each an alias of one list of 1 000 names: 2 million values from 14 kB of text. Without the
    // budget the loader builds them all (and only then finds that a link is not a pair).
    let names = vec!["'ROW'"; 1000].join(", ");
    let aliases = vec!["*n"; 2000].join(", ");
    let text = format!("{BASE}NAMES: &n [{names}]\nLANE_LINKS: [{aliases}]\n");
    assert!(text.len() < 16_000);
    expect_yaml(parse(&text), "MAX_LOT_YAML_VALUES");
}

#[test]
fn alias_bombs_in_unknown_keys_are_refused() {
    // The classic "billion laughs": nine levels of ten aliases, 10^9 values once expanded, in a key the lot
    // ignores (which the parser would skip without expanding, and an expanding reader would never finish).
    let mut text = format!("{BASE}L0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]\n");
    for k in 1..10 {
        let prev = vec![format!("*l{}", k - 1); 10].join(", ");
        writeln!(text, "L{k}: &l{k} [{prev}]").expect("writing to a String");
    }
    assert!(
        matches!(parse(&text), Err(Error::Yaml { .. })),
        "{:?}",
        parse(&text).map(|_| ())
    );
    // Quadratic expansion under the parser's own alias-count limit: `side` aliases of `side` values are just over
    // the value budget.
    let side = (MAX_LOT_YAML_VALUES as f64).sqrt() as usize + 1;
    let names = vec!["x"; side].join(", ");
    let aliases = vec!["*n"; side].join(", ");
    let text = format!("{BASE}NAMES: &n [{names}]\nMORE: [{aliases}]\n");
    expect_yaml(parse(&text), "MAX_LOT_YAML_VALUES");
}

#[test]
fn nesting_bombs_are_refused() {
    let depth = 10_000;
    let text = format!("{BASE}DEEP: {}{}\n", "[".repeat(depth), "]".repeat(depth));
    expect_yaml(parse(&text), "recursion limit");
    // Shallow unknown keys are still ignored.
    assert!(parse(&format!("{BASE}EXTRA: [[1, 2], {{'a': [3]}}]\n")).is_ok());
}
