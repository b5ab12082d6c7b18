//! Which device a pipeline computes on: `cpu` (the default everywhere) or `cuda` / `cuda:N` in a build with
//! `--features cuda`.
//!
//! ```
//! use training::device::DeviceSpec;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let spec: DeviceSpec = "cpu".parse()?;
//! assert!(spec.open()?.is_cpu());
//! assert_eq!("cuda:1".parse::<DeviceSpec>()?, DeviceSpec::Cuda(1));
//! assert!("gpu".parse::<DeviceSpec>().is_err());
//! # Ok(())
//! # }
//! ```

use std::fmt;
use std::str::FromStr;

use candle_core::Device;

/// A device named on a command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceSpec {
    /// The host CPU (the fast custom ops of `layers::ops` run here).
    #[default]
    Cpu,
    /// CUDA device `N` (`cuda` is `cuda:0`); needs a build with `--features cuda`.
    Cuda(usize),
}

/// Why a device could not be named or opened.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    /// The text names no device.
    #[error("unknown device {given:?}: expected cpu, cuda or cuda:N")]
    Unknown {
        /// What was given.
        given: String,
    },
    /// This binary was built without CUDA support.
    #[error("device {spec} needs a CUDA build: rebuild with `--features cuda` (e.g. `cargo run --release -p xtask --features cuda -- ...`)")]
    NotCompiled {
        /// The device asked for.
        spec: DeviceSpec,
    },
    /// The CUDA device could not be opened (no such device, no driver).
    #[error("cannot open device {spec}: {source}")]
    Open {
        /// The device asked for.
        spec: DeviceSpec,
        /// What candle said.
        source: candle_core::Error,
    },
}

impl fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSpec::Cpu => f.write_str("cpu"),
            DeviceSpec::Cuda(n) => write!(f, "cuda:{n}"),
        }
    }
}

impl FromStr for DeviceSpec {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let unknown = || DeviceError::Unknown { given: s.to_string() };
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" => Ok(DeviceSpec::Cpu),
            "cuda" => Ok(DeviceSpec::Cuda(0)),
            other => {
                let n = other.strip_prefix("cuda:").ok_or_else(unknown)?;
                n.parse::<usize>().map(DeviceSpec::Cuda).map_err(|_| unknown())
            }
        }
    }
}

impl DeviceSpec {
    /// Whether this build can open CUDA devices at all.
    pub const CUDA_COMPILED: bool = cfg!(feature = "cuda");

    /// Opens the device.
    pub fn open(&self) -> Result<Device, DeviceError> {
        match *self {
            DeviceSpec::Cpu => Ok(Device::Cpu),
            DeviceSpec::Cuda(_) if !Self::CUDA_COMPILED => Err(DeviceError::NotCompiled { spec: *self }),
            DeviceSpec::Cuda(n) => Device::new_cuda(n).map_err(|source| DeviceError::Open { spec: *self, source }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_every_form() {
        for (text, spec, shown) in [
            ("cpu", DeviceSpec::Cpu, "cpu"),
            (" CPU ", DeviceSpec::Cpu, "cpu"),
            ("cuda", DeviceSpec::Cuda(0), "cuda:0"),
            ("cuda:3", DeviceSpec::Cuda(3), "cuda:3"),
        ] {
            let got: DeviceSpec = text.parse().expect(text);
            assert_eq!(got, spec, "{text}");
            assert_eq!(got.to_string(), shown);
            assert_eq!(shown.parse::<DeviceSpec>().expect(shown), spec);
        }
        for bad in ["", "gpu", "cuda:", "cuda:-1", "cuda:x", "metal", "cuda0"] {
            let err = bad.parse::<DeviceSpec>().expect_err(bad);
            assert!(err.to_string().contains("expected cpu, cuda or cuda:N"), "{err}");
        }
    }

    #[test]
    fn cpu_opens() {
        assert!(DeviceSpec::Cpu.open().expect("cpu").is_cpu());
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_the_feature_says_how_to_build_it() {
        let err = DeviceSpec::Cuda(0).open().expect_err("no cuda in this build");
        assert!(matches!(err, DeviceError::NotCompiled { .. }), "{err:?}");
        assert!(err.to_string().contains("--features cuda"), "{err}");
    }
}
