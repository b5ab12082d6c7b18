//! The instruction set the kernels of [`crate::ops`] run on. By default pulp's best for the CPU, detected at run
//! time: AVX-512 (`x86-64-v4`: Skylake-SP, Sapphire Rapids, Zen 4), else AVX2 + FMA (`x86-64-v3`), else scalar
//! code. Every kernel is written once over pulp's [`Simd`] trait, so the choice changes only the lane count.
//!
//! The choice can be forced, to compare AVX-512 with AVX2 on one machine or to test the kernels' lane logic on
//! any CPU: the `PP_SIMD` environment variable (`native`, `avx2`, `scalar`, `emulated16`), read at the first
//! kernel call, or [`set_choice`]. `emulated16` runs the 16-lane code paths (those of AVX-512) on pulp's portable
//! 512-bit emulation: slow, but it checks on an AVX2 machine the row tails, tile ends and widening rules that
//! AVX-512 takes.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::OnceLock;

use pulp::{Simd, WithSimd};

/// Which instruction set the kernels use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// pulp's best for this CPU (the default).
    Native,
    /// AVX2 + FMA even where AVX-512 is available (scalar where AVX2 is not).
    Avx2,
    /// Scalar code, one lane.
    Scalar,
    /// Portable code with AVX-512's 16 f32 lanes, on any CPU.
    Emulated16,
}

impl Choice {
    /// The choice named `s` (`native`, `avx2`, `scalar`, `emulated16`).
    pub fn parse(s: &str) -> Option<Choice> {
        match s {
            "native" => Some(Choice::Native),
            "avx2" => Some(Choice::Avx2),
            "scalar" => Some(Choice::Scalar),
            "emulated16" => Some(Choice::Emulated16),
            _ => None,
        }
    }

    fn code(self) -> u8 {
        match self {
            Choice::Native => 1,
            Choice::Avx2 => 2,
            Choice::Scalar => 3,
            Choice::Emulated16 => 4,
        }
    }

    fn from_code(c: u8) -> Option<Choice> {
        [Choice::Native, Choice::Avx2, Choice::Scalar, Choice::Emulated16]
            .into_iter()
            .find(|ch| ch.code() == c)
    }
}

/// 0: not chosen yet (the environment is read at the first call).
static CHOICE: AtomicU8 = AtomicU8::new(0);

/// The current choice: [`set_choice`]'s, else `PP_SIMD`'s, else [`Choice::Native`]. An unknown `PP_SIMD` value
/// counts as `native` (and is reported once on stderr).
pub fn choice() -> Choice {
    if let Some(c) = Choice::from_code(CHOICE.load(Ordering::Relaxed)) {
        return c;
    }
    let c = match std::env::var("PP_SIMD") {
        Ok(v) => Choice::parse(&v).unwrap_or_else(|| {
            eprintln!("PP_SIMD={v:?} is not one of native, avx2, scalar, emulated16: using native");
            Choice::Native
        }),
        Err(_) => Choice::Native,
    };
    // A concurrent `set_choice` wins over the environment.
    let _ = CHOICE.compare_exchange(0, c.code(), Ordering::Relaxed, Ordering::Relaxed);
    Choice::from_code(CHOICE.load(Ordering::Relaxed)).unwrap_or(c)
}

/// Forces the instruction set of every later kernel call in this process.
pub fn set_choice(c: Choice) {
    CHOICE.store(c.code(), Ordering::Relaxed);
}

/// The name of the instruction set the kernels run on now (`avx512`, `avx2`, `scalar`, `emulated16`, or
/// `native` off x86-64), for result lines.
pub fn name() -> &'static str {
    match choice() {
        Choice::Scalar => "scalar",
        Choice::Emulated16 => "emulated16",
        #[cfg(target_arch = "x86_64")]
        Choice::Avx2 => match pulp::x86::V3::try_new() {
            Some(_) => "avx2",
            None => "scalar",
        },
        #[cfg(target_arch = "x86_64")]
        Choice::Native => match native() {
            pulp::Arch::V4(_) => "avx512",
            pulp::Arch::V3(_) => "avx2",
            _ => "scalar",
        },
        #[cfg(not(target_arch = "x86_64"))]
        Choice::Native | Choice::Avx2 => "native",
    }
}

/// pulp's best for this CPU, detected once (a detection is a dozen feature tests; the kernels dispatch per plane
/// or per task, thousands of times a step).
fn native() -> pulp::Arch {
    static ARCH: OnceLock<pulp::Arch> = OnceLock::new();
    *ARCH.get_or_init(pulp::Arch::new)
}

/// Runs `op` on the chosen instruction set.
#[inline]
pub(crate) fn dispatch<Op: WithSimd>(op: Op) -> Op::Output {
    match choice() {
        Choice::Native => native().dispatch(op),
        #[cfg(target_arch = "x86_64")]
        Choice::Avx2 => match pulp::x86::V3::try_new() {
            Some(v3) => Simd::vectorize(v3, op),
            None => Simd::vectorize(pulp::Scalar::new(), op),
        },
        #[cfg(not(target_arch = "x86_64"))]
        Choice::Avx2 => native().dispatch(op),
        Choice::Scalar => Simd::vectorize(pulp::Scalar::new(), op),
        Choice::Emulated16 => Simd::vectorize(pulp::Scalar512b, op),
    }
}
