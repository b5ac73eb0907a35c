//! [`BagWriter`]: an MCAP writer with this project's conventions (see the crate docs
//! and README for the file layout).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use seg_msgs::Message;

use crate::error::BagError;
use crate::types::type_info;

/// MCAP profile of every file we write.
pub const PROFILE: &str = "ros2";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Topic prefix of the channels that hold payloads that failed to decode as their
/// topic's declared type (`/ego/state` -> `/_malformed/ego/state`).
pub const MALFORMED_PREFIX: &str = "/_malformed";
/// Channel metadata key: the type a malformed payload should have had.
pub const META_DECLARED_TYPE: &str = "seg.declared_type";
/// Channel metadata key: the zenoh key expression of the channel.
pub const META_KEY: &str = "seg.key";

/// How a [`BagWriter`] chunks and compresses.
#[derive(Clone, Debug)]
pub struct WriterOptions {
    /// Target uncompressed chunk size, bytes: a chunk is closed (and flushed to the
    /// file) once it holds at least this much. *Default* 512 KiB.
    pub chunk_size: u64,
    /// A chunk is also closed and flushed once it is this old (wall clock), so that a
    /// slow recording loses at most this much when killed. *Default* 1 s.
    pub max_chunk_age: Duration,
    /// zstd compression (`false`: uncompressed chunks).
    pub compress: bool,
    /// zstd level (0 = zstd's default, 3). *Default* 0.
    pub compression_level: u32,
    /// Write a message index after each chunk (*default* true). Readers of this crate
    /// do not need them (they index chunks themselves); other tools use them to seek.
    /// Turning them off saves 16 bytes per message.
    pub message_indexes: bool,
    /// The MCAP header's `library` field.
    pub library: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_size: 512 * 1024,
            max_chunk_age: Duration::from_secs(1),
            compress: true,
            compression_level: 0,
            message_indexes: true,
            library: format!("seg-bag/{} ({})", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER),
        }
    }
}

/// What a channel holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChannelKind<'a> {
    /// Payloads of a seg-msgs type (schema `type_name`, encoding `ros2msg`).
    Typed(&'a str),
    /// Payloads of an unknown type (no schema).
    Untyped,
    /// Payloads that failed to decode as `declared` (no schema; topic under
    /// [`MALFORMED_PREFIX`]).
    Malformed(&'a str),
}

/// A channel registered with [`BagWriter::channel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ChannelId(u16);

/// Totals of a finished file.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WriteSummary {
    /// Messages written.
    pub messages: u64,
    /// Chunks written.
    pub chunks: u64,
    /// Per topic: messages written.
    pub per_topic: BTreeMap<String, u64>,
}

struct ChannelState {
    topic: String,
    sequence: u32,
    count: u64,
}

/// Writes one MCAP file: `ros2` profile, zstd chunks, one channel per topic with its
/// `ros2msg` schema, metadata records; each finished chunk is flushed to the file at
/// once, so that a killed writer loses at most the open chunk.
///
/// Finish it with [`BagWriter::finish`] (summary and indexes); dropping it finishes it
/// too, silently.
pub struct BagWriter<W: Write + Seek> {
    inner: mcap::Writer<W>,
    path: PathBuf,
    options: WriterOptions,
    topics: HashMap<(String, bool), ChannelId>,
    channels: HashMap<u16, ChannelState>,
    chunk_bytes: u64,
    chunk_opened: Option<Instant>,
    chunks: u64,
    messages: u64,
}

impl<W: Write + Seek> std::fmt::Debug for BagWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .field("chunks", &self.chunks)
            .finish_non_exhaustive()
    }
}

/// Uncompressed size of a message record besides its payload (opcode, length,
/// channel id, sequence, log and publish time).
const MESSAGE_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

impl BagWriter<BufWriter<File>> {
    /// Creates (or truncates) `path`.
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self, BagError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| BagError::Create { path: path.to_owned(), source })?;
        Self::new(BufWriter::with_capacity(1 << 20, file), path, options)
    }
}

impl<W: Write + Seek> BagWriter<W> {
    /// A writer on `w`; `path` is only used in error messages.
    pub fn new(w: W, path: impl Into<PathBuf>, options: WriterOptions) -> Result<Self, BagError> {
        let path = path.into();
        let compression = options.compress.then_some(mcap::Compression::Zstd);
        let mcap_options = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(options.library.clone())
            .compression(compression)
            .compression_level(options.compression_level)
            .compression_threads(0)
            .emit_message_indexes(options.message_indexes)
            // Chunks are closed by `note_written` (size or age), never mid-write by mcap.
            .chunk_size(None)
            // Buffer each chunk in memory and write it whole: the file on disk then always
            // ends with complete records, except while a chunk is being written out.
            .disable_seeking(true);
        let inner = mcap_options.create(w).map_err(|e| BagError::mcap(&path, e))?;
        Ok(Self {
            inner,
            path,
            options,
            topics: HashMap::new(),
            channels: HashMap::new(),
            chunk_bytes: 0,
            chunk_opened: None,
            chunks: 0,
            messages: 0,
        })
    }

