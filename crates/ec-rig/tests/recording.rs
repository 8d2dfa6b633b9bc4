//! Reading recordings back: whole, cut off at every point, corrupted, foreign (the reader of
//! `ec_rig::recording` against files the recorder wrote).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ec_rig::recorder::{RecordOptions, Recorder};
use ec_rig::recording::{read, ReadError};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-recording-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small recording: 3000 messages on a project topic, several chunks.
fn write_sample(path: &Path) {
    let mut rec = Recorder::create_with(path, &BTreeMap::from([("scene".to_string(), "test".to_string())]), RecordOptions::default()).unwrap();
    rec.add_topic("/test/value", "ec.Test", r#"{"type":"object"}"#).unwrap();
    for i in 0..3000u64 {
        let t = i as f64 * 1e-3;
        rec.json("/test/value", t, &serde_json::json!({"i": i, "pad": "x".repeat(100 + (i % 37) as usize)})).unwrap();
    }
    rec.finish().unwrap();
}

#[test]
fn a_complete_file_reads_back_whole() {
    let dir = temp_dir("complete");
    let path = dir.join("a.mcap");
    write_sample(&path);
    let rec = read(&path).unwrap();
    assert!(rec.report.complete && rec.report.cut_off.is_none());
    assert_eq!(rec.messages.len(), 3000);
    assert_eq!(rec.messages[2999].json().unwrap()["i"], 2999);
    assert_eq!(rec.metadata["ec.session"]["scene"], "test");
    assert_eq!(rec.metadata["ec.recording"]["ended"], "finished");
    // The mcap crate's own reader agrees.
    let bytes = std::fs::read(&path).unwrap();
    assert!(mcap::Summary::read(&bytes).unwrap().is_some());
    assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 3000);
}

#[test]
fn a_cut_off_file_yields_what_it_holds_at_every_cut() {
    let dir = temp_dir("cut");
    let path = dir.join("a.mcap");
    write_sample(&path);
    let bytes = std::fs::read(&path).unwrap();
    let chunks = mcap::Summary::read(&bytes).unwrap().unwrap().chunk_indexes.len();
    assert!(chunks >= 3, "small chunks: {chunks}");
    // The data end record (13 bytes) sits just before the summary.
    let data_end = mcap::read::footer(&bytes).unwrap().summary_start as usize - 13;
    let cut = dir.join("cut.mcap");
    let mut last = 0;
    let step = (bytes.len() / 97).max(1);
    for at in (0..bytes.len() - 1).step_by(step).chain([bytes.len() - 30]) {
        std::fs::write(&cut, &bytes[..at]).unwrap();
        let rec = read(&cut).unwrap_or_else(|e| panic!("cut at {at}: {e}"));
        let n = rec.messages.len();
        assert!(n >= last || at == bytes.len() - 30, "cut at {at}: {n} < {last}");
        last = n;
        if at < data_end {
            assert!(!rec.report.complete && rec.report.cut_off.is_some(), "cut at {at}");
        }
        for (k, m) in rec.messages.iter().enumerate() {
            assert_eq!(m.json().unwrap()["i"], k as u64);
        }
    }
    // Near the end everything before the cut is there: the last chunk came whole.
    assert!(last > 2500, "{last}");
    let line = read(&dir.join("cut.mcap")).unwrap().report;
    assert!(line.complete || line.recovery_line().unwrap().contains("recovered"));
}

#[test]
fn a_flipped_byte_in_a_chunk_is_reported_with_the_file_name() {
    let dir = temp_dir("flip");
    let path = dir.join("a.mcap");
    write_sample(&path);
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = &summary.chunk_indexes[1];
    // Inside the compressed records, away from the chunk header.
    let at = (chunk.chunk_start_offset + chunk.chunk_length - 40) as usize;
    for (i, flip) in [at, (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize].into_iter().enumerate() {
        let mut bad = bytes.clone();
        bad[flip] ^= 0x10;
        let file = dir.join(format!("flipped{i}.mcap"));
        std::fs::write(&file, &bad).unwrap();
        let err = read(&file).unwrap_err().to_string();
        assert!(err.contains(&format!("flipped{i}.mcap")) && err.contains("corrupt"), "{err}");
    }
    // A flipped byte in the metadata (outside any chunk) fails the data-section CRC.
    let meta = bytes.windows(4).position(|w| w == b"test").unwrap();
    bytes[meta] = b'b';
    std::fs::write(dir.join("meta.mcap"), &bytes).unwrap();
    let err = read(&dir.join("meta.mcap")).unwrap_err().to_string();
    assert!(err.contains("data section CRC"), "{err}");
}

#[test]
fn foreign_and_tiny_files() {
    let dir = temp_dir("foreign");
    std::fs::write(dir.join("t.mcap"), "not an mcap at all").unwrap();
    assert!(matches!(read(&dir.join("t.mcap")), Err(ReadError::NotMcap { .. })));
    std::fs::write(dir.join("empty.mcap"), "").unwrap();
    let rec = read(&dir.join("empty.mcap")).unwrap();
    assert!(rec.messages.is_empty() && rec.report.cut_off.is_some());
    assert!(matches!(read(&dir.join("missing.mcap")), Err(ReadError::Io { .. })));
}
