//! Reading plain or gzip-compressed text, and writing files atomically.

use crate::error::{FormatError, Result};
use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::Path;

/// Reads a whole text file, decompressing it when it is gzip (by magic bytes).
pub fn read_text(path: &Path) -> Result<String> {
    text_from_bytes(path, &read_bytes(path)?)
}

/// Reads a whole file's bytes.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    let mut raw = Vec::new();
    File::open(path)
        .and_then(|f| BufReader::new(f).read_to_end(&mut raw))
        .map_err(|e| FormatError::io(path, e))?;
    Ok(raw)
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
    let bytes = if is_gzip(raw) {
        let mut out = Vec::with_capacity(text_len_hint(raw));
        flate2::read::MultiGzDecoder::new(raw)
            .read_to_end(&mut out)
            .map_err(|e| FormatError::io(name, e))?;
        out
    } else {
        raw.to_vec()
    };
    String::from_utf8(bytes).map_err(|e| not_utf8(name, 0, e.utf8_error()))
}

/// Whether `raw` starts with gzip's magic bytes.
fn is_gzip(raw: &[u8]) -> bool {
    raw.starts_with(&[0x1f, 0x8b])
}

/// About how long the text of `raw` is: its length, or for gzip the length its last
/// member's trailer gives (modulo 2^32, so a hint only), capped at 64 times the bytes.
pub fn text_len_hint(raw: &[u8]) -> usize {
    if !is_gzip(raw) {
        return raw.len();
    }
    raw.len()
        .checked_sub(4)
        .map(|k| u32::from_le_bytes([raw[k], raw[k + 1], raw[k + 2], raw[k + 3]]) as usize)
        .unwrap_or(0)
        .min(raw.len().saturating_mul(64))
}

/// The error for text that is not UTF-8 (`offset`: the bytes before the part checked).
fn not_utf8(name: &Path, offset: usize, e: std::str::Utf8Error) -> FormatError {
    let at = offset + e.valid_up_to();
    let what = match e.error_len() {
        Some(n) => format!("invalid utf-8 sequence of {n} bytes from index {at}"),
        None => format!("incomplete utf-8 byte sequence from index {at}"),
    };
    FormatError::parse(name, 0, format!("not UTF-8 text: {what}"))
}

/// Bytes of decompressed text a piece of [`text_pieces`] holds at least (but its last).
pub(crate) const PIECE: usize = 1 << 18;

/// Hands `f` the text of `raw` (plain or gzip, by magic bytes) in order, in pieces of
/// whole lines (the last one perhaps without its line end), and returns the first error
/// that [`text_from_bytes`] and then `f` on the whole text would give: a decompression
/// error first, then text that is not UTF-8, then `f`'s first. With `overlap`, gzip is
/// decompressed on a second thread while `f` reads the pieces before; otherwise, and for
/// plain text, `f` gets the whole text at once.
pub fn text_pieces(
    name: &Path,
    raw: &[u8],
    overlap: bool,
    f: &mut dyn FnMut(&str) -> Result<()>,
) -> Result<()> {
    if !overlap || !is_gzip(raw) {
        return f(&text_from_bytes(name, raw)?);
    }
    let (tx, rx) = std::sync::mpsc::sync_channel::<std::io::Result<Vec<u8>>>(4);
    // (pieces read are sent back for their room to be used again)
    let (back_tx, back_rx) = std::sync::mpsc::channel::<Vec<u8>>();
    std::thread::scope(|s| {
        // (the reader owns its end, so that it is dropped, and the sender stopped, should
        // `f` panic)
        let rx = rx;
        s.spawn(move || {
            let mut dec = flate2::read::MultiGzDecoder::new(raw);
            let mut carry = Vec::new();
            loop {
                let mut buf = back_rx
                    .try_recv()
                    .unwrap_or_else(|_| Vec::with_capacity(2 * PIECE));
                buf.clear();
                buf.append(&mut carry);
                // a piece ends after its last line end (or at the end of the text)
                let (end, cut) = loop {
                    let n = match (&mut dec).take(PIECE as u64).read_to_end(&mut buf) {
                        Ok(n) => n,
                        Err(e) => {
                            let _ = tx.send(Err(e));
                            return;
                        }
                    };
                    if n == 0 {
                        break (true, buf.len());
                    }
                    if let Some(k) = buf.iter().rposition(|&b| b == b'\n') {
                        break (false, k + 1);
                    }
                };
                carry.extend_from_slice(&buf[cut..]);
                buf.truncate(cut);
                // (a send fails once the reader is gone: it stopped)
                if (!buf.is_empty() && tx.send(Ok(buf)).is_err()) || end {
                    return;
                }
            }
        });
        let mut first: Option<FormatError> = None;
        let mut offset = 0;
        let mut utf8_failed = false;
        for piece in &rx {
            let piece = piece.map_err(|e| FormatError::io(name, e))?;
            if !utf8_failed {
                match std::str::from_utf8(&piece) {
                    // (the whole text's check comes before any line is read)
                    Err(e) => {
                        first = Some(not_utf8(name, offset, e));
                        utf8_failed = true;
                    }
                    Ok(text) if first.is_none() => first = f(text).err(),
                    Ok(_) => {}
                }
            }
            offset += piece.len();
            let _ = back_tx.send(piece);
        }
        first.map_or(Ok(()), Err)
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::io::Write;

    /// `text` as one gzip member (for the tests of this crate).
    pub(crate) fn gz(text: impl AsRef<[u8]>) -> Vec<u8> {
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        e.write_all(text.as_ref()).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn pieces_are_whole_lines_in_order() {
        let name = Path::new("t.gz");
        // lines of all lengths, one longer than a piece, and no line end at the end
        let mut text = String::new();
        for k in 0..40_000 {
            text += &"x".repeat(k % 97);
            text += if k % 3 == 0 { "\r\n" } else { "\n" };
        }
        text += &"y".repeat(3 * PIECE);
        text += "\nlast";
        let mut raw = gz(&text[..1000]);
        raw.extend(gz(&text[1000..]));
        for overlap in [false, true] {
            let mut pieces = Vec::new();
            text_pieces(name, &raw, overlap, &mut |p| {
                pieces.push(p.to_string());
                Ok(())
            })
            .unwrap();
            assert_eq!(pieces.concat(), text);
            // (a piece ends at the last line end of PIECE bytes read or more)
            assert!(overlap == (pieces.len() > 4) && pieces.len() <= text.len() / PIECE + 1);
            let ends = pieces.iter().rev().skip(1);
            assert!(ends.clone().all(|p| p.ends_with('\n')));
        }
        // the first error of `f` is the one returned, and `f` is not called again
        let mut calls = 0;
        let e = text_pieces(name, &raw, true, &mut |_| {
            calls += 1;
            Err(FormatError::parse(name, calls, "stop"))
        })
        .unwrap_err();
        assert_eq!((e.to_string(), calls), ("t.gz:1: stop".to_string(), 1));
    }

    #[test]
    fn gzip_members_decode_whole_whatever_their_length_hint() {
        let name = Path::new("t.gz");
        assert_eq!(
            text_from_bytes(name, &gz("one\ntwo\n")).unwrap(),
            "one\ntwo\n"
        );
        // two members: the trailer's length is the last member's only
        let mut both = gz("a".repeat(100_000));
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
