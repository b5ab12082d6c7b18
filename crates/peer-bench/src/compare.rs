//! Jobs of both sides, run in alternation, and the comparison of their figures: for each figure the best of the
//! rounds on each side, and the ratio, above 1 where ours is better.

use std::collections::BTreeMap;

use crate::child::{run_captured, Invocation};
use crate::result_line::{self, ResultLine};
use crate::PeerBenchError;

/// Which way a figure improves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Better {
    /// Throughput: more is better.
    Higher,
    /// Latency: less is better.
    Lower,
}

/// Where a figure is read: the first `RESULT` line of `mode` from the expected source, field `field`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Pick {
    /// The `RESULT` line's source word (`candle`, `torch`).
    pub source: String,
    /// The line's mode word.
    pub mode: String,
    /// The field that holds the figure.
    pub field: String,
}

impl Pick {
    /// A pick of `field` from the `source` line of `mode`.
    pub fn new(source: &str, mode: &str, field: &str) -> Pick {
        Pick {
            source: source.into(),
            mode: mode.into(),
            field: field.into(),
        }
    }
}

/// One figure of a job.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FigureSpec {
    /// Its name in the report (`intent CNN training step, 200 px, batch 32 (samples/s)`).
    pub name: String,
    /// Which way it improves.
    pub better: Better,
    /// Where our side prints it.
    pub ours: Pick,
    /// Where the peer prints it.
    pub peer: Pick,
    /// More fields shown beside it, read from the same lines when both print them (`bwd_ms`).
    pub extras: Vec<String>,
}

/// One run of each side that yields one or more figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Job {
    /// Our side's command.
    pub ours: Invocation,
    /// The peer's command.
    pub peer: Invocation,
    /// The figures read from their output.
    pub figures: Vec<FigureSpec>,
}

/// One side's reading of one figure in one round.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Reading {
    /// The figure.
    pub value: f64,
    /// The extra fields the line holds, by name.
    pub extras: BTreeMap<String, f64>,
    /// The process's peak resident set, bytes, where measured.
    pub peak_rss_bytes: Option<u64>,
    /// The line's `cpu` field, where it has one.
    pub cpu: Option<String>,
}

/// Every round of one figure, both sides.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// What was compared.
    pub spec: FigureSpec,
    /// Our readings, one per round.
    pub ours: Vec<Reading>,
    /// The peer's readings, one per round.
    pub peer: Vec<Reading>,
}

impl Row {
    /// The best of `readings` for this figure's direction.
    fn best<'a>(&self, readings: &'a [Reading]) -> Option<&'a Reading> {
        readings.iter().max_by(|a, b| match self.spec.better {
            Better::Higher => a.value.total_cmp(&b.value),
            Better::Lower => b.value.total_cmp(&a.value),
        })
    }

    /// Our best reading.
    pub fn best_ours(&self) -> Option<&Reading> {
        self.best(&self.ours)
    }

    /// The peer's best reading.
    pub fn best_peer(&self) -> Option<&Reading> {
        self.best(&self.peer)
    }

    /// Best against best, above 1 where ours is better (`ours / peer` for throughput, `peer / ours` for latency).
    pub fn ratio(&self) -> Option<f64> {
        let (o, p) = (self.best_ours()?.value, self.best_peer()?.value);
        Some(match self.spec.better {
            Better::Higher => o / p,
            Better::Lower => p / o,
        })
    }

    /// One side's pick, the extras, and that side's readings.
    fn side_mut(&mut self, side: Side) -> (&Pick, &[String], &mut Vec<Reading>) {
        match side {
            Side::Ours => (&self.spec.ours, &self.spec.extras, &mut self.ours),
            Side::Peer => (&self.spec.peer, &self.spec.extras, &mut self.peer),
        }
    }

    /// The smallest peak resident set each side reached over its rounds, bytes: `(ours, peer)`.
    pub fn peak_rss(&self) -> (Option<u64>, Option<u64>) {
        let min = |r: &[Reading]| r.iter().filter_map(|x| x.peak_rss_bytes).min();
        (min(&self.ours), min(&self.peer))
    }
}

