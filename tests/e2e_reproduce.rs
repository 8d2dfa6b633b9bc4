//! `ec reproduce` as a user runs it: the Open rows from nothing (demonstrations, both contact
//! augmentations, the trials), killed with SIGKILL half-way and rerun, rerun with nothing to do,
//! and rerun after one input changed; the report it writes.

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::*;

fn reproduce(out: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ec"));
    c.args(["reproduce", "--rows", "open", "--n", "1", "--demonstrators", "0", "--workers", "2", "--json", "--out", s(out)]);
    c
}

fn ran(summary: &serde_json::Value) -> Vec<String> {
    summary["ran"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect()
}

#[test]
fn the_open_rows_from_nothing_survive_a_kill_resume_and_rerun_only_what_changed() {
    let _one = serial();
    let out = dir("reproduce", "open");
    // Killed (SIGKILL, the whole process group: `ec`, its step and that step's sidecar) once the
    // first step is stamped.
    let mut child = reproduce(&out).stdout(Stdio::null()).stderr(Stdio::null()).process_group(0).spawn().unwrap();
    let stamp = out.join("steps").join("demo-lock1.json");
    let started = Instant::now();
    while !stamp.exists() {
        assert!(started.elapsed() < Duration::from_secs(300), "the first step never finished");
        assert!(child.try_wait().unwrap().is_none(), "ec reproduce ended before its first step was stamped");
        std::thread::sleep(Duration::from_millis(100));
    }
    // SAFETY: kill has no memory preconditions; the group is the child's own.
    unsafe { libc::kill(-(child.id() as libc::pid_t), libc::SIGKILL) };
    child.wait().unwrap();
    let demo = out.join("demos").join("lock1-demo.mcap");
    let demo_bytes = std::fs::read(&demo).unwrap();

    let first = json(&ok(reproduce(&out).output().unwrap()));
    let steps = ran(&first);
    assert!(!steps.contains(&"demo-lock1".to_string()), "the finished step is not redone: {steps:?}");
    assert_eq!(std::fs::read(&demo).unwrap(), demo_bytes, "nor is its output touched");
    assert!(steps.contains(&"trials-open-locks".to_string()) && steps.contains(&"trials-open-drawers".to_string()), "{steps:?}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Locks",
        "## Drawers",
        "| Open | w/ augmentation |",
        "| Open | w/o augmentation |",
        "*paper 30 %*",
        "## Provenance",
        "| trials-open-locks | trials |",
    ] {
        assert!(report.contains(needle), "'{needle}' missing from the report:\n{report}");
    }
    // The report names the code that ran the steps, as each step's stamp records it.
    let built = String::from_utf8(ok(ec(&["--version"])).stdout).unwrap();
    let commit = built.trim().split_once(" (").map(|(_, c)| c.trim_end_matches(')')).unwrap().to_string();
    assert!(commit.len() >= 40, "ec --version names the commit it was built from: {built}");
    let stamp: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("steps").join("trials-open-locks.json")).unwrap()).unwrap();
    assert_eq!(stamp["commit"], commit.as_str());
    assert!(report.contains(&format!("that ran the steps (`+changes`: built with uncommitted changes): `{commit}`")), "{report}");
    // Each Open cell holds one trial: k/1.
    assert!(report.contains("(1/1)") || report.contains("(0/1)"), "{report}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<table>") && html.contains("data:image/png;base64,"), "the HTML carries its tables and pictures");
    assert!(!html.contains("src=\"http") && !html.contains("<script"), "self-contained, no server or network");
    assert!(out.join("report").join("open-lock1.png").exists());

    let again = json(&ok(reproduce(&out).output().unwrap()));
    assert_eq!(again["steps_run"], 0, "nothing to do: {again}");

    // A changed policy reruns the trials that read it, and only those.
    let policy = out.join("policies").join("drawer1-baseline.json");
    let mut p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&policy).unwrap()).unwrap();
    let speed = p["steps"][0]["speed"].as_f64().unwrap();
    p["steps"][0]["speed"] = serde_json::json!(speed * 0.9);
    std::fs::write(&policy, serde_json::to_string_pretty(&p).unwrap()).unwrap();
    let changed = json(&ok(reproduce(&out).output().unwrap()));
    assert_eq!(ran(&changed), ["trials-open-drawers"], "{changed}");
}

#[test]
fn a_failing_step_names_itself_and_its_log() {
    let out = dir("reproduce", "fail");
    // Drawers without their mechanism spec: the drawer demonstration fails; the locks' steps before it ran.
    let specs = out.join("specs");
    std::fs::create_dir_all(&specs).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/mechanisms");
    std::fs::copy(root.join("lock1.toml"), specs.join("lock1.toml")).unwrap();
    let run = ec_with_env(
        &["reproduce", "--rows", "open", "--n", "1", "--demonstrators", "0", "--workers", "1", "--out", s(&out.join("r"))],
        &[("EC_MECHANISMS_DIR", s(&specs))],
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("step ") && stderr.contains("failed") && stderr.contains("logs/"), "{stderr}");
    assert!(stderr.contains("rerun the same command to resume"), "{stderr}");
}
