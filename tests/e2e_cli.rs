//! The `ec` binary as a user runs it: bad input gives one clear line on stderr and a non-zero exit,
//! never a panic; good input prints what the docs say.

use std::process::{Command, Output};

fn ec(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ec")).args(args).output().expect("ec runs")
}

fn ec_with_env(args: &[&str], vars: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ec"));
    cmd.args(args);
    for (k, v) in vars {
        cmd.env(k, v);
    }
    cmd.output().expect("ec runs")
}

/// Asserts a user error: non-zero exit, exactly one line on stderr containing every `needle`.
fn assert_clear_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, got success; stderr: {stderr}");
    assert!(!stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one line on stderr, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    for needle in needles {
        assert!(lines[0].contains(needle), "'{needle}' missing from: {stderr}");
    }
}

fn temp_file(name: &str, contents: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

const READY: &str = "0,-0.785398163,0,-2.35619449,0,1.570796327,0.785398163";

#[test]
fn kin_fk_prints_position_and_quaternion() {
    let out = ec(&["kin", "fk", "--q", READY]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p: Vec<f64> = serde_json::from_value(v["position"].clone()).unwrap();
    let q: Vec<f64> = serde_json::from_value(v["quaternion_wxyz"].clone()).unwrap();
    // Ready pose: TCP 0.307 m ahead, 0.487 m up, pointing down (180° about x).
    assert!((p[0] - 0.30689).abs() < 1e-4 && p[1].abs() < 1e-9 && (p[2] - 0.48688).abs() < 1e-4, "{p:?}");
    assert!((q[1].abs() - 1.0).abs() < 1e-6, "{q:?}");
    let flange = ec(&["kin", "fk", "--q", READY, "--frame", "panda_link8"]);
    let v: serde_json::Value = serde_json::from_slice(&flange.stdout).unwrap();
    assert!((v["position"][2].as_f64().unwrap() - 0.59027).abs() < 1e-3);
}

#[test]
fn wrong_q_arity_is_one_clear_line() {
    assert_clear_error(&ec(&["kin", "fk", "--q", "0,0,0"]), &["--q", "expected 7 joint values, got 3"]);
}

#[test]
fn non_number_in_q_is_one_clear_line() {
    assert_clear_error(&ec(&["kin", "fk", "--q", "0,0,abc,0,0,0,0"]), &["--q", "'abc' is not a number"]);
}

#[test]
fn unknown_frame_lists_the_available_ones() {
    assert_clear_error(&ec(&["kin", "fk", "--q", READY, "--frame", "gripper"]), &["unknown frame 'gripper'", "panda_hand_tcp"]);
}

#[test]
fn missing_urdf_names_the_file() {
    assert_clear_error(&ec(&["kin", "fk", "--q", READY, "--urdf", "/nonexistent/robot.urdf"]), &["/nonexistent/robot.urdf"]);
    assert_clear_error(&ec(&["run", "--duration", "0.1", "--urdf", "/nonexistent/robot.urdf"]), &["/nonexistent/robot.urdf"]);
}

#[test]
fn malformed_urdf_names_the_file_and_element() {
    let broken = temp_file("broken.urdf", "<robot name=\"r\"><link name=\"a\"></robot>");
    let out = ec(&["kin", "fk", "--q", READY, "--urdf", broken.to_str().unwrap()]);
    assert_clear_error(&out, &["malformed URDF", "broken.urdf"]);
    let dangling = temp_file(
        "dangling.urdf",
        r#"<robot name="r"><link name="a"/><joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#,
    );
    let out = ec(&["kin", "fk", "--q", READY, "--urdf", dangling.to_str().unwrap()]);
    assert_clear_error(&out, &["dangling.urdf", "<joint name=\"j1\">", "\"b\""]);
}

#[test]
fn unknown_scene_lists_the_available_ones() {
    assert_clear_error(&ec(&["run", "--scene", "kitchen", "--duration", "0.1"]), &["unknown scene 'kitchen'", "available scenes: empty"]);
}

#[test]
fn bad_target_and_duration_are_one_clear_line() {
    assert_clear_error(&ec(&["run", "--target", "0.4,0.1", "--duration", "0.1"]), &["--target", "got 2 numbers"]);
    assert_clear_error(&ec(&["run", "--target", "2.0,0,0.3", "--duration", "0.1"]), &["out of reach"]);
    assert_clear_error(&ec(&["run", "--target", "0.4,0,-0.1", "--duration", "0.1"]), &["below the table"]);
    assert_clear_error(&ec(&["run", "--duration", "-1"]), &["--duration"]);
}

#[test]
fn missing_venv_is_one_clear_line() {
    let out = ec_with_env(&["run", "--duration", "0.1"], &[("EC_PYTHON", "/nonexistent/venv/bin/python")]);
    assert_clear_error(&out, &["Python not found at /nonexistent/venv/bin/python", "setup.sh"]);
}

#[test]
fn mismatched_iceoryx2_versions_are_one_clear_line() {
    // A distribution record claiming another iceoryx2 version, found before the venv's own.
    let dir = std::env::temp_dir().join(format!("ec-fake-iox2-{}", std::process::id()));
    let info = dir.join("iceoryx2-0.9.0.dist-info");
    std::fs::create_dir_all(&info).unwrap();
    std::fs::write(info.join("METADATA"), "Metadata-Version: 2.1\nName: iceoryx2\nVersion: 0.9.0\n").unwrap();
    let out = ec_with_env(&["run", "--duration", "0.1"], &[("PYTHONPATH", dir.to_str().unwrap())]);
    assert_clear_error(&out, &["iceoryx2 version mismatch", "0.10.0", "0.9.0"]);
}

#[test]
fn run_json_reports_a_settled_reach() {
    let out = ec(&["run", "--target", "0.4,0.1,0.4", "--duration", "2", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["steps"], 2000);
    assert!(v["final_position_error_m"].as_f64().unwrap() < 0.002, "{v}");
}

#[test]
fn doctor_passes_here_and_names_the_fix_when_the_venv_is_missing() {
    let out = ec(&["doctor"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    let out = ec_with_env(&["doctor", "--json"], &[("EC_PYTHON", "/nonexistent/python")]);
    assert!(!out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let venv = v["checks"].as_array().unwrap().iter().find(|c| c["name"] == "venv").unwrap();
    assert_eq!(venv["ok"], false);
    assert!(venv["fix"].as_str().unwrap().contains("setup.sh"));
}

#[test]
fn help_shows_examples() {
    for args in [&["--help"][..], &["run", "--help"], &["kin", "fk", "--help"], &["bench", "loop", "--help"]] {
        let out = ec(args);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("Example"), "{args:?}");
    }
}

#[test]
fn bench_loop_json_has_every_field() {
    let out = ec(&["bench", "loop", "--steps", "300", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for field in [
        "closed_loop_steps_per_s", "raw_mujoco_steps_per_s", "python_loop_steps_per_s",
        "rtt_us_p50", "rtt_us_p99", "control_us_p50", "render_fps_320x240",
    ] {
        assert!(v[field].as_f64().is_some_and(|x| x > 0.0), "{field} in {v}");
    }
}

#[test]
fn demo_segments_rejects_truncated_corrupt_and_foreign_mcap_files() {
    let dir = std::env::temp_dir().join(format!("ec-cli-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A real recording that is not a demonstration: no markers channel.
    let run = dir.join("run.mcap");
    let out = ec(&["run", "--duration", "0.2", "--record", run.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clear_error(&ec(&["demo", "segments", run.to_str().unwrap()]), &["run.mcap", "no '/demo/marker' channel"]);
    // The same file cut in half, and with garbage in the middle.
    let bytes = std::fs::read(&run).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_clear_error(&ec(&["demo", "segments", cut.to_str().unwrap()]), &["cut.mcap", "not a complete MCAP file"]);
    let mut garbled = bytes.clone();
    let mid = garbled.len() / 2;
    garbled[mid..mid + 64].fill(0xAB);
    let bad = dir.join("garbled.mcap");
    std::fs::write(&bad, &garbled).unwrap();
    assert_clear_error(&ec(&["demo", "segments", bad.to_str().unwrap()]), &["garbled.mcap"]);
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not an mcap").unwrap();
    assert_clear_error(&ec(&["demo", "plot", text.to_str().unwrap(), "--out", "/tmp/x.png"]), &["notes.mcap", "not a complete MCAP file"]);
    assert_clear_error(&ec(&["demo", "segments", "/nonexistent/demo.mcap"]), &["/nonexistent/demo.mcap"]);
}

#[test]
fn demo_record_without_a_mechanism_is_one_clear_line() {
    let out = ec(&["demo", "record", "--scene", "empty", "--out", "/tmp/ec-empty-demo.mcap"]);
    assert_clear_error(&out, &["no mechanism"]);
}
