//! Seeded mutations of an input's bytes: flips, deletions, duplications, splices of tokens that parsers find hard
//! (extreme numbers, `NaN`, deep nesting, unbalanced brackets, long strings), and swaps of one JSON value for
//! another of another type.

use seeded::SplitMix64;

/// Tokens spliced into inputs.
const TOKENS: &[&[u8]] = &[
    b"\"",
    b"{",
    b"}",
    b"[",
    b"]",
    b":",
    b",",
    b"null",
    b"true",
    b"-",
    b"0",
    b"-0",
    b"1e309",
    b"-1e309",
    b"NaN",
    b"Infinity",
    b"1e-400",
    b"18446744073709551616",
    b"-9223372036854775809",
    b"4294967296",
    b"\"\"",
    b"[[[[[[[[[[[[[[[[",
    b"{\"a\":",
    b"\\u0000",
    b"\xff\xfe",
    b"&a [1, *a]",
    b"*a",
    b"!!binary",
    b"~",
    b"99999999999",
    b"1e12",
    b"-1e12",
];

/// A mutated copy of `input`: 1 to 8 random edits.
pub fn mutate(input: &[u8], rng: &mut SplitMix64) -> Vec<u8> {
    let mut out = input.to_vec();
    let edits = 1 + below(rng, 8);
    for _ in 0..edits {
        let len = out.len();
        let at = below(rng, len + 1);
        match below(rng, 6) {
            0 if len > 0 => {
                let i = below(rng, len);
                out[i] ^= 1 << below(rng, 8);
            }
            1 if len > 0 => {
                let n = 1 + below(rng, 64.min(len));
                let start = below(rng, len + 1 - n);
                out.drain(start..start + n);
            }
            2 if len > 0 => {
                let n = 1 + below(rng, 256.min(len));
                let start = below(rng, len + 1 - n);
                let chunk = out[start..start + n].to_vec();
                out.splice(at..at, chunk);
            }
            3 => {
                let t = TOKENS[below(rng, TOKENS.len())];
                out.splice(at..at, t.iter().copied());
            }
            4 => replace_number(&mut out, rng),
            _ => {
                let t = TOKENS[below(rng, TOKENS.len())];
                let end = (at + t.len()).min(len);
                out.splice(at..end, t.iter().copied());
            }
        }
    }
    out
}

/// Replaces one run of digits by a token (a number of another size, or a value of another type).
fn replace_number(out: &mut Vec<u8>, rng: &mut SplitMix64) {
    let digits: Vec<usize> = out
        .iter()
        .enumerate()
        .filter(|(_, b)| b.is_ascii_digit())
        .map(|(i, _)| i)
        .collect();
    if digits.is_empty() {
        return;
    }
    let mut start = digits[below(rng, digits.len())];
    while start > 0 && (out[start - 1].is_ascii_digit() || out[start - 1] == b'.') {
        start -= 1;
    }
    let mut end = start;
    while end < out.len() && (out[end].is_ascii_digit() || out[end] == b'.' || out[end] == b'e') {
        end += 1;
    }
    let t = TOKENS[below(rng, TOKENS.len())];
    out.splice(start..end, t.iter().copied());
}

/// A draw in `0..n` (`0` when `n` is 0).
pub fn below(rng: &mut SplitMix64, n: usize) -> usize {
    if n == 0 {
        0
    } else {
        (rng.next_u64() % n as u64) as usize
    }
}
