//! One module per `cargo xtask` subcommand: clap arguments, a validated plan (every refusal before a file is
//! written), one library call, a report. A command module never imports another (the `tidy` tests check it);
//! what two commands need lives in a crate, or in `crate::cli` (flag parsers) and the crate root (`write_file`,
//! `workspace_root`).

pub(crate) mod bench_models;
pub(crate) mod bench_peer;
pub(crate) mod bench_realtime;
pub(crate) mod ci;
pub(crate) mod demo;
pub(crate) mod eval_intent;
pub(crate) mod eval_trajectory;
pub(crate) mod fuzz;
pub(crate) mod inspect;
pub(crate) mod measure_child;
pub(crate) mod render;
pub(crate) mod reproduce;
pub(crate) mod synth;
pub(crate) mod train_intent;
pub(crate) mod train_trajectory;
