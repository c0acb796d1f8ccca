//! Structured mutations of valid files: random byte edits, truncations, numbers replaced by
//! huge, negative, non-finite or malformed ones, a byte-order mark, invalid UTF-8 and repeated
//! lines. Most inputs stay close enough to the format to reach deep into a parser.

use proptest::prelude::*;

/// Numbers that have broken parsers: limits of the integer types, values past them, non-finite
/// and negative ones, subnormals, and things that only look like numbers.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "-1",
    "0.5",
    "1.5",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "1099511627776",
    "9007199254740993",
    "18446744073709551616",
    "99999999999999999999999999",
    "00000000000000000001",
    "1.",
    ".",
    "-",
    "",
];

/// One edit of a file.
#[derive(Debug, Clone)]
enum Edit {
    /// XOR a byte with a mask.
    Flip(u32, u8),
    /// Insert a byte.
    Insert(u32, u8),
    /// Remove up to `n` bytes.
    Delete(u32, u8),
    /// Cut the file short.
    Truncate(u32),
    /// Replace a number (a run of digits with its sign, point and exponent) by one of [`NUMBERS`].
    Number(u32, u32),
    /// Put a UTF-8 byte-order mark in front.
    Bom,
    /// Insert a byte that is never valid UTF-8 alone (`FF`) or a lead byte without its tail.
    InvalidUtf8(u32, bool),
    /// Repeat a line (a duplicate box, section or key).
    RepeatLine(u32, u8),
}

impl Edit {
    fn apply(&self, bytes: &mut Vec<u8>) {
        let at = |i: &u32, len: usize| pick(*i, len);
        match self {
            Self::Flip(i, mask) if !bytes.is_empty() => {
                let k = at(i, bytes.len());
                bytes[k] ^= mask;
            }
            Self::Insert(i, b) => bytes.insert(at(i, bytes.len() + 1), *b),
            Self::Delete(i, n) if !bytes.is_empty() => {
                let k = at(i, bytes.len());
                let end = (k + usize::from(*n)).min(bytes.len());
                bytes.drain(k..end);
            }
            Self::Truncate(i) => bytes.truncate(at(i, bytes.len() + 1)),
            Self::Number(which, value) => {
                let spans = number_spans(bytes);
                if !spans.is_empty() {
                    let (start, end) = spans[pick(*which, spans.len())];
                    let value = NUMBERS[pick(*value, NUMBERS.len())].as_bytes();
                    bytes.splice(start..end, value.iter().copied());
                }
            }
            Self::Bom => {
                bytes.splice(0..0, *b"\xEF\xBB\xBF");
            }
            Self::InvalidUtf8(i, lone_lead) => {
                let b = if *lone_lead { 0xC3 } else { 0xFF };
                bytes.insert(at(i, bytes.len() + 1), b);
            }
            Self::RepeatLine(i, times) => {
                let lines: Vec<(usize, usize)> = line_spans(bytes);
                if !lines.is_empty() {
                    let (start, end) = lines[pick(*i, lines.len())];
                    let line = bytes[start..end].to_vec();
                    for _ in 0..*times % 4 + 1 {
                        bytes.splice(end..end, line.iter().copied());
                    }
                }
            }
            _ => {}
        }
    }
}

/// Position `i` of `len` (0 when there is none).
fn pick(i: u32, len: usize) -> usize {
    if len == 0 { 0 } else { i as usize % len }
}

/// `(start, end)` of every number-like run that holds a digit.
fn number_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let numeric = |b: u8| b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E');
    let mut spans = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if numeric(bytes[i]) {
            let start = i;
            while i < bytes.len() && numeric(bytes[i]) {
                i += 1;
            }
            if bytes[start..i].iter().any(u8::is_ascii_digit) {
                spans.push((start, i));
            }
        } else {
            i += 1;
        }
    }
    spans
}

/// `(start, end)` of every line, its newline included.
fn line_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'\n' {
            spans.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < bytes.len() {
        spans.push((start, bytes.len()));
    }
    spans
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        4 => (any::<u32>(), 1u8..).prop_map(|(i, m)| Edit::Flip(i, m)),
        2 => (any::<u32>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        2 => (any::<u32>(), 1u8..16).prop_map(|(i, n)| Edit::Delete(i, n)),
        1 => any::<u32>().prop_map(Edit::Truncate),
        5 => (any::<u32>(), any::<u32>()).prop_map(|(i, v)| Edit::Number(i, v)),
        1 => Just(Edit::Bom),
        1 => (any::<u32>(), any::<bool>()).prop_map(|(i, l)| Edit::InvalidUtf8(i, l)),
        1 => (any::<u32>(), any::<u8>()).prop_map(|(i, n)| Edit::RepeatLine(i, n)),
    ]
}

/// Inputs made from `seeds`: mostly a seed with up to 8 edits, sometimes random bytes.
pub fn inputs(seeds: Vec<Vec<u8>>) -> BoxedStrategy<Vec<u8>> {
    let mutated = (
        proptest::sample::select(seeds),
        proptest::collection::vec(edit(), 0..8),
    )
        .prop_map(|(mut bytes, edits)| {
            edits.iter().for_each(|e| e.apply(&mut bytes));
            bytes
        });
    prop_oneof![
        15 => mutated,
        1 => proptest::collection::vec(any::<u8>(), 0..512),
    ]
    .boxed()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_lines_are_found() {
        assert_eq!(number_spans(b"1,-2.5e3,x,-,7"), [(0, 1), (2, 8), (13, 14)]);
        assert_eq!(line_spans(b"a\nbc\nd"), [(0, 2), (2, 5), (5, 6)]);
        let mut bytes = b"1,2\n".to_vec();
        let last = NUMBERS.len() as u32 - 1;
        Edit::Number(0, last).apply(&mut bytes);
        assert_eq!(bytes, b",2\n");
        Edit::RepeatLine(0, 0).apply(&mut bytes);
        assert_eq!(bytes, b",2\n,2\n");
    }
}
