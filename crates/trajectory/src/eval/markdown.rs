//! The trajectory sections of `docs/RESULTS.md` from a [`TrajectoryEval`]: per-step position and heading errors
//! of the paper's four predictors beside the paper's numbers, and the multimodal figures.

use super::{PerStep, Predictor, TrajectoryEval};
use crate::config::Variant;
use crate::error::{Error, Result};

/// The paper's numbers on real DLP data (ParkPredict+, ITSC 2022, Fig. 6).
pub mod paper {
    /// Mean position error per step (t = 0.4 ... 4.0 s), m, of each predictor of [`super::PAPER_ORDER`].
    pub const POSITION_ERROR_M: [(&str, [f64; 10]); 4] = [
        (
            "full",
            [0.054, 0.141, 0.275, 0.449, 0.658, 0.900, 1.169, 1.465, 1.786, 2.129],
        ),
        (
            "no_intent",
            [0.054, 0.184, 0.395, 0.674, 1.018, 1.421, 1.878, 2.381, 2.922, 3.492],
        ),
        (
            "no_image",
            [0.054, 0.359, 0.869, 1.525, 2.318, 3.234, 4.264, 5.415, 6.657, 7.944],
        ),
        (
            "ekf",
            [0.125, 0.32, 0.5, 0.77, 1.124, 1.502, 1.946, 2.446, 3.003, 3.616],
        ),
    ];
}

/// A labelled line of `(x, y)` points, for a chart.
pub type LineSeries = (String, Vec<(f64, f64)>);

/// The predictors of the paper's tables and plots, in its order.
pub const PAPER_ORDER: [Predictor; 4] = [
    Predictor::Model(Variant::Full),
    Predictor::Model(Variant::NoIntent),
    Predictor::Model(Variant::NoImage),
    Predictor::Ekf,
];

/// The per-step means of `key` in `series` (the field `what`), or an error naming both.
fn per_step<'a>(series: &'a PerStep, key: Predictor, what: &str) -> Result<&'a Vec<f64>> {
    series.get(&key).ok_or_else(|| Error::InvalidConfig {
        field: "eval-trajectory",
        reason: format!("{what} has no {key}"),
    })
}

/// A row `| label | x.xxx | ... |`.
fn row(label: &str, v: &[f64]) -> String {
    let cells: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
    format!("| {label} | {} |", cells.join(" | "))
}

impl TrajectoryEval {
    /// The trajectory sections of RESULTS.md (position error with the paper's rows, heading error, the
    /// multimodal table), linking `img/position_error.png`. Refused when a predictor of [`PAPER_ORDER`] is
    /// missing.
    pub fn results_markdown(&self) -> Result<String> {
        let mut position = Vec::new();
        let mut heading = Vec::new();
        for key in PAPER_ORDER {
            position.push(row(
                &format!("{key} (ours)"),
                per_step(&self.position_error_m, key, "position_error_m")?,
            ));
            heading.push(row(
                &key.to_string(),
                per_step(&self.heading_error_rad, key, "heading_error_rad")?,
            ));
        }
        let paper = paper::POSITION_ERROR_M.map(|(key, v)| row(&format!("{key} (paper)"), &v));
        let steps: Vec<String> = (1..=10).map(|i| format!("{:.1}", 0.4 * i as f64)).collect();
        let header = format!("| model | {} |\n|---|{}", steps.join(" | "), "---|".repeat(10));
        let mut md = String::new();
        let mut put = |line: String| {
            md.push_str(&line);
            md.push('\n');
        };
        put("## Trajectory: mean position error per step, ground-truth intent\n".into());
        put(format!(
            "Held-out test scenes, {} samples; metres at t = 0.4 ... 4.0 s.\n",
            self.samples
        ));
        put(header.clone());
        position.into_iter().chain(paper).for_each(&mut put);
        put("\n![position error](img/position_error.png)\n".into());
        put("## Trajectory: mean heading error per step (wrapped, rad)\n".into());
        put(header);
        heading.into_iter().for_each(&mut put);
        put("\n## Multimodal prediction, predicted intents (k = 3, Argoverse 2 conventions)\n".into());
        put("| model | minADE (m) | minFDE (m) | MR (2 m) | brier-minFDE |\n|---|---|---|---|---|".into());
        let mm = self.multimodal_k3.as_ref();
        let g = |x: Option<f64>| {
            x.filter(|x| x.is_finite())
                .map_or_else(|| "n/a".to_string(), |x| format!("{x:.3}"))
        };
        for (key, m) in [("model", mm.map(|m| &m.model)), ("ekf", mm.map(|m| &m.ekf))] {
            let a = m.map(|m| &m.argoverse);
            put(format!(
                "| {key} | {} | {} | {} | {} |",
                g(a.map(|a| a.min_ade_m)),
                g(a.map(|a| a.min_fde_m)),
                g(a.map(|a| a.miss_rate)),
                g(m.map(|m| m.brier_min_fde))
            ));
        }
        Ok(md)
    }