    /// The channel for `topic` with payloads of `kind`, registered on first use.
    ///
    /// A [`ChannelKind::Typed`] channel whose type seg-msgs does not know gets no
    /// schema, but its channel metadata still names the type.
    pub fn channel(&mut self, topic: &str, kind: ChannelKind<'_>) -> Result<ChannelId, BagError> {
        let malformed = matches!(kind, ChannelKind::Malformed(_));
        let topic = if malformed { format!("{MALFORMED_PREFIX}{topic}") } else { topic.to_owned() };
        if let Some(&id) = self.topics.get(&(topic.clone(), malformed)) {
            return Ok(id);
        }
        let mut metadata = BTreeMap::new();
        let schema_id = match kind {
            ChannelKind::Typed(type_name) => {
                if let Some(info) = type_info(type_name) {
                    self.inner
                        .add_schema(type_name, SCHEMA_ENCODING, info.schema_text().as_bytes())
                        .map_err(|e| BagError::mcap(&self.path, e))?
                } else {
                    metadata.insert(META_DECLARED_TYPE.to_owned(), type_name.to_owned());
                    0
                }
            }
            ChannelKind::Untyped => 0,
            ChannelKind::Malformed(declared) => {
                metadata.insert(META_DECLARED_TYPE.to_owned(), declared.to_owned());
                0
            }
        };
        let id = self
            .inner
            .add_channel(schema_id, &topic, MESSAGE_ENCODING, &metadata)
            .map_err(|e| BagError::mcap(&self.path, e))?;
        self.channels.insert(id, ChannelState { topic: topic.clone(), sequence: 0, count: 0 });
        let id = ChannelId(id);
        self.topics.insert((topic, malformed), id);
        Ok(id)
    }

    /// Writes one payload. Times are MCAP nanoseconds (sim time, by this project's
    /// convention).
    pub fn write(&mut self, channel: ChannelId, log_time: u64, publish_time: u64, data: &[u8]) -> Result<(), BagError> {
        let state = self
            .channels
            .get_mut(&channel.0)
            .ok_or_else(|| BagError::UnknownChannel { path: self.path.clone(), id: channel.0 })?;
        state.sequence = state.sequence.wrapping_add(1);
        state.count += 1;
        let header = MessageHeader { channel_id: channel.0, sequence: state.sequence, log_time, publish_time };
        self.inner.write_to_known_channel(&header, data).map_err(|e| BagError::mcap(&self.path, e))?;
        self.messages += 1;
        self.note_written(data.len() as u64 + MESSAGE_OVERHEAD)
    }

    /// Encodes `msg` and writes it on `topic` (channel of its type) at `time_ns`.
    pub fn write_message<T: Message>(&mut self, topic: &str, msg: &T, time_ns: u64) -> Result<(), BagError> {
        let data = seg_msgs::encode(msg).map_err(|source| BagError::Encode {
            topic: topic.to_owned(),
            type_name: T::TYPE_NAME,
            source,
        })?;
        let channel = self.channel(topic, ChannelKind::Typed(T::TYPE_NAME))?;
        self.write(channel, time_ns, time_ns, &data)
    }

    /// Writes a metadata record (closes the open chunk first).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<(), BagError> {
        let open = self.chunk_opened.is_some();
        self.inner
            .write_metadata(&Metadata { name: name.to_owned(), metadata })
            .map_err(|e| BagError::mcap(&self.path, e))?;
        if open {
            self.chunks += 1;
            self.chunk_bytes = 0;
            self.chunk_opened = None;
        }
        self.inner.flush().map_err(|e| BagError::mcap(&self.path, e))
    }

    /// Closes the open chunk, if any, and flushes everything to the file.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.inner.flush().map_err(|e| BagError::mcap(&self.path, e))?;
        if self.chunk_opened.take().is_some() {
            self.chunks += 1;
        }
        self.chunk_bytes = 0;
        Ok(())
    }

    /// Closes and flushes the open chunk if it is older than
    /// [`WriterOptions::max_chunk_age`]; call it now and then when messages are rare.
    /// When the open chunk reaches its maximum age ([`Self::flush_if_due`] then closes
    /// it); `None` while no chunk is open.
    pub fn flush_due_at(&self) -> Option<Instant> {
        self.chunk_opened.map(|t| t + self.options.max_chunk_age)
    }

    pub fn flush_if_due(&mut self, now: Instant) -> Result<(), BagError> {
        if self.flush_due_at().is_some_and(|t| now >= t) { self.flush() } else { Ok(()) }
    }

    fn note_written(&mut self, bytes: u64) -> Result<(), BagError> {
        let now = Instant::now();
        let opened = *self.chunk_opened.get_or_insert(now);
        self.chunk_bytes += bytes;
        if self.chunk_bytes >= self.options.chunk_size || now.duration_since(opened) >= self.options.max_chunk_age {
            self.flush()?;
        }
        Ok(())
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.messages
    }

    /// Chunks closed so far.
    pub fn chunk_count(&self) -> u64 {
        self.chunks
    }

    /// Writes the summary section and footer, and flushes.
    pub fn finish(self) -> Result<WriteSummary, BagError> {
        self.finish_into_inner().map(|(summary, _)| summary)
    }

    /// Like [`Self::finish`], and hands back the underlying writer.
    pub fn finish_into_inner(mut self) -> Result<(WriteSummary, W), BagError> {
        self.flush()?;
        self.inner.finish().map_err(|e| BagError::mcap(&self.path, e))?;
        let per_topic = self.channels.values().map(|c| (c.topic.clone(), c.count)).collect();
        let summary = WriteSummary { messages: self.messages, chunks: self.chunks, per_topic };
        let mut w = self.inner.into_inner();
        w.flush().map_err(|e| BagError::io(&self.path, e))?;
        Ok((summary, w))
    }
}
