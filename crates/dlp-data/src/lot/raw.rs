//! The serde schema of a lot file, mirroring `parking_map.yml` field for field (plus our optional keys). Nothing here
//! is validated; [`super::Lot::from_yaml_str`] checks these structs and builds the public types from them.

use std::fmt;
use std::marker::PhantomData;

use serde::de::{Deserializer, MapAccess, Visitor};
use serde::Deserialize;

/// The whole file. Unknown top-level keys are ignored.
#[derive(Debug, Deserialize)]
pub(crate) struct RawLot {
    #[serde(rename = "MAP_SIZE")]
    pub map_size: RawMapSize,
    #[serde(rename = "PARKING_AREAS")]
    pub parking_areas: OrderedMap<RawArea>,
    #[serde(rename = "WAYPOINTS")]
    pub waypoints: OrderedMap<RawSegment>,
    #[serde(rename = "ENTRANCE_AREA", default)]
    pub entrance_area: Option<RawBox>,
    #[serde(rename = "DRIVABLE_AREA", default)]
    pub drivable_area: Option<OrderedMap<RawShape>>,
    #[serde(rename = "LANE_LINKS", default)]
    pub lane_links: Option<Vec<Vec<String>>>,
}

/// `MAP_SIZE: {'x': 140, 'y': 80}`.
#[derive(Debug, Deserialize)]
pub(crate) struct RawMapSize {
    pub x: f64,
    pub y: f64,
}

/// One entry of `PARKING_AREAS`.
#[derive(Debug, Deserialize)]
pub(crate) struct RawArea {
    pub bounds: Vec<[f64; 2]>,
    pub areas: Vec<RawSubArea>,
}

/// One entry of an area's `areas` list.
#[derive(Debug, Deserialize)]
pub(crate) struct RawSubArea {
    pub shape: Vec<i64>,
    #[serde(default)]
    pub coords: Option<Vec<[f64; 2]>>,
}

/// One entry of `WAYPOINTS`.
#[derive(Debug, Deserialize)]
pub(crate) struct RawSegment {
    pub bounds: Vec<[f64; 2]>,
    pub nums: i64,
}

/// `{'min': [x, y], 'max': [x, y]}`.
#[derive(Debug, Deserialize)]
pub(crate) struct RawBox {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

/// One entry of `DRIVABLE_AREA`: a rectangle (`min` and `max`) or a polygon (`polygon`).
#[derive(Debug, Deserialize)]
pub(crate) struct RawShape {
    #[serde(default)]
    pub min: Option<[f64; 2]>,
    #[serde(default)]
    pub max: Option<[f64; 2]>,
    #[serde(default)]
    pub polygon: Option<Vec<[f64; 2]>>,
}

/// A YAML mapping with string keys, kept in file order (duplicates are kept too, and rejected during validation).
#[derive(Debug)]
pub(crate) struct OrderedMap<V>(pub Vec<(String, V)>);

impl<'de, V: Deserialize<'de>> Deserialize<'de> for OrderedMap<V> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct OrderedVisitor<V>(PhantomData<V>);

        impl<'de, V: Deserialize<'de>> Visitor<'de> for OrderedVisitor<V> {
            type Value = OrderedMap<V>;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a mapping with string keys")
            }

            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                // The hint is the parser's: trust it only for a small head start.
                let mut entries = Vec::with_capacity(map.size_hint().unwrap_or(0).min(1024));
                while let Some((key, value)) = map.next_entry::<String, V>()? {
                    entries.push((key, value));
                }
                Ok(OrderedMap(entries))
            }
        }

        deserializer.deserialize_map(OrderedVisitor(PhantomData))
    }
}
