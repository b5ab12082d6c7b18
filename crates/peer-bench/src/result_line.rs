//! The benchmark line format that both sides print: `RESULT <source> <mode> key=value ... cpu="<model>"`, one
//! figure per line, values unquoted or in double quotes (which may hold spaces).

use std::collections::BTreeMap;

/// One parsed `RESULT` line.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ResultLine {
    /// Who printed it (`candle`, `torch`).
    pub source: String,
    /// The figure's mode (`cnn-train`, `tf-infer-cached`, ...).
    pub mode: String,
    /// Every `key=value` pair, quotes removed.
    pub fields: BTreeMap<String, String>,
}

impl ResultLine {
    /// Field `key` as a finite number, or why not.
    pub fn number(&self, key: &str) -> Result<f64, String> {
        let raw = self.fields.get(key).ok_or_else(|| format!("no field `{key}`"))?;
        match raw.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) => Err(format!("field `{key}` is {v}, not a finite number")),
            Err(_) => Err(format!("field `{key}` is {raw:?}, not a number")),
        }
    }
}

/// `Some` for a line that starts with `RESULT` (after leading spaces): the parsed line, or why it is malformed
/// (fewer than two words after `RESULT`, a word without `=`, an unclosed quote, a key given twice). `None` for any
/// other line.
pub fn parse(line: &str) -> Option<Result<ResultLine, String>> {
    let rest = line.trim_start().strip_prefix("RESULT")?;
    if !rest.is_empty() && !rest.starts_with(char::is_whitespace) {
        return None; // `RESULTS ...` is not a result line
    }
    Some(parse_words(rest))
}

fn parse_words(rest: &str) -> Result<ResultLine, String> {
    let words = split_words(rest)?;
    let mut it = words.into_iter();
    let (Some(source), Some(mode)) = (it.next(), it.next()) else {
        return Err("a RESULT line needs a source and a mode".into());
    };
    let mut fields = BTreeMap::new();
    for word in it {
        let Some((key, value)) = word.split_once('=') else {
            return Err(format!("word {word:?} is not key=value"));
        };
        if key.is_empty() {
            return Err(format!("word {word:?} has an empty key"));
        }
        if fields.insert(key.to_string(), value.to_string()).is_some() {
            return Err(format!("key `{key}` is given twice"));
        }
    }
    Ok(ResultLine { source, mode, fields })
}

/// Words split at whitespace outside double quotes, the quotes removed.
fn split_words(s: &str) -> Result<Vec<String>, String> {
    let mut words = Vec::new();
    let mut word = String::new();
    let (mut quoted, mut in_word) = (false, false);
    for ch in s.chars() {
        match ch {
            '"' => {
                quoted = !quoted;
                in_word = true;
            }
            c if c.is_whitespace() && !quoted => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            c => {
                word.push(c);
                in_word = true;
            }
        }
    }
    if quoted {
        return Err("a quote is not closed".into());
    }
    if in_word {
        words.push(word);
    }
    Ok(words)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_sides_lines_parse_with_quoted_values() {
        let ours = "RESULT candle cnn-train size=200 batch=32 samples_per_s=306.24 peak_rss_mb=153 simd=avx2 \
                    cpu=\"AMD EPYC (family 25 model 1)\"";
        let r = parse(ours).expect("a RESULT line").expect("well formed");
        assert_eq!((r.source.as_str(), r.mode.as_str()), ("candle", "cnn-train"));
        assert_eq!(r.number("samples_per_s"), Ok(306.24));
        assert_eq!(r.fields["cpu"], "AMD EPYC (family 25 model 1)");
        assert_eq!(r.fields.len(), 6);
        let peer = parse("  RESULT torch tf-infer size=100 batch=1 threads=2 latency_ms=99.2")
            .expect("a RESULT line")
            .expect("well formed");
        assert_eq!(peer.number("latency_ms"), Ok(99.2));
    }

    #[test]
    fn other_lines_are_skipped_and_malformed_ones_say_why() {
        for other in ["", "epoch 3 loss=0.2", "RESULTS follow", "  note RESULT x y"] {
            assert_eq!(parse(other), None, "{other:?}");
        }
        for (bad, why) in [
            ("RESULT torch", "source and a mode"),
            ("RESULT torch cnn-fwd size=400 fast", "not key=value"),
            ("RESULT torch cnn-fwd =3", "empty key"),
            ("RESULT torch cnn-fwd cpu=\"Intel", "not closed"),
            ("RESULT torch cnn-fwd a=1 a=2", "twice"),
        ] {
            let err = parse(bad).expect("a RESULT line").expect_err(bad);
            assert!(err.contains(why), "{bad:?}: {err}");
        }
    }

    #[test]
    fn numbers_must_be_present_and_finite() {
        let r = parse("RESULT torch cnn-fwd a=1.5 b=NaN c=fast")
            .expect("a RESULT line")
            .expect("well formed");
        assert_eq!(r.number("a"), Ok(1.5));
        assert!(r.number("b").expect_err("NaN").contains("not a finite number"));
        assert!(r.number("c").expect_err("text").contains("not a number"));
        assert!(r.number("d").expect_err("absent").contains("no field `d`"));
    }
}
