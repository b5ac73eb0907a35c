//! A sequential walk over the records of an MCAP file that may be truncated or
//! unfinalised: it stops at the first incomplete record, never trusts a summary, and
//! yields the content of every complete chunk (after its CRC check). Used by
//! [`crate::recover`] and to read files without a summary.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{self, ChunkIndex, MessageHeader, Record, op};
use mcap::{Channel, Schema};

use crate::error::BagError;

/// Record header size: opcode and length.
const RECORD_HEADER: u64 = 1 + 8;

/// One thing found in the file, in file order.
#[derive(Debug)]
pub enum Item<'a> {
    /// The file header.
    Header(&'a records::Header),
    /// A schema (first definition of its id).
    Schema(&'a Arc<Schema<'static>>),
    /// A channel (first definition of its id).
    Channel(&'a Arc<Channel<'static>>),
    /// A message whose channel is known.
    Message {
        /// Its channel.
        channel: &'a Arc<Channel<'static>>,
        /// Its header.
        header: &'a MessageHeader,
        /// Its payload.
        data: &'a [u8],
        /// Whether it came from a chunk (else it stood alone in the data section).
        in_chunk: bool,
    },
    /// A complete, valid chunk was read (its records came as items before this).
    ChunkEnd(&'a ChunkIndex),
    /// A metadata record.
    Metadata(&'a records::Metadata),
    /// An attachment.
    Attachment {
        /// Its header.
        header: &'a records::AttachmentHeader,
        /// Its content.
        data: &'a [u8],
    },
}

/// Why the walk stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum WalkEnd {
    /// The data section ended properly (a Data End record, or a footer).
    Complete,
    /// The file ends exactly after a record, without a Data End record (an
    /// unfinalised file whose writer stopped between records).
    Unfinished,
    /// The file ends inside a record: `missing` bytes of it are not there.
    Truncated {
        /// Opcode of the incomplete record (`None` when even its header is cut).
        opcode: Option<u8>,
        /// Bytes missing to complete it.
        missing: u64,
    },
    /// A record's content cannot be parsed; nothing after it is trusted.
    BadRecord {
        /// Its opcode.
        opcode: u8,
        /// What was wrong.
        error: String,
    },
}

/// What a walk found.
#[derive(Clone, Debug)]
pub struct WalkReport {
    /// Size of the file, bytes.
    pub file_len: u64,
    /// Offset just past the last record that was read whole.
    pub valid_len: u64,
    /// Why it stopped.
    pub end: WalkEnd,
    /// Complete chunks read.
    pub chunks: u64,
    /// Messages of known channels yielded (in chunks or not).
    pub messages: u64,
    /// Chunks dropped (bad CRC, bad compression, bad content): offset and reason.
    pub bad_chunks: Vec<(u64, String)>,
    /// Messages dropped because their channel was never defined.
    pub orphan_messages: u64,
}

/// Walks the records of `path` in file order, calling `visit` for each item.
///
/// A file cut anywhere (even inside the magic bytes) walks without error up to the
/// cut; only I/O errors, a file that is not MCAP, and errors of `visit` are errors.
pub fn walk(path: &Path, mut visit: impl FnMut(Item<'_>) -> Result<(), BagError>) -> Result<WalkReport, BagError> {
    let file = File::open(path).map_err(|source| BagError::Open { path: path.to_owned(), source })?;
    let file_len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
    let mut r = Reader { inner: BufReader::with_capacity(1 << 20, file), path: path.to_owned(), pos: 0 };
    let mut report = WalkReport {
        file_len,
        valid_len: 0,
        end: WalkEnd::Unfinished,
        chunks: 0,
        messages: 0,
        bad_chunks: Vec::new(),
        orphan_messages: 0,
    };

    let mut magic = [0u8; 8];
    let got = r.read_up_to(&mut magic)?;
    if magic[..got] != mcap::MAGIC[..got] {
        return Err(BagError::NotMcap { path: path.to_owned() });
    }
    if got < magic.len() {
        report.end = WalkEnd::Truncated { opcode: None, missing: (magic.len() - got) as u64 };
        return Ok(report);
    }
    report.valid_len = r.pos;

    let mut links = Links::default();
    let mut body = Vec::new();
    loop {
        let offset = r.pos;
        let mut head = [0u8; RECORD_HEADER as usize];
        let got = r.read_up_to(&mut head)?;
        if got == 0 {
            report.end = WalkEnd::Unfinished;
            break;
        }
        if got < head.len() {
            report.end = WalkEnd::Truncated { opcode: Some(head[0]), missing: (head.len() - got) as u64 };
            break;
        }
        let opcode = head[0];
        let len = u64::from_le_bytes([head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8]]);
        let remaining = file_len.saturating_sub(r.pos);
        if len > remaining {
            report.end = WalkEnd::Truncated { opcode: Some(opcode), missing: len - remaining };
            break;
        }
        body.clear();
        body.resize(len as usize, 0);
        let got = r.read_up_to(&mut body)?;
        if got < body.len() {
            // The file shrank under us, or lied about its length.
            report.end = WalkEnd::Truncated { opcode: Some(opcode), missing: (body.len() - got) as u64 };
            break;
        }
        if opcode == op::FOOTER || opcode == op::DATA_END {
            report.valid_len = r.pos;
            report.end = WalkEnd::Complete;
            break;
        }
        let record = match crate::lengths::parse_record(opcode, &body) {
            Ok(record) => record,
            Err(error) => {
                report.end = WalkEnd::BadRecord { opcode, error };
                break;
            }
        };
        match record {
            Record::Chunk { header, data } => {
                let index = ChunkIndex {
                    message_start_time: header.message_start_time,
                    message_end_time: header.message_end_time,
                    chunk_start_offset: offset,
                    chunk_length: RECORD_HEADER + len,
                    message_index_offsets: BTreeMap::new(),
                    message_index_length: 0,
                    compression: header.compression.clone(),
                    compressed_size: header.compressed_size,
                    uncompressed_size: header.uncompressed_size,
                };
                match chunk_records(&body, &header, &data) {
                    Ok(records) => {
                        for record in records {
                            links.visit(record, true, &mut report, &mut visit)?;
                        }
                        report.chunks += 1;
                        visit(Item::ChunkEnd(&index))?;
                    }
                    Err(e) => {
                        tracing::warn!("{}: dropping the chunk at byte {offset}: {e}", path.display());
                        report.bad_chunks.push((offset, e));
                    }
                }
            }
            other => links.visit(other, false, &mut report, &mut visit)?,
        }
        report.valid_len = r.pos;
    }
    Ok(report)
}

/// Largest chunk (uncompressed) and record this crate reads: far above what any writer
/// makes (the recorder's chunks are about 512 KiB), far below what a corrupt length field
/// could make a reader reserve.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// Decompresses a chunk (its record `body`) and parses all its records, checking its CRC
/// and every record's lengths ([`crate::lengths`]); all or nothing.
///
/// The mcap crate's linear reader does the decompression and yields the raw records (a
/// `ChunkReader` would parse them unchecked); it is fed the chunk record alone, and never
/// more bytes than there are, with records limited to the chunk's uncompressed size. The
/// records of an uncompressed chunk must end inside it (the linear reader's count of
/// what is left underflows otherwise).
fn chunk_records(body: &[u8], header: &records::ChunkHeader, data: &[u8]) -> Result<Vec<Record<'static>>, String> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    if header.compression.is_empty() {
        crate::lengths::check_framing(data)?;
    }
    let limit = usize::try_from(header.uncompressed_size).unwrap_or(usize::MAX).min(MAX_RECORD_BYTES);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_emit_chunks(false)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(limit.max(MAX_CHUNK_HEADER)),
    );
    let mut head = vec![op::CHUNK];
    head.extend_from_slice(&(body.len() as u64).to_le_bytes());
    let mut input = head.chain(body);
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n.min(RECORD_HEADER as usize + body.len()));
                let got = read_all(&mut input, buf).map_err(|e| e.to_string())?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { opcode, data } => {
                out.push(crate::lengths::parse_record(opcode, data)?.into_owned());
            }
        }
    }
    Ok(out)
}

