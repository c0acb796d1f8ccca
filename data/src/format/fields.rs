//! Field-level parsing shared by the text formats: splitting a line into fields, and numbers,
//! frames and boxes as TrackEval reads them. Errors are plain messages; the callers add the file
//! and the line.

use std::path::Path;

use crate::error::{DataError, Result};
use crate::geometry::BBox;

/// Parses each non-blank line of `text` with `row`, which gets the line's fields (at least
/// `min_fields` of them); errors carry the file and line.
pub(crate) fn parse_rows<T>(
    text: &str,
    path: &Path,
    min_fields: usize,
    mut row: impl FnMut(&[&str]) -> std::result::Result<T, String>,
) -> Result<Vec<T>> {
    let mut out = Vec::with_capacity(text.len() / 40);
    let mut fields: Vec<&str> = Vec::with_capacity(16);
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        split_fields(line, &mut fields);
        if fields.len() < min_fields {
            let msg = format!(
                "expected at least {min_fields} fields, found {}",
                fields.len()
            );
            return Err(DataError::parse(path, i + 1, msg));
        }
        out.push(row(&fields).map_err(|m| DataError::parse(path, i + 1, m))?);
    }
    Ok(out)
}

/// Splits a line into fields: on commas when it has any (fields trimmed), else on white space.
pub(crate) fn split_fields<'a>(line: &'a str, fields: &mut Vec<&'a str>) {
    fields.clear();
    if line.contains(',') {
        fields.extend(line.split(',').map(str::trim));
    } else {
        fields.extend(line.split_ascii_whitespace());
    }
}

/// Parses a frame number numbered from `first` (1 for MOTChallenge, 0 for JRDB), at most
/// `u32::MAX`.
pub(crate) fn parse_frame(s: &str, first: u32) -> std::result::Result<u32, String> {
    let frame = parse_int(s).map_err(|m| format!("frame: {m}"))?;
    u32::try_from(frame)
        .ok()
        .filter(|&v| v >= first)
        .ok_or_else(|| {
            format!(
                "frame {frame} is out of range: frames are numbered from {first} to {}",
                u32::MAX
            )
        })
}

/// Parses `x, y, w, h`, requiring finite values and a non-negative size.
pub(crate) fn parse_box(f: &[&str]) -> std::result::Result<BBox, String> {
    let mut v = [0.0; 4];
    for (k, (slot, s)) in v.iter_mut().zip(f).enumerate() {
        *slot = parse_float(s).map_err(|m| format!("{}: {m}", ["x", "y", "width", "height"][k]))?;
    }
    if v[2] < 0.0 || v[3] < 0.0 {
        return Err(format!("negative box size {}×{}", v[2], v[3]));
    }
    Ok(BBox::new(v[0], v[1], v[2], v[3]))
}

/// Parses a finite number.
pub(crate) fn parse_float(s: &str) -> std::result::Result<f64, String> {
    if let Some(v) = parse_plain_decimal(s) {
        return Ok(v);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("non-finite number `{s}`")),
        Err(_) => Err(format!("not a number: `{s}`")),
    }
}

/// Fast path for the common `[-]digits[.digits]` with at most 15 significant digits: the
/// mantissa and `10^k` (k ≤ 15) are exact in `f64`, so one division gives the correctly rounded
/// value, the same as `str::parse` (Clinger's fast path). `None` for anything else.
fn parse_plain_decimal(s: &str) -> Option<f64> {
    const POW10: [f64; 16] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    ];
    let (neg, body) = match s.as_bytes() {
        [b'-', rest @ ..] => (true, rest),
        bytes => (false, bytes),
    };
    let (mut mantissa, mut digits, mut frac, mut seen_dot) = (0u64, 0usize, 0usize, false);
    for &b in body {
        match b {
            b'0'..=b'9' => {
                mantissa = mantissa * 10 + u64::from(b - b'0');
                digits += 1;
                frac += usize::from(seen_dot);
            }
            b'.' if !seen_dot => seen_dot = true,
            _ => return None,
        }
        if digits > 15 {
            return None;
        }
    }
    if digits == 0 {
        return None;
    }
    let v = mantissa as f64 / POW10[frac];
    Some(if neg { -v } else { v })
}

/// Parses an integer, also written as an integral float (`3.0`), as TrackEval's `int(float(x))`
/// accepts.
pub(crate) fn parse_int(s: &str) -> std::result::Result<i64, String> {
    if let Ok(v) = s.parse::<i64>() {
        return Ok(v);
    }
    let v = parse_float(s)?;
    if v.fract() != 0.0 || v.abs() > 9.0e15 {
        return Err(format!("not an integer: `{s}`"));
    }
    Ok(v as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn fast_decimal_path_agrees_with_std() {
        for s in [
            "0",
            "-0",
            "1",
            "113.84",
            "274.5",
            "57.307",
            "-1",
            "0.1",
            "3407.15",
            "123456789012345",
            "0.000000000000001",
            ".5",
            "5.",
            "-.25",
        ] {
            let want: f64 = s.parse().unwrap();
            assert_eq!(parse_float(s).unwrap().to_bits(), want.to_bits(), "{s}");
        }
        for s in [
            "1234567890123456",
            "1e3",
            "+1",
            "1.2.3",
            "-",
            ".",
            "",
            "0x1",
            "1_0",
        ] {
            assert_eq!(parse_plain_decimal(s), None, "{s}");
        }
    }

    proptest! {
        #[test]
        fn fast_decimal_path_is_exact(int in 0u64..10_000_000, frac in 0u64..100_000_000, neg: bool) {
            let s = format!("{}{int}.{frac}", if neg { "-" } else { "" });
            let want: f64 = s.parse().unwrap();
            prop_assert_eq!(parse_float(&s).unwrap().to_bits(), want.to_bits());
        }
    }
}
