//! `seg-bag recover`: rewrite the readable part of a truncated or unfinalised MCAP
//! file as a valid, finalised one.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::{Attachment, Message};
use serde::Serialize;

use crate::error::BagError;
use crate::scan::{Item, WalkEnd, walk};
use crate::writer::{PROFILE, WriterOptions};

/// What [`recover`] salvaged and what it lost.
#[derive(Clone, Debug, Serialize)]
pub struct RecoverReport {
    /// The damaged file.
    pub input: PathBuf,
    /// The file written.
    pub output: PathBuf,
    /// Size of the input, bytes.
    pub input_len: u64,
    /// Bytes of the input read as complete records.
    pub valid_len: u64,
    /// Whether the input's data section was complete (it only lacked, or had a broken,
    /// summary).
    pub complete: bool,
    /// Why reading stopped, in words.
    pub end: String,
    /// Complete chunks recovered.
    pub chunks: u64,
    /// Messages recovered.
    pub messages: u64,
    /// Messages recovered per topic.
    pub per_topic: BTreeMap<String, u64>,
    /// Metadata records recovered (by name).
    pub metadata: Vec<String>,
    /// Attachments recovered.
    pub attachments: u64,
    /// Chunks dropped because their content was damaged: byte offset and reason.
    pub bad_chunks: Vec<(u64, String)>,
    /// Messages dropped because their channel was never defined.
    pub orphan_messages: u64,
    /// Log time of the first and last message recovered (ns).
    pub log_time_range: Option<(u64, u64)>,
}

impl RecoverReport {
    /// Bytes of the input that could not be used.
    pub fn lost_bytes(&self) -> u64 {
        self.input_len - self.valid_len
    }
}

/// Reads `input` record by record up to the first incomplete or unparsable one, and
/// writes every complete chunk's messages (and every schema, channel, metadata record
/// and attachment before that point) into a new, finalised MCAP `output`.
///
/// Never panics on any input; a file that is not MCAP at all is an error.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, BagError> {
    let options = WriterOptions::default();
    let file = File::create(output).map_err(|source| BagError::Create { path: output.to_owned(), source })?;
    let mut writer: Option<mcap::Writer<BufWriter<File>>> = None;
    let mut pending = Some(BufWriter::with_capacity(1 << 20, file));
    let mut per_topic = BTreeMap::new();
    let mut metadata = Vec::new();
    let mut attachments = 0;
    let mut range: Option<(u64, u64)> = None;
    let open = |profile: &str, w: BufWriter<File>| {
        mcap::WriteOptions::new()
            .profile(profile)
            .library(options.library.clone())
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(options.chunk_size))
            .compression_threads(0)
            .create(w)
            .map_err(|e| BagError::mcap(output, e))
    };

    let walked = walk(input, |item| {
        if writer.is_none() {
            // The header (first record) gives the profile; a file cut before it gets ours.
            let profile = if let Item::Header(h) = &item { h.profile.clone() } else { PROFILE.to_owned() };
            if let Some(w) = pending.take() {
                writer = Some(open(&profile, w)?);
            }
        }
        let Some(w) = writer.as_mut() else {
            return Ok(());
        };
        match item {
            Item::Message { channel, header, data, .. } => {
                w.write(&Message {
                    channel: Arc::clone(channel),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: std::borrow::Cow::Borrowed(data),
                })
                .map_err(|e| BagError::mcap(output, e))?;
                *per_topic.entry(channel.topic.clone()).or_insert(0) += 1;
                range = Some(match range {
                    None => (header.log_time, header.log_time),
                    Some((a, b)) => (a.min(header.log_time), b.max(header.log_time)),
                });
            }
            Item::Metadata(m) => {
                w.write_metadata(m).map_err(|e| BagError::mcap(output, e))?;
                metadata.push(m.name.clone());
            }
            Item::Attachment { header, data } => {
                w.attach(&Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name.clone(),
                    media_type: header.media_type.clone(),
                    data: std::borrow::Cow::Borrowed(data),
                })
                .map_err(|e| BagError::mcap(output, e))?;
                attachments += 1;
            }
            // Schemas and channels are written with their first message.
            Item::Header(_) | Item::Schema(_) | Item::Channel(_) | Item::ChunkEnd(_) => {}
        }
        Ok(())
    })?;

    let mut w = match (writer, pending) {
        (Some(w), _) => w,
        (None, Some(p)) => open(PROFILE, p)?,
        (None, None) => unreachable!("the output is either pending or open"),
    };
    w.finish().map_err(|e| BagError::mcap(output, e))?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner).map_err(|e| BagError::io(output, e))?;

    let end = match &walked.end {
        WalkEnd::Complete => "the data section was complete".to_owned(),
        WalkEnd::Unfinished => "the file ends between records (unfinalised)".to_owned(),
        WalkEnd::Truncated { opcode: Some(op), missing } => {
            format!("the file ends inside a {} record ({missing} bytes missing)", opcode_name(*op))
        }
        WalkEnd::Truncated { opcode: None, missing } => {
            format!("the file ends inside the magic bytes ({missing} missing)")
        }
        WalkEnd::BadRecord { opcode, error } => format!("a {} record cannot be parsed: {error}", opcode_name(*opcode)),
    };
    Ok(RecoverReport {
        input: input.to_owned(),
        output: output.to_owned(),
        input_len: walked.file_len,
        valid_len: walked.valid_len,
        complete: walked.end == WalkEnd::Complete,
        end,
        chunks: walked.chunks,
        messages: walked.messages,
        per_topic,
        metadata,
        attachments,
        bad_chunks: walked.bad_chunks,
        orphan_messages: walked.orphan_messages,
        log_time_range: range,
    })
}

/// The record name of an opcode, for messages.
pub fn opcode_name(opcode: u8) -> String {
    use mcap::records::op;
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message index".into(),
        op::CHUNK_INDEX => "chunk index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata index".into(),
        op::SUMMARY_OFFSET => "summary offset".into(),
        op::DATA_END => "data end".into(),
        other => format!("opcode {other:#04x}"),
    }
}
