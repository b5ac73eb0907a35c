//! Reading recordings: [`Bag`] opens an MCAP file or a folder of them and iterates its
//! messages in log-time (sim-time) order, raw ([`Bag::messages`]) or decoded
//! ([`Bag::read`]).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use seg_msgs::Message;

use crate::error::BagError;
use crate::scan::{Item, WalkEnd, walk};
use crate::writer::META_DECLARED_TYPE;

/// One channel of a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id (per file).
    pub id: u16,
    /// Topic (`/ego/state`, ...).
    pub topic: String,
    /// Schema name, i.e. the ROS 2 type name (`None`: no schema).
    pub type_name: Option<String>,
    /// Schema encoding (`ros2msg`), empty without schema.
    pub schema_encoding: String,
    /// Message encoding (`cdr`).
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// The type its payloads have or should have had: the schema name, else the
    /// declared type of the channel metadata.
    pub fn declared_type(&self) -> Option<&str> {
        self.type_name.as_deref().or_else(|| self.metadata.get(META_DECLARED_TYPE).map(String::as_str))
    }
}

/// How a file was opened.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FileState {
    /// Finalised: read through its summary and indexes.
    Finalised,
    /// No usable summary: its records were walked; `lost_bytes` at the end did not
    /// form a complete record (the last, unfinished chunk of a killed recorder).
    Unfinalised {
        /// Bytes at the end that could not be read.
        lost_bytes: u64,
        /// Why the walk stopped, in words.
        reason: String,
    },
}

/// One opened MCAP file.
#[derive(Debug)]
pub struct BagFile {
    path: Arc<Path>,
    profile: String,
    state: FileState,
    summary: mcap::Summary,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    counts: BTreeMap<u16, u64>,
    time_range: Option<(u64, u64)>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages outside chunks (walked files only), sorted by log time.
    loose: Vec<(MessageHeader, Vec<u8>)>,
}

