//! `summary.md` of the demo: the intent top-k of the shipped intent model and the EKF baseline on the scene, and the replay's
//! per-step and k-mode errors against the EKF ([`realtime::ReplayScore`]).

use std::fmt::Write as _;

use super::{DEMO_SECONDS, DEMO_SEED};

/// The scene's figures: intent top-k (the shipped intent model of preset `intent_preset` vs the EKF, from
/// eval-intent on this scene) and per-step position errors of
/// the model's most likely mode, of its best of k, and of the EKF, on the vehicle-frames with a full future.
pub(super) fn summary_markdown(
    score: &realtime::ReplayScore,
    dt_s: f64,
    intent_eval: &intent::eval::IntentEval,
    intent_preset: &str,
    seconds: f64,
) -> anyhow::Result<String> {
    let mut md = String::new();
    writeln!(md, "# Demo summary\n")?;
    writeln!(
        md,
        "One generated scene ({DEMO_SECONDS:.0} s, seed {DEMO_SEED}) that the shipped models never saw; \
         the data is synthetic. Produced by `cargo xtask demo` in {seconds:.0} s.\n"
    )?;
    writeln!(
        md,
        "## Intent top-k ({} (vehicle, frame) groups)\n",
        intent_eval.samples
    )?;
    writeln!(
        md,
        "| model | top-1 | top-2 | top-3 | top-4 | top-5 |\n|---|---|---|---|---|---|"
    )?;
    let shipped = format!("shipped (`{intent_preset}`)");
    for (name, figures) in [
        (shipped.as_str(), &intent_eval.models.cnn),
        ("EKF baseline", &intent_eval.models.ekf),
    ] {
        let v: Vec<String> = (0..5)
            .map(|k| {
                figures
                    .get(k)
                    .filter(|x| x.is_finite())
                    .map_or("n/a".into(), |x| format!("{x:.3}"))
            })
            .collect();
        writeln!(md, "| {name} | {} |", v.join(" | "))?;
    }
    writeln!(
        md,
        "\n## Position error per step, predicted intents ({} vehicle-frames)\n",
        score.samples
    )?;
    let n = score.most_likely.position_error_m.len();
    let steps: Vec<String> = (1..=n).map(|i| format!("{:.1} s", dt_s * i as f64)).collect();
    writeln!(md, "| model | {} |\n|---|{}", steps.join(" | "), "---|".repeat(n))?;
    for (name, s) in [("most likely mode", &score.most_likely), ("EKF", &score.ekf)] {
        let v: Vec<String> = s.position_error_m.iter().map(|m| format!("{:.2}", m.mean)).collect();
        writeln!(md, "| {name} | {} |", v.join(" | "))?;
    }
    let (a3, a1) = (&score.modes.argoverse, &score.ekf_modes.argoverse);
    writeln!(md, "\n## Multimodal (Argoverse 2 conventions)\n")?;
    writeln!(
        md,
        "| model | minADE (m) | minFDE (m) | MR (2 m) | brier-minFDE |\n|---|---|---|---|---|"
    )?;
    for (name, a) in [("model, k = 3", a3), ("EKF, k = 1", a1)] {
        writeln!(
            md,
            "| {name} | {:.2} | {:.2} | {:.3} | {:.2} |",
            a.min_ade_m.mean, a.min_fde_m.mean, a.miss_rate.value, a.brier_min_fde.mean
        )?;
    }
    Ok(md)
}
