//! The process's resident-memory high-water mark (Linux `VmHWM`), for the figures that state peak memory: a
//! training step, a fuzz run, a full-size scene. `None` where the kernel does not expose it.

/// The peak resident set size of this process so far, in bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line
        .trim_start_matches("VmHWM:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

/// Resets the high-water mark to the current resident size (writes `5` to `/proc/self/clear_refs`), so a later
/// [`peak_rss_bytes`] measures one step alone. Returns whether the kernel took it.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_sees_a_large_allocation_and_resets() {
        let Some(before) = peak_rss_bytes() else {
            return; // not Linux: nothing to measure
        };
        let block = std::hint::black_box(vec![1u8; 64 << 20]);
        let after = peak_rss_bytes().expect("still readable");
        assert!(after >= before.max(64 << 20), "{before} -> {after}");
        drop(block);
        if reset_peak_rss() {
            let reset = peak_rss_bytes().expect("readable");
            assert!(reset < after, "the mark came down after the reset: {after} -> {reset}");
        }
    }
}
