//! Integration tests of the parking-lot map (`dlp_data::lot`) against the numbers of the DLP lot
//! (docs: `dlp-format.md` §2) and against small hand-written lot files.

use std::path::{Path, PathBuf};

use dlp_data::lot::{DrivableSource, Links, Lot, Route, AUTO_LINK_RADIUS_M, DLP_MAP_PATH, TOOLKIT_ENTRANCE_AREA};
use dlp_data::Error;
use glam::DVec2;

const TOL: f64 = 1e-9;

fn fixture_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(DLP_MAP_PATH)
}

fn dlp_text() -> String {
    std::fs::read_to_string(fixture_path()).expect("fixtures/maps/dlp.yml is readable")
}

fn parse(text: &str) -> Result<Lot, Error> {
    Lot::from_yaml_str(text, Path::new("test.yml"))
}

fn close(a: DVec2, b: DVec2) -> bool {
    (a - b).abs().max_element() < TOL
}

fn assert_corners(lot: &Lot, id: u32, expected: [(f64, f64); 4]) {
    let spot = lot.spot(id).expect("spot exists");
    for (k, (got, want)) in spot.corners_m.iter().zip(expected).enumerate() {
        let want = DVec2::new(want.0, want.1);
        assert!(close(*got, want), "spot {id} corner {k}: got {got}, want {want}");
    }
}

