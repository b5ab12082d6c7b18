//! `cargo xtask ci`: every check CI runs, in order, stopping at the first failure.

use std::process::Command;

use anyhow::{bail, Context};

use crate::workspace_root;

/// One check: its name, cargo's arguments and extra environment variables.
type Step = (
    &'static str,
    &'static [&'static str],
    &'static [(&'static str, &'static str)],
);

pub(crate) fn run() -> anyhow::Result<()> {
    let steps: [Step; 4] = [
        ("fmt", &["fmt", "--all", "--", "--check"], &[]),
        (
            "clippy",
            &["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"],
            &[],
        ),
        ("test", &["test", "--workspace"], &[]),
        (
            "doc",
            &["doc", "--workspace", "--no-deps"],
            &[("RUSTDOCFLAGS", "-D warnings")],
        ),
    ];
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    for (name, args, envs) in steps {
        eprintln!("==> cargo {}", args.join(" "));
        let status = Command::new(&cargo)
            .args(args)
            .envs(envs.iter().copied())
            .current_dir(workspace_root())
            .status()
            .with_context(|| format!("cannot run cargo for step {name}"))?;
        if !status.success() {
            bail!("step `{name}` failed ({status})");
        }
    }
    eprintln!("==> all checks passed");
    Ok(())
}
