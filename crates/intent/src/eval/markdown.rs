//! The intent section of `docs/RESULTS.md` from an [`IntentEval`]: our top-k beside the paper's, the always-bypass
//! floor, the spot-labelled groups alone and by distance to the taken spot, and every group by decision phase.

use std::fmt::Write;

use super::IntentEval;
use crate::error::{Error, Result};

/// The paper's intent numbers on real DLP data (ParkPredict+, ITSC 2022, Table II): top-1, top-3, top-5.
pub mod paper {
    /// The ParkPredict+ CNN.
    pub const TOPK_CNN: [f64; 3] = [0.754, 1.000, 1.000];
    /// The paper's "EKF" row (its constants were typed into a notebook).
    pub const TOPK_EKF: [f64; 3] = [0.602, 0.873, 0.991];
}

/// The header and our two rows (CNN, EKF) of a top-1..5 table; `cnn` and `ekf` hold at least 5 values.
fn topk_table(md: &mut String, cnn: &[f64], ekf: &[f64]) -> std::fmt::Result {
    writeln!(
        md,
        "| model | top-1 | top-2 | top-3 | top-4 | top-5 |\n|---|---|---|---|---|---|"
    )?;
    for (name, v) in [("CNN (ours, synthetic)", cnn), ("EKF (ours, synthetic)", ekf)] {
        let cells: Vec<String> = v[..5].iter().map(|x| format!("{x:.3}")).collect();
        writeln!(md, "| {name} | {} |", cells.join(" | "))?;
    }
    Ok(())
}

/// A table cell: three decimals, or a dash where a bin is empty.
fn cell(v: Option<f64>) -> String {
    v.map_or("–".to_string(), |x| format!("{x:.3}"))
}

impl IntentEval {
    /// The `## Intent: top-k accuracy` section of RESULTS.md, ending with the link to `img/intent_topk.png`.
    /// Refused when the evaluation holds fewer than five top-k values per model.
    pub fn results_markdown(&self) -> Result<String> {
        let (cnn, ekf) = (&self.models.cnn, &self.models.ekf);
        if cnn.len() < 5 || ekf.len() < 5 {
            return Err(Error::Shape {
                what: "eval-intent models",
                expected: "top-1..5 per model".into(),
                got: format!("{} and {} values", cnn.len(), ekf.len()),
            });
        }
        self.write_markdown(cnn, ekf).map_err(|e| Error::NoData {
            what: format!("formatting the intent results: {e}"),
        })
    }

    fn write_markdown(&self, cnn: &[f64], ekf: &[f64]) -> std::result::Result<String, std::fmt::Error> {
        let mut md = String::new();
        writeln!(md, "## Intent: top-k accuracy\n")?;
        writeln!(md, "Held-out test scenes, {} (vehicle, frame) groups.\n", self.samples)?;
        topk_table(&mut md, cnn, ekf)?;
        let [c1, c3, c5] = paper::TOPK_CNN;
        let [e1, e3, e5] = paper::TOPK_EKF;
        writeln!(
            md,
            "| ParkPredict+ CNN (paper, real DLP) | {c1:.3} | | {c3:.3} | | {c5:.3} |"
        )?;
        writeln!(
            md,
            "| \"EKF\" (paper, constants typed into a notebook) | {e1:.3} | | {e3:.3} | | {e5:.3} |\n"
        )?;
        // Top-1 is read against the share of bypass labels (what always answering "bypass" scores), and beside it
        // the ranking of the spot a driver takes, on the spot-labelled groups alone.
        let floor = self.always_bypass_top1;
        writeln!(
            md,
            "{:.1}% of the groups are labelled bypass, so a predictor that always answers \"bypass\" scores top-1 \
             {floor:.3}.",
            100.0 * floor
        )?;
        let spots = &self.spot_labelled;
        let nan = |v: &[Option<f64>]| v.iter().map(|x| x.unwrap_or(f64::NAN)).collect::<Vec<_>>();
        let (c, e) = (nan(&spots.cnn), nan(&spots.ekf));
        if spots.samples > 0 && c.len() >= 5 && e.len() >= 5 {
            writeln!(md, "On the {} spot-labelled groups alone:\n", spots.samples)?;
            topk_table(&mut md, &c, &e)?;
        }
        writeln!(
            md,
            "\nThe same groups by the distance from the vehicle to the spot it takes:\n\n\
             | distance | groups | CNN top-1 | CNN top-3 | EKF top-1 | EKF top-3 |\n|---|---|---|---|---|---|"
        )?;
        for b in &self.spot_labelled_by_distance {
            let range = match b.to_m {
                Some(to) => format!("{:.0}–{to:.0} m", b.from_m),
                None => format!("≥ {:.0} m", b.from_m),
            };
            let cells = [b.cnn[0], b.cnn[1], b.ekf[0], b.ekf[1]].map(cell);
            writeln!(md, "| {range} | {} | {} |", b.samples, cells.join(" | "))?;
        }
        if !self.by_phase.is_empty() {
            writeln!(
                md,
                "\nEvery group by where the driver stands in its decision (from the simulator's sidecars): before \
                 it chose the spot it parks in (or it never parks), from that choice to the start of its parking \
                 manoeuvre, and during the manoeuvre:\n\n\
                 | phase | groups | CNN top-1 | CNN top-3 | EKF top-1 | EKF top-3 |\n|---|---|---|---|---|---|"
            )?;
            for r in &self.by_phase {
                let cells = [r.cnn[0], r.cnn[1], r.ekf[0], r.ekf[1]].map(cell);
                writeln!(md, "| {} | {} | {} |", r.phase.as_str(), r.groups, cells.join(" | "))?;
            }
            for r in &self.manoeuvring_by_reversal {
                let cells = [r.cnn[0], r.cnn[1], r.ekf[0], r.ekf[1]].map(cell);
                let part = r.part.replace('_', " ");
                writeln!(md, "| manoeuvring, {part} | {} | {} |", r.groups, cells.join(" | "))?;
            }
            if !self.manoeuvring_by_reversal.is_empty() {
                writeln!(
                    md,
                    "
The last two rows split the manoeuvre at the vehicle's first backward motion in it (a reverse-in manoeuvre drives past its spot first; nose-in ones never reverse)."
                )?;
            }
        }
        writeln!(md, "\n![top-k](img/intent_topk.png)\n")?;
        Ok(md)
    }

