//! The mutational engine: a seeded RNG, the mutations (byte-level and, for text
//! targets, token-level), the outcome features that decide which inputs join the
//! working corpus, and the corpus itself.

use rand::{Rng as _, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};
use std::collections::HashSet;
use std::hash::{DefaultHasher, Hash, Hasher};

/// The engine's deterministic RNG (`ChaCha8`, seeded per target from `--seed` and the
/// target's name, so that one target's inputs do not depend on which others run).
#[derive(Debug, Clone)]
pub struct Rng(ChaCha8Rng);

impl Rng {
    /// The RNG of target `name` for run seed `seed`.
    pub fn for_target(seed: u64, name: &str) -> Self {
        let mut h = Sha256::new();
        h.update(seed.to_le_bytes());
        h.update(name.as_bytes());
        Self(ChaCha8Rng::from_seed(h.finalize().into()))
    }

    /// A uniform index in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { self.0.random_range(0..n) }
    }

    /// True with probability `1 / n`.
    pub fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }

    /// A random byte.
    pub fn byte(&mut self) -> u8 {
        self.0.next_u32() as u8
    }

    /// A random `u64`.
    pub fn u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// A random element of a non-empty slice.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// What kind of bytes a target reads: binary inputs get byte mutations only, text
/// inputs mostly token mutations (and some byte mutations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Binary formats (CDR, MCAP, safetensors).
    Binary,
    /// UTF-8 text (TOML files, `--set` arguments).
    Text,
}

/// The outcome of one input, as a set of features (hashes of normalised strings: an
/// error kind, `ok`, a count bucket, ...). An input whose outcome has a feature the
/// target has not seen yet joins the working corpus: a cheap stand-in for coverage,
/// which a stable toolchain cannot instrument for a fuzzer.
#[derive(Debug, Default, Clone)]
pub struct Outcome {
    features: Vec<u64>,
    /// The normalised texts too (`seg-fuzz repro --show`).
    texts: Option<Vec<String>>,
}

impl Outcome {
    /// An outcome that also keeps the normalised texts of its features.
    pub fn showing() -> Self {
        Self { features: Vec::new(), texts: Some(Vec::new()) }
    }

    /// Records a feature: `text` normalised (see [`normalise`]) and hashed.
    pub fn add(&mut self, text: &str) {
        let mut h = DefaultHasher::new();
        let n = normalise(text);
        n.hash(&mut h);
        self.features.push(h.finish());
        if let Some(t) = self.texts.as_mut() {
            t.push(n);
        }
    }

    /// The normalised texts (only for [`Self::showing`]).
    pub fn texts(&self) -> &[String] {
        self.texts.as_deref().unwrap_or_default()
    }

    /// Records an error's message as a feature.
    pub fn error(&mut self, what: &str, e: &dyn std::fmt::Display) {
        self.add(&format!("{what}: {e}"));
    }

    /// The value of `r`, or `None` with its error recorded as a feature (`what: error`):
    /// a target stops at the first step that refuses its input.
    pub fn ok<T, E: std::fmt::Display>(&mut self, what: &str, r: Result<T, E>) -> Option<T> {
        r.map_err(|e| self.error(what, &e)).ok()
    }

    /// Records `what` with a small count, bucketed (0, 1, 2, 3-4, 5-8, ...).
    pub fn count(&mut self, what: &str, n: usize) {
        let bucket = if n < 3 { n } else { usize::BITS as usize - (n - 1).leading_zeros() as usize + 1 };
        self.add(&format!("{what} count bucket {bucket}"));
    }

    /// Forgets the features (to reuse the allocation for the next input).
    pub fn clear(&mut self) {
        self.features.clear();
        if let Some(t) = self.texts.as_mut() {
            t.clear();
        }
    }

    /// The features recorded.
    pub fn features(&self) -> &[u64] {
        &self.features
    }
}

