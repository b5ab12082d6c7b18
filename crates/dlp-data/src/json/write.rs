//! Writing a scene as the five DLP files, in the layout of the official `generate_tokens.py`: keyed objects in
//! file order, record fields in the official order, `""` for no link, Python `json.dump` separators (`", "`, `": "`).

use std::io::{self, Write};

use serde::ser::{SerializeMap, Serializer};
use serde::Serialize;

use crate::token::Token;
use crate::types::{Agent, Frame, Instance, Obstacle, SceneRecord};

/// A link field: `""` for none, else 40 hex digits.
struct Link(Option<Token>);

impl Serialize for Link {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            None => s.serialize_str(""),
            Some(t) => t.serialize(s),
        }
    }
}

#[derive(Serialize)]
struct OutScene<'a> {
    scene_token: Token,
    filename: &'a str,
    timestamp: &'a str,
    first_frame: Token,
    last_frame: Token,
    agents: Vec<Token>,
    obstacles: Vec<Token>,
}

#[derive(Serialize)]
struct OutFrame<'a> {
    frame_token: Token,
    scene_token: Token,
    timestamp: f64,
    prev: Link,
    next: Link,
    instances: TokenList<'a>,
}

#[derive(Serialize)]
struct OutAgent<'a> {
    agent_token: Token,
    scene_token: Token,
    #[serde(rename = "type")]
    agent_type: &'a str,
    size: [f64; 2],
    first_instance: Token,
    last_instance: Token,
}

#[derive(Serialize)]
struct OutInstance<'a> {
    instance_token: Token,
    agent_token: Token,
    frame_token: Token,
    coords: [f64; 2],
    heading: f64,
    speed: f64,
    acceleration: [f64; 2],
    mode: &'a str,
    prev: Link,
    next: Link,
}

#[derive(Serialize)]
struct OutObstacle<'a> {
    obstacle_token: Token,
    scene_token: Token,
    #[serde(rename = "type")]
    obstacle_type: &'a str,
    size: [f64; 2],
    coords: [f64; 2],
    heading: f64,
}

struct TokenList<'a>(&'a [crate::token::InstanceToken]);

impl Serialize for TokenList<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter().map(|t| t.0))
    }
}

/// Python `json.dump`'s default separators.
struct PythonFormatter;

impl serde_json::ser::Formatter for PythonFormatter {
    fn begin_array_value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        if first {
            Ok(())
        } else {
            w.write_all(b", ")
        }
    }
    fn begin_object_key<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        if first {
            Ok(())
        } else {
            w.write_all(b", ")
        }
    }
    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        w.write_all(b": ")
    }
    fn write_f64<W: ?Sized + Write>(&mut self, w: &mut W, value: f64) -> io::Result<()> {
        w.write_all(python_float_repr(value).as_bytes())
    }
}

/// Python's `repr(float)`: the shortest digits that round-trip, in positional notation when the decimal exponent
/// is in [−4, 16), else as `d.ddde±XX` (at least two exponent digits); integral values keep a trailing `.0`.
pub(crate) fn python_float_repr(v: f64) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "NaN".into()
        } else if v > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        };
    }
    let sci = format!("{v:e}");
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let (sign, mantissa) = mantissa.strip_prefix('-').map_or(("", mantissa), |m| ("-", m));
    let digits: String = mantissa.chars().filter(char::is_ascii_digit).collect();
    if (-4..16).contains(&exp) {
        let n = digits.len() as i32;
        let body = if exp < 0 {
            format!("0.{}{digits}", "0".repeat((-exp - 1) as usize))
        } else if exp + 1 >= n {
            format!("{digits}{}.0", "0".repeat((exp + 1 - n) as usize))
        } else {
            let (int, frac) = digits.split_at((exp + 1) as usize);
            format!("{int}.{frac}")
        };
        format!("{sign}{body}")
    } else {
        let (first, rest) = digits.split_at(1);
        let frac = if rest.is_empty() {
            String::new()
        } else {
            format!(".{rest}")
        };
        let esign = if exp < 0 { '-' } else { '+' };
        format!("{sign}{first}{frac}e{esign}{:02}", exp.abs())
    }
}

fn to_writer<W: Write, T: Serialize + ?Sized>(w: W, value: &T) -> io::Result<()> {
    let mut ser = serde_json::Serializer::with_formatter(w, PythonFormatter);
    value.serialize(&mut ser).map_err(io::Error::other)
}

