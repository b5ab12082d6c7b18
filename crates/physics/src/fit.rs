//! Fitting the intent baseline's free parameters on labelled training groups, in one place for every pipeline:
//! the softmax temperature alone ([`IntentBaseline::fit`], when every candidate is a point the path can reach:
//! spots and lane exits), or the temperature together with the constant distance of a "bypass" candidate
//! ([`IntentBaseline::fit_with_bypass`], when the group's last candidate is "none of these spots").

use crate::error::Result;
use crate::intent::{fit_temperature, log_likelihood, IntentBaseline};

/// The grid of bypass distances searched by [`IntentBaseline::fit_with_bypass`]: 0.25 m steps in [0.25, 15] m.
pub const BYPASS_GRID_M: (f64, usize) = (0.25, 60);

impl IntentBaseline {
    /// Sets `temperature_m` to the maximum-likelihood temperature of `groups` (each: every candidate's distance
    /// to the path, and the index of the true one), see [`fit_temperature`]. With no groups, nothing changes.
    pub fn fit(&mut self, groups: &[(Vec<f64>, usize)]) -> Result<()> {
        if !groups.is_empty() {
            self.temperature_m = fit_temperature(groups)?;
        }
        Ok(())
    }

    /// Fits the temperature and a constant distance `b` for a bypass candidate appended to every group, by
    /// maximum likelihood: `spot_groups` hold the spots' distances and the label (`len` = bypass); for each `b`
    /// on [`BYPASS_GRID_M`] the temperature is fitted, and the pair with the highest log-likelihood wins (ties to
    /// the smaller `b`). Sets `temperature_m` and returns `b`; with no groups, returns `None` and changes nothing.
    pub fn fit_with_bypass(&mut self, spot_groups: &[(Vec<f64>, usize)]) -> Result<Option<f64>> {
        if spot_groups.is_empty() {
            return Ok(None);
        }
        let (step, n) = BYPASS_GRID_M;
        let mut best: Option<(f64, f64, f64)> = None;
        for i in 1..=n {
            let b = step * i as f64;
            let groups: Vec<(Vec<f64>, usize)> = spot_groups
                .iter()
                .map(|(d, label)| {
                    let mut d = d.clone();
                    d.push(b);
                    (d, *label)
                })
                .collect();
            let t = fit_temperature(&groups)?;
            let ll = log_likelihood(&groups, t)?;
            if best.is_none_or(|(_, _, l)| ll > l) {
                best = Some((b, t, ll));
            }
        }
        Ok(best.map(|(b, t, _)| {
            self.temperature_m = t;
            b
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Ekf, EkfConfig};

    fn baseline() -> IntentBaseline {
        IntentBaseline {
            ekf: Ekf::new(EkfConfig::default()).expect("ekf"),
            horizon_steps: 10,
            dt_s: 0.4,
            temperature_m: 1.0,
        }
    }

    #[test]
    fn bypass_distance_separates_near_spots_from_far_ones() {
        // Taken spots lie within 1 m of the path; when the label is bypass, every spot is beyond 6 m.
        let mut groups = Vec::new();
        for k in 0..40 {
            let near = 0.2 + 0.02 * f64::from(k);
            groups.push((vec![near, 7.0 + f64::from(k % 3)], 0));
            groups.push((vec![6.5 + 0.05 * f64::from(k), 9.0], 2));
        }
        let mut b = baseline();
        let bypass = b.fit_with_bypass(&groups).expect("fit").expect("groups");
        assert!((1.0..=6.5).contains(&bypass), "bypass distance {bypass}");
        assert!(b.temperature_m > 0.0 && b.temperature_m < 5.0, "{}", b.temperature_m);
        let mut empty = baseline();
        assert_eq!(empty.fit_with_bypass(&[]).expect("fit"), None);
        assert_eq!(empty.temperature_m, 1.0);
    }

    #[test]
    fn fit_sets_the_temperature_of_the_data() {
        let groups: Vec<(Vec<f64>, usize)> = (0..30u32)
            .map(|k| (vec![0.5, 2.0 + f64::from(k % 4)], (k % 3 / 2) as usize))
            .collect();
        let mut b = baseline();
        b.fit(&groups).expect("fit");
        assert_eq!(b.temperature_m, fit_temperature(&groups).expect("direct"));
        assert_ne!(b.temperature_m, 1.0);
    }
}
