//! A reader that passes an MCAP file through without its top-level attachment records.
//!
//! The replay uses no attachment, and the `mcap` crate (0.26) panics on an attachment record whose body is shorter
//! than its own header (`read.rs`: `&body[header_len..body.len() - 4]`, found by `fuzz/fuzz_targets/replay_mcap`;
//! the crash input is in `fuzz/regressions/replay_mcap/`). Dropping them before the parser sees them keeps a
//! malformed attachment from stopping the replay, and saves reading a large one into memory. Attachments are
//! top-level records only (the MCAP specification allows none in chunks); every other byte passes unchanged, so
//! the parser still judges the rest of the file (and its errors name what it found).

use std::io::{self, Read};

/// The MCAP opcode of an attachment record.
const ATTACHMENT: u8 = 0x09;
/// The magic at the start of a file.
const MAGIC_LEN: u64 = 8;

/// Where the reader is in the file's top-level framing.
enum At {
    /// Passing the magic through: bytes left.
    Magic(u64),
    /// Gathering a record header (opcode and u64 length): the bytes so far.
    Header([u8; 9], usize),
    /// Passing a header through: the header, the bytes of it already given, and its length (9, or fewer for a
    /// header cut by the end of the file, after which nothing follows).
    EmitHeader([u8; 9], usize, usize),
    /// After a truncated header: the end.
    End,
    /// Passing a record body through: bytes left.
    Body(u64),
    /// Discarding an attachment's body: bytes left.
    Skip(u64),
}

/// `inner` without its top-level attachment records.
pub(crate) struct WithoutAttachments<R> {
    inner: R,
    at: At,
}

impl<R: Read> WithoutAttachments<R> {
    pub(super) fn new(inner: R) -> Self {
        Self { inner, at: At::Magic(MAGIC_LEN) }
    }
}

impl<R: Read> Read for WithoutAttachments<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        loop {
            match &mut self.at {
                At::Magic(left) | At::Body(left) if *left > 0 => {
                    let want = buf.len().min(usize::try_from(*left).unwrap_or(usize::MAX));
                    let n = self.inner.read(&mut buf[..want])?;
                    *left -= n as u64;
                    return Ok(n);
                }
                At::Magic(_) | At::Body(_) => self.at = At::Header([0; 9], 0),
                At::Header(header, got) => {
                    let n = self.inner.read(&mut header[*got..])?;
                    if n == 0 {
                        // The end of the file, or a header cut by it (passed on for the parser to report).
                        if *got == 0 {
                            return Ok(0);
                        }
                        self.at = At::EmitHeader(*header, 0, *got);
                        continue;
                    }
                    *got += n;
                    if *got == 9 {
                        let header = *header;
                        let length = u64::from_le_bytes(header[1..9].try_into().expect("8 bytes"));
                        self.at = if header[0] == ATTACHMENT { At::Skip(length) } else { At::EmitHeader(header, 0, 9) };
                    }
                }
                At::EmitHeader(header, given, total) => {
                    let n = (*total - *given).min(buf.len());
                    buf[..n].copy_from_slice(&header[*given..*given + n]);
                    *given += n;
                    if *given == *total {
                        let length = u64::from_le_bytes(header[1..9].try_into().expect("8 bytes"));
                        self.at = if *total == 9 { At::Body(length) } else { At::End };
                    }
                    return Ok(n);
                }
                At::End => return Ok(0),
                At::Skip(left) => {
                    if *left == 0 {
                        self.at = At::Header([0; 9], 0);
                        continue;
                    }
                    let mut scratch = [0u8; 4096];
                    let want = scratch.len().min(usize::try_from(*left).unwrap_or(usize::MAX));
                    let n = self.inner.read(&mut scratch[..want])?;
                    if n == 0 {
                        return Ok(0);
                    }
                    *left -= n as u64;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads all of `r` in pieces of `step` bytes.
    fn read_all(mut r: impl Read, step: usize) -> std::vec::Vec<u8> {
        let mut out = std::vec::Vec::new();
        let mut buf = std::vec![0u8; step];
        loop {
            let n = r.read(&mut buf).unwrap();
            if n == 0 {
                return out;
            }
            out.extend_from_slice(&buf[..n]);
        }
    }

    fn record(op: u8, body: &[u8]) -> std::vec::Vec<u8> {
        [&[op][..], &(body.len() as u64).to_le_bytes(), body].concat()
    }

    #[test]
    fn only_the_attachment_records_are_dropped_whatever_the_read_sizes() {
        let magic = b"\x89MCAP0\r\n".to_vec();
        let (a, b) = (record(0x01, b"header body"), record(0x05, &[3u8; 5000]));
        let attachment = record(ATTACHMENT, &[9u8; 300]);
        let file = [&magic[..], &a, &attachment, &b, &record(ATTACHMENT, &[]), &a].concat();
        let expected = [&magic[..], &a, &b, &a].concat();
        for step in [1, 2, 7, 9, 10, 4096, 100_000] {
            assert_eq!(read_all(WithoutAttachments::new(&file[..]), step), expected, "reads of {step}");
        }
        // A file cut inside a header or a body passes through as it is cut (for the parser to report).
        for cut in [magic.len() + 4, magic.len() + a.len() + 5, magic.len() + a.len() + attachment.len() + 20] {
            let got = read_all(WithoutAttachments::new(&file[..cut]), 3);
            let kept: std::vec::Vec<u8> = if cut > magic.len() + a.len() + attachment.len() {
                [&file[..magic.len() + a.len()], &file[magic.len() + a.len() + attachment.len()..cut]].concat()
            } else {
                file[..cut].to_vec()
            };
            assert_eq!(got, kept, "cut at {cut}");
        }
    }
}
