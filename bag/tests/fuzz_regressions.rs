//! Regression tests of what fuzzing (`seg-fuzz`, targets `bag-reader`, `bag-recover` and
//! `dataset-build`, see fuzz/README.md) found in the readers: each builds the kind of
//! damaged file the fuzzer made, from a valid recording, and checks that it is read with
//! a clear error or warning, without a panic or a huge allocation.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::io::Cursor;
use std::ops::Range;
use std::path::{Path, PathBuf};

use mcap::records::op;
use seg_bag::synth::{SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagInfo, BagWriter, FileState, WriterOptions, recover};

/// A finalised recording of a short synthetic run: 1 episode of each task type, 3 ticks.
fn recording(compress: bool) -> Vec<u8> {
    let msgs = synthesize(&SynthSpec::per_task_type(1, 3)).unwrap();
    let options = WriterOptions { chunk_size: 4096, compress, ..WriterOptions::default() };
    let mut w = BagWriter::new(Cursor::new(Vec::new()), "r.mcap", options).unwrap();
    w.write_metadata("seg.recorder", [("k".to_owned(), "v".to_owned())].into()).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish_into_inner().unwrap().1.into_inner()
}

/// Every record from byte `from` on: (opcode, body range), up to the footer (included).
fn records(bytes: &[u8], from: usize) -> Vec<(u8, Range<usize>)> {
    let mut out = Vec::new();
    let mut at = from;
    while at + 9 <= bytes.len() {
        let opcode = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((opcode, at + 9..at + 9 + len));
        if opcode == op::FOOTER {
            break;
        }
        at += 9 + len;
    }
    out
}

