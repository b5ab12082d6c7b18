//! Early stopping on a validation score where lower is better (a loss, or a negated accuracy), saved in
//! checkpoints so that a resumed run stops where an uninterrupted one would.

use serde::{Deserialize, Serialize};

/// What early stopping decided after an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// A new best score: keep these weights.
    Improved,
    /// No improvement, patience left.
    Wait,
    /// No improvement for `patience` epochs: stop.
    Stop,
}

/// The early-stopping tracker (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlyStopping {
    /// Epochs without improvement before stopping.
    pub patience: usize,
    /// The best score so far (lower is better).
    pub best: Option<f64>,
    /// The (0-based) epoch of the best score.
    pub best_epoch: usize,
    /// Epochs since the best.
    pub bad_epochs: usize,
}

impl EarlyStopping {
    /// A fresh tracker.
    pub fn new(patience: usize) -> EarlyStopping {
        EarlyStopping {
            patience,
            best: None,
            best_epoch: 0,
            bad_epochs: 0,
        }
    }

    /// Records the score of `epoch` (0-based). A NaN score never improves.
    pub fn update(&mut self, epoch: usize, score: f64) -> Verdict {
        if self.best.is_none_or(|b| score < b) {
            self.best = Some(score);
            self.best_epoch = epoch;
            self.bad_epochs = 0;
            Verdict::Improved
        } else {
            self.bad_epochs += 1;
            if self.bad_epochs >= self.patience {
                Verdict::Stop
            } else {
                Verdict::Wait
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn early_stopping_waits_for_patience() {
        let mut e = EarlyStopping::new(2);
        assert_eq!(e.update(0, 1.0), Verdict::Improved);
        assert_eq!(e.update(1, 0.5), Verdict::Improved);
        assert_eq!(e.update(2, 0.6), Verdict::Wait);
        assert_eq!(e.update(3, 0.4), Verdict::Improved);
        assert_eq!(e.update(4, 0.4), Verdict::Wait);
        assert_eq!(e.update(5, 0.9), Verdict::Stop);
        assert_eq!((e.best, e.best_epoch), (Some(0.4), 3));
    }
}
