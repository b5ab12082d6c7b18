//! The one configuration of the rasterizer, with named presets.

use serde::{Deserialize, Serialize};

use crate::color::Palette;
use crate::error::{Error, Result};

/// How a spot is judged free.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpotTest {
    /// The toolkit's test: no pixel of obstacles or current agent boxes (drawn as on the global canvas) in a
    /// square window of `2·spot_window_half_px` pixels at the spot's integer centre.
    OccupancyWindow,
    /// Geometric: the inset spot rectangle does not overlap (positive area) any obstacle or current agent box.
    Geometric,
}

/// How crops are rendered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RenderMode {
    /// The toolkit's pipeline: the whole global frame, the ego redrawn, a truncated-centre outer crop with black
    /// padding, Pillow's NEAREST rotation (16.16 fixed point) and the inner crop.
    Compat,
    /// Every shape transformed straight into the crop's ego frame (exact, untruncated centre) and scan-filled there.
    Fast,
}

/// Everything that changes a picture. Each field is used (a test shows that changing any of them changes the
/// output); nothing is retyped elsewhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RasterConfig {
    /// Side of a square crop, pixels; even (the ego sits at pixel `size_px / 2`). The sensing limit is
    /// `L = size_px · resolution_m_per_px / 2`.
    pub size_px: u32,
    /// Metres per pixel, for the global frame and crops alike.
    pub resolution_m_per_px: f64,
    /// How far each spot edge is moved inwards before drawing, metres (`SemanticVisualizer(spot_margin=0.3)`).
    pub spot_margin_m: f64,
    /// Half the side of the occupancy window of [`SpotTest::OccupancyWindow`], pixels (the toolkit's fixed 8).
    pub spot_window_half_px: u32,
    /// Number of past poses drawn as a fading tail (`steps`); 0 draws only the current box.
    pub tail_steps: usize,
    /// Frames between tail poses (`stride`, 1 frame = 0.04 s); at least 1.
    pub tail_stride: usize,
    /// The free-spot test.
    pub spot_test: SpotTest,
    /// The crop renderer.
    pub mode: RenderMode,
    /// Agent types (file strings) that are neither drawn nor occupy spots; the toolkit skips
    /// `Pedestrian`, `Bicycle` and `Undefined`. Obstacles are never filtered.
    pub skip_agent_types: Vec<String>,
    /// Layer colours.
    pub palette: Palette,
}

/// Largest accepted crop side or global canvas side, pixels.
pub const MAX_SIDE_PX: u32 = 16_384;

impl RasterConfig {
    fn base(size_px: u32, resolution_m_per_px: f64, tail_steps: usize, tail_stride: usize) -> RasterConfig {
        RasterConfig {
            size_px,
            resolution_m_per_px,
            spot_margin_m: 0.3,
            spot_window_half_px: 8,
            tail_steps,
            tail_stride,
            spot_test: SpotTest::OccupancyWindow,
            mode: RenderMode::Fast,
            skip_agent_types: vec!["Pedestrian".into(), "Bicycle".into(), "Undefined".into()],
            palette: Palette::default(),
        }
    }

    /// The intent model's input: 400×400 at 0.1 m/px (L = 20 m, as the paper's 6629-wide linear layer implies),
    /// 10-step tails with stride 10 (0.4 s).
    pub fn intent() -> RasterConfig {
        RasterConfig::base(400, 0.1, 10, 10)
    }

    /// The paper's data: 200×200 at 0.1 m/px (L = 10 m), 10-step tails with stride 10.
    pub fn paper() -> RasterConfig {
        RasterConfig::base(200, 0.1, 10, 10)
    }

    /// The trajectory model's history images: 100×100 at 0.4 m/px (L = 20 m), 10-step tails with stride 10.
    pub fn trajectory() -> RasterConfig {
        RasterConfig::base(100, 0.4, 10, 10)
    }

    /// The toolkit's `SemanticVisualizer` defaults in compatible mode: 400×400 at 0.1 m/px, steps 5, stride 5.
    pub fn toolkit() -> RasterConfig {
        RasterConfig {
            mode: RenderMode::Compat,
            ..RasterConfig::base(400, 0.1, 5, 5)
        }
    }

