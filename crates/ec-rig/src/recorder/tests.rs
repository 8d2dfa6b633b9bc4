//! Unit tests of [`super`].

use super::*;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-recorder-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn record(path: &Path, options: RecordOptions, n: u64) -> Result<Recorder, RecordError> {
    let mut rec = Recorder::create_with(path, &BTreeMap::new(), options)?;
    rec.add_topic("/test/value", "ec.Test", r#"{"type":"object"}"#)?;
    for i in 0..n {
        rec.json("/test/value", i as f64 * 1e-3, &json!({"i": i}))?;
    }
    Ok(rec)
}

fn partials(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.ends_with(".partial")).collect();
    names.sort();
    names
}

#[test]
fn writes_to_a_partial_file_and_renames_it_when_finished() {
    let dir = temp_dir("rename");
    let path = dir.join("a.mcap");
    let rec = record(&path, RecordOptions::default(), 10).unwrap();
    let temp = rec.temp_path().to_path_buf();
    let name = temp.file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with(&format!("a.mcap.{}-", std::process::id())) && name.ends_with(".partial"), "{name}");
    assert!(temp.exists() && !path.exists());
    assert_eq!(rec.finish().unwrap(), path);
    assert!(path.exists() && !temp.exists());
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 10);
}

#[test]
fn refuses_to_overwrite_unless_asked() {
    let dir = temp_dir("overwrite");
    let path = dir.join("a.mcap");
    record(&path, RecordOptions::default(), 5).unwrap().finish().unwrap();
    let err = record(&path, RecordOptions::default(), 5).err().unwrap();
    assert!(matches!(err, RecordError::Exists { .. }) && err.to_string().contains("--force"), "{err}");
    assert!(partials(&dir).is_empty(), "{:?}", partials(&dir));
    record(&path, RecordOptions { overwrite: true }, 7).unwrap().finish().unwrap();
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 7);
}

#[test]
fn concurrent_writers_do_not_share_a_file() {
    let dir = temp_dir("concurrent");
    let path = dir.join("a.mcap");
    let first = record(&path, RecordOptions::default(), 20).unwrap();
    let second = record(&path, RecordOptions::default(), 30).unwrap();
    assert_ne!(first.temp_path(), second.temp_path());
    second.finish().unwrap();
    let err = first.finish().unwrap_err();
    let RecordError::Collision { temp, .. } = &err else { panic!("{err}") };
    // The first finished file is untouched; the loser is complete at its temporary name.
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 30);
    let kept = crate::recording::read(temp).unwrap();
    assert!(kept.report.complete && kept.messages.len() == 20);
}

#[test]
fn a_dropped_recorder_still_finishes_its_file() {
    let dir = temp_dir("drop");
    let path = dir.join("a.mcap");
    drop(record(&path, RecordOptions::default(), 12).unwrap());
    let rec = crate::recording::read(&path).unwrap();
    assert!(rec.report.complete && rec.messages.len() == 12);
    assert_eq!(rec.metadata["ec.recording"]["ended"], "dropped before finish()");
    // One that recorded nothing leaves nothing.
    drop(record(&dir.join("empty.mcap"), RecordOptions::default(), 0).unwrap());
    assert!(!dir.join("empty.mcap").exists() && partials(&dir).is_empty());
}

#[test]
fn an_interrupt_finishes_the_file_and_stops_writes() {
    let dir = temp_dir("interrupt");
    let path = dir.join("a.mcap");
    let mut rec = record(&path, RecordOptions::default(), 15).unwrap();
    rec.interrupted = || Some(interrupt::SIGINT);
    let err = rec.json("/test/value", 1.0, &json!({"i": 99})).unwrap_err();
    assert!(matches!(err, RecordError::Interrupted { messages: 15, .. }), "{err}");
    assert!(err.to_string().starts_with("interrupted by SIGINT"), "{err}");
    // Already in place and complete, before the recorder is even dropped.
    let read = crate::recording::read(&path).unwrap();
    assert!(read.report.complete && read.messages.len() == 15);
    assert_eq!(read.metadata["ec.recording"]["ended"], "interrupted by SIGINT");
    assert!(rec.json("/test/value", 1.1, &json!({})).is_err());
    drop(rec);
    assert!(partials(&dir).is_empty());
}

#[test]
fn a_forced_recording_that_ends_early_keeps_the_old_file() {
    let dir = temp_dir("forced-early");
    let path = dir.join("a.mcap");
    record(&path, RecordOptions::default(), 9).unwrap().finish().unwrap();
    let forced = RecordOptions { overwrite: true };
    // Interrupted: the old file stays, the new one is complete at its temporary name.
    let mut rec = record(&path, forced, 4).unwrap();
    let temp = rec.temp_path().to_path_buf();
    rec.interrupted = || Some(interrupt::SIGTERM);
    assert!(matches!(rec.json("/test/value", 1.0, &json!({})).unwrap_err(), RecordError::Interrupted { .. }));
    drop(rec);
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 9, "the old file is untouched");
    assert_eq!(crate::recording::read(&temp).unwrap().messages.len(), 4);
    std::fs::remove_file(&temp).unwrap();
    // Dropped by an error, and finished early on purpose: the same.
    drop(record(&path, forced, 3).unwrap());
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 9);
    let kept = record(&path, forced, 2).unwrap().finish_early("interrupted").unwrap();
    assert_ne!(kept, path);
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 9);
    // An interrupt before the first message leaves nothing, however it ends.
    let mut rec = record(&dir.join("b.mcap"), RecordOptions::default(), 0).unwrap();
    rec.interrupted = || Some(interrupt::SIGINT);
    assert!(rec.add_topic("/test/more", "ec.Test", r#"{"type":"object"}"#).is_err());
    drop(rec);
    assert!(!dir.join("b.mcap").exists());
    // A finished one replaces it.
    record(&path, forced, 5).unwrap().finish().unwrap();
    assert_eq!(crate::recording::read(&path).unwrap().messages.len(), 5);
}

#[test]
fn a_partial_left_by_a_process_that_is_gone_is_removed_when_the_path_is_recorded_again() {
    let dir = temp_dir("stale");
    let path = dir.join("a.mcap");
    // A child that has exited: its pid is gone.
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let gone = child.id();
    child.wait().unwrap();
    let stale = dir.join(format!("a.mcap.{gone}-0.partial"));
    std::fs::write(&stale, vec![0u8; 1000]).unwrap();
    // One of a process still running (this one's parent) stays.
    let alive = dir.join(format!("a.mcap.{}-0.partial", std::os::unix::process::parent_id()));
    std::fs::write(&alive, b"x").unwrap();
    let other = dir.join(format!("b.mcap.{gone}-0.partial"));
    std::fs::write(&other, b"x").unwrap();
    record(&path, RecordOptions::default(), 2).unwrap().finish().unwrap();
    assert!(!stale.exists(), "the stale partial is removed");
    assert!(alive.exists() && other.exists(), "a running writer's and another path's stay");
}

#[test]
fn a_full_disk_is_said_so() {
    // What the mcap crate returns when a write hits ENOSPC (a 200 kB tmpfs, by hand: `ec run
    // --record` then reads "no space left on the disk (No space left on device (os error 28))").
    let full = mcap::McapError::Io(std::io::Error::from(std::io::ErrorKind::StorageFull));
    assert!(describe(&full).starts_with("no space left on the disk"), "{}", describe(&full));
    let other = mcap::McapError::Io(std::io::Error::from(std::io::ErrorKind::PermissionDenied));
    assert!(describe(&other).contains("ermission denied"), "{}", describe(&other));
}
