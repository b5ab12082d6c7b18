//! Progress bars on stderr for long steps (hidden when stderr is not a terminal).

use indicatif::{ProgressBar, ProgressStyle};

/// Runs `work` behind a bar of `len` steps labelled `msg`, handing it the [`Ticker`] that advances the bar (from
/// any thread); the bar is cleared when `work` returns. For steps that report through a callback, such as
/// `dlp_data::Dataset::load_named_observed` (a full-size scene takes seconds to load, a folder of them minutes).
pub fn counted<T>(len: usize, msg: &str, work: impl FnOnce(&Ticker) -> T) -> T {
    let ticker = Ticker {
        bar: bar(len as u64, msg),
    };
    let out = work(&ticker);
    ticker.bar.finish_and_clear();
    out
}

/// Advances a [`counted`] bar, and prints notes above it.
pub struct Ticker {
    bar: ProgressBar,
}

impl Ticker {
    /// One more step done.
    pub fn tick(&self) {
        self.bar.inc(1);
    }

    /// One more step done, with a note for the user (printed on stderr, also when the bar is hidden).
    pub fn tick_noting(&self, note: Option<String>) {
        if let Some(note) = note {
            self.bar.suspend(|| eprintln!("{note}"));
        }
        self.bar.inc(1);
    }
}

/// A bar of `len` steps labelled `msg`.
pub fn bar(len: u64, msg: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}