impl BagFile {
    /// Opens one MCAP file: through its summary if it has one, else by walking its
    /// records (warning that it is unfinalised and how much is lost).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let mut file = File::open(path).map_err(|source| BagError::Open { path: path.to_owned(), source })?;
        let len = file.metadata().map_err(|e| BagError::io(path, e))?.len();
        let mut magic = [0u8; 8];
        let head = read_up_to(&mut file, &mut magic).map_err(|e| BagError::io(path, e))?;
        if magic[..head] != mcap::MAGIC[..head] {
            return Err(BagError::NotMcap { path: path.to_owned() });
        }
        if let Err(e) = check_summary_lengths(&mut file, len) {
            return Self::from_walk(path, &format!("its summary cannot be read ({e})"));
        }
        match read_summary(&mut file, len) {
            Ok(Some(summary)) if usable(&summary) => Ok(Self::from_summary(path, file, summary)),
            Ok(_) => Self::from_walk(path, "it has no summary (an unfinalised recording?)"),
            Err(mcap::McapError::BadMagic | mcap::McapError::BadFooter | mcap::McapError::UnexpectedEof) => {
                Self::from_walk(path, "it has no footer (an unfinalised or truncated recording?)")
            }
            Err(e) => Self::from_walk(path, &format!("its summary cannot be read ({e})")),
        }
    }

    fn from_summary(path: &Path, mut file: File, summary: mcap::Summary) -> Self {
        let profile = read_profile(&mut file).unwrap_or_default();
        let mut metadata = Vec::new();
        for index in &summary.metadata_indexes {
            match read_record(&mut file, index.offset, index.length) {
                Ok(Some(m)) => metadata.push((m.name, m.metadata)),
                Ok(None) => {
                    tracing::warn!("{}: metadata index at {} is not a metadata record", path.display(), index.offset);
                }
                Err(e) => tracing::warn!("{}: cannot read metadata {:?}: {e}", path.display(), index.name),
            }
        }
        let counts = summary.stats.as_ref().map(|s| s.channel_message_counts.clone()).unwrap_or_default();
        let time_range =
            summary.stats.as_ref().filter(|s| s.message_count > 0).map(|s| (s.message_start_time, s.message_end_time));
        let channels = summary.channels.values().map(|c| (c.id, Arc::new(channel_info(c)))).collect();
        Self {
            path: Arc::from(path),
            profile,
            state: FileState::Finalised,
            summary,
            channels,
            counts,
            time_range,
            metadata,
            loose: Vec::new(),
        }
    }

    fn from_walk(path: &Path, why: &str) -> Result<Self, BagError> {
        let mut summary = mcap::Summary::default();
        let mut profile = String::new();
        let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
        let mut range: Option<(u64, u64)> = None;
        let mut metadata = Vec::new();
        let mut loose = Vec::new();
        let report = walk(path, |item| {
            match item {
                Item::Header(h) => profile.clone_from(&h.profile),
                Item::Schema(s) => {
                    summary.schemas.insert(s.id, Arc::clone(s));
                }
                Item::Channel(c) => {
                    summary.channels.insert(c.id, Arc::clone(c));
                }
                Item::Message { channel, header, data, in_chunk } => {
                    *counts.entry(channel.id).or_insert(0) += 1;
                    range = Some(match range {
                        None => (header.log_time, header.log_time),
                        Some((a, b)) => (a.min(header.log_time), b.max(header.log_time)),
                    });
                    if !in_chunk {
                        loose.push((*header, data.to_vec()));
                    }
                }
                Item::ChunkEnd(index) => summary.chunk_indexes.push(index.clone()),
                Item::Metadata(m) => metadata.push((m.name.clone(), m.metadata.clone())),
                Item::Attachment { .. } => {}
            }
            Ok(())
        })?;
        loose.sort_by_key(|(h, _)| h.log_time);
        let lost_bytes = report.file_len - report.valid_len;
        let reason = match &report.end {
            WalkEnd::Complete => "the data section is complete, only the summary is missing".to_owned(),
            WalkEnd::Unfinished => "the file ends between records".to_owned(),
            WalkEnd::Truncated { opcode, missing } => format!(
                "the file ends inside a {} record ({missing} bytes missing)",
                opcode.map_or_else(|| "magic".to_owned(), crate::recover::opcode_name)
            ),
            WalkEnd::BadRecord { opcode, error } => {
                format!("a {} record cannot be parsed ({error})", crate::recover::opcode_name(*opcode))
            }
        };
        tracing::warn!(
            "{}: {why}: read {} messages in {} complete chunks; {reason}; {lost_bytes} bytes at the end are lost \
             (`seg-bag recover` rewrites it as a finalised file)",
            path.display(),
            report.messages,
            report.chunks,
        );
        let channels = summary.channels.values().map(|c| (c.id, Arc::new(channel_info(c)))).collect();
        Ok(Self {
            path: Arc::from(path),
            profile,
            state: FileState::Unfinalised { lost_bytes, reason },
            summary,
            channels,
            counts,
            time_range: range,
            metadata,
            loose,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The MCAP profile (`ros2` for our recordings).
    pub fn profile(&self) -> &str {
        &self.profile
    }

    /// Whether it was finalised, and what was lost if not.
    pub fn state(&self) -> &FileState {
        &self.state
    }

    /// Its channels by id.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.values().map(AsRef::as_ref)
    }

    /// Messages per channel id.
    pub fn message_counts(&self) -> &BTreeMap<u16, u64> {
        &self.counts
    }

    /// Number of messages (saturating: a summary's counts are whatever the file says).
    pub fn message_count(&self) -> u64 {
        self.counts.values().fold(0, |a, b| a.saturating_add(*b))
    }

    /// Log time of the first and last message (ns).
    pub fn time_range(&self) -> Option<(u64, u64)> {
        self.time_range
    }

    /// Number of chunks.
    pub fn chunk_count(&self) -> usize {
        self.summary.chunk_indexes.len()
    }

    /// Metadata records: name and key/values, in file order.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }
}

/// Whether a summary can drive an indexed read: it has chunk indexes, or nothing to
/// index.
fn usable(summary: &mcap::Summary) -> bool {
    !summary.chunk_indexes.is_empty() || summary.stats.as_ref().is_some_and(|s| s.message_count == 0)
}

fn channel_info(c: &mcap::Channel<'_>) -> ChannelInfo {
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        type_name: c.schema.as_ref().map(|s| s.name.clone()),
        schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
        message_encoding: c.message_encoding.clone(),
        metadata: c.metadata.clone(),
    }
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

fn read_summary(file: &mut File, len: u64) -> Result<Option<mcap::Summary>, mcap::McapError> {
    let mut reader = SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Checks the lengths of every record of the summary section (see [`crate::lengths`])
/// before the mcap crate's summary reader parses them: the records from the footer's
/// `summary_start` on, as that reader walks them, up to the footer. A summary section
/// with a chunk in it (the reader would unpack it) or with a record that crosses the end
/// of the file is refused too. A file without a valid footer passes: the summary reader
/// rejects it.
fn check_summary_lengths(file: &mut File, len: u64) -> Result<(), String> {
    use mcap::records::op;
    // Footer record (opcode, length, 20 bytes) and the end magic.
    const TAIL: u64 = 1 + 8 + 20 + 8;
    if len < TAIL + 8 {
        return Ok(());
    }
    let mut tail = [0u8; TAIL as usize];
    file.seek(SeekFrom::Start(len - TAIL)).map_err(|e| e.to_string())?;
    file.read_exact(&mut tail).map_err(|e| e.to_string())?;
    if tail[0] != op::FOOTER || tail[29..] != mcap::MAGIC[..] {
        return Ok(());
    }
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().unwrap_or_default());
    if summary_start == 0 || summary_start >= len {
        return Ok(());
    }
    let mut section = vec![0u8; usize::try_from(len - summary_start).map_err(|e| e.to_string())?];
    file.seek(SeekFrom::Start(summary_start)).map_err(|e| e.to_string())?;
    file.read_exact(&mut section).map_err(|e| e.to_string())?;
    let mut at = 0usize;
    while let Some(head) = section.get(at..at + 9) {
        let opcode = head[0];
        if opcode == op::FOOTER {
            break;
        }
        let n = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        let Some(body) = usize::try_from(n).ok().and_then(|n| section.get(at + 9..(at + 9).checked_add(n)?)) else {
            return Err(format!(
                "the {} record at byte {} of the summary section ({n} bytes) crosses the end of the file",
                crate::recover::opcode_name(opcode),
                summary_start + at as u64
            ));
        };
        if opcode == op::CHUNK {
            return Err(format!("the summary section holds a chunk at byte {}", summary_start + at as u64));
        }
        crate::lengths::check(opcode, body).map_err(|e| e.to_string())?;
        at += 9 + body.len();
    }
    Ok(())
}

/// The profile of the header record (right after the magic).
fn read_profile(file: &mut File) -> Option<String> {
    let mut head = [0u8; 9];
    file.seek(SeekFrom::Start(8)).ok()?;
    file.read_exact(&mut head).ok()?;
    if head[0] != mcap::records::op::HEADER {
        return None;
    }
    let len = u64::from_le_bytes(head[1..9].try_into().ok()?);
    let mut body = vec![0u8; usize::try_from(len.min(1 << 16)).ok()?];
    file.read_exact(&mut body).ok()?;
    match crate::lengths::parse_record(head[0], &body).ok()? {
        Record::Header(h) => Some(h.profile),
        _ => None,
    }
}

/// The metadata record at `offset` (`length` bytes, opcode and length included).
fn read_record(file: &mut File, offset: u64, length: u64) -> Result<Option<mcap::records::Metadata>, mcap::McapError> {
    if offset.checked_add(length).is_none_or(|end| end > file.metadata().map_or(0, |m| m.len())) {
        return Err(mcap::McapError::BadIndex);
    }
    file.seek(SeekFrom::Start(offset))?;
    let mut buf = vec![0u8; usize::try_from(length).unwrap_or(usize::MAX).min(64 << 20)];
    file.read_exact(&mut buf)?;
    if buf.len() < 9 {
        return Ok(None);
    }
    if crate::lengths::check(buf[0], &buf[9..]).is_err() {
        return Err(mcap::McapError::BadIndex);
    }
    match mcap::parse_record(buf[0], &buf[9..])? {
        Record::Metadata(m) => Ok(Some(m)),
        _ => Ok(None),
    }
}

/// A message read from a recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BagMessage {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// The file it came from.
    pub file: Arc<Path>,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// Log time, ns (sim time for our recordings).
    pub log_time_ns: u64,
    /// Publish time, ns (sim time for our recordings).
    pub publish_time_ns: u64,
    /// The CDR payload.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// The topic.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Decodes the payload as `T`, checking the channel's type first.
    pub fn decode<T: Message>(&self) -> Result<T, BagError> {
        if self.channel.type_name.as_deref() != Some(T::TYPE_NAME) {
            return Err(BagError::TypeMismatch {
                path: self.file.to_path_buf(),
                topic: self.channel.topic.clone(),
                expected: T::TYPE_NAME,
                found: self.channel.declared_type().unwrap_or_default().to_owned(),
            });
        }
        seg_msgs::decode(&self.data).map_err(|source| BagError::Decode {
            path: self.file.to_path_buf(),
            topic: self.channel.topic.clone(),
            type_name: T::TYPE_NAME.to_owned(),
            log_time_ns: self.log_time_ns,
            source: Box::new(source),
        })
    }
}

