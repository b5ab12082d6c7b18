//! Child processes: one side's benchmark run with its output captured, and its peak resident memory read from
//! the kernel.
//!
//! The peak comes from `getrusage(RUSAGE_CHILDREN)` in a wrapper process whose only child is the benchmark
//! ([`run_as_wrapper`]; the caller's binary re-invokes itself to run it): that figure is the largest of the
//! waited-for children, so only a process with a single child reads one child's peak. The wrapper prints it as a
//! last line, [`PEAK_RSS_MARKER`] and the KiB. The benchmark inherits the wrapper's resident set at its `exec`
//! (Linux keeps the old image's high-water mark), so the wrapper must stay small: it allocates nothing before.

use std::ffi::OsString;
use std::io::Read;
use std::process::{Command, Stdio};

use crate::PeerBenchError;

/// The start of the wrapper's last line, followed by the child's peak resident set in KiB.
pub const PEAK_RSS_MARKER: &str = "PEER_BENCH_PEAK_RSS_KIB=";

/// Lines of a failed child's stderr kept for its error.
const TAIL_LINES: usize = 20;

/// A program with its arguments and the changes to the inherited environment. Serialized as the command line
/// ([`Invocation::display`]) and the removed variables.
#[derive(Clone, Debug, PartialEq)]
pub struct Invocation {
    /// The program (a path, or a name looked up in `PATH`).
    pub program: OsString,
    /// Its arguments.
    pub args: Vec<OsString>,
    /// Variables set for it.
    pub env_set: Vec<(OsString, OsString)>,
    /// Inherited variables it does not see.
    pub env_remove: Vec<OsString>,
}

impl serde::Serialize for Invocation {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let removed: Vec<String> = self
            .env_remove
            .iter()
            .map(|k| k.to_string_lossy().into_owned())
            .collect();
        let mut st = s.serialize_struct("Invocation", 2)?;
        st.serialize_field("command", &self.display())?;
        st.serialize_field("env_removed", &removed)?;
        st.end()
    }
}

impl Invocation {
    /// `program` with `args` and the inherited environment unchanged.
    pub fn new(program: impl Into<OsString>, args: impl IntoIterator<Item = impl Into<OsString>>) -> Invocation {
        Invocation {
            program: program.into(),
            args: args.into_iter().map(Into::into).collect(),
            env_set: Vec::new(),
            env_remove: Vec::new(),
        }
    }

    /// The command line, variables set first, for messages and reports (words joined by spaces, unquoted).
    pub fn display(&self) -> String {
        let env = self
            .env_set
            .iter()
            .map(|(k, v)| format!("{}={} ", k.to_string_lossy(), v.to_string_lossy()));
        let words = std::iter::once(&self.program)
            .chain(&self.args)
            .map(|w| w.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ");
        env.collect::<String>() + &words
    }

    fn command(&self, wrapper: Option<&Invocation>) -> Command {
        let mut cmd = match wrapper {
            Some(w) => {
                let mut c = Command::new(&w.program);
                c.args(&w.args).arg(&self.program);
                c
            }
            None => Command::new(&self.program),
        };
        cmd.args(&self.args);
        for k in &self.env_remove {
            cmd.env_remove(k);
        }
        for (k, v) in &self.env_set {
            cmd.env(k, v);
        }
        cmd
    }
}

/// What a finished run left.
#[derive(Clone, Debug)]
pub struct Captured {
    /// Its standard output, the wrapper's marker line removed.
    pub stdout: String,
    /// The child's peak resident set, bytes (`None` without a wrapper, or where the wrapper could not read it).
    pub peak_rss_bytes: Option<u64>,
}

/// Runs `inv` (through `wrapper` when given: `wrapper.program wrapper.args inv.program inv.args`), waits for it,
/// and returns its output; an exit other than success is an error holding the last lines of its stderr.
pub fn run_captured(inv: &Invocation, wrapper: Option<&Invocation>) -> Result<Captured, PeerBenchError> {
    let command = inv.display();
    let mut child = inv
        .command(wrapper)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| PeerBenchError::Spawn {
            command: command.clone(),
            source,
        })?;
    // Both pipes drained at once (stderr on a thread), so neither child write blocks on a full pipe.
    let mut err_pipe = child.stderr.take();
    let stderr = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(p) = err_pipe.as_mut() {
            let _ = p.read_to_string(&mut s);
        }
        s
    });
    let mut stdout = String::new();
    let read = child.stdout.take().map_or(Ok(0), |mut p| p.read_to_string(&mut stdout));
    let status = child.wait();
    let stderr = stderr.join().unwrap_or_default();
    let io = |source| PeerBenchError::Io {
        command: command.clone(),
        source,
    };
    read.map_err(io)?;
    let status = status.map_err(io)?;
    if !status.success() {
        return Err(PeerBenchError::Failed {
            command,
            status: status.to_string(),
            tail: tail(&stderr, TAIL_LINES),
        });
    }
    let (stdout, peak_kib) = take_marker(&stdout);
    Ok(Captured {
        stdout,
        peak_rss_bytes: peak_kib.map(|k| k * 1024),
    })
}