/// Room for a chunk header with a short compression name, whatever the chunk's size.
const MAX_CHUNK_HEADER: usize = 4096;

/// Reads as much of `buf` as `r` holds.
fn read_all(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got)
}

/// Schemas and channels seen so far, to link messages to their channel.
#[derive(Default)]
struct Links {
    schemas: HashMap<u16, Arc<Schema<'static>>>,
    channels: HashMap<u16, Arc<Channel<'static>>>,
}

impl Links {
    fn visit(
        &mut self,
        record: Record<'_>,
        in_chunk: bool,
        report: &mut WalkReport,
        visit: &mut impl FnMut(Item<'_>) -> Result<(), BagError>,
    ) -> Result<(), BagError> {
        match record {
            Record::Header(h) => visit(Item::Header(&h)),
            Record::Schema { header, data } => {
                if header.id == 0 || self.schemas.contains_key(&header.id) {
                    return Ok(());
                }
                let schema = Arc::new(Schema {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: Cow::Owned(data.into_owned()),
                });
                visit(Item::Schema(&schema))?;
                self.schemas.insert(schema.id, schema);
                Ok(())
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return Ok(());
                }
                let schema = if c.schema_id == 0 { None } else { self.schemas.get(&c.schema_id).cloned() };
                if c.schema_id != 0 && schema.is_none() {
                    tracing::warn!("channel {} ({}) refers to unknown schema {}", c.id, c.topic, c.schema_id);
                }
                let channel = Arc::new(Channel {
                    id: c.id,
                    topic: c.topic,
                    schema,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                });
                visit(Item::Channel(&channel))?;
                self.channels.insert(channel.id, channel);
                Ok(())
            }
            Record::Message { header, data } => {
                if let Some(channel) = self.channels.get(&header.channel_id) {
                    report.messages += 1;
                    visit(Item::Message { channel, header: &header, data: &data, in_chunk })
                } else {
                    report.orphan_messages += 1;
                    Ok(())
                }
            }
            Record::Metadata(m) => visit(Item::Metadata(&m)),
            Record::Attachment { header, data, .. } => visit(Item::Attachment { header: &header, data: &data }),
            // Indexes, statistics, summary offsets, nested chunks and private records
            // carry nothing a reader or a rewrite needs.
            _ => Ok(()),
        }
    }
}

/// A reader that counts its position and treats a short read as the end of the file.
struct Reader {
    inner: BufReader<File>,
    path: PathBuf,
    pos: u64,
}

impl Reader {
    /// Reads as much of `buf` as the file holds; returns the number of bytes read.
    fn read_up_to(&mut self, buf: &mut [u8]) -> Result<usize, BagError> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(BagError::io(&self.path, e)),
            }
        }
        self.pos += got as u64;
        Ok(got)
    }
}
