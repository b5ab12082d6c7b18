//! `reproduce`'s stage marks, RESULTS.md and plots.

use super::stages::{action, Action, StageMark};
use super::*;

/// Evaluation outputs as the two evaluations print them.
fn shipped() -> anyhow::Result<(IntentEval, TrajectoryEval)> {
    let intent = serde_json::json!({"samples": 12, "models": {"cnn": [0.8, 0.9, 1.0, 1.0, 1.0], "ekf": [0.5, 0.7, 0.9, 1.0, 1.0]},
        "ci95": {"cnn": [], "ekf": []}, "ci_method": "Wilson score, 95%", "always_bypass_top1": 0.75,
        "spot_labelled": {"samples": 0, "cnn": [], "ekf": []}, "spot_labelled_by_distance": [],
        "test_scenes": ["T"], "bypass_labels": 9, "mean_candidates": 4.0, "ekf_temperature_m": 1.0,
        "ekf_bypass_distance_m": 5.0});
    let text = std::fs::read_to_string(workspace_root().join("fixtures/models/trajectory-full/eval/summary.json"))?;
    Ok((serde_json::from_value(intent)?, serde_json::from_str(&text)?))
}

#[test]
fn results_hold_the_source_and_both_sections() -> anyhow::Result<()> {
    let (intent, traj) = shipped()?;
    let md = results_markdown(&plan_source(&Plan::of(Scale::Small), 3), &intent, &traj)?;
    for part in [
        "`cargo xtask reproduce --scale small` (seed 3)",
        "**The data is synthetic**",
        "## Intent: top-k accuracy",
        "## Trajectory: mean position error per step",
        "| full (paper) | 0.054 |",
    ] {
        assert!(md.contains(part), "{part} not in\n{md}");
    }
    Ok(())
}

#[test]
fn stages_skip_resume_or_refuse_by_their_marks() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let out = dir.path();
    let mark = |seed: &str, data: &str| StageMark {
        command: words(&["train-intent", "--data", "d", "--seed", seed]),
        data: Some(data.into()),
        code: "c0ffee".into(),
    };
    let write = |name: &str, m: &StageMark| std::fs::write(out.join(name), serde_json::to_string(m).expect("json"));
    // Nothing there: run. Started with the same mark: resume. Done with it: skip.
    assert_eq!(action(out, &mark("1", "d1"), false)?, Action::Run { resume: false });
    write(".started", &mark("1", "d1"))?;
    assert_eq!(action(out, &mark("1", "d1"), false)?, Action::Run { resume: true });
    write(".done", &mark("1", "d1"))?;
    assert_eq!(action(out, &mark("1", "d1"), false)?, Action::Skip);
    // Another seed, other data or other code: refused naming both marks, or restarted when asked.
    for other in [
        mark("2", "d1"),
        mark("1", "d2"),
        StageMark {
            code: "beef".into(),
            ..mark("1", "d1")
        },
    ] {
        let err = format!("{:#}", action(out, &other, false).expect_err("another stage"));
        assert!(
            err.contains("found: ") && err.contains("asked: ") && err.contains("--restart"),
            "{err}"
        );
        assert!(err.contains(&serde_json::to_string(&other)?), "{err}");
        assert_eq!(action(out, &other, true)?, Action::Restart);
    }
    // An interrupted stage of another mark, and an earlier toolkit's plain-text marker, are refused too.
    std::fs::remove_file(out.join(".done"))?;
    assert!(action(out, &mark("2", "d1"), false).is_err());
    std::fs::write(out.join(".done"), "train-intent --data d --seed 1")?;
    let err = format!("{:#}", action(out, &mark("1", "d1"), false).expect_err("old marker"));
    assert!(err.contains("not a stage mark"), "{err}");
    assert_eq!(action(out, &mark("1", "d1"), true)?, Action::Restart);
    Ok(())
}

#[test]
fn results_and_plots_are_written_keeping_the_hand_written_tail() -> anyhow::Result<()> {
    let (intent, traj) = shipped()?;
    let dir = tempfile::tempdir()?;
    write_plots(dir.path(), &intent, &traj)?;
    assert!(dir.path().join("intent_topk.png").exists() && dir.path().join("position_error.png").exists());
    // A missing file is no error, and a second write keeps what was added below the marker.
    let path = dir.path().join("RESULTS.md");
    let tail = "\n## by hand\n";
    write_results(&path, "# Results\n\nfirst\n")?;
    std::fs::write(&path, format!("{}{tail}", std::fs::read_to_string(&path)?))?;
    write_results(&path, "# Results\n\nsecond\n")?;
    let m = report::markdown::HAND_WRITTEN;
    assert_eq!(
        std::fs::read_to_string(&path)?,
        format!("# Results\n\nsecond\n\n{m}\n{tail}")
    );
    Ok(())
}
