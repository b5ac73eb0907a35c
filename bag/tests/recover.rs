//! `recover` on files cut at many byte offsets: always a valid, finalised MCAP holding
//! exactly the messages of the complete chunks before the cut; never a panic.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;

use seg_bag::scan::{Item, WalkEnd, walk};
use seg_bag::synth::{SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagWriter, FileState, WriterOptions, recover};

/// A recording with metadata first (as the recorder writes it) and many small chunks.
fn recording(path: &Path) -> u64 {
    let msgs = synthesize(&SynthSpec::per_task_type(1, 6)).unwrap();
    let mut w = BagWriter::create(path, WriterOptions { chunk_size: 8 * 1024, ..WriterOptions::default() }).unwrap();
    w.write_metadata("seg.recorder", BTreeMap::from([("namespace".to_owned(), "seg/w0".to_owned())])).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish().unwrap();
    msgs.len() as u64
}

/// (end offset of each complete chunk, messages up to and including it).
fn chunk_ends(path: &Path) -> Vec<(u64, u64)> {
    let mut out = Vec::new();
    let mut n = 0;
    walk(path, |item| {
        match item {
            Item::Message { .. } => n += 1,
            Item::ChunkEnd(index) => out.push((index.chunk_start_offset + index.chunk_length, n)),
            _ => {}
        }
        Ok(())
    })
    .unwrap();
    out
}

/// Checks `path` with the mcap crate's own strict reader: magic at both ends, summary,
/// every message linked to its channel.
fn independent_count(path: &Path) -> u64 {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let streamed = mcap::MessageStream::new(&bytes).unwrap().map(Result::unwrap).count() as u64;
    assert_eq!(summary.stats.unwrap().message_count, streamed);
    streamed
}

#[test]
fn recover_salvages_every_complete_chunk_at_every_cut() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    let total = recording(&full);
    let bytes = std::fs::read(&full).unwrap();
    let ends = chunk_ends(&full);
    assert!(ends.len() >= 5, "want many chunks, got {}", ends.len());
    assert_eq!(ends.last().unwrap().1, total);

    let mut cuts: Vec<u64> = (0..bytes.len() as u64).step_by(53).collect();
    for (end, _) in &ends {
        cuts.extend([end - 1, *end, end + 1]);
    }
    cuts.extend([1, 7, 8, 9, 20, bytes.len() as u64 - 1, bytes.len() as u64]);
    cuts.sort_unstable();
    cuts.dedup();

    let cut_path = dir.path().join("cut.mcap");
    let out_path = dir.path().join("recovered.mcap");
    for &cut in &cuts {
        std::fs::write(&cut_path, &bytes[..cut as usize]).unwrap();
        let expected = ends.iter().take_while(|(end, _)| *end <= cut).last().map_or(0, |(_, n)| *n);
        let report = recover(&cut_path, &out_path).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert_eq!(report.messages, expected, "cut at {cut}: {report:?}");
        assert_eq!(independent_count(&out_path), expected, "cut at {cut}");
        assert_eq!(report.valid_len + report.lost_bytes(), cut);
        // Our reader sees a finalised file with the same content.
        let bag = Bag::open(&out_path).unwrap();
        assert_eq!(*bag.files()[0].state(), FileState::Finalised);
        assert_eq!(bag.messages().map(Result::unwrap).count() as u64, expected);
        // Metadata (written before the first chunk) survives once the cut is past it.
        if cut >= ends[0].0 {
            assert_eq!(report.metadata, ["seg.recorder"], "cut at {cut}");
        }
        if cut == bytes.len() as u64 {
            assert!(report.complete);
        }
        // The unrecovered file reads the same messages (with a warning).
        if cut >= 8 {
            let raw = Bag::open(&cut_path).unwrap();
            assert_eq!(raw.message_count(), expected, "cut at {cut}");
        }
    }
}

#[test]
fn recovering_a_good_file_keeps_everything_and_is_idempotent() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    let total = recording(&full);
    let once = dir.path().join("once.mcap");
    let twice = dir.path().join("twice.mcap");
    let r1 = recover(&full, &once).unwrap();
    assert!(r1.complete);
    assert_eq!(r1.messages, total);
    assert_eq!(r1.lost_bytes(), r1.input_len - r1.valid_len);
    let r2 = recover(&once, &twice).unwrap();
    assert_eq!(r2.messages, total);
    assert_eq!(r1.per_topic, r2.per_topic);
    let a: Vec<_> = Bag::open(&full).unwrap().messages().map(Result::unwrap).map(|m| (m.log_time_ns, m.data)).collect();
    let b: Vec<_> =
        Bag::open(&twice).unwrap().messages().map(Result::unwrap).map(|m| (m.log_time_ns, m.data)).collect();
    assert_eq!(a, b);
    let bag = Bag::open(&twice).unwrap();
    assert_eq!(bag.files()[0].profile(), "ros2");
    assert!(bag.metadata_named("seg.recorder").is_some());
}

#[test]
fn damaged_chunks_are_skipped_and_garbage_is_not_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    recording(&full);
    let ends = chunk_ends(&full);
    let mut bytes = std::fs::read(&full).unwrap();
    // Flip a byte inside the second chunk's compressed data: its CRC (or zstd) fails,
    // the records around it are intact.
    let (first_end, first_n) = ends[0];
    let (second_end, second_n) = ends[1];
    let mid = usize::try_from(u64::midpoint(first_end, second_end)).unwrap();
    bytes[mid] ^= 0xff;
    let damaged = dir.path().join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let out = dir.path().join("out.mcap");
    let report = recover(&damaged, &out).unwrap();
    assert_eq!(report.bad_chunks.len(), 1, "{report:?}");
    let total = ends.last().unwrap().1;
    assert_eq!(report.messages, total - (second_n - first_n));
    assert!(!matches!(report.end.as_str(), ""));
    assert_eq!(independent_count(&out), report.messages);

    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"PK\x03\x04 certainly not mcap").unwrap();
    let err = recover(&garbage, &out).unwrap_err();
    assert!(err.to_string().contains("garbage.mcap"), "{err}");
    let err = recover(&dir.path().join("missing.mcap"), &out).unwrap_err();
    assert!(err.to_string().contains("missing.mcap"), "{err}");
}

#[test]
fn walk_reports_why_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    recording(&full);
    let bytes = std::fs::read(&full).unwrap();
    let report = walk(&full, |_| Ok(())).unwrap();
    assert_eq!(report.end, WalkEnd::Complete);
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let report = walk(&cut, |_| Ok(())).unwrap();
    assert!(matches!(report.end, WalkEnd::Truncated { opcode: Some(_), missing } if missing > 0), "{report:?}");
    std::fs::write(&cut, &bytes[..4]).unwrap();
    let report = walk(&cut, |_| Ok(())).unwrap();
    assert_eq!(report.end, WalkEnd::Truncated { opcode: None, missing: 4 });
}
