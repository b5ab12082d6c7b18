//! A training run's per-epoch table (`log.csv`): a fixed header of named columns, one row of numbers per
//! finished epoch, rewritten whole and atomically after each row, so an interrupted run leaves a complete log of
//! the epochs it finished and a resumed run reloads it ([`CsvLog::load`]).

use std::path::{Path, PathBuf};

use fsio::write_atomic;

/// Why a log could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CsvLogError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file (or its folder).
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a log of this shape.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong (header, line number and content).
        message: String,
    },
}

/// A table of per-epoch numbers with a fixed header, kept in memory and rewritten to disk after each row.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvLog {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl CsvLog {
    /// An empty log that will live at `path` with these columns (nothing is written until the first row).
    pub fn new(path: &Path, header: &[&str]) -> Self {
        Self {
            path: path.to_path_buf(),
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Reads a log written by [`CsvLog::push`], checking its header and that every line holds one number per
    /// column.
    pub fn load(path: &Path, header: &[&str]) -> Result<Self, CsvLogError> {
        let format = |message: String| CsvLogError::Format {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|source| CsvLogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut lines = text.lines();
        let found: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        if found != header {
            return Err(format(format!("header {found:?}, expected {header:?}")));
        }
        let mut log = Self::new(path, header);
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
            let row = line
                .split(',')
                .map(|c| c.parse::<f64>())
                .collect::<Result<Vec<f64>, _>>()
                .map_err(|_| format(format!("line {} is not numbers: {line:?}", i + 2)))?;
            if row.len() != header.len() {
                return Err(format(format!(
                    "line {} has {} fields, expected {}",
                    i + 2,
                    row.len(),
                    header.len()
                )));
            }
            log.rows.push(row);
        }
        Ok(log)
    }

    /// Appends a row and rewrites the file.
    pub fn push(&mut self, row: Vec<f64>) -> Result<(), CsvLogError> {
        if row.len() != self.header.len() {
            return Err(CsvLogError::Format {
                path: self.path.clone(),
                message: format!("row of {} values for {} columns", row.len(), self.header.len()),
            });
        }
        self.rows.push(row);
        self.save()
    }

    /// Drops rows after the first `n` (a resumed run restarting from an earlier checkpoint) and rewrites the file.
    pub fn truncate(&mut self, n: usize) -> Result<(), CsvLogError> {
        self.rows.truncate(n);
        self.save()
    }

    fn save(&self) -> Result<(), CsvLogError> {
        let mut text = self.header.join(",");
        text.push('\n');
        for r in &self.rows {
            let cells: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
            text.push_str(&cells.join(","));
            text.push('\n');
        }
        write_atomic(&self.path, text.as_bytes()).map_err(|(path, source)| CsvLogError::Io { path, source })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The rows so far.
    pub fn rows(&self) -> &[Vec<f64>] {
        &self.rows
    }

    /// One column as (first column, this column) points, e.g. (epoch, loss).
    pub fn series(&self, column: &str) -> Result<Vec<(f64, f64)>, CsvLogError> {
        let Some(c) = self.header.iter().position(|h| h == column) else {
            return Err(CsvLogError::Format {
                path: self.path.clone(),
                message: format!("no column {column:?}"),
            });
        };
        Ok(self.rows.iter().map(|r| (r[0], r[c])).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_truncate_and_refusals() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("log.csv");
        let mut log = CsvLog::new(&path, &["epoch", "loss"]);
        log.push(vec![1.0, 0.5]).expect("push");
        log.push(vec![2.0, 0.25]).expect("push");
        assert!(log.push(vec![3.0]).is_err());
        let mut back = CsvLog::load(&path, &["epoch", "loss"]).expect("load");
        assert_eq!(back, log);
        assert_eq!(back.series("loss").expect("col"), vec![(1.0, 0.5), (2.0, 0.25)]);
        back.truncate(1).expect("truncate");
        assert_eq!(CsvLog::load(&path, &["epoch", "loss"]).expect("load").rows().len(), 1);
        assert!(CsvLog::load(&path, &["epoch", "other"]).is_err());
        std::fs::write(&path, "epoch,loss\n1,x\n").expect("write");
        let e = CsvLog::load(&path, &["epoch", "loss"])
            .expect_err("not numbers")
            .to_string();
        assert!(e.contains("line 2"), "{e}");
    }
}
