//! Reliability through the real loop (Rust runtime + Python MuJoCo sidecar): the runtime owns its
//! safety limits (a policy file can lower them, never raise them, and the loop's guard stops a
//! push into a wall at the runtime's force limit whatever the file says), and trials neither run
//! twice nor clash over one output folder.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

mod common;
use common::*;

/// A lock-1 demonstration's augmented policy (made once per test binary).
fn lock_policy() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let d = dir("reliability", "fixture");
        let demo = record_demo(&d, "lock1", "lock1.mcap");
        let policy = d.join("lock1-aug.json");
        ok(ec(&["augment", "contact", "--demo", s(&demo), "--out", s(&policy)]));
        policy
    })
}

fn edited(dir: &Path, name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let mut policy: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(lock_policy()).unwrap()).unwrap();
    edit(&mut policy);
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_string_pretty(&policy).unwrap()).unwrap();
    path
}

#[test]
fn a_policy_above_the_runtimes_limits_is_refused_when_it_is_loaded() {
    let d = dir("reliability", "refused");
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit, &[&str]); 7] = [
        ("limit.json", |p| p["steps"][0]["thresholds"]["force_limit_n"] = 1000.0.into(), &["steps[0].thresholds.force_limit_n", "1000", "30 N"]),
        ("negative.json", |p| p["steps"][0]["thresholds"]["force_limit_n"] = (-1.0).into(), &["steps[0].thresholds.force_limit_n", "-1", "30 N"]),
        ("magnitude.json", |p| p["steps"][1]["force_magnitude"] = 200.0.into(), &["steps[1].force_magnitude", "200", "30 N"]),
        ("gamma.json", |p| p["gains"]["gamma"] = 1e12.into(), &["gains.gamma", "1000000000000", "10000"]),
        ("speed.json", |p| p["steps"][0]["speed"] = 5.0.into(), &["steps[0].speed", "5", "0.1 m/s"]),
        ("torque.json", |p| p["steps"][2]["thresholds"]["torque_limit_nm"] = 50.0.into(), &["steps[2].thresholds.torque_limit_nm", "50", "4 N·m"]),
        ("end_on.json", |p| p["steps"][0]["end_on"].as_array_mut().unwrap().push("force_limit".into()), &["steps[0].end_on", "force_limit"]),
    ];
    for (name, edit, needles) in cases {
        let path = edited(&d, name, edit);
        let mut with_name = vec![name];
        with_name.extend_from_slice(needles);
        assert_error_last_line(&ec(&["policy", "show", s(&path)]), &with_name);
        let out = d.join(format!("out-{name}"));
        assert_error_last_line(&ec(&["trials", "open", "--policy", s(&path), "--scene", "lock1", "--n", "1", "--out", s(&out)]), &with_name);
        assert!(!out.join("results").exists(), "{name}: no trial ran");
    }
    // Lowering a limit is the file's right.
    let lower = edited(&d, "lower.json", |p| p["steps"][0]["thresholds"]["force_limit_n"] = 20.0.into());
    ok(ec(&["policy", "show", s(&lower)]));
}

#[test]
fn a_lock_policy_is_refused_on_a_drawer() {
    let d = dir("reliability", "kind");
    let out = ec(&["trials", "open", "--policy", s(lock_policy()), "--scene", "lock2,drawer1", "--n", "1", "--out", s(&d.join("out"))]);
    assert_error_last_line(&out, &["lock1-aug.json", "lock", "drawer", "drawer1"]);
    assert!(!d.join("out").join("results").exists());
    let policy: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(lock_policy()).unwrap()).unwrap();
    assert_eq!(policy["provenance"]["mechanism"], "lock", "the policy records what it was made from");
}

#[test]
fn a_push_into_a_wall_stops_at_the_runtimes_force_limit_whatever_the_policy_says() {
    // Inside the limits: the lift pushes the pin against the vertical slot's wall with the
    // largest force a file may ask for, and the policy's own force limit waits 5 s before it fires
    // (the file's to choose).
    let d = dir("reliability", "wall");
    let path = edited(&d, "wall.json", |p| {
        let step = &mut p["steps"][0];
        step["force_magnitude"] = 30.0.into();
        step["thresholds"]["min_duration_s"] = 5.0.into();
    });
    ok(ec(&["policy", "show", s(&path)]));
    let out = d.join("out");
    ok(ec(&["trials", "open", "--policy", s(&path), "--scene", "lock1", "--n", "2", "--out", s(&out), "--record-every", "0", "--json"]));
    let results: Vec<_> = walk(&out.join("results")).into_iter().filter(|p| p.extension().is_some_and(|e| e == "json")).collect();
    assert_eq!(results.len(), 2);
    for r in results {
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
        let peak = r["peak_force_n"].as_f64().unwrap();
        assert!(peak <= 33.0, "the filtered force reached {peak:.1} N: {r}");
        assert!(peak < 30.0 || r["aborted_by"] == "force_limit", "{r}");
    }
}