/// The wrapper's body: runs `program args` with this process's standard streams, waits, prints a newline, then
/// [`PEAK_RSS_MARKER`] and the child's peak resident set (KiB) on a line of its own, and returns the child's exit
/// code (1 when a signal ended it). Call it from a process that has started no other child.
pub fn run_as_wrapper(program: &OsString, args: &[OsString]) -> std::io::Result<i32> {
    let status = Command::new(program).args(args).status()?;
    if let Ok(usage) = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN) {
        // A line of its own even after output that did not end its last line.
        println!("\n{PEAK_RSS_MARKER}{}", usage.max_rss());
    }
    Ok(status.code().unwrap_or(1))
}

/// `stdout` without the wrapper's marker lines, and the value of the last one.
fn take_marker(stdout: &str) -> (String, Option<u64>) {
    let mut kept = String::with_capacity(stdout.len());
    let mut peak = None;
    for line in stdout.lines() {
        match line.strip_prefix(PEAK_RSS_MARKER) {
            Some(v) => peak = v.trim().parse::<u64>().ok().or(peak),
            None => {
                kept.push_str(line);
                kept.push('\n');
            }
        }
    }
    (kept, peak)
}

/// The last `n` lines of `s`.
fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Invocation {
        Invocation::new("sh", ["-c", script])
    }

    #[test]
    fn output_is_captured_and_the_environment_changes_apply() {
        let mut inv = sh("echo \"a=$PB_SET b=${PB_GONE:-unset}\"");
        inv.env_set.push(("PB_SET".into(), "1".into()));
        inv.env_remove.push("PB_GONE".into());
        let got = run_captured(&inv, None).expect("sh runs");
        assert_eq!(got.stdout, "a=1 b=unset\n");
        assert_eq!(got.peak_rss_bytes, None);
        assert!(inv.display().starts_with("PB_SET=1 sh -c"), "{}", inv.display());
        let json = serde_json::to_value(&inv).expect("serializes");
        assert_eq!(json["command"], inv.display());
        assert_eq!(json["env_removed"], serde_json::json!(["PB_GONE"]));
    }

    #[test]
    fn a_failed_child_names_its_command_and_its_last_stderr_lines() {
        let script = "for i in $(seq 1 30); do echo line$i >&2; done; exit 3";
        let err = run_captured(&sh(script), None).expect_err("exit 3");
        let msg = err.to_string();
        assert!(msg.contains("sh -c") && msg.contains("exit status: 3"), "{msg}");
        assert!(
            msg.contains("line30") && msg.contains("line11") && !msg.contains("line10\n"),
            "{msg}"
        );
        let missing = run_captured(&Invocation::new("/nonexistent/peer-bench-prog", ["x"]), None);
        assert!(matches!(missing, Err(PeerBenchError::Spawn { .. })), "{missing:?}");
    }

    #[test]
    fn the_marker_line_is_taken_out_of_the_output() {
        let (kept, peak) = take_marker("RESULT a b x=1\nPEER_BENCH_PEAK_RSS_KIB=2048\n");
        assert_eq!((kept.as_str(), peak), ("RESULT a b x=1\n", Some(2048)));
        assert_eq!(take_marker("no marker\n"), ("no marker\n".to_string(), None));
    }

    /// `sh` as the wrapper that prints a marker, standing in for a binary that calls [`run_as_wrapper`]: the
    /// marker becomes the peak, in bytes.
    #[test]
    fn a_wrapper_s_marker_becomes_the_peak() {
        let wrapper = Invocation::new("sh", ["-c", "\"$@\"; echo PEER_BENCH_PEAK_RSS_KIB=4096", "wrap"]);
        let got = run_captured(&Invocation::new("echo", ["hello"]), Some(&wrapper)).expect("runs");
        assert_eq!(got.stdout, "hello\n");
        assert_eq!(got.peak_rss_bytes, Some(4096 * 1024));
    }

    /// The kernel's figure for a child that fills a 64 MiB buffer (`dd` reads into one block of that size).
    #[test]
    fn the_children_s_peak_sees_a_large_child() {
        let before = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN)
            .expect("getrusage")
            .max_rss();
        let code = run_as_wrapper(
            &"dd".into(),
            &["if=/dev/zero", "of=/dev/null", "bs=64M", "count=1", "status=none"].map(OsString::from),
        )
        .expect("dd runs");
        assert_eq!(code, 0);
        let after = nix::sys::resource::getrusage(nix::sys::resource::UsageWho::RUSAGE_CHILDREN)
            .expect("getrusage")
            .max_rss();
        assert!(after >= 64 * 1024, "peak {after} KiB (before {before})");
    }
}