/// A message reduced to its kind: source snippet lines (`  |`, `3 | text`, carets) are
/// dropped, runs of digits that start a word become `#`, text in backticks, double
/// quotes or square brackets becomes `_`, paths (`/...` words) become `/_`, and it is cut
/// at 120 characters. `input truncated at byte 12: f64 needs 8 bytes` ->
/// `input truncated at byte #: f64 needs # bytes`.
pub fn normalise(text: &str) -> String {
    let mut out = String::with_capacity(text.len().min(160));
    for line in text.lines() {
        let t = line.trim_start();
        let snippet = t.starts_with('|')
            || (t.starts_with(|c: char| c.is_ascii_digit())
                && t.trim_start_matches(|c: char| c.is_ascii_digit()).trim_start().starts_with('|'))
            || (!t.is_empty() && t.chars().all(|c| matches!(c, '^' | ' ' | '|' | '-')));
        if snippet {
            continue;
        }
        if !out.is_empty() {
            out.push('\n');
        }
        // Quoted text is the input's own (names, values), and may hold quotes itself:
        // everything from the first to the last backtick (or double quote) goes.
        let mut line = line.to_owned();
        for q in ['`', '"'] {
            if let (Some(a), Some(b)) = (line.find(q), line.rfind(q))
                && b > a
            {
                line.replace_range(a..=b, if q == '`' { "`_`" } else { "\"_\"" });
            }
        }
        normalise_line(&line, &mut out);
        if out.len() >= 120 {
            break;
        }
    }
    out
}

fn normalise_line(text: &str, out: &mut String) {
    let mut chars = text.chars().peekable();
    let mut prev_alnum = false;
    while let Some(c) = chars.next() {
        if out.len() >= 120 {
            break;
        }
        match c {
            '`' | '"' | '[' => {
                let close = if c == '[' { ']' } else { c };
                for d in chars.by_ref() {
                    if d == close {
                        break;
                    }
                }
                out.push(c);
                out.push('_');
                out.push(close);
                prev_alnum = false;
            }
            '/' if !prev_alnum => {
                while chars.peek().is_some_and(|d| !d.is_whitespace() && !matches!(d, ':' | ',' | ')')) {
                    chars.next();
                }
                out.push_str("/_");
                prev_alnum = false;
            }
            c if c.is_ascii_alphanumeric() && !prev_alnum && hex_word(c, chars.clone()) => {
                // A hex number (a CRC, a hash): `FEA31245`.
                while chars.peek().is_some_and(char::is_ascii_alphanumeric) {
                    chars.next();
                }
                out.push('#');
                prev_alnum = true;
            }
            c if c.is_ascii_digit() && !prev_alnum => {
                while chars.peek().is_some_and(|d| d.is_ascii_alphanumeric() || *d == '.' || *d == '_') {
                    chars.next();
                }
                out.push('#');
                prev_alnum = true;
            }
            c => {
                out.push(c);
                prev_alnum = c.is_alphanumeric() || c == '_';
            }
        }
    }
}

/// Whether the word starting with `first` (then `rest`) is a hex number of 4 or more
/// digits with at least one decimal digit.
fn hex_word(first: char, rest: impl Iterator<Item = char>) -> bool {
    if !first.is_ascii_hexdigit() {
        return false;
    }
    let (mut len, mut digit) = (1, first.is_ascii_digit());
    for c in rest.take_while(char::is_ascii_alphanumeric) {
        if !c.is_ascii_hexdigit() {
            return false;
        }
        digit |= c.is_ascii_digit();
        len += 1;
    }
    len >= 4 && digit
}

/// Interesting byte values.
const BYTES: &[u8] = &[0, 1, 2, 0x7f, 0x80, 0xff, 0xfe, 0x20, b'0', 0x10, 0x40, b'\n'];
/// Interesting 16-bit values.
const U16S: &[u16] = &[0, 1, 0x7f, 0x80, 0xff, 0x100, 0x7fff, 0x8000, 0xfffe, 0xffff];
/// Interesting 32-bit values: the edges of lengths and counts.
const U32S: &[u32] = &[
    0,
    1,
    2,
    3,
    4,
    7,
    8,
    16,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
];
/// Interesting 64-bit values.
const U64S: &[u64] = &[
    0,
    1,
    8,
    0xffff_ffff,
    0x1_0000_0000,
    0x7fff_ffff_ffff_ffff,
    0x8000_0000_0000_0000,
    0xffff_ffff_ffff_fffe,
    u64::MAX,
    1 << 40,
];