    /// A preset by name: `intent`, `paper`, `trajectory` or `toolkit`.
    pub fn preset(name: &str) -> Option<RasterConfig> {
        match name {
            "intent" => Some(RasterConfig::intent()),
            "paper" => Some(RasterConfig::paper()),
            "trajectory" => Some(RasterConfig::trajectory()),
            "toolkit" => Some(RasterConfig::toolkit()),
            _ => None,
        }
    }

    /// The names [`RasterConfig::preset`] knows.
    pub const PRESETS: &'static [&'static str] = &["intent", "paper", "trajectory", "toolkit"];

    /// The sensing limit `L = size_px · resolution / 2`, metres.
    pub fn sensing_limit_m(&self) -> f64 {
        f64::from(self.size_px) * self.resolution_m_per_px / 2.0
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.size_px < 2 || self.size_px % 2 != 0 || self.size_px > MAX_SIDE_PX {
            return bad(
                "size_px",
                format!("{} is not an even number in 2..={MAX_SIDE_PX}", self.size_px),
            );
        }
        let r = self.resolution_m_per_px;
        if !(r.is_finite() && r > 0.0) {
            return bad("resolution_m_per_px", format!("{r} is not a positive number"));
        }
        if !(self.spot_margin_m.is_finite() && self.spot_margin_m >= 0.0 && self.spot_margin_m < 10.0) {
            return bad("spot_margin_m", format!("{} is not in [0, 10) m", self.spot_margin_m));
        }
        if self.spot_window_half_px > 1024 {
            return bad(
                "spot_window_half_px",
                format!("{} is above 1024", self.spot_window_half_px),
            );
        }
        if self.tail_stride == 0 {
            return bad("tail_stride", "must be at least 1".into());
        }
        if self.tail_steps > 1000 || self.tail_steps.saturating_mul(self.tail_stride) > 1_000_000 {
            return bad(
                "tail_steps",
                format!("{} steps of {} frames is too long", self.tail_steps, self.tail_stride),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_round_trip() {
        for name in RasterConfig::PRESETS {
            let c = RasterConfig::preset(name).expect("known preset");
            c.validate().expect("valid preset");
            let json = serde_json::to_string(&c).expect("serialize");
            let back: RasterConfig = serde_json::from_str(&json).expect("deserialize");
            assert_eq!(back, c);
        }
        assert_eq!(RasterConfig::intent().sensing_limit_m(), 20.0);
        assert!((RasterConfig::paper().sensing_limit_m() - 10.0).abs() < 1e-12);
        assert!((RasterConfig::trajectory().sensing_limit_m() - 20.0).abs() < 1e-12);
        assert!(RasterConfig::preset("nope").is_none());
    }

    #[test]
    fn invalid_fields_are_named() {
        let check = |c: RasterConfig, field: &str| match c.validate() {
            Err(Error::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected an error on {field}, got {other:?}"),
        };
        check(
            RasterConfig {
                size_px: 401,
                ..RasterConfig::intent()
            },
            "size_px",
        );
        check(
            RasterConfig {
                resolution_m_per_px: f64::NAN,
                ..RasterConfig::intent()
            },
            "resolution_m_per_px",
        );
        check(
            RasterConfig {
                resolution_m_per_px: 0.0,
                ..RasterConfig::intent()
            },
            "resolution_m_per_px",
        );
        check(
            RasterConfig {
                spot_margin_m: -1.0,
                ..RasterConfig::intent()
            },
            "spot_margin_m",
        );
        check(
            RasterConfig {
                tail_stride: 0,
                ..RasterConfig::intent()
            },
            "tail_stride",
        );
        check(
            RasterConfig {
                tail_steps: 5000,
                ..RasterConfig::intent()
            },
            "tail_steps",
        );
        check(
            RasterConfig {
                spot_window_half_px: 5000,
                ..RasterConfig::intent()
            },
            "spot_window_half_px",
        );
        assert!(serde_json::from_str::<RasterConfig>(r#"{"size_px": 4}"#).is_err());
    }
}