    /// Mean position error over t for each predictor of [`PAPER_ORDER`], as `(label, [(t s, m)])` series for a
    /// line chart.
    pub fn position_error_series(&self) -> Result<Vec<LineSeries>> {
        PAPER_ORDER
            .iter()
            .map(|&key| {
                let v = per_step(&self.position_error_m, key, "position_error_m")?;
                let t = |i: usize| self.dt_s * (i + 1) as f64;
                Ok((key.to_string(), v.iter().enumerate().map(|(i, &e)| (t(i), e)).collect()))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An evaluation with known per-step figures and a multimodal block.
    fn sample_eval() -> TrajectoryEval {
        let ten = |a: f64| (1..=10).map(|i| a * i as f64).collect::<Vec<_>>();
        let per = serde_json::json!({"full": ten(0.1), "no_intent": ten(0.2), "no_image": ten(0.3), "ekf": ten(0.25)});
        let mm = serde_json::json!({"minADE": 0.5, "minFDE": 1.0, "MR": 0.1, "brier_minFDE": 1.2, "agents": 7,
            "nuscenes": {"minADE": 0.5, "minFDE": 1.0, "MR": 0.1}});
        let multimodal = serde_json::json!({"model": mm, "ekf": mm,
            "intents": {"source": "s", "temperature_m": 2.0, "top1_is_ground_truth_spot": 0.5},
            "predict_ms": {"p50": 1.0, "p95": 2.0, "includes": "i"}});
        let traj = serde_json::json!({"samples": 7, "dt_s": 0.4, "test_scenes": ["T"], "position_error_m": per,
            "heading_error_rad": per, "heading_error_unwrapped_rad": per, "multimodal_k3": multimodal, "k": 3,
            "runs": ["r"]});
        serde_json::from_value(traj).expect("a TrajectoryEval")
    }

    #[test]
    fn markdown_holds_our_rows_the_papers_and_the_multimodal_table() {
        let md = sample_eval().results_markdown().expect("all four predictors");
        for line in [
            "| full (ours) | 0.100 | 0.200 |",
            "| full (paper) | 0.054 |",
            "| no_intent | 0.200 | 0.400 |",
            "| model | 0.500 | 1.000 | 0.100 | 1.200 |",
            "Held-out test scenes, 7 samples",
        ] {
            assert!(md.contains(line), "{line} not in\n{md}");
        }
    }

    #[test]
    fn a_missing_predictor_is_named() {
        let mut e = sample_eval();
        e.position_error_m.remove(&Predictor::Ekf);
        let err = e.results_markdown().expect_err("no ekf");
        assert!(err.to_string().contains("position_error_m has no ekf"), "{err}");
        assert!(e.position_error_series().is_err());
    }

    #[test]
    fn the_multimodal_json_keeps_its_flat_keys() {
        let e = sample_eval();
        let json = serde_json::to_value(&e).expect("json");
        let model = &json["multimodal_k3"]["model"];
        assert_eq!(
            (model["minADE"].as_f64(), model["nuscenes"]["MR"].as_f64()),
            (Some(0.5), Some(0.1))
        );
        let series = e.position_error_series().expect("four predictors");
        assert_eq!(series[1].0, "no_intent");
        assert!((series[0].1[1].0 - 0.8).abs() < 1e-12 && (series[0].1[1].1 - 0.2).abs() < 1e-12);
    }
}