/// Numbers that text mutations put where a number was.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "0.5",
    "-0.0",
    "1e309",
    "-1e309",
    "1e-400",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "255",
    "256",
    "65535",
    "65536",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775808",
    "-9223372036854775809",
    "18446744073709551615",
    "18446744073709551616",
    "1_000",
    "0x10",
    "0o7",
    "0b1",
    "1.",
    ".5",
    "1e",
    "86400",
    "86401",
];

/// The tokens every text target's dictionary starts with (TOML syntax and values).
pub const TEXT_TOKENS: &[&str] = &[
    "[",
    "]",
    "{",
    "}",
    "[[",
    "]]",
    "=",
    "\"",
    "'",
    "\"\"\"",
    "'''",
    ".",
    ",",
    "\n",
    "#",
    " ",
    "\t",
    "\r\n",
    "\\",
    "\\u0000",
    "\\n",
    "inf",
    "nan",
    "-1",
    "1e309",
    "true",
    "false",
    "0",
    "\"\"",
    "[]",
    "{}",
    "1979-05-27T07:32:00Z",
    "=\"",
    "\u{feff}",
    "\u{0}",
    "é",
    "{name}",
    "{node}",
    "{run_dir}",
    "{namespace}",
    "{timestamp}",
    "{x}",
    "{{",
    "}}",
];

/// Mutations of one input.
#[derive(Debug)]
pub struct Mutator<'a> {
    /// The target's RNG.
    pub rng: &'a mut Rng,
    /// Tokens for insertions and replacements (binary and text).
    pub dict: &'a [Vec<u8>],
    /// Longest input made.
    pub max_len: usize,
}

