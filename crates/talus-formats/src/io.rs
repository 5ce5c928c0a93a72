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
        let mut out = Vec::new();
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