/// A decoded message with its times.
#[derive(Clone, Debug, PartialEq)]
pub struct Stamped<T> {
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Publish time, ns.
    pub publish_time_ns: u64,
    /// The message.
    pub msg: T,
}

/// A topic of a recording, over all its files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicSummary {
    /// The topic.
    pub topic: String,
    /// The type of its payloads (schema name, or declared type of a schema-less
    /// channel); several if files disagree.
    pub type_names: Vec<String>,
    /// Whether its channels have a schema.
    pub has_schema: bool,
    /// Messages.
    pub count: u64,
}

/// A recording: one MCAP file, or every `*.mcap` of a folder (in name order).
#[derive(Debug)]
pub struct Bag {
    path: PathBuf,
    files: Vec<BagFile>,
}

impl Bag {
    /// Opens a file, or every `*.mcap` file of a folder (not recursive, in name
    /// order). A missing path is an error naming it; an unfinalised file is read up
    /// to its last complete chunk, with a warning.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|source| BagError::Open { path: path.to_owned(), source })?;
        let files = if meta.is_dir() {
            let mut names: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|source| BagError::Open { path: path.to_owned(), source })?
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            names.sort();
            if names.is_empty() {
                return Err(BagError::NoFiles { path: path.to_owned() });
            }
            names.iter().map(BagFile::open).collect::<Result<Vec<_>, _>>()?
        } else {
            vec![BagFile::open(path)?]
        };
        Ok(Self { path: path.to_owned(), files })
    }

    /// The path opened.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its files.
    pub fn files(&self) -> &[BagFile] {
        &self.files
    }

    /// Every topic, sorted, with its type and message count.
    pub fn topics(&self) -> Vec<TopicSummary> {
        let mut out: BTreeMap<String, TopicSummary> = BTreeMap::new();
        for file in &self.files {
            for c in file.channels() {
                let t = out.entry(c.topic.clone()).or_insert_with(|| TopicSummary {
                    topic: c.topic.clone(),
                    type_names: Vec::new(),
                    has_schema: c.type_name.is_some(),
                    count: 0,
                });
                if let Some(ty) = c.declared_type()
                    && !t.type_names.iter().any(|x| x == ty)
                {
                    t.type_names.push(ty.to_owned());
                }
                t.has_schema &= c.type_name.is_some();
                t.count = t.count.saturating_add(file.counts.get(&c.id).copied().unwrap_or(0));
            }
        }
        out.into_values().collect()
    }

    /// Number of messages.
    pub fn message_count(&self) -> u64 {
        self.files.iter().map(BagFile::message_count).fold(0, u64::saturating_add)
    }

    /// Metadata records of every file, in order.
    pub fn metadata(&self) -> impl Iterator<Item = &(String, BTreeMap<String, String>)> {
        self.files.iter().flat_map(|f| f.metadata.iter())
    }

    /// The first metadata record called `name`.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata().find(|(n, _)| n == name).map(|(_, m)| m)
    }

    /// Every message, file by file, each file in log-time order.
    pub fn messages(&self) -> Messages<'_> {
        Messages::new(self, None)
    }

    /// The messages of `topics` (all must exist), file by file, each file in
    /// log-time order.
    pub fn messages_on(&self, topics: &[&str]) -> Result<Messages<'_>, BagError> {
        for topic in topics {
            self.check_topic(topic)?;
        }
        Ok(Messages::new(self, Some(topics.iter().map(|t| (*t).to_owned()).collect())))
    }

    /// The messages of `topic` decoded as `T`, in log-time order. The topic must exist
    /// and carry `T`; a payload that does not decode is an `Err` item (the iteration
    /// goes on after it).
    pub fn read<T: Message>(&self, topic: &str) -> Result<Typed<'_, T>, BagError> {
        self.check_topic(topic)?;
        for file in &self.files {
            for c in file.channels().filter(|c| c.topic == topic) {
                if c.type_name.as_deref() != Some(T::TYPE_NAME) {
                    return Err(BagError::TypeMismatch {
                        path: file.path.to_path_buf(),
                        topic: topic.to_owned(),
                        expected: T::TYPE_NAME,
                        found: c.declared_type().unwrap_or_default().to_owned(),
                    });
                }
            }
        }
        Ok(Typed { inner: Messages::new(self, Some([topic.to_owned()].into())), _type: PhantomData })
    }

    /// Like [`Self::read`], collected, stopping at the first error.
    pub fn read_all<T: Message>(&self, topic: &str) -> Result<Vec<Stamped<T>>, BagError> {
        self.read::<T>(topic)?.collect()
    }

    fn check_topic(&self, topic: &str) -> Result<(), BagError> {
        if self.files.iter().any(|f| f.channels().any(|c| c.topic == topic)) {
            return Ok(());
        }
        Err(BagError::UnknownTopic {
            path: self.path.clone(),
            topic: topic.to_owned(),
            available: self.topics().into_iter().map(|t| t.topic).collect(),
        })
    }
}