impl Mutator<'_> {
    /// Writes a mutant of `input` into `out`: 1 to 8 stacked mutations (byte-level for
    /// binary targets; token-level three times in four for text targets). `other` is
    /// another corpus entry, for splicing.
    pub fn mutate(&mut self, input: &[u8], other: &[u8], kind: InputKind, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(input);
        let mut n = 1;
        while n < 8 && self.rng.one_in(2) {
            n += 1;
        }
        for _ in 0..n {
            if kind == InputKind::Text && !self.rng.one_in(4) {
                self.text_op(out, other);
            } else {
                self.byte_op(out, other);
            }
        }
        out.truncate(self.max_len);
    }

    /// An offset in `0..len`, aligned to `align` half of the time (CDR aligns
    /// primitives to their size, relative to the 4-byte header).
    fn offset(&mut self, len: usize, width: usize) -> Option<usize> {
        if len < width {
            return None;
        }
        let at = self.rng.below(len - width + 1);
        Some(if self.rng.one_in(2) { at - at % width } else { at })
    }

    /// One byte-level mutation.
    pub fn byte_op(&mut self, buf: &mut Vec<u8>, other: &[u8]) {
        let len = buf.len();
        match self.rng.below(16) {
            0 if len > 0 => {
                let at = self.rng.below(len);
                buf[at] ^= 1 << self.rng.below(8);
            }
            1 if len > 0 => {
                let at = self.rng.below(len);
                buf[at] = *self.rng.pick(BYTES);
            }
            2 => {
                if let Some(at) = self.offset(len, 2) {
                    let v = *self.rng.pick(U16S);
                    buf[at..at + 2].copy_from_slice(&v.to_le_bytes());
                }
            }
            3 | 4 => {
                if let Some(at) = self.offset(len, 4) {
                    let v = match self.rng.below(4) {
                        0 => (len as u32).wrapping_add(self.rng.below(9) as u32).wrapping_sub(4),
                        _ => *self.rng.pick(U32S),
                    };
                    buf[at..at + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
            5 => {
                if let Some(at) = self.offset(len, 8) {
                    let v = match self.rng.below(4) {
                        0 => len as u64,
                        _ => *self.rng.pick(U64S),
                    };
                    buf[at..at + 8].copy_from_slice(&v.to_le_bytes());
                }
            }
            6 => {
                // Small arithmetic on a u8 or u32.
                let delta = self.rng.below(71) as i64 - 35;
                if self.rng.one_in(2) {
                    if let Some(at) = self.offset(len, 4) {
                        let v = u32::from_le_bytes([buf[at], buf[at + 1], buf[at + 2], buf[at + 3]]);
                        buf[at..at + 4].copy_from_slice(&(v.wrapping_add(delta as u32)).to_le_bytes());
                    }
                } else if len > 0 {
                    let at = self.rng.below(len);
                    buf[at] = buf[at].wrapping_add(delta as u8);
                }
            }
            7 if len > 0 => {
                let at = self.rng.below(len);
                buf[at] = self.rng.byte();
            }
            8 => {
                // Insert a run of random bytes, or of one repeated byte.
                let most = if self.rng.one_in(8) { 256 } else { 16 };
                let n = 1 + self.rng.below(most);
                let at = self.rng.below(len + 1);
                let run: Vec<u8> = if self.rng.one_in(2) {
                    (0..n).map(|_| self.rng.byte()).collect()
                } else {
                    vec![*self.rng.pick(BYTES); n]
                };
                buf.splice(at..at, run);
            }
            9 if len > 0 => {
                let at = self.rng.below(len);
                let most = if self.rng.one_in(8) { 4096 } else { 16 };
                let n = 1 + self.rng.below((len - at).min(most));
                buf.drain(at..at + n);
            }
            10 if len > 0 => {
                // Duplicate a run in place or elsewhere.
                let from = self.rng.below(len);
                let n = 1 + self.rng.below((len - from).min(256));
                let run = buf[from..from + n].to_vec();
                let at = self.rng.below(len + 1);
                buf.splice(at..at, run);
            }
            11 if len > 1 => {
                // Copy a run over another place.
                let from = self.rng.below(len);
                let n = 1 + self.rng.below((len - from).min(64));
                let to = self.rng.below(len);
                let run = buf[from..from + n].to_vec();
                let end = (to + n).min(len);
                buf[to..end].copy_from_slice(&run[..end - to]);
            }
            12 if len > 0 => buf.truncate(self.rng.below(len)),
            13 if !other.is_empty() => {
                // Splice: a prefix of this input, a suffix of the other.
                let cut = self.rng.below(len + 1);
                let from = self.rng.below(other.len());
                buf.truncate(cut);
                buf.extend_from_slice(&other[from..]);
            }
            14 if !other.is_empty() => {
                // Insert a run of the other input.
                let from = self.rng.below(other.len());
                let n = 1 + self.rng.below((other.len() - from).min(512));
                let at = self.rng.below(len + 1);
                buf.splice(at..at, other[from..from + n].iter().copied());
            }
            15 if !self.dict.is_empty() => {
                let token = self.rng.pick(self.dict).clone();
                if self.rng.one_in(2) || len < token.len() {
                    let at = self.rng.below(len + 1);
                    buf.splice(at..at, token);
                } else {
                    let at = self.rng.below(len - token.len() + 1);
                    buf[at..at + token.len()].copy_from_slice(&token);
                }
            }
            _ => {
                if len > 0 {
                    let at = self.rng.below(len);
                    buf[at] = self.rng.byte();
                } else {
                    buf.push(self.rng.byte());
                }
            }
        }
    }

    /// One token-level mutation of text (works on bytes; lines are `\n`-separated,
    /// words are runs of `[A-Za-z0-9_.+-]`).
    pub fn text_op(&mut self, buf: &mut Vec<u8>, other: &[u8]) {
        match self.rng.below(10) {
            0 | 1 => {
                // Insert a token at a random place, or after a space or newline.
                let Some(token) = self.token() else { return self.byte_op(buf, other) };
                let at = self.boundary(buf);
                buf.splice(at..at, token);
            }
            2 | 3 => {
                // Replace a word with a token.
                let Some((a, b)) = self.word(buf) else { return self.byte_op(buf, other) };
                let Some(token) = self.token() else { return };
                buf.splice(a..b, token);
            }
            4 => {
                // Replace a number with an interesting one.
                let numbers: Vec<(usize, usize)> = words(buf)
                    .filter(|&(a, b)| buf[a..b].iter().any(u8::is_ascii_digit) || &buf[a..b] == b"inf")
                    .collect();
                if numbers.is_empty() {
                    return self.byte_op(buf, other);
                }
                let (a, b) = *self.rng.pick(&numbers);
                let n = self.rng.pick(NUMBERS).as_bytes().to_vec();
                buf.splice(a..b, n);
            }
            5 => {
                // Duplicate a line.
                let lines = line_spans(buf);
                let (a, b) = *self.rng.pick(&lines);
                let line = buf[a..b].to_vec();
                let at = self.rng.pick(&lines).0;
                buf.splice(at..at, line);
            }
            6 => {
                // Delete a line.
                let lines = line_spans(buf);
                let (a, b) = *self.rng.pick(&lines);
                buf.drain(a..b);
            }
            7 => {
                // Swap two lines.
                let lines = line_spans(buf);
                let (i, j) = (self.rng.below(lines.len()), self.rng.below(lines.len()));
                let (x, y) = (lines[i.min(j)], lines[i.max(j)]);
                if x != y {
                    let mut s = buf[..x.0].to_vec();
                    s.extend_from_slice(&buf[y.0..y.1]);
                    s.extend_from_slice(&buf[x.1..y.0]);
                    s.extend_from_slice(&buf[x.0..x.1]);
                    s.extend_from_slice(&buf[y.1..]);
                    *buf = s;
                }
            }
            8 if !other.is_empty() => {
                // Insert a line of the other input.
                let lines = line_spans(other);
                let (a, b) = *self.rng.pick(&lines);
                let at = self.rng.pick(&line_spans(buf)).0;
                buf.splice(at..at, other[a..b].iter().copied());
            }
            _ => {
                // Replace a quoted string's content with a token.
                let quotes: Vec<usize> = buf.iter().enumerate().filter(|(_, c)| **c == b'"').map(|(i, _)| i).collect();
                if quotes.len() < 2 {
                    return self.byte_op(buf, other);
                }
                let i = self.rng.below(quotes.len() - 1);
                let (a, b) = (quotes[i] + 1, quotes[i + 1]);
                let Some(token) = self.token() else { return };
                buf.splice(a..b, token);
            }
        }
    }

    fn token(&mut self) -> Option<Vec<u8>> {
        if self.dict.is_empty() { None } else { Some(self.rng.pick(self.dict).clone()) }
    }

    /// A place to insert at: anywhere, or just after a space or newline.
    fn boundary(&mut self, buf: &[u8]) -> usize {
        if self.rng.one_in(2) {
            let spaces: Vec<usize> =
                buf.iter().enumerate().filter(|(_, c)| matches!(c, b' ' | b'\n')).map(|(i, _)| i + 1).collect();
            if !spaces.is_empty() {
                return *self.rng.pick(&spaces);
            }
        }
        self.rng.below(buf.len() + 1)
    }

    fn word(&mut self, buf: &[u8]) -> Option<(usize, usize)> {
        let all: Vec<(usize, usize)> = words(buf).collect();
        if all.is_empty() { None } else { Some(*self.rng.pick(&all)) }
    }
}

fn is_word(c: u8) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, b'_' | b'.' | b'+' | b'-')
}