/// Removes a top-level key and its flow value (up to the first line that is `}` or `]`) from a lot file.
fn strip_key(text: &str, key: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    for line in text.lines() {
        if line.starts_with(&format!("{key}:")) {
            skipping = !(line.trim_end().ends_with('}') || line.trim_end().ends_with(']'));
            continue;
        }
        if skipping {
            skipping = !(line == "}" || line == "]");
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    out
}

// ---------------------------------------------------------------------------------------------------------------
// Spots

#[test]
fn dlp_has_364_spots_numbered_in_order() {
    let lot = Lot::dlp();
    assert_eq!(lot.spots().len(), 364);
    for (k, spot) in lot.spots().iter().enumerate() {
        assert_eq!(spot.id as usize, k + 1);
        assert_eq!(lot.spot(spot.id), Some(spot));
    }
    assert!(lot.spot(0).is_none());
    assert!(lot.spot(365).is_none());
}

#[test]
fn areas_keep_file_order_and_id_ranges() {
    let lot = Lot::dlp();
    let got: Vec<(&str, u32, u32)> = lot
        .parking_areas()
        .iter()
        .map(|a| (a.name.as_str(), a.spot_ids.start, a.spot_ids.end - 1))
        .collect();
    let want = [
        ("A", 1, 42),
        ("B", 43, 92),
        ("C", 93, 134),
        ("D", 135, 184),
        ("E", 185, 226),
        ("F", 227, 276),
        ("G", 277, 318),
        ("H", 319, 343),
        ("I", 344, 364),
    ];
    assert_eq!(got, want);
    for area in lot.parking_areas() {
        for id in area.spot_ids.clone() {
            assert_eq!(lot.spot(id).map(|s| s.area.as_str()), Some(area.name.as_str()));
        }
    }
}

#[test]
fn spot_1_and_42_corners() {
    let lot = Lot::dlp();
    let w: f64 = (138.42 - 28.53) / 42.0;
    assert!((w - 2.616_428_571_428_571).abs() < TOL);
    assert_corners(
        &lot,
        1,
        [(28.53, 73.73), (28.53 + w, 73.73), (28.53 + w, 68.51), (28.53, 68.51)],
    );
    assert_corners(
        &lot,
        42,
        [
            (28.53 + 41.0 * w, 73.73),
            (138.42, 73.73),
            (138.42, 68.51),
            (28.53 + 41.0 * w, 68.51),
        ],
    );
}

/// First (top-left) and last (bottom-right) spot of an area `xmin..xmax × ymin..ymax` cut into `rows × cols`.
fn check_area(
    lot: &Lot,
    name: &str,
    (xmin, xmax): (f64, f64),
    (ymin, ymax): (f64, f64),
    (rows, cols): (usize, usize),
    first: u32,
) {
    let area = lot
        .parking_areas()
        .iter()
        .find(|a| a.name == name)
        .expect("area exists");
    assert_eq!(area.spot_ids, first..first + (rows * cols) as u32, "area {name}");
    assert_eq!((area.sub_areas[0].rows, area.sub_areas[0].cols), (rows, cols));
    let (w, h) = ((xmax - xmin) / cols as f64, (ymax - ymin) / rows as f64);
    assert_corners(
        lot,
        first,
        [(xmin, ymax), (xmin + w, ymax), (xmin + w, ymax - h), (xmin, ymax - h)],
    );
    assert_corners(
        lot,
        area.spot_ids.end - 1,
        [(xmax - w, ymin + h), (xmax, ymin + h), (xmax, ymin), (xmax - w, ymin)],
    );
}

#[test]
fn first_and_last_spot_of_every_area() {
    let lot = Lot::dlp();
    check_area(&lot, "A", (28.53, 138.42), (68.51, 73.73), (1, 42), 1);
    check_area(&lot, "B", (7.71, 76.54), (50.4, 61.4), (2, 25), 43);
    check_area(&lot, "C", (83.82, 138.42), (50.4, 61.4), (2, 21), 93);
    check_area(&lot, "D", (7.71, 76.54), (31.93, 43.24), (2, 25), 135);
    check_area(&lot, "E", (83.82, 138.42), (31.93, 43.24), (2, 21), 185);
    check_area(&lot, "F", (7.71, 76.54), (13.51, 24.68), (2, 25), 227);
    check_area(&lot, "G", (83.82, 138.42), (13.51, 24.68), (2, 21), 277);
    check_area(&lot, "H", (7.71, 76.54), (0.95, 6.48), (1, 25), 319);
    check_area(&lot, "I", (83.82, 138.42), (0.95, 6.48), (1, 21), 344);
}

#[test]
fn second_row_starts_below_first() {
    // Area B: 25 columns, so spot 43 + 25 = 68 is the first spot of the lower row.
    let lot = Lot::dlp();
    let w = (76.54 - 7.71) / 25.0;
    assert_corners(
        &lot,
        68,
        [(7.71, 55.9), (7.71 + w, 55.9), (7.71 + w, 50.4), (7.71, 50.4)],
    );
}

#[test]
fn spot_inset_center_heading_contains() {
    let lot = Lot::dlp();
    let spot = lot.spot(1).expect("spot 1");
    let [tl, tr, br, bl] = spot.inset(0.3);
    assert!((tr.x - tl.x - 2.016_428_571_428_571).abs() < TOL);
    assert!((tl.y - bl.y - 4.62).abs() < TOL);
    let [otl, otr, obr, obl] = spot.corners_m;
    assert!(close(tl, DVec2::new(otl.x + 0.3, otl.y - 0.3)));
    assert!(close(tr, DVec2::new(otr.x - 0.3, otr.y - 0.3)));
    assert!(close(br, DVec2::new(obr.x - 0.3, obr.y + 0.3)));
    assert!(close(bl, DVec2::new(obl.x + 0.3, obl.y + 0.3)));
    let w = (138.42 - 28.53) / 42.0;
    assert!(close(spot.center(), DVec2::new(28.53 + w / 2.0, (73.73 + 68.51) / 2.0)));
    assert!((spot.heading_rad() - std::f64::consts::FRAC_PI_2).abs() < TOL);
    assert!(spot.contains(spot.center()));
    assert!(spot.contains(otl));
    assert!(!spot.contains(DVec2::new(otr.x + 0.01, spot.center().y)));
    // Every spot centre lies in exactly its own spot.
    for s in lot.spots() {
        let holders: Vec<u32> = lot
            .spots()
            .iter()
            .filter(|o| o.contains(s.center()))
            .map(|o| o.id)
            .collect();
        assert_eq!(holders, vec![s.id]);
    }
}

#[test]
fn inside_parking_area_is_strict_bbox() {
    let lot = Lot::dlp();
    assert!(lot.inside_parking_area(lot.spot(1).expect("spot 1").center()));
    assert!(lot.spots().iter().all(|s| lot.inside_parking_area(s.center())));
    assert!(!lot.inside_parking_area(DVec2::new(50.0, 64.95))); // aisle 1
    assert!(!lot.inside_parking_area(DVec2::new(28.53, 70.0))); // on A's left edge
    assert!(lot.inside_parking_area(DVec2::new(28.54, 70.0)));
}

// ---------------------------------------------------------------------------------------------------------------
// Entrance and map size

#[test]
fn entrance_is_strict_and_matches_toolkit() {
    let lot = Lot::dlp();
    assert_eq!(lot.map_size_m(), DVec2::new(140.0, 80.0));
    assert_eq!(lot.entrance_area(), TOOLKIT_ENTRANCE_AREA);
    assert!(lot.inside_entrance(DVec2::new(14.38, 76.21)));
    assert!(!lot.inside_entrance(DVec2::new(5.0, 75.0)));
    assert!(!lot.inside_entrance(DVec2::new(25.0, 75.0)));
    assert!(!lot.inside_entrance(DVec2::new(15.0, 70.0)));
    assert!(!lot.inside_entrance(DVec2::new(15.0, 80.0)));
    let without = parse(&strip_key(&dlp_text(), "ENTRANCE_AREA")).expect("parses");
    assert_eq!(without.entrance_area(), TOOLKIT_ENTRANCE_AREA);
}

// ---------------------------------------------------------------------------------------------------------------
// Waypoints

#[test]
fn waypoints_expand_with_linspace() {
    let lot = Lot::dlp();
    assert_eq!(lot.segments().len(), 34);
    assert_eq!(lot.waypoints().len(), 258);
    for (k, w) in lot.waypoints().iter().enumerate() {
        assert_eq!(w.index, k);
    }
    let names: Vec<&str> = lot.segments().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(&names[..4], &["R1L", "R1R", "R2L", "R2R"]);
    assert_eq!(&names[31..], &["EXT", "EXTL", "EXTR"]);
    let check = |name: &str, n: usize, first: (f64, f64), last: (f64, f64)| {
        let pts = lot.segment_waypoints(name).expect("segment exists");
        assert_eq!(pts.len(), n, "{name}");
        assert!(pts.iter().all(|w| w.segment == name));
        assert!(close(pts[0].position_m, DVec2::new(first.0, first.1)), "{name} first");
        assert!(close(pts[n - 1].position_m, DVec2::new(last.0, last.1)), "{name} last");
    };
    check("R1L", 27, (80.45, 64.95), (9.09, 64.95));
    check("R2R", 21, (137.12, 46.82), (85.12, 46.82));
    check("C1", 13, (3.07, 60.66), (3.07, 4.5));
    check("C2", 13, (80.18, 60.72), (80.18, 4.5));
    check("R4C2TL", 2, (78.65, 12.5), (76.65, 11.0));
    check("EXT", 2, (14.38, 76.21), (14.38, 70.9));
    check("EXTL", 1, (11.88, 67.0), (11.88, 67.0));
    let r1l = lot.segment_waypoints("R1L").expect("R1L");
    assert!(close(
        r1l[1].position_m,
        DVec2::new(80.45 - (80.45 - 9.09) / 26.0, 64.95)
    ));
    let c2 = lot.segment("C2").expect("C2");
    assert_eq!(
        (c2.nums, c2.start_m, c2.end_m),
        (13, DVec2::new(80.18, 60.72), DVec2::new(80.18, 4.5))
    );
    assert_eq!(c2.indices.len(), 13);
    assert!(lot.segment("nope").is_none());
    assert!(lot.segment_waypoints("nope").is_none());
}

// ---------------------------------------------------------------------------------------------------------------
// Parsing: the built-in file, the official format, errors

#[test]
fn builtin_equals_loaded_fixture() {
    let loaded = Lot::load(fixture_path()).expect("fixture loads");
    assert_eq!(Lot::dlp(), loaded);
}

/// A small lot in the official `parking_map.yml` style: flow mappings, quoted keys, comments inside them, trailing
/// commas, `coords: null`, integer coordinates, an unknown key, and area keys that are not in alphabetical order.
const OFFICIAL_STYLE: &str = r#"
MAP_SIZE: {'x': 40, 'y': 20}

PARKING_AREAS: {
    'Z': { # listed first, so its spots come first
        'bounds': [
            [0, 20],
            [10, 20],
            [10, 15],
            [0, 15]],
        'areas': [
            {
                'shape': [1, 4],
                'coords': null
            },
        ]},
    'A': { # two rows, explicit coords
        'bounds': [ [20, 20], [40, 20], [40, 10], [20, 10], ],
        'areas': [
            {
                'shape': [2, 2],
                'coords': [[20, 20], [30, 20], [30, 10], [20, 10]],
            }
        ]},
}

WAYPOINTS: {
    'ROW': { # the aisle
        'bounds': [
            [0, 12],
            [30, 12]
        ],
        'nums': 7
    },
    'COL': {
        'bounds': [[33, 12], [33, 2]],
        'nums': 3,
    },
    'DOT': {'bounds': [[36, 2], [36, 2]], 'nums': 1}, # a single point
}

SOMETHING_ELSE: {'ignored': true}
"#;

#[test]
fn official_style_file_parses() {
    let lot = parse(OFFICIAL_STYLE).expect("official style parses");
    assert_eq!(lot.map_size_m(), DVec2::new(40.0, 20.0));
    let names: Vec<&str> = lot.parking_areas().iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["Z", "A"]);
    assert_eq!(lot.spots().len(), 8);
    assert_eq!(lot.spot(1).map(|s| s.area.as_str()), Some("Z"));
    assert_eq!(lot.spot(5).map(|s| s.area.as_str()), Some("A"));
    assert_corners(&lot, 8, [(25.0, 15.0), (30.0, 15.0), (30.0, 10.0), (25.0, 10.0)]);
    // A's bounds (not its sub-area coords) define its bbox.
    assert!(lot.inside_parking_area(DVec2::new(35.0, 15.0)));
    assert_eq!(lot.waypoints().len(), 11);
    assert!(close(lot.waypoints()[1].position_m, DVec2::new(5.0, 12.0)));
    assert_eq!(lot.entrance_area(), TOOLKIT_ENTRANCE_AREA);
    // No LANE_LINKS: automatic links join ROW's end to COL (3 m) and COL's end to DOT (3 m).
    let g = lot.lane_graph();
    assert_eq!(g.links(), Links::Auto);
    assert!(g.is_connected());
    assert_eq!(g.edge_count(), 6 + 2 + 2);
    // No DRIVABLE_AREA: the corridor fallback covers every waypoint.
    assert_eq!(lot.drivable_area().source(), DrivableSource::LaneGraphCorridor);
    assert!(lot.waypoints().iter().all(|w| lot.is_drivable(w.position_m)));
    assert!(!lot.is_drivable(DVec2::new(5.0, 18.0)));
}

#[test]
fn dlp_without_extra_keys_is_the_official_lot() {
    // Stripping our three extra keys leaves the official file's content: the automatic links must connect it.
    let mut text = dlp_text();
    for key in ["ENTRANCE_AREA", "DRIVABLE_AREA", "LANE_LINKS"] {
        text = strip_key(&text, key);
    }
    let lot = parse(&text).expect("parses");
    let dlp = Lot::dlp();
    assert_eq!(lot.spots(), dlp.spots());
    assert_eq!(lot.waypoints(), dlp.waypoints());
    assert_eq!(lot.lane_graph().links(), Links::Auto);
    assert!(
        lot.lane_graph().is_connected(),
        "auto links with radius {AUTO_LINK_RADIUS_M} m"
    );
    assert_eq!(lot.drivable_area().source(), DrivableSource::LaneGraphCorridor);
    let agreement = grid_agreement(&lot);
    assert!(agreement >= 0.9, "fallback agreement {agreement}");
}

fn expect_invalid(text: &str, field: &str) {
    match parse(text) {
        Err(Error::InvalidMap { field: f, path, .. }) => {
            assert_eq!(f, field);
            assert_eq!(path, Path::new("test.yml"));
        }
        other => panic!("expected InvalidMap at {field}, got {other:?}"),
    }
}

#[test]
fn bad_files_give_typed_errors() {
    // Not YAML.
    match parse("PARKING_AREAS: {'A': [") {
        Err(e @ Error::Yaml { .. }) => assert!(e.to_string().starts_with("test.yml: "), "{e}"),
        other => panic!("expected Yaml, got {other:?}"),
    }
    // Missing key.
    match parse(&strip_key(OFFICIAL_STYLE, "WAYPOINTS")) {
        Err(Error::Yaml { message, path }) => {
            assert!(message.contains("WAYPOINTS"), "{message}");
            assert_eq!(path, Path::new("test.yml"));
        }
        other => panic!("expected Yaml, got {other:?}"),
    }
    // Wrong type deep inside: the parser names the field path.
    match parse(&OFFICIAL_STYLE.replace("'nums': 7", "'nums': 'seven'")) {
        Err(Error::Yaml { message, .. }) => {
            assert!(message.contains("WAYPOINTS.ROW.nums"), "{message}")
        }
        other => panic!("expected Yaml, got {other:?}"),
    }
    expect_invalid(
        &OFFICIAL_STYLE.replace("'shape': [1, 4]", "'shape': [0, 4]"),
        "PARKING_AREAS.Z.areas[0].shape",
    );
    expect_invalid(
        &OFFICIAL_STYLE.replace("'shape': [2, 2]", "'shape': [2, -1]"),
        "PARKING_AREAS.A.areas[0].shape",
    );
    expect_invalid(
        &OFFICIAL_STYLE.replace("'shape': [2, 2]", "'shape': [2]"),
        "PARKING_AREAS.A.areas[0].shape",
    );
    expect_invalid(
        &OFFICIAL_STYLE.replace("[10, 20],", "[.nan, 20],"),
        "PARKING_AREAS.Z.bounds[1][0]",
    );
    expect_invalid(
        &OFFICIAL_STYLE.replace("[33, 2]]", "[33, .inf]]"),
        "WAYPOINTS.COL.bounds[1][1]",
    );
    expect_invalid(&OFFICIAL_STYLE.replace("'nums': 3", "'nums': 0"), "WAYPOINTS.COL.nums");
    expect_invalid(
        &OFFICIAL_STYLE.replace("[40, 10], [20, 10], ]", "[40, 10], ]"),
        "PARKING_AREAS.A.bounds",
    );
    expect_invalid(&OFFICIAL_STYLE.replace("'COL'", "'ROW'"), "WAYPOINTS.ROW");
    expect_invalid(
        &format!("{OFFICIAL_STYLE}\nLANE_LINKS: [['ROW', 'NOPE']]\n"),
        "LANE_LINKS[0]",
    );
    expect_invalid(&format!("{OFFICIAL_STYLE}\nLANE_LINKS: [['ROW']]\n"), "LANE_LINKS[0]");
    expect_invalid(
        &format!("{OFFICIAL_STYLE}\nENTRANCE_AREA: {{'min': [5, 5], 'max': [1, 9]}}\n"),
        "ENTRANCE_AREA",
    );
    expect_invalid(
        &format!("{OFFICIAL_STYLE}\nDRIVABLE_AREA: {{'X': {{'polygon': [[0, 0], [1, 1]]}}}}\n"),
        "DRIVABLE_AREA.X.polygon",
    );
    expect_invalid(
        &format!("{OFFICIAL_STYLE}\nDRIVABLE_AREA: {{'X': {{'min': [0, 0]}}}}\n"),
        "DRIVABLE_AREA.X",
    );
    // Unreadable file.
    let missing = Path::new("/nonexistent/dir/lot.yml");
    match Lot::load(missing) {
        Err(e @ Error::Io { .. }) => {
            assert!(e.to_string().contains("/nonexistent/dir/lot.yml"), "{e}")
        }
        other => panic!("expected Io, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Drivable area

/// The measured 1 m grid: 80 rows of 140 `0`/`1`, top row first (y in [79, 80)).
fn measured_grid() -> Vec<Vec<bool>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/drivable_grid_1m.txt");
    let text = std::fs::read_to_string(path).expect("grid file");
    let rows: Vec<Vec<bool>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.chars().map(|c| c == '1').collect())
        .collect();
    assert_eq!(rows.len(), 80);
    assert!(rows.iter().all(|r| r.len() == 140));
    rows
}

fn grid_agreement(lot: &Lot) -> f64 {
    let grid = measured_grid();
    let mut agree = 0usize;
    for (k, row) in grid.iter().enumerate() {
        for (i, &want) in row.iter().enumerate() {
            let p = DVec2::new(i as f64 + 0.5, (79 - k) as f64 + 0.5);
            agree += usize::from(lot.is_drivable(p) == want);
        }
    }
    agree as f64 / (80.0 * 140.0)
}

#[test]
fn drivable_area_matches_base_map() {
    let lot = Lot::dlp();
    let area = lot.drivable_area();
    assert_eq!(area.source(), DrivableSource::MapFile);
    assert_eq!(area.shapes().len(), 11);
    let agreement = grid_agreement(&lot);
    assert!(agreement >= 0.97, "agreement {agreement}");
    assert!(lot.waypoints().iter().all(|w| lot.is_drivable(w.position_m)));
    assert!(lot.spots().iter().all(|s| !lot.is_drivable(s.center())));
    for s in area.shapes() {
        assert!(s.shape.outline_m().len() >= 4, "{}", s.name);
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Lane graph and routing

fn assert_valid_route(lot: &Lot, route: &Route) {
    let g = lot.lane_graph();
    assert_eq!(route.nodes.len(), route.points_m.len());
    let mut sum = 0.0;
    for w in route.nodes.windows(2) {
        sum += g
            .edge_length(w[0], w[1])
            .expect("consecutive route nodes share an edge");
    }
    assert!((route.length_m - sum).abs() < TOL, "{} vs {sum}", route.length_m);
    for (n, p) in route.nodes.iter().zip(&route.points_m) {
        assert_eq!(g.position_m(*n), Some(*p));
    }
}

#[test]
fn graph_is_connected_and_symmetric() {
    let lot = Lot::dlp();
    let g = lot.lane_graph();
    assert_eq!(g.node_count(), 258);
    assert_eq!(g.links(), Links::FromFile);
    assert!(g.is_connected());
    // 224 edges along the 34 segments plus one per listed link.
    assert_eq!(g.edge_count(), 224 + 53);
    for a in 0..g.node_count() {
        for e in g.neighbors(a) {
            assert_eq!(g.edge_length(e.to, a), Some(e.length_m));
            let d = g.position_m(a).zip(g.position_m(e.to)).map(|(p, q)| p.distance(q));
            assert_eq!(d, Some(e.length_m));
        }
    }
    assert!(g.neighbors(10_000).is_empty());
    let c2 = lot.segment("C2").expect("C2").indices.clone();
    let r1l = lot.segment("R1L").expect("R1L").indices.clone();
    // R1L runs on across the top of C2 into R1R.
    let r1r_end = lot.segment("R1R").expect("R1R").indices.end - 1;
    assert!(g.edge_length(r1l.start, r1r_end).is_some());
    // Aisle 2 crosses C2 at C2's fourth point.
    let r2l = lot.segment("R2L").expect("R2L").indices.start;
    assert!(g.edge_length(r2l, c2.start + 3).is_some());
}

#[test]
fn nearest_node_snaps() {
    let lot = Lot::dlp();
    let g = lot.lane_graph();
    let ext = lot.segment("EXT").expect("EXT").indices.start;
    assert_eq!(g.nearest_node(DVec2::new(14.4, 76.5)), Some(ext));
    assert_eq!(g.nearest_node(DVec2::new(f64::NAN, 1.0)), None);
}

#[test]
fn route_entrance_to_spot_100() {
    let lot = Lot::dlp();
    let g = lot.lane_graph();
    let from = DVec2::new(15.0, 78.0);
    let to = lot.spot(100).expect("spot 100").center();
    let route = g.route(from, to).expect("connected");
    assert_valid_route(&lot, &route);
    assert_eq!(route.nodes.first().copied(), g.nearest_node(from));
    assert_eq!(route.nodes.last().copied(), g.nearest_node(to));
    assert!((route.snap_start_m - from.distance(route.points_m[0])).abs() < TOL);
    assert!((route.snap_end_m - to.distance(*route.points_m.last().expect("non-empty"))).abs() < TOL);
    let straight = route.points_m[0].distance(*route.points_m.last().expect("non-empty"));
    assert!(route.length_m >= straight);
    // It leaves through EXT and reaches spot 100 (area C, upper row) along aisle 1.
    let segs: Vec<&str> = route
        .nodes
        .iter()
        .map(|&n| lot.waypoints()[n].segment.as_str())
        .collect();
    assert_eq!(segs.first(), Some(&"EXT"));
    assert!(segs.contains(&"R1L") && segs.last() == Some(&"R1R"), "{segs:?}");
    assert_eq!(g.route(from, to), Some(route), "deterministic");
}

#[test]
fn route_along_one_segment_and_to_itself() {
    let lot = Lot::dlp();
    let g = lot.lane_graph();
    let seg = lot.segment("R3R").expect("R3R");
    let route = g.route(seg.start_m, seg.end_m).expect("route");
    assert_eq!(route.nodes, seg.indices.clone().collect::<Vec<_>>());
    assert!((route.length_m - 52.0).abs() < 1e-9);
    assert_eq!((route.snap_start_m, route.snap_end_m), (0.0, 0.0));
    let same = g.route_nodes(5, 5).expect("route");
    assert_eq!((same.nodes, same.length_m), (vec![5], 0.0));
    assert!(g.route_nodes(0, 9999).is_none());
}

/// Plain Dijkstra over `neighbors`, as the reference for A*.
fn dijkstra(lot: &Lot, start: usize) -> Vec<f64> {
    let g = lot.lane_graph();
    let n = g.node_count();
    let mut dist = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    dist[start] = 0.0;
    for _ in 0..n {
        let Some(u) = (0..n)
            .filter(|&i| !done[i])
            .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        else {
            break;
        };
        done[u] = true;
        for e in g.neighbors(u) {
            dist[e.to] = dist[e.to].min(dist[u] + e.length_m);
        }
    }
    dist
}

#[test]
fn astar_matches_dijkstra_on_random_pairs() {
    let lot = Lot::dlp();
    let g = lot.lane_graph();
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let nodes: Vec<usize> = (0..30)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 33) as usize % g.node_count()
        })
        .collect();
    for &a in &nodes {
        let dist = dijkstra(&lot, a);
        for &b in &nodes {
            let route = g.route_nodes(a, b).expect("connected");
            assert_valid_route(&lot, &route);
            assert!(
                (route.length_m - dist[b]).abs() < 1e-9,
                "{a}->{b}: {} vs {}",
                route.length_m,
                dist[b]
            );
            assert_eq!(route.nodes.first(), Some(&a));
            assert_eq!(route.nodes.last(), Some(&b));
        }
    }
}

/// A ring of four segments with a chord, small enough to enumerate every simple path.
const RING: &str = r#"
MAP_SIZE: {'x': 20, 'y': 20}
PARKING_AREAS: {'P': {'bounds': [[8, 12], [12, 12], [12, 8], [8, 8]], 'areas': [{'shape': [1, 1], 'coords': null}]}}
WAYPOINTS: {
    'S': {'bounds': [[2, 2], [18, 2]], 'nums': 3},
    'E': {'bounds': [[18, 4], [18, 18]], 'nums': 3},
    'N': {'bounds': [[16, 18], [2, 18]], 'nums': 2},
    'W': {'bounds': [[2, 16], [2, 4]], 'nums': 4},
    'X': {'bounds': [[4, 4], [16, 16]], 'nums': 2}, # diagonal chord
}
LANE_LINKS: [['S', 'E'], ['E', 'N'], ['N', 'W'], ['W', 'S'], ['X', 'S'], ['X', 'N'], ['X', 'W'], ['X', 'E']]
"#;

fn all_simple_path_lengths(lot: &Lot, from: usize, to: usize) -> Vec<f64> {
    fn walk(lot: &Lot, u: usize, to: usize, seen: &mut Vec<bool>, len: f64, out: &mut Vec<f64>) {
        if u == to {
            out.push(len);
            return;
        }
        for e in lot.lane_graph().neighbors(u) {
            if !seen[e.to] {
                seen[e.to] = true;
                walk(lot, e.to, to, seen, len + e.length_m, out);
                seen[e.to] = false;
            }
        }
    }
    let mut seen = vec![false; lot.lane_graph().node_count()];
    seen[from] = true;
    let mut out = Vec::new();
    walk(lot, from, to, &mut seen, 0.0, &mut out);
    out
}

#[test]
fn astar_is_shortest_on_enumerable_graph() {
    let lot = parse(RING).expect("ring parses");
    let g = lot.lane_graph();
    assert_eq!(g.node_count(), 14);
    assert!(g.is_connected());
    for a in 0..g.node_count() {
        for b in 0..g.node_count() {
            let route = g.route_nodes(a, b).expect("connected");
            assert_valid_route(&lot, &route);
            let paths = all_simple_path_lengths(&lot, a, b);
            let best = paths.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(paths.iter().all(|&l| route.length_m <= l + 1e-9));
            assert!((route.length_m - best).abs() < 1e-9, "{a}->{b}");
        }
    }
}
