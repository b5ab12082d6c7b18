//! Structure-aware mutation of command lines. An input is the arguments joined by NUL bytes (no argument of a
//! real command line holds one); a mutation edits one argument's bytes, drops, repeats or swaps arguments, or
//! puts in a flag or a value that flag parsers find hard.

use seeded::SplitMix64;

use crate::mutate::{below, mutate};

/// Flags and values spliced into command lines.
const WORDS: &[&str] = &[
    "--",
    "-",
    "--help",
    "--seed",
    "--iters",
    "--scenes",
    "--minutes",
    "--epochs",
    "--batch",
    "--lr",
    "--split",
    "--lot",
    "--resume",
    "--restart",
    "--preset",
    "--json",
    "--out",
    "0",
    "1",
    "-1",
    "NaN",
    "inf",
    "1e309",
    "18446744073709551616",
    "0.9999999999999999",
    "paper",
    "",
    " ",
    "=",
    "--seed=",
    "/nonexistent",
];

/// The arguments of a NUL-joined command line.
pub fn split_argv(input: &[u8]) -> Vec<String> {
    if input.is_empty() {
        return Vec::new();
    }
    input
        .split(|&b| b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect()
}

/// The NUL-joined form of `args`.
pub fn join_argv<S: AsRef<str>>(args: &[S]) -> Vec<u8> {
    args.iter()
        .map(|a| a.as_ref().as_bytes())
        .collect::<Vec<_>>()
        .join(&0u8)
}

/// A mutated copy of the NUL-joined command line `input`: 1 to 4 edits of its arguments.
pub fn mutate_argv(input: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let mut args: Vec<Vec<u8>> = if input.is_empty() {
        Vec::new()
    } else {
        input.split(|&b| b == 0).map(<[u8]>::to_vec).collect()
    };
    for _ in 0..1 + below(rng, 4) {
        let n = args.len();
        let i = below(rng, n);
        match below(rng, 6) {
            0 if n > 0 => args[i] = mutate(&args[i], rng),
            1 if n > 1 => {
                args.remove(i);
            }
            2 if n > 0 => {
                let a = args[i].clone();
                args.insert(below(rng, n + 1), a);
            }
            3 if n > 1 => {
                let j = below(rng, n);
                args.swap(i, j);
            }
            4 if n > 0 => args[i] = word(rng),
            _ => {
                let w = word(rng);
                args.insert(below(rng, n + 1), w);
            }
        }
    }
    args.join(&0u8)
}

/// One of [`WORDS`].
fn word(rng: &mut SplitMix64) -> Vec<u8> {
    WORDS[below(rng, WORDS.len())].as_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argv_round_trips_and_mutants_stay_command_lines() {
        let line = ["train-intent", "--data", "fixtures/scenes", "--epochs", "2"];
        let joined = join_argv(&line);
        assert_eq!(split_argv(&joined), line);
        let mut rng = SplitMix64::new(3);
        let mut changed = 0;
        for _ in 0..100 {
            let m = split_argv(&mutate_argv(&joined, &mut rng));
            changed += usize::from(m != line);
            assert!(m.len() <= line.len() + 4, "{m:?}");
        }
        assert!(changed >= 90, "mutants differ from the input: {changed}");
    }
}