/// Spans of the words of `buf`.
fn words(buf: &[u8]) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut i = 0;
    std::iter::from_fn(move || {
        while i < buf.len() && !is_word(buf[i]) {
            i += 1;
        }
        if i >= buf.len() {
            return None;
        }
        let a = i;
        while i < buf.len() && is_word(buf[i]) {
            i += 1;
        }
        Some((a, i))
    })
}

/// Spans of the lines of `buf`, each with its `\n`; at least one (possibly empty).
fn line_spans(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut a = 0;
    for (i, c) in buf.iter().enumerate() {
        if *c == b'\n' {
            out.push((a, i + 1));
            a = i + 1;
        }
    }
    if a < buf.len() || out.is_empty() {
        out.push((a, buf.len()));
    }
    out
}

/// Identifiers found in `text` (`[A-Za-z_][A-Za-z0-9_]*`, 2 to 40 characters), for a
/// text target's dictionary: the key names of its seed files.
pub fn identifiers(text: &str) -> Vec<String> {
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for w in text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')) {
        if (2..=40).contains(&w.len()) && w.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') && seen.insert(w)
        {
            out.push(w.to_owned());
        }
    }
    out
}

/// The working corpus of one target: the seeds, then every input that reached an
/// outcome feature not seen before (up to `max` entries).
#[derive(Debug)]
pub struct Corpus {
    entries: Vec<Vec<u8>>,
    seen: HashSet<u64>,
    max: usize,
}

