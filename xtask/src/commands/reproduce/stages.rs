//! The stages of a reproduction as child `xtask` processes, and the marks that say what made each stage's output.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use serde::de::DeserializeOwned;
use trajectory::Variant;

use super::Plan;
use crate::workspace_root;

pub(super) fn path(p: &Path) -> String {
    p.display().to_string()
}

pub(super) fn words(w: &[&str]) -> Vec<String> {
    w.iter().map(|s| s.to_string()).collect()
}

/// What made a stage's output, recorded in `.started` before the stage runs and in `.done` after: its command
/// line (without the device, which is not part of a run), a fingerprint of its input data
/// (`dlp_data::folder_fingerprint`; none for the synthesis) and the code (git HEAD).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub(super) struct StageMark {
    pub(super) command: Vec<String>,
    pub(super) data: Option<String>,
    pub(super) code: String,
}

/// What a stage does given the marks in its folder.
#[derive(Debug, PartialEq)]
pub(super) enum Action {
    /// Done by the same mark: nothing to do.
    Skip,
    /// Run it; `resume`: an interrupted run of the same mark is continued.
    Run { resume: bool },
    /// Start it over (`--restart` was given and its folder holds another mark's work).
    Restart,
}

/// The action for a stage with `mark` in `out`: done with the same mark, skip; started with the same mark,
/// resume; a folder holding another mark's work is refused naming both marks, unless `restart`.
pub(super) fn action(out: &Path, mark: &StageMark, restart: bool) -> anyhow::Result<Action> {
    // A mark file as found: absent, a mark, or text that is not one (e.g. an earlier toolkit's `.done`).
    let read = |name: &str| -> Option<Result<StageMark, String>> {
        let text = std::fs::read_to_string(out.join(name)).ok()?;
        Some(serde_json::from_str(&text).map_err(|_| format!("{name} {text:?}, not a stage mark")))
    };
    let (done, started) = (read(".done"), read(".started"));
    let found = match (&done, &started) {
        (Some(Ok(d)), _) if d == mark => return Ok(Action::Skip),
        (None, Some(Ok(s))) if s == mark => return Ok(Action::Run { resume: true }),
        (None, None) => return Ok(Action::Run { resume: false }),
        (Some(other), _) | (None, Some(other)) => other,
    };
    if restart {
        return Ok(Action::Restart);
    }
    let found = match found {
        Ok(m) => serde_json::to_string(m)?,
        Err(text) => text.clone(),
    };
    bail!(
        "{} holds the output of another stage than this reproduce asks for:\n  found: {found}\n  asked: {}\npass \
         --restart to redo it (and what follows it), or choose another --work folder",
        out.display(),
        serde_json::to_string(mark)?
    )
}

/// How a stage whose folder holds another mark's output starts over.
enum Fresh {
    /// The command takes this flag (a trainer's `--restart`).
    Flag(&'static str),
    /// The folder's scenes are removed first (the synthesis writes beside whatever is there).
    RemoveScenes,
}

/// The stages of one reproduction, in their folders.
pub(super) struct Stages {
    data: PathBuf,
    runs: PathBuf,
    seed: String,
    code: String,
    device: String,
    restart: bool,
}

impl Stages {
    /// The stages under `work` (`data/`, `runs/`), marked with the current code version; training runs on
    /// `device`; `restart` redoes stages whose folders hold another mark's output.
    pub(super) fn new(work: &Path, seed: u64, device: String, restart: bool) -> Stages {
        Stages {
            data: work.join("data"),
            runs: work.join("runs"),
            seed: seed.to_string(),
            code: crate::git_commit(),
            device,
            restart,
        }
    }

    /// The generated scenes' folder.
    pub(super) fn data(&self) -> &Path {
        &self.data
    }

    fn mark(&self, command: Vec<String>, data: Option<&str>) -> StageMark {
        StageMark {
            command,
            data: data.map(str::to_string),
            code: self.code.clone(),
        }
    }

