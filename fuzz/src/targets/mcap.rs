//! The MCAP readers: seg-bag's reader ([`seg_bag::Bag`], with `seg-bag info`'s
//! [`seg_bag::BagInfo`]), `seg-bag recover`, and the data set builder
//! (`seg_train::dataset::build`, which reads with `dataset::read::{open, read}` and then
//! assembles episodes). They read paths, so each input is written to a scratch file
//! (in `/dev/shm`).
//!
//! Seeds (small, so that inputs/s stay useful; `recordings/sample.mcap` is 2.6 MB):
//! synthetic runs written by seg-bag's writer (compressed and not, with and without
//! message indexes, several chunks), the same cut in the middle (unfinalised), a file
//! written with the mcap crate without CRCs and with uncompressed chunks (so that
//! mutated chunk content is parsed, not rejected by its CRC), and from the real
//! recording: its first messages (START event, first ticks) and its first END event
//! rewritten uncompressed, and its first 4 KiB as they are.

use super::{Env, Target, scratch_file, scratch_path};
use crate::engine::{InputKind, Outcome};
use seg_bag::synth::{SynthEpisode, SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagInfo, BagWriter, FileState, WriterOptions};
use seg_msgs::{Outcome as EpOutcome, TaskType};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::time::Duration;

/// Most messages a target iterates (a file of a few KiB holds far fewer).
const MAX_MESSAGES: usize = 100_000;

fn writer_options(compress: bool, indexes: bool, chunk_size: u64) -> WriterOptions {
    WriterOptions {
        chunk_size,
        max_chunk_age: Duration::from_hours(1),
        compress,
        compression_level: 0,
        message_indexes: indexes,
        library: "seg-fuzz seed".into(),
    }
}

/// A synthetic run (`episodes` of `ticks` ticks, 8 beams, 2 path points) as an MCAP
/// file written by [`BagWriter`].
fn synth_file(episodes: &[(TaskType, EpOutcome)], ticks: u32, options: WriterOptions) -> Result<Vec<u8>, String> {
    let spec = SynthSpec {
        episodes: episodes
            .iter()
            .map(|&(task_type, outcome)| SynthEpisode { task_type, ev_slot: 15, outcome, ticks })
            .collect(),
        dt_ns: 100_000_000,
        beams: 8,
        path_points: 2,
    };
    let messages = synthesize(&spec).map_err(|e| e.to_string())?;
    let mut w = BagWriter::new(Cursor::new(Vec::new()), "seed.mcap", options).map_err(|e| e.to_string())?;
    write_all(&mut w, &messages).map_err(|e| e.to_string())?;
    w.write_metadata("seg.run", BTreeMap::from([("graph".to_owned(), "fuzz".to_owned())]))
        .map_err(|e| e.to_string())?;
    let (_, cursor) = w.finish_into_inner().map_err(|e| e.to_string())?;
    Ok(cursor.into_inner())
}

/// A file written with the mcap crate directly: no CRCs, uncompressed chunks of about
/// 1 KiB, a schema-less channel, a metadata record and an attachment.
fn raw_file() -> Result<Vec<u8>, String> {
    let e = |e: mcap::McapError| e.to_string();
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .library("seg-fuzz seed")
        .compression(None)
        .chunk_size(Some(1024))
        .calculate_chunk_crcs(false)
        .calculate_data_section_crc(false)
        .calculate_summary_section_crc(false)
        .calculate_attachment_crcs(false)
        .create(Cursor::new(Vec::new()))
        .map_err(e)?;
    let spec = SynthSpec {
        episodes: vec![SynthEpisode {
            task_type: TaskType::OvYields,
            ev_slot: 16,
            outcome: EpOutcome::Success,
            ticks: 2,
        }],
        dt_ns: 100_000_000,
        beams: 4,
        path_points: 1,
    };
    let messages = synthesize(&spec).map_err(|e| e.to_string())?;
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, m) in messages.iter().enumerate() {
        let topic = m.topic();
        let id = if let Some(id) = channels.get(&topic) {
            *id
        } else {
            let schema = seg_msgs::schema_for(m.type_name).unwrap_or_default();
            let sid = w.add_schema(m.type_name, "ros2msg", schema.as_bytes()).map_err(e)?;
            let meta = BTreeMap::from([("seg.key".to_owned(), format!("seg{topic}"))]);
            let id = w.add_channel(sid, &topic, "cdr", &meta).map_err(e)?;
            channels.insert(topic, id);
            id
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq as u32,
            log_time: m.stamp_ns,
            publish_time: m.stamp_ns,
        };
        w.write_to_known_channel(&header, &m.payload).map_err(e)?;
    }
    let untyped = w.add_channel(0, "/ov/expert", "cdr", &BTreeMap::new()).map_err(e)?;
    let header = mcap::records::MessageHeader { channel_id: untyped, sequence: 0, log_time: 1, publish_time: 1 };
    w.write_to_known_channel(&header, &[0, 1, 0, 0, 7]).map_err(e)?;
    w.write_metadata(&mcap::records::Metadata {
        name: "seg.run".into(),
        metadata: BTreeMap::from([("k".to_owned(), "v".to_owned())]),
    })
    .map_err(e)?;
    w.attach(&mcap::Attachment {
        log_time: 5,
        create_time: 6,
        name: "note.txt".into(),
        media_type: "text/plain".into(),
        data: std::borrow::Cow::Borrowed(b"seed"),
    })
    .map_err(e)?;
    w.finish().map_err(e)?;
    Ok(w.into_inner().into_inner())
}

