//! A small Rust lexer for the tidy checks: identifiers, punctuation (`::` as one token), literals; comments are
//! dropped; items under `#[cfg(test)]` can be skipped.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Ident,
    Punct,
    Literal,
    Lifetime,
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct Token<'a> {
    pub(crate) kind: Kind,
    pub(crate) text: &'a str,
    pub(crate) line: usize,
}

pub(crate) fn lex(src: &str) -> Vec<Token<'_>> {
    let b = src.as_bytes();
    let at = |i: usize| b.get(i).copied().unwrap_or(0);
    let (mut out, mut i, mut line) = (Vec::new(), 0, 1);
    while i < b.len() {
        let w = ident_end(b, i); // the end of a word (identifier, keyword, number) starting at `i`
        let word = &src[i..w];
        let hashes = b[w..].iter().take_while(|&&c| c == b'#').count();
        let char_width = || src[i + 1..].chars().next().map_or(1, char::len_utf8);
        let (kind, end) = match (at(i), at(i + 1)) {
            (c, _) if c.is_ascii_whitespace() => (None, i + 1),
            (b'/', b'/') => (None, b[i..].iter().position(|&c| c == b'\n').map_or(b.len(), |p| i + p)),
            (b'/', b'*') => (None, block_comment_end(b, i)),
            (b'"', _) => (Some(Kind::Literal), quoted_end(b, i + 1, b'"')),
            (b'\'', b'\\') => (Some(Kind::Literal), quoted_end(b, i + 1, b'\'')),
            (b'\'', _) if at(i + 1 + char_width()) == b'\'' => (Some(Kind::Literal), i + 2 + char_width()),
            (b'\'', _) => (Some(Kind::Lifetime), ident_end(b, i + 1)),
            (b':', b':') => (Some(Kind::Punct), i + 2),
            _ if w == i => (Some(Kind::Punct), i + 1),
            _ if matches!(word, "r" | "br" | "cr") && at(w + hashes) == b'"' => {
                (Some(Kind::Literal), raw_end(b, w + hashes + 1, hashes))
            }
            _ if matches!(word, "b" | "c") && at(w) == b'"' => (Some(Kind::Literal), quoted_end(b, w + 1, b'"')),
            _ if word == "b" && at(w) == b'\'' => (Some(Kind::Literal), quoted_end(b, w + 1, b'\'')),
            _ if word == "r" && hashes == 1 => (Some(Kind::Ident), ident_end(b, w + 1)), // `r#unsafe` is no keyword
            _ if at(i).is_ascii_digit() => (Some(Kind::Literal), w),
            _ => (Some(Kind::Ident), w),
        };
        if let Some(kind) = kind {
            out.push(Token {
                kind,
                text: &src[i..end],
                line,
            });
        }
        line += b[i..end].iter().filter(|&&c| c == b'\n').count();
        i = end;
    }
    out
}

pub(crate) fn ident_end(b: &[u8], i: usize) -> usize {
    let is_ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_' || c >= 0x80;
    (i..b.len()).find(|&j| !is_ident(b[j])).unwrap_or(b.len())
}

/// Past the `*/` closing the (nested) block comment at `i`.
pub(crate) fn block_comment_end(b: &[u8], mut i: usize) -> usize {
    let mut depth = 0;
    while i + 1 < b.len() {
        match &b[i..i + 2] {
            b"/*" => (depth, i) = (depth + 1, i + 2),
            b"*/" if depth == 1 => return i + 2,
            b"*/" => (depth, i) = (depth - 1, i + 2),
            _ => i += 1,
        }
    }
    b.len()
}

/// Past the closing `quote` of a literal whose body starts at `i` (backslash escapes).
pub(crate) fn quoted_end(b: &[u8], mut i: usize, quote: u8) -> usize {
    while i < b.len() && b[i] != quote {
        i += if b[i] == b'\\' { 2 } else { 1 };
    }
    (i + 1).min(b.len())
}

/// Past the `"` and `hashes` `#`s closing a raw string whose body starts at `i`.
pub(crate) fn raw_end(b: &[u8], i: usize, hashes: usize) -> usize {
    let closes = |j: usize| b[j] == b'"' && b[j + 1..].iter().take(hashes).filter(|&&c| c == b'#').count() == hashes;
    (i..b.len()).find(|&j| closes(j)).map_or(b.len(), |j| j + 1 + hashes)
}

/// The tokens outside items marked `#[cfg(test)]` (the unit tests); a `#![cfg(test)]` drops what follows.
pub(crate) fn non_test_tokens<'a>(toks: &[Token<'a>]) -> Vec<Token<'a>> {
    let at = |i: usize| toks.get(i).map_or("", |t| t.text);
    let (mut out, mut i) = (Vec::new(), 0);
    while i < toks.len() {
        let inner = at(i + 1) == "!";
        let a = i + 1 + usize::from(inner);
        if at(i) == "#" && (a..a + 6).map(at).eq(["[", "cfg", "(", "test", ")", "]"]) {
            if inner {
                break;
            }
            i = skip_item(toks, i);
        } else {
            out.push(toks[i]);
            i += 1;
        }
    }
    out
}

/// Past the item (or `{..}` group) starting at `i`: its attributes, then up to a `;` or the `}` closing its body.
pub(crate) fn skip_item(toks: &[Token<'_>], mut i: usize) -> usize {
    let mut depth = 0;
    while i < toks.len() {
        match toks[i].text {
            "(" | "[" | "{" => depth += 1,
            ")" | "]" => depth -= 1,
            "}" if depth == 1 => return i + 1,
            "}" => depth -= 1,
            ";" if depth == 0 => return i + 1,
            _ => {}
        }
        i += 1;
    }
    i
}
