//! Value parsers for command-line flags whose type alone admits nonsense: counts that must be positive, rates
//! that must be positive and finite, fractions that must lie in [0, 1). clap reports a refused value with the
//! flag's name before anything runs.

/// A count of at least 1 (`--batch 0` would divide the work into no batches).
pub(crate) fn positive_count(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("not a count: {e}")),
    }
}

/// A finite number above 0 (a learning rate, a duration).
pub(crate) fn positive_finite(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive finite number")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// `--split`: `paper` (the built-in protocol) or a manifest file (read when the command runs).
pub(crate) fn split_source(s: &str) -> Result<dlp_data::split_manifest::SplitSource, String> {
    if s.trim().is_empty() {
        return Err("give `paper` or a manifest file".into());
    }
    Ok(dlp_data::split_manifest::SplitSource::parse(s))
}

/// A share of the scenes in [0, 1).
pub(crate) fn fraction(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} is not in [0, 1)")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// A share in [0, 1].
pub(crate) fn share(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} is not in [0, 1]")),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// A batch size of at least 2 (batch norm needs two items).
pub(crate) fn batch_size(s: &str) -> Result<usize, String> {
    match positive_count(s)? {
        1 => Err("must be at least 2 (batch norm)".into()),
        n => Ok(n),
    }
}

/// An intent preset name: Table I's (`IntentConfig::preset`) or the dense model's (`DenseConfig::preset`).
pub(crate) fn intent_preset(s: &str) -> Result<String, String> {
    if intent::dense::DenseConfig::PRESETS.contains(&s) {
        return intent::dense::DenseConfig::preset(s)
            .map(|_| s.to_string())
            .map_err(|e| e.to_string());
    }
    intent::IntentConfig::preset(s).map(|_| s.to_string()).map_err(|e| {
        format!(
            "{e} (or the dense model's: {})",
            intent::dense::DenseConfig::PRESETS.join(", ")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsers_accept_the_sensible_and_refuse_the_rest() {
        assert_eq!(positive_count("3"), Ok(3));
        for bad in ["0", "-1", "x", "1.5", ""] {
            assert!(positive_count(bad).is_err(), "{bad}");
        }
        assert_eq!(positive_finite("1e-3"), Ok(1e-3));
        for bad in ["0", "-1", "NaN", "inf", "x"] {
            assert!(positive_finite(bad).is_err(), "{bad}");
        }
        assert_eq!(fraction("0"), Ok(0.0));
        assert_eq!(fraction("0.2"), Ok(0.2));
        for bad in ["1", "-0.5", "2", "NaN", "x"] {
            assert!(fraction(bad).is_err(), "{bad}");
        }
    }
}