/// From the real recording: its first `n` messages and its first END event, rewritten
/// uncompressed (same topics, schemas, metadata and payloads).
fn sample_head(env: &Env, n: usize) -> Result<Vec<u8>, String> {
    let path = env.root.join("recordings/sample.mcap");
    let bag = Bag::open(&path).map_err(|e| e.to_string())?;
    let mut w = BagWriter::new(Cursor::new(Vec::new()), "seed.mcap", writer_options(false, true, 4096))
        .map_err(|e| e.to_string())?;
    let mut end_written = false;
    for (i, m) in bag.messages().enumerate() {
        let m = m.map_err(|e| e.to_string())?;
        let is_end = m.topic() == "/episode" && i >= n;
        if i >= n && (end_written || !is_end) {
            if end_written {
                break;
            }
            continue;
        }
        end_written |= is_end;
        let kind = match m.channel.type_name.as_deref() {
            Some(t) => seg_bag::ChannelKind::Typed(t),
            None => seg_bag::ChannelKind::Untyped,
        };
        let id = w.channel(m.topic(), kind).map_err(|e| e.to_string())?;
        w.write(id, m.log_time_ns, m.publish_time_ns, &m.data).map_err(|e| e.to_string())?;
    }
    for (name, meta) in bag.metadata() {
        w.write_metadata(name, meta.clone()).map_err(|e| e.to_string())?;
    }
    let (_, cursor) = w.finish_into_inner().map_err(|e| e.to_string())?;
    Ok(cursor.into_inner())
}

/// The seeds of every MCAP target.
fn seeds(env: &Env) -> Result<Vec<Vec<u8>>, String> {
    let one = [(TaskType::Solo, EpOutcome::Success)];
    let two = [(TaskType::EvYields, EpOutcome::Collision), (TaskType::OvYields, EpOutcome::Timeout)];
    let plain = synth_file(&one, 3, writer_options(false, true, 2048))?;
    let mut out = vec![
        plain.clone(),
        synth_file(&one, 3, writer_options(true, true, 512 * 1024))?,
        synth_file(&two, 2, writer_options(false, false, 1024))?,
        raw_file()?,
        sample_head(env, 40)?,
    ];
    // Unfinalised: cut inside the data section.
    out.push(plain[..plain.len() / 2].to_vec());
    let sample = env.read("recordings/sample.mcap")?;
    out.push(sample[..sample.len().min(4096)].to_vec());
    Ok(out)
}

fn dict(_: &Env) -> Vec<Vec<u8>> {
    let mut d: Vec<Vec<u8>> = vec![
        mcap::MAGIC.to_vec(),
        b"ros2".to_vec(),
        b"cdr".to_vec(),
        b"ros2msg".to_vec(),
        b"zstd".to_vec(),
        b"lz4".to_vec(),
        b"/episode".to_vec(),
        b"/ego/state".to_vec(),
        b"/ego/scan".to_vec(),
        b"/_malformed/ego/state".to_vec(),
        b"seg.declared_type".to_vec(),
        b"sensor_msgs/msg/LaserScan".to_vec(),
        b"seg_msgs/msg/EpisodeEvent".to_vec(),
        seg_msgs::cdr::ENCAPSULATION_HEADER.to_vec(),
    ];
    // Record opcodes with a length of 0 (a record header).
    for op in 0x01..=0x0f_u8 {
        let mut r = vec![op];
        r.extend_from_slice(&0u64.to_le_bytes());
        d.push(r);
    }
    d
}

fn state_name(s: &FileState) -> &'static str {
    match s {
        FileState::Finalised => "finalised",
        FileState::Unfinalised { .. } => "unfinalised",
    }
}