/// Iterator over raw messages (see [`Bag::messages`]).
pub struct Messages<'a> {
    bag: &'a Bag,
    topics: Option<BTreeSet<String>>,
    next_file: usize,
    cursor: Option<Cursor<'a>>,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages").field("topics", &self.topics).field("next_file", &self.next_file).finish()
    }
}

/// Reading position in one file: an indexed reader over its chunks, merged with the
/// loose (unchunked) messages.
struct Cursor<'a> {
    file: &'a BagFile,
    handle: File,
    /// Size of the file (a chunk index may point past its end).
    len: u64,
    reader: IndexedReader,
    channel_ids: Option<BTreeSet<u16>>,
    buf: Vec<u8>,
    next_chunked: Option<BagMessage>,
    chunked_done: bool,
    loose: std::iter::Peekable<std::slice::Iter<'a, (MessageHeader, Vec<u8>)>>,
}

impl<'a> Messages<'a> {
    fn new(bag: &'a Bag, topics: Option<BTreeSet<String>>) -> Self {
        Self { bag, topics, next_file: 0, cursor: None }
    }

    fn open_cursor(&self, file: &'a BagFile) -> Result<Cursor<'a>, BagError> {
        let handle =
            File::open(&*file.path).map_err(|source| BagError::Open { path: file.path.to_path_buf(), source })?;
        let len = handle.metadata().map_err(|e| BagError::io(&*file.path, e))?.len();
        let mut options = IndexedReaderOptions::new()
            .with_order(ReadOrder::LogTime)
            .with_record_length_limit(crate::scan::MAX_RECORD_BYTES);
        let channel_ids = self.topics.as_ref().map(|topics| {
            file.channels.values().filter(|c| topics.contains(&c.topic)).map(|c| c.id).collect::<BTreeSet<u16>>()
        });
        if let Some(topics) = &self.topics {
            options = options.include_topics(topics.iter().cloned());
        }
        let reader =
            IndexedReader::new_with_options(&file.summary, options).map_err(|e| BagError::mcap(&*file.path, e))?;
        Ok(Cursor {
            file,
            handle,
            len,
            reader,
            channel_ids,
            buf: Vec::new(),
            next_chunked: None,
            chunked_done: false,
            loose: file.loose.iter().peekable(),
        })
    }
}

impl Cursor<'_> {
    fn wanted(&self, channel_id: u16) -> bool {
        self.channel_ids.as_ref().is_none_or(|ids| ids.contains(&channel_id))
    }