/// Runs every job `rounds` times, alternating sides (round 1: job 1 ours, job 1 peer, job 2 ours, ...), so a
/// machine whose speed drifts shifts both sides alike; `wrapper` measures each process's peak memory (see
/// [`crate::child`]). `progress` hears each command before it starts. Any failed run, missing line or field stops
/// the comparison with an error naming the command.
pub fn run(
    jobs: &[Job],
    rounds: usize,
    wrapper: Option<&Invocation>,
    mut progress: impl FnMut(&str),
) -> Result<Vec<Row>, PeerBenchError> {
    let mut rows: Vec<Row> = jobs
        .iter()
        .flat_map(|j| j.figures.iter())
        .map(|spec| Row {
            spec: spec.clone(),
            ours: Vec::new(),
            peer: Vec::new(),
        })
        .collect();
    for _ in 0..rounds {
        let mut row = 0;
        for job in jobs {
            let n = job.figures.len();
            for (side, inv) in [(Side::Ours, &job.ours), (Side::Peer, &job.peer)] {
                let command = inv.display();
                progress(&command);
                let got = run_captured(inv, wrapper)?;
                let lines = parse_all(&got.stdout, &command)?;
                for r in &mut rows[row..row + n] {
                    let (pick, extras, readings) = r.side_mut(side);
                    let mut reading = read(&lines, pick, extras, &command)?;
                    reading.peak_rss_bytes = got.peak_rss_bytes;
                    readings.push(reading);
                }
            }
            row += n;
        }
    }
    Ok(rows)
}

#[derive(Clone, Copy)]
enum Side {
    Ours,
    Peer,
}

/// Every `RESULT` line of a run's output.
fn parse_all(stdout: &str, command: &str) -> Result<Vec<ResultLine>, PeerBenchError> {
    stdout
        .lines()
        .filter_map(|l| result_line::parse(l).map(|r| (l, r)))
        .map(|(l, r)| {
            r.map_err(|why| PeerBenchError::Malformed {
                command: command.into(),
                line: l.into(),
                why,
            })
        })
        .collect()
}

/// The figure `pick` names, and the extras its line holds.
fn read(lines: &[ResultLine], pick: &Pick, extras: &[String], command: &str) -> Result<Reading, PeerBenchError> {
    let line = lines
        .iter()
        .find(|l| l.source == pick.source && l.mode == pick.mode)
        .ok_or_else(|| PeerBenchError::NoResult {
            command: command.into(),
            source_word: pick.source.clone(),
            mode: pick.mode.clone(),
        })?;
    let value = line.number(&pick.field).map_err(|why| PeerBenchError::Malformed {
        command: command.into(),
        line: format!("RESULT {} {} ...", line.source, line.mode),
        why,
    })?;
    let extras = extras
        .iter()
        .filter_map(|k| line.number(k).ok().map(|v| (k.clone(), v)))
        .collect();
    Ok(Reading {
        value,
        extras,
        peak_rss_bytes: None,
        cpu: line.fields.get("cpu").cloned(),
    })
}

/// The rows as a Markdown table: figure, CPU, the peer's best and ours, the ratio ([`Row::ratio`]); the extras
/// of the best runs and the smallest peak resident sets (MB) of both sides in one more column.
pub fn markdown(rows: &[Row], peer_name: &str) -> String {
    let mut s =
        format!("| figure | CPU | {peer_name} | ours | ratio (above 1: ours better) | also ({peer_name} / ours) |\n");
    s.push_str("|---|---|---|---|---|---|\n");
    for r in rows {
        let (o, p) = (r.best_ours(), r.best_peer());
        let num = |x: Option<&Reading>| x.map_or("-".into(), |x| format_value(x.value));
        let cpu = o.and_then(|x| x.cpu.clone()).unwrap_or_else(|| "-".into());
        let ratio = r.ratio().map_or("-".into(), |v| format!("{v:.2}"));
        let mut also = Vec::new();
        for k in &r.spec.extras {
            let get = |x: Option<&Reading>| x.and_then(|x| x.extras.get(k)).copied();
            if let (Some(a), Some(b)) = (get(p), get(o)) {
                also.push(format!("{k} {} / {}", format_value(a), format_value(b)));
            }
        }
        if let (Some(ours), Some(peer)) = r.peak_rss() {
            also.push(format!(
                "peak RSS {:.0} / {:.0} MB",
                peer as f64 / 1e6,
                ours as f64 / 1e6
            ));
        }
        s.push_str(&format!(
            "| {} | {cpu} | {} | {} | {ratio} | {} |\n",
            r.spec.name,
            num(p),
            num(o),
            also.join("; ")
        ));
    }
    s
}