    /// Runs `mark`'s command in `out` as its [`action`] says, with `extra` flags that are not part of the mark
    /// (`--resume` when continuing), starting over as `fresh` says.
    fn run(&self, out: &Path, mark: &StageMark, extra: &[String], fresh: Fresh) -> anyhow::Result<()> {
        let mut command = [mark.command.as_slice(), extra].concat();
        match action(out, mark, self.restart)? {
            Action::Skip => {
                println!("reproduce: {} already done", mark.command[0]);
                return Ok(());
            }
            Action::Run { resume: true } if out.join("config.json").exists() => command.push("--resume".into()),
            Action::Run { .. } => {}
            Action::Restart => match fresh {
                Fresh::Flag(flag) => command.push(flag.into()),
                // Scenes of another synthesis would mix with the new ones: the folder's scenes go first.
                Fresh::RemoveScenes => {
                    for name in dlp_data::scene_names(out).unwrap_or_default() {
                        for suffix in dlp_data::paths::SUFFIXES {
                            let file = out.join(format!("{name}{suffix}"));
                            std::fs::remove_file(&file).with_context(|| format!("removing {}", file.display()))?;
                        }
                        let sidecar = dlp_data::sidecar::SynthSidecar::path_of(&out.join(&name));
                        if sidecar.exists() {
                            std::fs::remove_file(&sidecar)
                                .with_context(|| format!("removing {}", sidecar.display()))?;
                        }
                    }
                }
            },
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let _ = std::fs::remove_file(out.join(".done"));
        crate::write_file(&out.join(".started"), serde_json::to_string(mark)?.as_bytes())?;
        run_xtask(&command)?;
        crate::write_file(&out.join(".done"), serde_json::to_string(mark)?.as_bytes())
    }

    pub(super) fn synth(&self, plan: &Plan) -> anyhow::Result<()> {
        let (scenes, minutes) = (plan.scenes.to_string(), plan.minutes.to_string());
        let data = path(&self.data);
        let cmd = [
            "synth",
            "--out",
            &data,
            "--scenes",
            &scenes,
            "--minutes",
            &minutes,
            "--seed",
            &self.seed,
        ];
        self.run(&self.data, &self.mark(words(&cmd), None), &[], Fresh::RemoveScenes)
    }

    /// A training stage: the device is passed on but not marked; `--restart` starts the run over.
    fn train(&self, out: PathBuf, cmd: Vec<String>, data_fingerprint: &str) -> anyhow::Result<PathBuf> {
        let device = words(&["--device", &self.device]);
        self.run(
            &out,
            &self.mark(cmd, Some(data_fingerprint)),
            &device,
            Fresh::Flag("--restart"),
        )?;
        Ok(out)
    }

    pub(super) fn train_intent(&self, plan: &Plan, data_fingerprint: &str) -> anyhow::Result<PathBuf> {
        let out = self.runs.join("intent");
        let (data, run, epochs) = (path(&self.data), path(&out), plan.intent_epochs.to_string());
        let (patience, val) = (
            plan.intent_patience.to_string(),
            plan.intent_max_val_samples.to_string(),
        );
        let mut cmd = words(&[
            "train-intent",
            "--data",
            &data,
            "--out",
            &run,
            "--preset",
            plan.intent_preset,
        ]);
        cmd.extend(words(&[
            "--epochs",
            &epochs,
            "--seed",
            &self.seed,
            "--loss",
            plan.intent_loss,
            "--patience",
            &patience,
            "--max-val-samples",
            &val,
        ]));
        if let Some(k) = plan.intent_max_samples {
            cmd.extend(words(&["--max-samples", &k.to_string()]));
        }
        self.train(out, cmd, data_fingerprint)
    }

    pub(super) fn train_trajectory(
        &self,
        plan: &Plan,
        variant: Variant,
        data_fingerprint: &str,
    ) -> anyhow::Result<PathBuf> {
        let out = self.runs.join(format!("trajectory-{variant}"));
        let (data, run, v) = (path(&self.data), path(&out), variant.to_string());
        let epochs = plan.trajectory_epochs.to_string();
        let mut cmd = words(&["train-trajectory", "--data", &data, "--out", &run, "--variant", &v]);
        cmd.extend(words(&[
            "--preset",
            plan.trajectory_preset,
            "--optimizer",
            plan.trajectory_optimizer,
        ]));
        cmd.extend(words(&[
            "--decoder-history-prefix",
            "--epochs",
            &epochs,
            "--seed",
            &self.seed,
        ]));
        if let Some(k) = plan.trajectory_max_samples {
            cmd.extend(words(&["--max-samples", &k.to_string()]));
        }
        if let Some((factor, from, every)) = plan.trajectory_lr_decay {
            let (f, a, e) = (factor.to_string(), from.to_string(), every.to_string());
            cmd.extend(words(&[
                "--lr-decay-factor",
                &f,
                "--lr-decay-from",
                &a,
                "--lr-decay-every",
                &e,
            ]));
        }
        self.train(out, cmd, data_fingerprint)
    }
}

/// Reads a saved evaluation output (`--report-from`) as its typed result ([`IntentEval`](intent::eval::IntentEval), [`TrajectoryEval`](trajectory::eval::TrajectoryEval)).
pub(super) fn read_json<T: DeserializeOwned>(p: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// Runs an evaluation with `--json`, keeps its last stdout line as `out`, and returns it parsed as its typed
/// result (`eval-intent` prints an [`IntentEval`](intent::eval::IntentEval), `eval-trajectory` a [`TrajectoryEval`](trajectory::eval::TrajectoryEval)).
pub(super) fn json_stage<T: DeserializeOwned + serde::Serialize>(out: &Path, args: &[String]) -> anyhow::Result<T> {
    let stdout = run_xtask_capture(args)?;
    let last = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .context("the evaluation printed nothing")?;
    let v: T =
        serde_json::from_str(last).with_context(|| format!("{}: last line is not its result: {last}", args[0]))?;
    crate::write_file(out, serde_json::to_string_pretty(&v)?.as_bytes())?;
    Ok(v)
}

fn xtask_command(args: &[String]) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the xtask binary")?;
    println!("reproduce: xtask {}", args.join(" "));
    let mut c = Command::new(exe);
    c.args(args).current_dir(workspace_root());
    Ok(c)
}

fn run_xtask(args: &[String]) -> anyhow::Result<()> {
    let status = xtask_command(args)?
        .status()
        .with_context(|| format!("starting xtask {}", args[0]))?;
    if !status.success() {
        bail!("xtask {} failed ({status})", args.join(" "));
    }
    Ok(())
}

fn run_xtask_capture(args: &[String]) -> anyhow::Result<String> {
    let out = xtask_command(args)?
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("starting xtask {}", args[0]))?;
    if !out.status.success() {
        bail!("xtask {} failed ({})", args.join(" "), out.status);
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}
