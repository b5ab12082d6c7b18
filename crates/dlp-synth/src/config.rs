//! Simulator configuration: serde, defaults for a busy DLP-like lot, and validation.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// An inclusive range of a scalar.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
}

impl Range {
    const fn new(min: f64, max: f64) -> Range {
        Range { min, max }
    }
}

/// Everything the simulator reads. [`SynthConfig::default`] is a busy lot: a 10-minute scene has more than 40
/// moving vehicles. Check a hand-made or deserialized value with [`SynthConfig::validate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Seeds every random draw; the same config and seed give byte-identical files.
    pub seed: u64,
    /// Simulated length of a scene, s (frames are 0.04 s apart).
    pub duration_s: f64,
    /// Scene names are `{name_prefix}_{index:04}` (e.g. `SYN_0001`).
    pub name_prefix: String,
    /// Share of spots that hold static vehicles (DLP obstacles), drawn per scene in this range.
    pub obstacle_share: Range,
    /// Largest number of static buses (each covers a 2 × 2 block of spots).
    pub max_buses: u32,
    /// Share of static and arriving vehicles that are `Medium Vehicle` (the rest are `Car`).
    pub medium_vehicle_share: f64,
    /// Mean arrivals per minute through the entrance (Poisson process).
    pub arrivals_per_min: f64,
    /// Share of the non-obstacle spots that start the scene holding a parked vehicle that leaves during it.
    pub initial_leaver_share: f64,
    /// Share of arriving vehicles that park and later leave within the scene.
    pub leave_share: f64,
    /// Time a leaving vehicle stays parked, s.
    pub dwell_s: Range,
    /// Per-driver cruising speed, m/s.
    pub cruise_speed_mps: Range,
    /// Forward speed during parking maneuvers, m/s.
    pub maneuver_speed_mps: f64,
    /// Reverse speed, m/s.
    pub reverse_speed_mps: f64,
    /// Largest acceleration, m/s².
    pub max_accel_mps2: f64,
    /// Largest braking deceleration, m/s² (the hard limit; normal braking is gentler).
    pub max_decel_mps2: f64,
    /// Share of drivers who prefer to reverse into a spot.
    pub reverse_in_share: f64,
    /// How far ahead drivers see free spots while cruising, m.
    pub sensing_range_m: f64,
    /// Standard deviation of the spot-utility noise (higher: choices less tied to distance).
    pub utility_noise: f64,
    /// Per-driver acceptance threshold on the utility scale at the start of the search (mean, spread).
    pub pickiness: Range,
    /// How fast the acceptance threshold drops while searching, utility per minute.
    pub impatience_per_min: f64,
    /// Lateral offset of the driving lane from the aisle centre line, m (right-hand traffic).
    pub lane_offset_m: f64,
    /// Standard deviation of the annotation-like noise added to positions, m.
    pub position_noise_m: f64,
    /// Correlation time of that noise, s. A tracker's position error drifts rather than jumps from frame to frame:
    /// each axis's error is an Ornstein–Uhlenbeck process sampled at 25 Hz, `n(k) = a·n(k−1) + σ·√(1 − a²)·w(k)`
    /// with `a = exp(−Δt / τ)` and `w` standard normal (stationary, standard deviation σ =
    /// `position_noise_m`), so the speed from finite differences of the coordinates stays close to the speed field.
    /// `0` gives white noise, a fresh draw every frame.
    pub position_noise_tau_s: f64,
    /// Largest number of moving vehicles in the lot at once (arrivals wait at the gate beyond it).
    pub max_moving: u32,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 1,
            duration_s: 600.0,
            name_prefix: "SYN".into(),
            obstacle_share: Range::new(0.4, 0.7),
            max_buses: 2,
            medium_vehicle_share: 0.25,
            arrivals_per_min: 5.0,
            initial_leaver_share: 0.06,
            leave_share: 0.25,
            dwell_s: Range::new(40.0, 240.0),
            cruise_speed_mps: Range::new(2.0, 5.0),
            maneuver_speed_mps: 1.3,
            reverse_speed_mps: 0.9,
            max_accel_mps2: 2.0,
            max_decel_mps2: 3.0,
            reverse_in_share: 0.35,
            sensing_range_m: 25.0,
            utility_noise: 0.6,
            pickiness: Range::new(0.2, 1.2),
            impatience_per_min: 1.5,
            lane_offset_m: 1.4,
            position_noise_m: 0.015,
            position_noise_tau_s: 1.0,
            max_moving: 40,
        }
    }
}

fn check(field: &'static str, v: f64, ok: bool, reason: &'static str) -> Result<()> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(Error::InvalidConfig {
            field,
            value: v.to_string(),
            reason,
        })
    }
}

