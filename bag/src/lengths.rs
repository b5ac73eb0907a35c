//! Checks the length prefixes of a record before the mcap crate parses it.
//!
//! The mcap crate reads a string or byte field by reserving its declared length first
//! (binrw's `count`), so a corrupt length (up to 4 GiB) reserves that much before the
//! read fails; on a machine without overcommit the process aborts. It also slices an
//! Attachment record's CRC without checking that the body holds it (a panic). Every
//! record this crate hands to `mcap::parse_record`, or lets the mcap crate parse, passes
//! [`check`] first: a length longer than the bytes left is a clear error instead.

use mcap::records::op;

/// The record's fields do not fit its body.
#[derive(Debug)]
pub(crate) struct BadLength(pub String);

impl std::fmt::Display for BadLength {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Why a check stopped.
enum Stop {
    /// The body ends inside a fixed-size field: the parser fails there cleanly, before
    /// any length-prefixed field, so there is nothing more to check.
    Short,
    /// A declared length exceeds the bytes left.
    Bad(String),
}

struct Fields<'a> {
    body: &'a [u8],
    pos: usize,
}

impl Fields<'_> {
    fn left(&self) -> usize {
        self.body.len() - self.pos
    }

    fn skip(&mut self, n: usize) -> Result<(), Stop> {
        if self.left() < n {
            return Err(Stop::Short);
        }
        self.pos += n;
        Ok(())
    }

    fn u32(&mut self) -> Result<usize, Stop> {
        let b = self.body.get(self.pos..self.pos + 4).ok_or(Stop::Short)?;
        self.pos += 4;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }

    /// A `u32` length and that many bytes (a string, or a schema's data).
    fn prefixed(&mut self, what: &str) -> Result<(), Stop> {
        let at = self.pos;
        let n = self.u32()?;
        if n > self.left() {
            return Err(Stop::Bad(format!(
                "{what} at byte {at} of the record declares {n} bytes, {} are left",
                self.left()
            )));
        }
        self.pos += n;
        Ok(())
    }

    /// A `u32` byte length and string pairs.
    fn string_map(&mut self, what: &str) -> Result<(), Stop> {
        let n = self.u32()?;
        let end = self.pos.saturating_add(n);
        while self.pos < end {
            self.prefixed(what)?;
            self.prefixed(what)?;
        }
        Ok(())
    }

    /// A `u32` byte length and entries of `entry` bytes (no allocation ahead). Like the
    /// parser, it reads whole entries until it has read at least the byte length.
    fn int_map(&mut self, entry: usize) -> Result<(), Stop> {
        let n = self.u32()?;
        self.skip(n.div_ceil(entry).saturating_mul(entry))
    }
}

/// Checks that every length-prefixed field of record `opcode` fits in `body`.
pub(crate) fn check(opcode: u8, body: &[u8]) -> Result<(), BadLength> {
    let mut f = Fields { body, pos: 0 };
    let result = match opcode {
        op::HEADER => f.prefixed("profile").and_then(|()| f.prefixed("library")),
        op::SCHEMA => f
            .skip(2)
            .and_then(|()| f.prefixed("schema name"))
            .and_then(|()| f.prefixed("schema encoding"))
            .and_then(|()| f.prefixed("schema data")),
        op::CHANNEL => f
            .skip(4)
            .and_then(|()| f.prefixed("topic"))
            .and_then(|()| f.prefixed("message encoding"))
            .and_then(|()| f.string_map("channel metadata")),
        op::CHUNK => f.skip(28).and_then(|()| f.prefixed("chunk compression")),
        op::CHUNK_INDEX => f
            .skip(32)
            .and_then(|()| f.int_map(2 + 8))
            .and_then(|()| f.skip(8))
            .and_then(|()| f.prefixed("chunk index compression")),
        op::ATTACHMENT => {
            f.skip(16)
                .and_then(|()| f.prefixed("attachment name"))
                .and_then(|()| f.prefixed("attachment media type"))
                // The data length (u64) and the CRC (u32) must follow.
                .and_then(|()| {
                    if f.left() < 12 {
                        Err(Stop::Bad(format!(
                            "attachment record ends {} bytes after its media type, before its CRC",
                            f.left()
                        )))
                    } else {
                        Ok(())
                    }
                })
        }
        op::ATTACHMENT_INDEX => f
            .skip(40)
            .and_then(|()| f.prefixed("attachment index name"))
            .and_then(|()| f.prefixed("attachment index media type")),
        op::METADATA => f.prefixed("metadata name").and_then(|()| f.string_map("metadata")),
        op::METADATA_INDEX => f.skip(16).and_then(|()| f.prefixed("metadata index name")),
        _ => Ok(()),
    };
    match result {
        Ok(()) | Err(Stop::Short) => Ok(()),
        Err(Stop::Bad(m)) => Err(BadLength(format!("{} record: {m}", crate::recover::opcode_name(opcode)))),
    }
}

/// Checks that the records of an uncompressed chunk's data (opcode, `u64` length, body,
/// one after the other) end exactly at its end.
pub(crate) fn check_framing(data: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    while at < data.len() {
        let Some(head) = data.get(at..at + 9) else {
            return Err(format!("the chunk's records end inside a record header at byte {at} of {}", data.len()));
        };
        let len = u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
        let left = (data.len() - at - 9) as u64;
        if len > left {
            return Err(format!(
                "a {} record of {len} bytes at byte {at} of the chunk's records crosses their end ({left} bytes left)",
                crate::recover::opcode_name(head[0])
            ));
        }
        at += 9 + len as usize;
    }
    Ok(())
}

/// [`check`], then `mcap::parse_record`.
pub(crate) fn parse_record(opcode: u8, body: &[u8]) -> Result<mcap::records::Record<'_>, String> {
    check(opcode, body).map_err(|e| e.to_string())?;
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn valid_records_pass() {
        let mut header = string(b"ros2");
        header.extend(string(b"lib"));
        assert!(check(op::HEADER, &header).is_ok());
        assert!(mcap::parse_record(op::HEADER, &header).is_ok());
        let mut meta = string(b"name");
        let mut map = string(b"k");
        map.extend(string(b"v"));
        meta.extend((map.len() as u32).to_le_bytes());
        meta.extend(map);
        assert!(check(op::METADATA, &meta).is_ok());
        assert!(mcap::parse_record(op::METADATA, &meta).is_ok());
        // Too short for its fixed fields: left to the parser.
        assert!(check(op::CHUNK_INDEX, &[0; 5]).is_ok());
    }

    #[test]
    fn a_string_length_over_the_body_is_refused() {
        // A metadata record whose name claims 0xffff_fff0 bytes: the mcap crate would
        // reserve them (4 GiB) before failing; the check names the field instead.
        let mut body = 0xffff_fff0u32.to_le_bytes().to_vec();
        body.extend_from_slice(b"short");
        let e = check(op::METADATA, &body).unwrap_err().to_string();
        assert!(e.contains("metadata name") && e.contains("4294967280"), "{e}");
    }

    #[test]
    fn an_attachment_without_its_crc_is_refused() {
        // An attachment record that ends right after its data length: the mcap crate
        // slices `body[header..len - 4]` and panics.
        let mut body = vec![0u8; 16];
        body.extend(string(b"a"));
        body.extend(string(b"t"));
        body.extend(0u64.to_le_bytes());
        let e = check(op::ATTACHMENT, &body).unwrap_err().to_string();
        assert!(e.contains("CRC"), "{e}");
    }
}