/// Serializes `items` as one object keyed by each record's token.
fn write_keyed<'a, W: Write, I, O: Serialize>(
    w: W,
    items: &'a [I],
    key: impl Fn(&I) -> Token,
    out: impl Fn(&'a I) -> O,
) -> io::Result<()> {
    struct Keyed<'a, I, K, F> {
        items: &'a [I],
        key: K,
        out: F,
    }
    impl<'a, I, O: Serialize, K: Fn(&I) -> Token, F: Fn(&'a I) -> O> Serialize for Keyed<'a, I, K, F> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut map = s.serialize_map(Some(self.items.len()))?;
            for item in self.items {
                map.serialize_entry(&(self.key)(item), &(self.out)(item))?;
            }
            map.end()
        }
    }
    to_writer(w, &Keyed { items, key, out })
}

pub(crate) fn write_scene_record<W: Write>(w: W, s: &SceneRecord) -> io::Result<()> {
    to_writer(
        w,
        &OutScene {
            scene_token: s.token.0,
            filename: &s.filename,
            timestamp: &s.timestamp,
            first_frame: s.first_frame.0,
            last_frame: s.last_frame.0,
            agents: s.agents.iter().map(|t| t.0).collect(),
            obstacles: s.obstacles.iter().map(|t| t.0).collect(),
        },
    )
}

pub(crate) fn write_frames<W: Write>(w: W, frames: &[Frame]) -> io::Result<()> {
    write_keyed(
        w,
        frames,
        |f| f.token.0,
        |f| OutFrame {
            frame_token: f.token.0,
            scene_token: f.scene.0,
            timestamp: f.timestamp_s,
            prev: Link(f.prev.map(|t| t.0)),
            next: Link(f.next.map(|t| t.0)),
            instances: TokenList(&f.instances),
        },
    )
}

pub(crate) fn write_agents<W: Write>(w: W, agents: &[Agent]) -> io::Result<()> {
    write_keyed(
        w,
        agents,
        |a| a.token.0,
        |a| OutAgent {
            agent_token: a.token.0,
            scene_token: a.scene.0,
            agent_type: a.agent_type.as_str(),
            size: [a.size.length_m, a.size.width_m],
            first_instance: a.first_instance.0,
            last_instance: a.last_instance.0,
        },
    )
}

pub(crate) fn write_instances<W: Write>(w: W, instances: &[Instance]) -> io::Result<()> {
    write_keyed(
        w,
        instances,
        |i| i.token.0,
        |i| OutInstance {
            instance_token: i.token.0,
            agent_token: i.agent.0,
            frame_token: i.frame.0,
            coords: i.coords_m.to_array(),
            heading: i.heading_rad,
            speed: i.speed_mps,
            acceleration: [i.acceleration.lateral_mps2, i.acceleration.tangential_mps2],
            mode: &i.mode,
            prev: Link(i.prev.map(|t| t.0)),
            next: Link(i.next.map(|t| t.0)),
        },
    )
}

pub(crate) fn write_obstacles<W: Write>(w: W, obstacles: &[Obstacle]) -> io::Result<()> {
    write_keyed(
        w,
        obstacles,
        |o| o.token.0,
        |o| OutObstacle {
            obstacle_token: o.token.0,
            scene_token: o.scene.0,
            obstacle_type: o.obstacle_type.as_str(),
            size: [o.size.length_m, o.size.width_m],
            coords: o.coords_m.to_array(),
            heading: o.heading_rad,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::python_float_repr;

    #[test]
    fn matches_python_repr() {
        for (v, s) in [
            (0.0, "0.0"),
            (-0.0, "-0.0"),
            (4.0, "4.0"),
            (0.04, "0.04"),
            (88.55000000004657, "88.55000000004657"),
            (-9.265358979293481e-05, "-9.265358979293481e-05"),
            (0.0001, "0.0001"),
            (1e-05, "1e-05"),
            (123.0, "123.0"),
            (1e16, "1e+16"),
            (1234567890123456.0, "1234567890123456.0"),
            (1.2345678901234568e+17, "1.2345678901234568e+17"),
            (-std::f64::consts::PI, "-3.141592653589793"),
            (5e-324, "5e-324"),
            (1.7976931348623157e308, "1.7976931348623157e+308"),
        ] {
            assert_eq!(python_float_repr(v), s, "{v:e}");
        }
    }
}
