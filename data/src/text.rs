//! Reading and writing whole text files: the one way every tool reads gt, results,
//! `seqinfo.ini` and JSON. A leading UTF-8 byte-order mark (which many Windows tools write) is
//! skipped, and invalid UTF-8 is an error naming the file and the line.

use std::path::Path;

use crate::durable::write_atomic;
use crate::error::{DataError, Result};

/// The UTF-8 encoding of U+FEFF, the byte-order mark.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Reads a whole text file, naming it in the error; see `decode_text`.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    decode_text(bytes, path)
}

/// The text of a file's bytes without a leading byte-order mark. Invalid UTF-8 is an error
/// naming `path` and the 1-based line of the first bad byte.
pub(crate) fn decode_text(mut bytes: Vec<u8>, path: &Path) -> Result<String> {
    if bytes.starts_with(BOM) {
        bytes.drain(..BOM.len());
    }
    String::from_utf8(bytes).map_err(|e| {
        let bytes = e.as_bytes();
        let at = e.utf8_error().valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        let column = 1 + at
            - bytes[..at]
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |p| p + 1);
        DataError::parse(
            path,
            line,
            format!(
                "invalid UTF-8 (byte {:#04x} at byte {column} of the line)",
                bytes[at]
            ),
        )
    })
}

/// Writes a whole text file atomically, creating the parent folders (see
/// [`write_atomic`]).
pub(crate) fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("d/seqinfo.ini")
    }

    #[test]
    fn a_leading_byte_order_mark_is_skipped() {
        let text = decode_text(b"\xEF\xBB\xBF[Sequence]\n".to_vec(), p()).unwrap();
        assert_eq!(text, "[Sequence]\n");
        // Only a leading one: elsewhere U+FEFF is a character of the text.
        let inner = decode_text(b"a\xEF\xBB\xBF".to_vec(), p()).unwrap();
        assert_eq!(inner, "a\u{feff}");
    }

    #[test]
    fn invalid_utf8_names_the_file_and_the_line() {
        let err = decode_text(b"1,1\n2,2\n3,\xFF,3\n".to_vec(), p()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "d/seqinfo.ini:3: invalid UTF-8 (byte 0xff at byte 3 of the line)"
        );
        let first = decode_text(b"\xEF\xBB\xBF\xC3".to_vec(), p()).unwrap_err();
        assert_eq!(
            first.to_string(),
            "d/seqinfo.ini:1: invalid UTF-8 (byte 0xc3 at byte 1 of the line)"
        );
    }

    #[test]
    fn read_text_reads_files_and_names_missing_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a/b.txt");
        write_text(&path, "x\n").unwrap();
        std::fs::write(&path, b"\xEF\xBB\xBFx\n").unwrap();
        assert_eq!(read_text(&path).unwrap(), "x\n");
        let missing = read_text(&dir.path().join("none")).unwrap_err().to_string();
        assert!(missing.contains("none: "), "{missing}");
    }
}