#[test]
fn a_scene_or_policy_named_twice_runs_once_and_a_busy_output_folder_is_refused() {
    let d = dir("reliability", "twice");
    let out = d.join("out");
    let p = s(lock_policy());
    let r = json(&ok(ec(&[
        "trials",
        "open",
        "--policy",
        p,
        "--policy",
        p,
        "--scene",
        "lock1,lock1",
        "--n",
        "1",
        "--out",
        s(&out),
        "--record-every",
        "0",
        "--json",
    ])));
    let cells = r["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 1, "one row: {r}");
    assert_eq!(cells[0]["n"], 1, "{r}");
    assert_eq!(r["ran"], 1, "{r}");
    // Another run holding the folder: refused at once, nothing run.
    let lock = std::fs::OpenOptions::new().write(true).open(out.join(".lock")).unwrap();
    lock.try_lock().unwrap();
    let busy = ec(&["trials", "open", "--policy", p, "--scene", "lock2", "--n", "1", "--out", s(&out)]);
    assert_error_last_line(&busy, &["in use", "--out"]);
    assert!(!out.join("results").read_dir().unwrap().flatten().any(|e| e.path().join("lock2").exists()));
    drop(lock);
    ok(ec(&["trials", "open", "--policy", p, "--scene", "lock2", "--n", "1", "--out", s(&out), "--record-every", "0"]));
}

fn sigint_after(args: &[&str], after: std::time::Duration) -> std::process::Output {
    sigint_when(args, || true, after)
}

/// Runs `ec args`, sends SIGINT once `ready()` holds and `after` has passed since then.
fn sigint_when(args: &[&str], ready: impl Fn() -> bool, after: std::time::Duration) -> std::process::Output {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ec"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while !ready() {
        assert!(child.try_wait().unwrap().is_none(), "ec {args:?} ended before it was ready to interrupt");
        assert!(start.elapsed() < std::time::Duration::from_secs(60), "ec {args:?} never got ready to interrupt");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(after);
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    child.wait_with_output().unwrap()
}

/// Whether a recording of `path` is being written (its `.partial` file exists).
fn recording_started(path: &Path) -> bool {
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::read_dir(path.parent().unwrap()).unwrap().flatten().any(|e| {
        let f = e.file_name().to_string_lossy().into_owned();
        f.starts_with(&name) && f.ends_with(".partial")
    })
}

#[test]
fn force_never_loses_the_old_file_when_the_new_run_fails_or_is_interrupted() {
    let d = dir("reliability", "force");
    let demo = record_demo(&d, "lock1", "demo.mcap");
    let truth = d.join("demo.truth.mcap");
    let (demo_bytes, truth_bytes) = (std::fs::read(&demo).unwrap(), std::fs::read(&truth).unwrap());
    let unchanged = || {
        assert_eq!(std::fs::read(&demo).unwrap(), demo_bytes, "the demonstration is untouched");
        assert_eq!(std::fs::read(&truth).unwrap(), truth_bytes, "its truth file too");
    };
    // An unknown scene, forced: refused, the old pair stays.
    assert_error_last_line(&ec(&["demo", "record", "--scene", "kitchen", "--out", s(&demo), "--force"]), &["kitchen"]);
    unchanged();
    // Interrupted halfway through a forced recording (a demonstration takes ~2 s once it
    // records): the old pair stays.
    let args = ["demo", "record", "--scene", "lock2", "--out", s(&demo), "--force"];
    let out = sigint_when(&args, || recording_started(&demo), std::time::Duration::from_millis(300));
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    unchanged();
    // A policy replaced by a failing augmentation stays too.
    let policy = d.join("policy.json");
    ok(ec(&["augment", "contact", "--demo", s(&demo), "--method", "demonstration", "--out", s(&policy)]));
    let policy_bytes = std::fs::read(&policy).unwrap();
    let not_a_demo = d.join("reach.mcap");
    ok(ec(&["run", "--duration", "0.1", "--record", s(&not_a_demo)]));
    assert!(!ec(&["augment", "contact", "--demo", s(&not_a_demo), "--out", s(&policy), "--force"]).status.success());
    assert_eq!(std::fs::read(&policy).unwrap(), policy_bytes, "the policy is untouched");
    // A finished forced run does replace them.
    ok(ec(&["demo", "record", "--scene", "lock1", "--seed", "1", "--out", s(&demo), "--force"]));
    assert_ne!(std::fs::read(&demo).unwrap(), demo_bytes);
}

#[test]
fn ctrl_c_right_after_the_start_of_a_recording_leaves_nothing_that_blocks_the_rerun() {
    let d = dir("reliability", "early");
    let demo = d.join("early.mcap");
    let out = sigint_after(&["demo", "record", "--scene", "lock1", "--out", s(&demo)], std::time::Duration::from_millis(200));
    assert!(!out.status.success());
    assert!(!demo.exists() && !d.join("early.truth.mcap").exists(), "{:?}", walk(&d));
    // The rerun needs no --force.
    ok(ec(&["demo", "record", "--scene", "lock1", "--out", s(&demo)]));
}
