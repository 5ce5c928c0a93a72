//! Reading plain or gzip-compressed text, and writing files atomically.

use crate::error::{FormatError, Result};
use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::Path;

/// Reads a whole text file, decompressing it when it is gzip (by magic bytes).
pub fn read_text(path: &Path) -> Result<String> {
    let mut raw = Vec::new();
    File::open(path)
        .and_then(|f| BufReader::new(f).read_to_end(&mut raw))
        .map_err(|e| FormatError::io(path, e))?;
    text_from_bytes(path, &raw)
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, synced, then renamed
/// over the target. A reader never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let res = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    res.map_err(|e: std::io::Error| {
        let _ = std::fs::remove_file(&tmp);
        FormatError::io(path, e)
    })
}

/// Decodes text that may be gzip-compressed (by magic bytes); `name` is used in messages.
pub fn text_from_bytes(name: &Path, raw: &[u8]) -> Result<String> {
    let bytes = if raw.starts_with(&[0x1f, 0x8b]) {
        // room for the text at once: a gzip member ends with its text's length modulo
        // 2^32 (the last member's, for several: a hint only, capped)
        let hint = raw
            .len()
            .checked_sub(4)
            .map(|k| u32::from_le_bytes([raw[k], raw[k + 1], raw[k + 2], raw[k + 3]]) as usize)
            .unwrap_or(0)
            .min(raw.len().saturating_mul(64));
        let mut out = Vec::with_capacity(hint);
        flate2::read::MultiGzDecoder::new(raw)
            .read_to_end(&mut out)
            .map_err(|e| FormatError::io(name, e))?;
        out
    } else {
        raw.to_vec()
    };
    String::from_utf8(bytes)
        .map_err(|e| FormatError::parse(name, 0, format!("not UTF-8 text: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn gz(text: &str) -> Vec<u8> {
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(text.as_bytes()).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn gzip_members_decode_whole_whatever_their_length_hint() {
        let name = Path::new("t.gz");
        assert_eq!(
            text_from_bytes(name, &gz("one\ntwo\n")).unwrap(),
            "one\ntwo\n"
        );
        // two members: the trailer's length is the last member's only
        let mut both = gz(&"a".repeat(100_000));
        both.extend(gz("b"));
        let text = text_from_bytes(name, &both).unwrap();
        assert_eq!(text.len(), 100_001);
        assert!(text.ends_with("ab"));
        assert_eq!(text_from_bytes(name, b"plain").unwrap(), "plain");
        let mut cut = gz("some text");
        cut.truncate(cut.len() - 6);
        assert!(text_from_bytes(name, &cut).is_err());
    }
}
