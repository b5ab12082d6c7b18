//! `xtask measure-child -- PROGRAM ARGS...` (hidden): runs the command with this process's streams, then prints
//! its peak resident memory as `bench-peer` reads it, and exits with its code. `bench-peer` starts one of these
//! per run, so each measured process is the only child of a small one (see `peer_bench::child`).

use std::ffi::OsString;

/// Arguments of `measure-child`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// The command and its arguments.
    #[arg(required = true, trailing_var_arg = true, allow_hyphen_values = true)]
    command: Vec<OsString>,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let (program, rest) = args
        .command
        .split_first()
        .ok_or_else(|| anyhow::anyhow!("measure-child: no command given"))?;
    let code = peer_bench::child::run_as_wrapper(program, rest)
        .map_err(|e| anyhow::anyhow!("measure-child: starting {}: {e}", program.to_string_lossy()))?;
    std::process::exit(code)
}