/// Where the summary section starts, and the body of its first `opcode` record. The
/// footer's summary CRC is zeroed (0: not checked), so that the patched summary is
/// read as it is.
fn summary_record(bytes: &mut [u8], opcode: u8) -> Range<usize> {
    let n = bytes.len();
    bytes[n - 12..n - 8].fill(0);
    let summary_start = u64::from_le_bytes(bytes[n - 37 + 9..n - 37 + 17].try_into().unwrap()) as usize;
    records(bytes, summary_start).into_iter().find(|(o, _)| *o == opcode).unwrap().1
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn put_u32(bytes: &mut [u8], at: usize, v: u32) {
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

fn put_u64(bytes: &mut [u8], at: usize, v: u64) {
    bytes[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

fn reason(bag: &Bag) -> String {
    match bag.files()[0].state() {
        FileState::Unfinalised { reason, .. } => reason.clone(),
        FileState::Finalised => String::from("finalised"),
    }
}

/// The magic and a header record: the start of an unfinalised file.
fn head() -> Vec<u8> {
    let mut b = mcap::MAGIC.to_vec();
    let mut body = 4u32.to_le_bytes().to_vec();
    body.extend_from_slice(b"ros2");
    body.extend_from_slice(&0u32.to_le_bytes());
    b.push(op::HEADER);
    b.extend_from_slice(&(body.len() as u64).to_le_bytes());
    b.extend_from_slice(&body);
    b
}

fn push_record(b: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    b.push(opcode);
    b.extend_from_slice(&(body.len() as u64).to_le_bytes());
    b.extend_from_slice(body);
}

/// Fuzzing found it: a metadata record whose name declares 1.7 GiB in a 1 KiB file. The
/// mcap crate reserved the declared length before failing (an abort where the system
/// does not overcommit); now the walk stops there naming the field.
#[test]
fn regression_bag_metadata_record_with_a_huge_string_length() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = head();
    let mut body = 0x6c00_0000u32.to_le_bytes().to_vec();
    body.extend_from_slice(b"seg.recorder and then the file ends");
    push_record(&mut b, op::METADATA, &body);
    let path = write(dir.path(), "meta.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    let r = reason(&bag);
    assert!(r.contains("metadata name") && r.contains("1811939328"), "{r}");
    let report = recover(&path, &dir.path().join("out.mcap")).unwrap();
    assert!(report.end.contains("metadata name"), "{}", report.end);
}

/// Fuzzing found it (with this crate's chunk reading, which feeds the mcap crate's
/// linear reader the whole chunk record): a chunk whose records run past its compressed
/// size into its padding made that reader's count of what is left underflow (a panic).
/// The chunk is now dropped naming the record.
#[test]
fn regression_bag_chunk_record_crossing_the_chunk_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = recording(false);
    let chunk = records(&b, 8).into_iter().find(|(o, _)| *o == op::CHUNK).unwrap().1;
    // Header: 3 x u64, u32 CRC, compression "" (u32 0), then the u64 compressed size.
    let size_at = chunk.start + 8 * 3 + 4 + 4;
    let size = u64::from_le_bytes(b[size_at..size_at + 8].try_into().unwrap());
    put_u64(&mut b, size_at, size - 5);
    put_u32(&mut b, chunk.start + 24, 0); // no CRC
    // Cut after that chunk: an unfinalised file, walked.
    b.truncate(chunk.end);
    let path = write(dir.path(), "chunk.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    assert_eq!(bag.message_count(), 0, "the chunk is dropped");
    let out = dir.path().join("out.mcap");
    let report = recover(&path, &out).unwrap();
    assert_eq!(report.bad_chunks.len(), 1);
    assert!(report.bad_chunks[0].1.contains("crosses their end"), "{:?}", report.bad_chunks);
}

/// Fuzzing found it: a statistics record whose per-channel counts add up past `u64::MAX`
/// made `message_count` (and `seg-bag info`) panic on the overflow; the sums saturate.
#[test]
fn regression_bag_statistics_with_overflowing_counts() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = recording(true);
    let stats = summary_record(&mut b, op::STATISTICS);
    // message_count, 3 counts (u16, 4 x u32), start and end time, then the map.
    let map_len_at = stats.start + 8 + 2 + 4 * 4 + 8 + 8;
    let map_len = u32::from_le_bytes(b[map_len_at..map_len_at + 4].try_into().unwrap()) as usize;
    for entry in (map_len_at + 4..map_len_at + 4 + map_len).step_by(10) {
        put_u64(&mut b, entry + 2, u64::MAX / 2);
    }
    let path = write(dir.path(), "stats.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    assert_eq!(bag.files()[0].state(), &FileState::Finalised);
    assert_eq!(bag.message_count(), u64::MAX);
    assert!(bag.topics().iter().all(|t| t.count == u64::MAX / 2));
    BagInfo::of(&bag).unwrap().render_text();
}

/// Fuzzing found it: a statistics record whose last message time is before its first
/// made `seg-bag info` panic on the subtraction; the duration is 0.
#[test]
fn regression_bag_statistics_with_end_before_start() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = recording(true);
    let stats = summary_record(&mut b, op::STATISTICS);
    put_u64(&mut b, stats.start + 8 + 2 + 4 * 4, u64::MAX); // message_start_time
    let path = write(dir.path(), "times.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    let info = BagInfo::of(&bag).unwrap();
    assert_eq!(info.duration_s, 0.0);
}

/// Opens a recording whose first summary record `opcode` has the string length at byte
/// `at` of its body set to 2 GiB: the summary is refused (with a warning naming the
/// field), and the file is read by walking its records instead. That nothing near 2 GiB
/// is reserved is checked by seg-fuzz's regression tests, which replay the fuzzer's
/// inputs under its counting allocator (fuzz/tests/regressions.rs).
fn huge_summary_string(opcode: u8, at: impl Fn(&[u8], Range<usize>) -> usize) {
    let dir = tempfile::tempdir().unwrap();
    let mut b = recording(true);
    let n = synthesize(&SynthSpec::per_task_type(1, 3)).unwrap().len() as u64;
    let rec = summary_record(&mut b, opcode);
    let at = at(&b, rec);
    put_u32(&mut b, at, 0x7fff_ffff);
    let path = write(dir.path(), "summary.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    assert!(matches!(bag.files()[0].state(), FileState::Unfinalised { .. }), "walked, not read through the summary");
    assert_eq!(bag.messages().flatten().count() as u64, n);
}

/// Fuzzing found it: a chunk index in the summary whose compression name declares
/// 70 MiB. The mcap crate's summary reader reserved it before failing.
#[test]
fn regression_bag_summary_chunk_index_with_a_huge_string_length() {
    // 4 x u64, the offsets map (u32 length, entries), u64 message index length.
    let at = |b: &[u8], r: Range<usize>| {
        let map_len = u32::from_le_bytes(b[r.start + 32..r.start + 36].try_into().unwrap()) as usize;
        r.start + 36 + map_len + 8
    };
    huge_summary_string(op::CHUNK_INDEX, at);
}

/// Fuzzing found it: a metadata index in the summary whose name declares 320 MiB (the
/// data set builder reserved it, through seg-bag).
#[test]
fn regression_bag_summary_metadata_index_with_a_huge_string_length() {
    huge_summary_string(op::METADATA_INDEX, |_, r| r.start + 16);
}

/// Found reading the reader while fixing the above: a chunk index in the summary whose
/// sizes go past the end of the file. The reader zero-filled a buffer of the indexed
/// size (up to the whole `u64` range) before its read failed; now it refuses a chunk
/// past the end of the file, and chunks over 256 MiB.
#[test]
fn regression_bag_summary_chunk_index_beyond_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (what, delta, sizes) in
        [("compressed size", 0, [100 << 20, 1 << 40]), ("uncompressed size", 8, [300 << 20, 1 << 40])]
    {
        for size in sizes {
            let mut b = recording(true);
            let rec = summary_record(&mut b, op::CHUNK_INDEX);
            let map_len = u32::from_le_bytes(b[rec.start + 32..rec.start + 36].try_into().unwrap()) as usize;
            let compression_len_at = rec.start + 36 + map_len + 8;
            let compression_len =
                u32::from_le_bytes(b[compression_len_at..compression_len_at + 4].try_into().unwrap()) as usize;
            put_u64(&mut b, compression_len_at + 4 + compression_len + delta, size);
            let path = write(dir.path(), "index.mcap", &b);
            let bag = Bag::open(&path).unwrap();
            let first = bag.messages().next().unwrap();
            assert!(first.is_err(), "{what} {size}: {first:?}");
        }
    }
}

/// An attachment record that ends right after its data length, without its CRC: the
/// mcap crate slices the CRC out of the body unchecked (a panic); the walk now stops there.
#[test]
fn regression_bag_attachment_without_its_crc() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = head();
    let mut body = vec![0u8; 16];
    for s in [&b"a.txt"[..], b"text/plain"] {
        body.extend_from_slice(&(s.len() as u32).to_le_bytes());
        body.extend_from_slice(s);
    }
    body.extend_from_slice(&0u64.to_le_bytes());
    push_record(&mut b, op::ATTACHMENT, &body);
    let path = write(dir.path(), "attachment.mcap", &b);
    let bag = Bag::open(&path).unwrap();
    assert!(reason(&bag).contains("CRC"), "{}", reason(&bag));
    recover(&path, &dir.path().join("out.mcap")).unwrap();
}
