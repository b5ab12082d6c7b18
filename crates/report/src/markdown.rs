//! Generated markdown with a hand-written tail: `docs/RESULTS.md` is written by `cargo xtask reproduce` down to
//! the [`HAND_WRITTEN`] line, and what a reader wrote below it survives every regeneration.

/// The line below which a generated document is written by hand and kept by every regeneration.
pub const HAND_WRITTEN: &str = "<!-- Below this line is hand-written: cargo xtask reproduce keeps it. -->";

/// The new document: the `generated` part (cut at a marker if it held one), the [`HAND_WRITTEN`] marker line,
/// then everything after the first marker line of the `old` document, byte for byte. Without an old document, or
/// with one that has no marker, nothing follows the marker.
pub fn keep_hand_written(old: Option<&str>, generated: &str) -> String {
    let ours = generated.split(HAND_WRITTEN).next().unwrap_or_default().trim_end();
    let tail = old
        .and_then(|o| o.split_once(HAND_WRITTEN))
        .and_then(|(_, t)| t.split_once('\n'));
    format!("{ours}\n\n{HAND_WRITTEN}\n{}", tail.map_or("", |(_, t)| t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regeneration_keeps_the_hand_written_tail_once() {
        let (m, new) = (HAND_WRITTEN, "# Results\n\nnew figures\n");
        // No old document, or one without a marker: the generated part, the marker, nothing after it.
        for old in [None, Some("# Results\n\nold figures\n")] {
            assert_eq!(
                keep_hand_written(old, new),
                format!("# Results\n\nnew figures\n\n{m}\n")
            );
        }
        // The tail after the old marker line is kept byte for byte; the old generated part is not.
        let tail = "\n## dlp-synth\n\nKnown gaps: seed 3 (0.97 m).\n\n  trailing  \n";
        let md = keep_hand_written(Some(&format!("# Results\n\nold figures\n\n{m}\n{tail}")), new);
        assert_eq!(md, format!("# Results\n\nnew figures\n\n{m}\n{tail}"));
        // Regenerating changes nothing and never duplicates the marker, even from generated text holding one.
        assert_eq!(keep_hand_written(Some(&md), new), md);
        let again = keep_hand_written(Some(&md), &format!("{new}\n{m}\nstray\n"));
        assert_eq!((again.matches(m).count(), again == md), (1, true));
    }
}