    /// Top-k accuracy over k = 1, 2, ... for each model, as `(label, [(k, accuracy)])` series for a line chart.
    pub fn topk_series(&self) -> Vec<(&'static str, Vec<(f64, f64)>)> {
        let series = |v: &[f64]| v.iter().enumerate().map(|(i, &a)| ((i + 1) as f64, a)).collect();
        vec![("CNN", series(&self.models.cnn)), ("EKF", series(&self.models.ekf))]
    }
}

#[cfg(test)]
mod tests {
    use crate::eval::{DistanceBin, IntentEval, PerModel, PhaseRow, SpotLabelled};

    /// An evaluation with known figures (12 groups, 3 spot-labelled, two distance bins, one empty).
    pub(crate) fn sample_eval() -> IntentEval {
        IntentEval {
            samples: 12,
            models: PerModel {
                cnn: vec![0.8, 0.9, 1.0, 1.0, 1.0],
                ekf: vec![0.5, 0.7, 0.9, 1.0, 1.0],
            },
            ci95: PerModel {
                cnn: vec![],
                ekf: vec![],
            },
            ci_method: "Wilson score, 95%".into(),
            always_bypass_top1: 0.75,
            spot_labelled: SpotLabelled {
                samples: 3,
                cnn: [0.33, 0.66, 1.0, 1.0, 1.0].map(Some).to_vec(),
                ekf: [0.0, 0.33, 0.66, 1.0, 1.0].map(Some).to_vec(),
            },
            spot_labelled_by_distance: vec![
                DistanceBin {
                    from_m: 0.0,
                    to_m: Some(5.0),
                    samples: 2,
                    cnn: [Some(0.5), Some(1.0)],
                    ekf: [Some(0.0), Some(1.0)],
                },
                DistanceBin {
                    from_m: 5.0,
                    to_m: None,
                    samples: 0,
                    cnn: [None; 2],
                    ekf: [None; 2],
                },
            ],
            by_phase: vec![PhaseRow {
                phase: dlp_data::sidecar::Phase::Manoeuvring,
                groups: 4,
                cnn: [Some(0.75), Some(1.0)],
                ekf: [Some(0.5), None],
            }],
            manoeuvring_by_reversal: vec![crate::eval::phase::ReversalRow {
                part: "after_reversing".into(),
                groups: 1,
                cnn: [Some(1.0), Some(1.0)],
                ekf: [Some(0.0), Some(1.0)],
            }],
            test_scenes: vec!["T".into()],
            bypass_labels: 9,
            mean_candidates: 4.0,
            ekf_temperature_m: 1.0,
            ekf_bypass_distance_m: 5.0,
        }
    }

    #[test]
    fn markdown_holds_our_numbers_the_floor_and_the_papers_labelled() {
        let md = sample_eval().results_markdown().expect("five values per model");
        for line in [
            "| CNN (ours, synthetic) | 0.800 | 0.900 | 1.000 | 1.000 | 1.000 |",
            "| ParkPredict+ CNN (paper, real DLP) | 0.754 | | 1.000 | | 1.000 |",
            "75.0% of the groups are labelled bypass",
            "On the 3 spot-labelled groups alone",
            "| EKF (ours, synthetic) | 0.000 | 0.330 | 0.660 | 1.000 | 1.000 |",
            "| 0–5 m | 2 | 0.500 | 1.000 | 0.000 | 1.000 |",
            "| ≥ 5 m | 0 | – | – | – | – |",
            "| phase | groups | CNN top-1 | CNN top-3 | EKF top-1 | EKF top-3 |",
            "| manoeuvring | 4 | 0.750 | 1.000 | 0.500 | – |",
            "| manoeuvring, after reversing | 1 | 1.000 | 1.000 | 0.000 | 1.000 |",
        ] {
            assert!(md.contains(line), "{line} not in\n{md}");
        }
        let mut real = sample_eval();
        real.by_phase.clear();
        real.manoeuvring_by_reversal.clear();
        let md = real.results_markdown().expect("markdown");
        assert!(!md.contains("| phase |"), "no phase table without sidecars");
        let json = serde_json::to_value(&real).expect("json");
        assert!(json.get("by_phase").is_none(), "no by_phase key without sidecars");
        assert!(json.get("manoeuvring_by_reversal").is_none());
    }

    #[test]
    fn too_few_topk_values_are_refused() {
        let mut e = sample_eval();
        e.models.ekf.truncate(3);
        let err = e.results_markdown().expect_err("three values");
        assert!(err.to_string().contains("3 values"), "{err}");
    }

    #[test]
    fn topk_series_runs_over_k() {
        let s = sample_eval().topk_series();
        assert_eq!(s[0].1[..2], [(1.0, 0.8), (2.0, 0.9)]);
        assert_eq!(s[1].0, "EKF");
    }
}
