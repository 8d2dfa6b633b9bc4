//! What the end-to-end tests share: running `ec` as a user does, checking its output and errors,
//! temporary folders, walking result trees, running timing-sensitive tests one at a time.
// Each test binary uses its own part of this.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

/// `ec ARGS…`, its output collected.
pub fn ec(args: &[&str]) -> Output {
    ec_with_env(args, &[])
}

/// `ec ARGS…` with environment variables set.
pub fn ec_with_env(args: &[&str], vars: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ec"));
    cmd.args(args);
    for (k, v) in vars {
        cmd.env(k, v);
    }
    cmd.output().expect("ec runs")
}

/// The output of a run that must succeed.
pub fn ok(out: Output) -> Output {
    assert!(out.status.success(), "ec failed: {}\n{}", String::from_utf8_lossy(&out.stderr), String::from_utf8_lossy(&out.stdout));
    out
}

/// Its stdout as JSON.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)))
}

fn assert_failed_without_panic(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "expected failure, got success; stderr: {stderr}");
    assert!(!stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE") && !stderr.contains("Traceback"), "panic or traceback: {stderr}");
    stderr
}

fn assert_names_all(line: &str, needles: &[&str], stderr: &str) {
    assert!(line.starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(line.contains(needle), "'{needle}' missing from: {stderr}");
    }
}

/// A user error: non-zero exit, no panic, exactly one line on stderr, naming every needle.
pub fn assert_clear_error(out: &Output, needles: &[&str]) {
    let stderr = assert_failed_without_panic(out);
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    assert_names_all(lines[0], needles, &stderr);
}

/// A failure whose last stderr line is the error naming every needle (warnings and progress may
/// come before it).
pub fn assert_error_last_line(out: &Output, needles: &[&str]) {
    let stderr = assert_failed_without_panic(out);
    let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("");
    assert_names_all(last, needles, &stderr);
}

/// A fresh temporary folder `ec-<group>-<pid>-<name>`.
pub fn dir(group: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ec-{group}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `ec demo record` of `scene` (scene seed 0) into `dir/name`.
pub fn record_demo(dir: &Path, scene: &str, name: &str) -> PathBuf {
    let demo = dir.join(name);
    ok(ec(&["demo", "record", "--scene", scene, "--seed", "0", "--out", s(&demo)]));
    demo
}

/// Every file below `dir`.
pub fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

static SERIAL: Mutex<()> = Mutex::new(());

/// Tests that measure time (or load the machine) run one at a time within a test binary.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}
