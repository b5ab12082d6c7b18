//! Our benchmark against a peer's (PyTorch's), both run as child processes in alternation on one machine, each
//! figure read from the `RESULT` lines both print ([`result_line`]), each process's peak resident memory read
//! from the kernel ([`child`]), and the best of the rounds on each side compared ([`compare`]).
//!
//! Knows nothing of models or of either benchmark's modes: the caller says which commands to run and which
//! fields hold the figures.
//!
//! ```
//! use peer_bench::{child::Invocation, compare};
//! let job = compare::Job {
//!     ours: Invocation::new("echo", ["RESULT candle fwd img_per_s=160"]),
//!     peer: Invocation::new("echo", ["RESULT torch fwd img_per_s=64"]),
//!     figures: vec![compare::FigureSpec {
//!         name: "forward (img/s)".into(),
//!         better: compare::Better::Higher,
//!         ours: compare::Pick::new("candle", "fwd", "img_per_s"),
//!         peer: compare::Pick::new("torch", "fwd", "img_per_s"),
//!         extras: vec![],
//!     }],
//! };
//! let rows = compare::run(&[job], 1, None, |_| {})?;
//! assert_eq!(rows[0].ratio(), Some(2.5));
//! # Ok::<(), peer_bench::PeerBenchError>(())
//! ```

pub mod child;
pub mod compare;
pub mod result_line;

/// Why a comparison stopped.
#[derive(Debug, thiserror::Error)]
pub enum PeerBenchError {
    /// The program could not be started (not found, not executable).
    #[error("{command}: could not start: {source}")]
    Spawn {
        /// The command line.
        command: String,
        /// The system's error.
        source: std::io::Error,
    },
    /// Reading its output or waiting for it failed.
    #[error("{command}: {source}")]
    Io {
        /// The command line.
        command: String,
        /// The system's error.
        source: std::io::Error,
    },
    /// It exited with a failure.
    #[error("{command}: {status}; its last stderr lines:\n{tail}")]
    Failed {
        /// The command line.
        command: String,
        /// How it exited.
        status: String,
        /// The end of its stderr.
        tail: String,
    },
    /// It printed no `RESULT` line of the mode the figure is read from.
    #[error("{command}: printed no `RESULT {source_word} {mode}` line")]
    NoResult {
        /// The command line.
        command: String,
        /// The source word looked for.
        source_word: String,
        /// The mode looked for.
        mode: String,
    },
    /// A `RESULT` line it printed is malformed, or lacks the figure's field.
    #[error("{command}: {line}: {why}")]
    Malformed {
        /// The command line.
        command: String,
        /// The line (or its first words).
        line: String,
        /// What is wrong with it.
        why: String,
    },
}