fn check_range(min_field: &'static str, max_field: &'static str, r: Range, lo: f64, hi: f64) -> Result<()> {
    check(min_field, r.min, r.min >= lo && r.min <= hi, "out of range")?;
    check(max_field, r.max, r.max >= lo && r.max <= hi, "out of range")?;
    check(max_field, r.max, r.max >= r.min, "below `min`")
}

impl SynthConfig {
    /// The default config with a given seed.
    pub fn with_seed(seed: u64) -> Self {
        SynthConfig {
            seed,
            ..SynthConfig::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let unit = |f: &'static str, v: f64| check(f, v, (0.0..=1.0).contains(&v), "must lie in [0, 1]");
        check(
            "duration_s",
            self.duration_s,
            self.duration_s >= 0.04 && self.duration_s <= 24.0 * 3600.0,
            "must lie in [0.04 s, 24 h]",
        )?;
        if self.name_prefix.is_empty() || !self.name_prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(Error::InvalidConfig {
                field: "name_prefix",
                value: self.name_prefix.clone(),
                reason: "must be non-empty ASCII letters, digits or `_`",
            });
        }
        check_range(
            "obstacle_share.min",
            "obstacle_share.max",
            self.obstacle_share,
            0.0,
            0.95,
        )?;
        unit("medium_vehicle_share", self.medium_vehicle_share)?;
        check(
            "arrivals_per_min",
            self.arrivals_per_min,
            (0.0..=60.0).contains(&self.arrivals_per_min),
            "must lie in [0, 60]",
        )?;
        unit("initial_leaver_share", self.initial_leaver_share)?;
        unit("leave_share", self.leave_share)?;
        check_range("dwell_s.min", "dwell_s.max", self.dwell_s, 0.0, 1e6)?;
        check_range(
            "cruise_speed_mps.min",
            "cruise_speed_mps.max",
            self.cruise_speed_mps,
            0.5,
            5.5,
        )?;
        check(
            "maneuver_speed_mps",
            self.maneuver_speed_mps,
            (0.3..=2.5).contains(&self.maneuver_speed_mps),
            "must lie in [0.3, 2.5]",
        )?;
        check(
            "reverse_speed_mps",
            self.reverse_speed_mps,
            (0.3..=2.0).contains(&self.reverse_speed_mps),
            "must lie in [0.3, 2]",
        )?;
        check(
            "max_accel_mps2",
            self.max_accel_mps2,
            self.max_accel_mps2 > 0.2 && self.max_accel_mps2 <= 3.0,
            "must lie in (0.2, 3]",
        )?;
        check(
            "max_decel_mps2",
            self.max_decel_mps2,
            self.max_decel_mps2 >= 1.0 && self.max_decel_mps2 <= 3.0,
            "must lie in [1, 3]",
        )?;
        unit("reverse_in_share", self.reverse_in_share)?;
        check(
            "sensing_range_m",
            self.sensing_range_m,
            (12.0..=100.0).contains(&self.sensing_range_m),
            "must lie in [12, 100]",
        )?;
        check(
            "utility_noise",
            self.utility_noise,
            (0.0..=10.0).contains(&self.utility_noise),
            "must lie in [0, 10]",
        )?;
        check_range("pickiness.min", "pickiness.max", self.pickiness, -10.0, 10.0)?;
        check(
            "impatience_per_min",
            self.impatience_per_min,
            (0.0..=100.0).contains(&self.impatience_per_min),
            "must lie in [0, 100]",
        )?;
        check(
            "lane_offset_m",
            self.lane_offset_m,
            (0.0..=2.5).contains(&self.lane_offset_m),
            "must lie in [0, 2.5]",
        )?;
        check(
            "position_noise_m",
            self.position_noise_m,
            (0.0..=0.5).contains(&self.position_noise_m),
            "must lie in [0, 0.5]",
        )?;
        check(
            "position_noise_tau_s",
            self.position_noise_tau_s,
            (0.0..=60.0).contains(&self.position_noise_tau_s),
            "must lie in [0, 60]",
        )?;
        if self.max_moving == 0 {
            return Err(Error::InvalidConfig {
                field: "max_moving",
                value: "0".into(),
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_bad_values_are_named() {
        assert!(SynthConfig::default().validate().is_ok());
        let cfg = SynthConfig {
            cruise_speed_mps: Range::new(4.0, 3.0),
            ..SynthConfig::default()
        };
        match cfg.validate() {
            Err(Error::InvalidConfig { field, .. }) => assert_eq!(field, "cruise_speed_mps.max"),
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
        let cfg = SynthConfig {
            duration_s: f64::NAN,
            ..SynthConfig::default()
        };
        assert!(cfg.validate().is_err());
        let parsed: SynthConfig = serde_json::from_str(r#"{"seed": 9, "duration_s": 60}"#).expect("parses");
        assert_eq!(parsed.seed, 9);
        assert_eq!(parsed.arrivals_per_min, SynthConfig::default().arrivals_per_min);
    }
}