/// Four significant digits at most, two decimals at most.
fn format_value(v: f64) -> String {
    if v.abs() >= 1000.0 {
        format!("{v:.0}")
    } else if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A side that prints `RESULT <source> <mode> ...` lines with the values given, appending to a log file so the
    /// test sees the order of runs.
    fn side(log: &std::path::Path, tag: &str, lines: &str) -> Invocation {
        let script = format!("echo {tag} >> {}; printf '%s\\n' {lines}", log.display());
        Invocation::new("sh", ["-c", &script])
    }

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("peer-bench-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    fn figure(name: &str, better: Better, mode: &str, field: &str) -> FigureSpec {
        FigureSpec {
            name: name.into(),
            better,
            ours: Pick::new("candle", mode, field),
            peer: Pick::new("torch", mode, field),
            extras: vec!["bwd_ms".into()],
        }
    }

    #[test]
    fn rounds_alternate_sides_and_the_best_of_each_side_makes_the_ratio() {
        let d = dir("order");
        let log = d.join("order.log");
        let _ = std::fs::remove_file(&log);
        let jobs = vec![
            Job {
                ours: side(
                    &log,
                    "ours-train",
                    "'RESULT candle train samples_per_s=300 bwd_ms=60 cpu=\"X Y\"'",
                ),
                peer: side(
                    &log,
                    "peer-train",
                    "'noise' 'RESULT torch train samples_per_s=100 bwd_ms=80'",
                ),
                figures: vec![figure("train", Better::Higher, "train", "samples_per_s")],
            },
            Job {
                ours: side(
                    &log,
                    "ours-infer",
                    "'RESULT candle infer latency_ms=50' 'RESULT candle infer-cached latency_ms=20'",
                ),
                peer: side(&log, "peer-infer", "'RESULT torch infer latency_ms=100'"),
                figures: vec![
                    figure("rerun", Better::Lower, "infer", "latency_ms"),
                    FigureSpec {
                        ours: Pick::new("candle", "infer-cached", "latency_ms"),
                        ..figure("cached", Better::Lower, "infer", "latency_ms")
                    },
                ],
            },
        ];
        let mut heard = Vec::new();
        let rows = run(&jobs, 2, None, |c| heard.push(c.to_string())).expect("runs");
        let order = std::fs::read_to_string(&log).expect("log");
        assert_eq!(
            order.split_whitespace().collect::<Vec<_>>(),
            ["ours-train", "peer-train", "ours-infer", "peer-infer"].repeat(2)
        );
        assert_eq!(heard.len(), 8);
        assert_eq!(rows.len(), 3);
        assert!(rows.iter().all(|r| r.ours.len() == 2 && r.peer.len() == 2));
        assert_eq!(rows[0].ratio(), Some(3.0));
        assert_eq!(rows[1].ratio(), Some(2.0));
        assert_eq!(rows[2].ratio(), Some(5.0));
        let table = markdown(&rows, "PyTorch");
        assert!(
            table.contains("| train | X Y | 100.0 | 300.0 | 3.00 | bwd_ms 80.00 / 60.00 |"),
            "{table}"
        );
        assert!(table.contains("| cached | - | 100.0 | 20.00 | 5.00 |  |"), "{table}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn the_best_follows_the_figure_s_direction() {
        let reading = |v| Reading {
            value: v,
            extras: BTreeMap::new(),
            peak_rss_bytes: Some((v as u64) << 20),
            cpu: None,
        };
        let mut row = Row {
            spec: figure("f", Better::Higher, "m", "x"),
            ours: vec![reading(3.0), reading(5.0)],
            peer: vec![reading(2.0), reading(1.0)],
        };
        assert_eq!(row.ratio(), Some(2.5));
        assert_eq!(row.peak_rss(), (Some(3 << 20), Some(1 << 20)));
        row.spec.better = Better::Lower;
        assert_eq!(row.ratio(), Some(1.0 / 3.0));
    }

    #[test]
    fn a_missing_line_or_field_names_the_command() {
        let d = dir("missing");
        let log = d.join("x.log");
        let job = |ours_lines: &str| Job {
            ours: side(&log, "o", ours_lines),
            peer: side(&log, "p", "'RESULT torch train samples_per_s=1'"),
            figures: vec![figure("train", Better::Higher, "train", "samples_per_s")],
        };
        let err = run(&[job("'RESULT candle other samples_per_s=1'")], 1, None, |_| {}).expect_err("no line");
        assert!(
            matches!(&err, PeerBenchError::NoResult { mode, .. } if mode == "train"),
            "{err}"
        );
        assert!(err.to_string().contains("echo o"), "{err}");
        let err = run(&[job("'RESULT candle train samples_per_s=fast'")], 1, None, |_| {}).expect_err("text");
        assert!(err.to_string().contains("not a number"), "{err}");
        let err = run(&[job("'RESULT candle train x'")], 1, None, |_| {}).expect_err("malformed");
        assert!(err.to_string().contains("not key=value"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