    fn message(&self, header: &MessageHeader, data: &[u8]) -> Option<BagMessage> {
        let channel = self.file.channels.get(&header.channel_id)?;
        Some(BagMessage {
            channel: Arc::clone(channel),
            file: Arc::clone(&self.file.path),
            sequence: header.sequence,
            log_time_ns: header.log_time,
            publish_time_ns: header.publish_time,
            data: data.to_vec(),
        })
    }

    /// The next message from the chunks, `None` at their end.
    fn pull_chunked(&mut self) -> Result<Option<BagMessage>, BagError> {
        let path = &self.file.path;
        while let Some(event) = self.reader.next_event() {
            match event.map_err(|e| BagError::mcap(&**path, e))? {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    if offset.checked_add(length as u64).is_none_or(|end| end > self.len) {
                        return Err(BagError::mcap(&**path, mcap::McapError::BadChunkStartOffset(offset)));
                    }
                    self.buf.resize(length, 0);
                    self.handle.seek(SeekFrom::Start(offset)).map_err(|e| BagError::io(&**path, e))?;
                    self.handle.read_exact(&mut self.buf).map_err(|e| BagError::io(&**path, e))?;
                    self.reader.insert_chunk_record_data(offset, &self.buf).map_err(|e| BagError::mcap(&**path, e))?;
                }
                IndexedReadEvent::Message { header, data } => {
                    // The indexed reader filters by topic, except when a file has none
                    // of the topics asked for: then it yields everything.
                    if self.channel_ids.as_ref().is_some_and(|ids| !ids.contains(&header.channel_id)) {
                        continue;
                    }
                    let channel = self.file.channels.get(&header.channel_id);
                    if let Some(channel) = channel {
                        return Ok(Some(BagMessage {
                            channel: Arc::clone(channel),
                            file: Arc::clone(path),
                            sequence: header.sequence,
                            log_time_ns: header.log_time,
                            publish_time_ns: header.publish_time,
                            data: data.to_vec(),
                        }));
                    }
                    tracing::warn!("{}: message on unknown channel {} skipped", path.display(), header.channel_id);
                }
            }
        }
        Ok(None)
    }

    fn next(&mut self) -> Option<Result<BagMessage, BagError>> {
        if self.next_chunked.is_none() && !self.chunked_done {
            match self.pull_chunked() {
                Ok(Some(m)) => self.next_chunked = Some(m),
                Ok(None) => self.chunked_done = true,
                Err(e) => {
                    self.chunked_done = true;
                    return Some(Err(e));
                }
            }
        }
        while let Some((h, _)) = self.loose.peek() {
            if self.wanted(h.channel_id) {
                break;
            }
            self.loose.next();
        }
        let loose_first = match (self.loose.peek(), &self.next_chunked) {
            (Some((h, _)), Some(m)) => h.log_time < m.log_time_ns,
            (Some(_), None) => true,
            (None, _) => false,
        };
        if loose_first {
            let (h, data) = self.loose.next()?;
            return self.message(h, data).map(Ok).or_else(|| self.next());
        }
        self.next_chunked.take().map(Ok)
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<BagMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(cursor) = self.cursor.as_mut() {
                if let Some(item) = cursor.next() {
                    return Some(item);
                }
                self.cursor = None;
            }
            let file = self.bag.files.get(self.next_file)?;
            self.next_file += 1;
            if let Some(topics) = &self.topics
                && !file.channels.values().any(|c| topics.contains(&c.topic))
            {
                continue;
            }
            match self.open_cursor(file) {
                Ok(c) => self.cursor = Some(c),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Iterator over decoded messages of one topic (see [`Bag::read`]).
pub struct Typed<'a, T> {
    inner: Messages<'a>,
    _type: PhantomData<fn() -> T>,
}

impl<T> std::fmt::Debug for Typed<'_, T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Typed").field("inner", &self.inner).finish()
    }
}

impl<T: Message> Iterator for Typed<'_, T> {
    type Item = Result<Stamped<T>, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        let m = match self.inner.next()? {
            Ok(m) => m,
            Err(e) => return Some(Err(e)),
        };
        Some(m.decode::<T>().map(|msg| Stamped { log_time_ns: m.log_time_ns, publish_time_ns: m.publish_time_ns, msg }))
    }
}

/// Counts of decodable and undecodable payloads per topic (a full pass).
pub fn decode_check(bag: &Bag) -> Result<HashMap<String, (u64, u64)>, BagError> {
    let mut out: HashMap<String, (u64, u64)> = HashMap::new();
    for m in bag.messages() {
        let m = m?;
        let ok = m
            .channel
            .type_name
            .as_deref()
            .and_then(crate::types::type_info)
            .is_some_and(|t| t.inspect(&m.data).is_ok());
        let e = out.entry(m.channel.topic.clone()).or_default();
        if ok {
            e.0 += 1;
        } else {
            e.1 += 1;
        }
    }
    Ok(out)
}
