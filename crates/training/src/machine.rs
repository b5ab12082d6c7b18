//! What machine a figure was measured on: every benchmark line names its CPU, since the machines of one kind
//! come with different CPUs and a speed figure means little without it.

/// The CPU's model name (Linux `/proc/cpuinfo`, the first `model name`), or `"unknown CPU"` where it cannot be
/// read.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| model_name(&text))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// The first `model name` of a `/proc/cpuinfo` text.
fn model_name(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .filter(|v| !v.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_model_name_is_read_and_its_absence_is_none() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.00GHz\n\
                    processor\t: 1\nmodel name\t: other\n";
        assert_eq!(model_name(text).as_deref(), Some("Intel(R) Xeon(R) CPU @ 2.00GHz"));
        assert_eq!(model_name("processor : 0\n"), None);
        assert_eq!(model_name("model name\t:\n"), None);
        assert!(!cpu_model().is_empty());
    }
}
