//! What machine a figure was measured on: every benchmark line names its CPU, since the machines of one kind
//! come with different CPUs and a speed figure means little without it.

/// The CPU's model name with its family and model numbers (Linux `/proc/cpuinfo`, the first processor's), e.g.
/// `AMD EPYC (family 25 model 1)`, or `"unknown CPU"` where it cannot be read. The numbers tell apart CPUs that
/// a virtual machine names alike: "AMD EPYC" is Zen 3 as family 25 model 1 and Zen 4 as family 25 model 17.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| describe(&text))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// The first `model name` of a `/proc/cpuinfo` text, followed by the first `cpu family` and `model` numbers
/// where both are given.
fn describe(cpuinfo: &str) -> Option<String> {
    let name = field(cpuinfo, "model name").filter(|v| !v.is_empty())?;
    match (field(cpuinfo, "cpu family"), field(cpuinfo, "model")) {
        (Some(f), Some(m)) if !f.is_empty() && !m.is_empty() => Some(format!("{name} (family {f} model {m})")),
        _ => Some(name),
    }
}

/// The value of the first line whose key (the text before `:`, trimmed) is `key`.
fn field(cpuinfo: &str, key: &str) -> Option<String> {
    cpuinfo
        .lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim() == key)
        .map(|(_, v)| v.trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_model_name_is_read_with_its_family_and_model() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 85\n\
                    model name\t: Intel(R) Xeon(R) CPU @ 2.00GHz\nprocessor\t: 1\ncpu family\t: 7\nmodel\t\t: 1\n\
                    model name\t: other\n";
        assert_eq!(
            describe(text).as_deref(),
            Some("Intel(R) Xeon(R) CPU @ 2.00GHz (family 6 model 85)")
        );
        assert_eq!(describe("model name\t: AMD EPYC\n").as_deref(), Some("AMD EPYC"));
        assert_eq!(describe("processor : 0\ncpu family : 6\nmodel : 85\n"), None);
        assert_eq!(describe("model name\t:\n"), None);
        assert!(!cpu_model().is_empty());
    }
}