/// Opens the input with seg-bag, lists it, iterates and decodes every message, and
/// builds `seg-bag info`'s report.
fn bag_reader(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let path = scratch_file("bag-reader.mcap", data)?;
    let Some(bag) = out.ok("open", Bag::open(&path)) else { return Ok(()) };
    for f in bag.files() {
        out.add(state_name(f.state()));
        if let FileState::Unfinalised { reason, .. } = f.state() {
            out.add(reason);
        }
        let _ = std::hint::black_box((f.profile(), f.time_range(), f.chunk_count(), f.message_count()));
    }
    let topics = bag.topics();
    out.count("topics", topics.len());
    let mut n = 0usize;
    for m in bag.messages().take(MAX_MESSAGES) {
        n += 1;
        match m {
            Ok(m) => {
                if let Some(info) = m.channel.type_name.as_deref().and_then(seg_bag::types::type_info) {
                    match info.inspect(&m.data) {
                        Ok(_) => out.add(&format!("{} decodes", info.type_name)),
                        Err(e) => out.error("payload", &e),
                    }
                }
            }
            Err(e) => out.error("message", &e),
        }
    }
    out.count("messages", n);
    for t in &topics {
        if t.type_names.iter().any(|n| n == <seg_msgs::EpisodeEvent as seg_msgs::Message>::TYPE_NAME) {
            match bag.read_all::<seg_msgs::EpisodeEvent>(&t.topic) {
                Ok(v) => out.count("episode events", v.len()),
                Err(e) => out.error("read episode events", &e),
            }
        }
    }
    match BagInfo::of(&bag) {
        Ok(info) => {
            out.count("episodes", info.episodes.len());
            let _ = std::hint::black_box(info.render_text());
        }
        Err(e) => out.error("info", &e),
    }
    match seg_bag::reader::decode_check(&bag) {
        Ok(m) => out.count("decode check topics", m.len()),
        Err(e) => out.error("decode check", &e),
    }
    Ok(())
}

/// `seg-bag recover` of the input. Oracle: what it writes opens as a finalised file
/// whose messages all read, as many per topic as the report says.
fn bag_recover(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    let input = scratch_file("bag-recover-in.mcap", data)?;
    let output = scratch_path("bag-recover-out.mcap")?;
    let Some(report) = out.ok("recover", seg_bag::recover(&input, &output)) else { return Ok(()) };
    out.add(&report.end);
    out.count("recovered messages", usize::try_from(report.messages).unwrap_or(usize::MAX));
    out.count("bad chunks", report.bad_chunks.len());
    let bag = Bag::open(&output).map_err(|e| format!("the recovered file does not open: {e}"))?;
    if let Some(f) = bag.files().iter().find(|f| *f.state() != FileState::Finalised) {
        return Err(format!("the recovered file is not finalised: {:?}", f.state()));
    }
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    for m in bag.messages().take(MAX_MESSAGES) {
        let m = m.map_err(|e| format!("a message of the recovered file does not read: {e}"))?;
        *per_topic.entry(m.topic().to_owned()).or_insert(0) += 1;
    }
    if per_topic != report.per_topic {
        return Err(format!(
            "the recovered file has {per_topic:?} messages per topic, the report says {:?}",
            report.per_topic
        ));
    }
    Ok(())
}

/// The data set builder on the input, as `seg-train dataset FILE` runs it.
fn dataset_build(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    use seg_train::dataset::{BuildOptions, DatasetConfig, build};
    static CONFIG: std::sync::OnceLock<DatasetConfig> = std::sync::OnceLock::new();
    let cfg = CONFIG.get_or_init(DatasetConfig::default);
    let path = scratch_file("dataset-build.mcap", data)?;
    match build(&[path], cfg, &BuildOptions { strict: false, progress: false }) {
        Ok(b) => {
            out.add("built");
            out.count("transitions", b.summary.transitions);
            for s in &b.summary.sources {
                out.count("episodes found", s.episodes_found);
                out.count("episodes used", s.episodes_used);
            }
            for d in &b.summary.dropped {
                out.add(d.reason.as_str());
            }
        }
        Err(e) => out.error("build", &e),
    }
    Ok(())
}

/// The MCAP targets.
pub static TARGETS: [Target; 3] = [
    Target {
        name: "bag-reader",
        about: "seg_bag::Bag::open, messages (decoded), read, BagInfo, decode_check; seeds: seg-bag writer files, \
                recordings/sample.mcap's head",
        kind: InputKind::Binary,
        hidden: false,
        max_len: 256 * 1024,
        seeds,
        dict,
        run: bag_reader,
        mutate: None,
    },
    Target {
        name: "bag-recover",
        about: "seg_bag::recover; oracle: the output opens finalised with the reported messages per topic",
        kind: InputKind::Binary,
        hidden: false,
        max_len: 256 * 1024,
        seeds,
        dict,
        run: bag_recover,
        mutate: None,
    },
    Target {
        name: "dataset-build",
        about: "seg_train::dataset::build (read::open, read::read, episode::assemble, replay) on one file",
        kind: InputKind::Binary,
        hidden: false,
        max_len: 256 * 1024,
        seeds,
        dict,
        run: dataset_build,
        mutate: None,
    },
];
