//! Third-party readers: a recording decodes message by message with the `PyPI` `mcap` +
//! `mcap-ros2-support` packages (the project venv, made by scripts/setup.sh), and their
//! counts per topic equal ours.

// Test helpers outside #[test] functions unwrap too (clippy.toml only covers the tests).
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use seg_bag::synth::{SynthSpec, synthesize, write_all};
use seg_bag::{Bag, BagWriter, ChannelKind, WriterOptions};

/// The project venv's python (scripts/setup.sh makes it); the test fails without it.
fn venv_python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup.sh to create the venv with mcap and mcap-ros2-support",
        python.display()
    );
    python
}

/// Runs `bag/tests/read_mcap.py` on `file`.
pub fn python_read(python: &Path, file: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_mcap.py");
    let out = Command::new(python).arg(&script).arg(file).output().unwrap();
    assert!(
        out.status.success(),
        "read_mcap.py failed on {}:\n{}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn counts(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v.as_object().unwrap().iter().map(|(k, n)| (k.clone(), n.as_u64().unwrap())).collect()
}

/// Compares the Python reader's counts with ours; returns the Python report.
pub fn compare_with_python(python: &Path, file: &Path) -> serde_json::Value {
    let report = python_read(python, file);
    let bag = Bag::open(file).unwrap();
    let ours_decoded: BTreeMap<String, u64> =
        bag.topics().into_iter().filter(|t| t.has_schema && t.count > 0).map(|t| (t.topic, t.count)).collect();
    let ours_raw: BTreeMap<String, u64> =
        bag.topics().into_iter().filter(|t| !t.has_schema && t.count > 0).map(|t| (t.topic, t.count)).collect();
    assert_eq!(counts(&report["decoded"]), ours_decoded, "{}", file.display());
    assert_eq!(counts(&report["no_schema"]), ours_raw, "{}", file.display());
    assert_eq!(report["profile"], "ros2");
    assert_eq!(report["summary_message_count"].as_u64(), Some(bag.message_count()));
    report
}

#[test]
fn python_mcap_ros2_decodes_every_message_of_a_recording() {
    let python = venv_python();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let msgs = synthesize(&SynthSpec::per_task_type(1, 8)).unwrap();
    let mut w = BagWriter::create(&path, WriterOptions { chunk_size: 32 * 1024, ..WriterOptions::default() }).unwrap();
    write_all(&mut w, &msgs).unwrap();
    // A malformed payload and an unknown topic, as the recorder would keep them.
    let bad = w.channel("/ego/cmd", ChannelKind::Malformed("seg_msgs/msg/ControlCommand")).unwrap();
    w.write(bad, 1, 1, b"\xde\xad").unwrap();
    let unknown = w.channel("/debug/blob", ChannelKind::Untyped).unwrap();
    w.write(unknown, 2, 2, b"\x00\x01\x00\x00blob").unwrap();
    w.finish().unwrap();

    let report = compare_with_python(&python, &path);
    // Every topic of the run was decoded, stamps included.
    assert_eq!(report["decoded"].as_object().unwrap().len(), 10);
    assert_eq!(report["first_stamp"]["/ego/state"], serde_json::json!([0, 0]));
    assert_eq!(report["first_stamp"]["/clock"], serde_json::json!([0, 0]));
}

#[test]
fn python_reads_a_recovered_file() {
    let python = venv_python();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let msgs = synthesize(&SynthSpec::per_task_type(1, 8)).unwrap();
    let mut w = BagWriter::create(&path, WriterOptions { chunk_size: 8 * 1024, ..WriterOptions::default() }).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = dir.path().join("recovered.mcap");
    let r = seg_bag::recover(&cut, &out).unwrap();
    assert!(r.messages > 0 && r.messages < msgs.len() as u64);
    compare_with_python(&python, &out);
}

#[test]
fn python_reads_a_file_without_message_indexes() {
    let python = venv_python();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lean.mcap");
    let msgs = synthesize(&SynthSpec::per_task_type(1, 8)).unwrap();
    let options = WriterOptions { chunk_size: 16 * 1024, message_indexes: false, ..WriterOptions::default() };
    let mut w = BagWriter::create(&path, options).unwrap();
    write_all(&mut w, &msgs).unwrap();
    w.finish().unwrap();
    let bag = Bag::open(&path).unwrap();
    assert_eq!(bag.messages().count(), msgs.len());
    compare_with_python(&python, &path);
}