impl Corpus {
    /// An empty corpus holding at most `max` entries.
    pub fn new(max: usize) -> Self {
        Self { entries: Vec::new(), seen: HashSet::new(), max }
    }

    /// Adds a seed (whatever its outcome).
    pub fn add_seed(&mut self, input: Vec<u8>, outcome: &Outcome) {
        self.seen.extend(outcome.features());
        self.entries.push(input);
    }

    /// Records the outcome of `input`; keeps the input if the outcome is new. Returns
    /// whether it was kept.
    pub fn offer(&mut self, input: &[u8], outcome: &Outcome) -> bool {
        let mut new = false;
        for f in outcome.features() {
            new |= self.seen.insert(*f);
        }
        if new && self.entries.len() < self.max {
            self.entries.push(input.to_vec());
            return true;
        }
        false
    }

    /// Entries.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Distinct outcome features seen.
    pub fn outcomes(&self) -> usize {
        self.seen.len()
    }

    /// Entry `i`.
    pub fn get(&self, i: usize) -> &[u8] {
        &self.entries[i]
    }
}

/// The first 16 hex digits of the SHA-256 of `bytes` (crash and corpus file names).
pub fn short_hash(bytes: &[u8]) -> String {
    seg_train::dataset::read::hex(&Sha256::digest(bytes)[..8])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalise_keeps_the_kind_and_drops_the_numbers() {
        assert_eq!(
            normalise("input truncated at byte 12: f64 needs 8 bytes, 3 left"),
            "input truncated at byte #: f64 needs # bytes, # left"
        );
        assert_eq!(normalise("unknown key `abc` in /tmp/x.toml: 3"), "unknown key `_` in /_: #");
        assert_eq!(normalise("no node `a`b` (nodes: x; or `graph`)"), "no node `_`)");
        assert_eq!(
            normalise("CRC failed (expected FFFF0000, got a72589a4), f64 u32 face"),
            "CRC failed (expected #, got #), f64 u32 face"
        );
        assert_eq!(normalise("\"quoted\" u32 [00, a3]"), "\"_\" u32 [_]");
        assert_eq!(
            normalise("TOML parse error at line 1, column 5\n  |\n1 | v = [1,\n  |     ^\ninvalid array"),
            "TOML parse error at line #, column #\ninvalid array"
        );
    }

    #[test]
    fn mutations_are_deterministic_and_bounded() {
        let dict = vec![b"tok".to_vec()];
        let run = |seed| {
            let mut rng = Rng::for_target(seed, "t");
            let mut out = Vec::new();
            let mut all = Vec::new();
            for i in 0..2000 {
                let input = format!("a = {i}\n[b]\nc = \"x\"\n").into_bytes();
                let mut m = Mutator { rng: &mut rng, dict: &dict, max_len: 64 };
                m.mutate(
                    &input,
                    b"other = 1\n",
                    if i % 2 == 0 { InputKind::Text } else { InputKind::Binary },
                    &mut out,
                );
                assert!(out.len() <= 64);
                all.push(out.clone());
            }
            all
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
        // Not the identity most of the time.
        let changed =
            run(3).iter().enumerate().filter(|(i, o)| **o != format!("a = {i}\n[b]\nc = \"x\"\n").into_bytes()).count();
        assert!(changed > 1800, "{changed}");
    }

    #[test]
    fn corpus_keeps_inputs_with_new_outcomes_only() {
        let mut c = Corpus::new(10);
        let mut a = Outcome::default();
        a.add("ok");
        c.add_seed(b"seed".to_vec(), &a);
        assert!(!c.offer(b"x", &a));
        let mut b = Outcome::default();
        b.add("error 12");
        assert!(c.offer(b"y", &b));
        let mut b2 = Outcome::default();
        b2.add("error 13");
        assert!(!c.offer(b"z", &b2), "same kind once normalised");
        assert_eq!((c.len(), c.outcomes()), (2, 2));
    }

    #[test]
    fn identifiers_are_key_names() {
        assert_eq!(
            identifiers("[graph]\nname = \"collect\"\ngrace_period_s = 10\n"),
            ["graph", "name", "collect", "grace_period_s"]
        );
    }
}
