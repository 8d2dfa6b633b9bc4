//! The `ec` binary as a user runs it: bad input gives one clear line on stderr and a non-zero exit,
//! never a panic; good input prints what the docs say.

use std::process::{Command, Output};

mod common;
use common::*;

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
    for field in
        ["closed_loop_steps_per_s", "raw_mujoco_steps_per_s", "python_loop_steps_per_s", "rtt_us_p50", "rtt_us_p99", "control_us_p50", "render_fps_320x240"]
    {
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
    // The same file cut in half: what it holds is recovered (a warning says how much), and it
    // is still not a demonstration.
    let bytes = std::fs::read(&run).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = ec(&["demo", "segments", cut.to_str().unwrap()]);
    assert_error_last_line(&out, &["cut.mcap", "no '/demo/marker' channel", "the file was cut off after t = "]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cut.mcap: recovered "), "{}", String::from_utf8_lossy(&out.stderr));
    // Garbage in the middle of a complete file is corruption, not a cut.
    let mut garbled = bytes.clone();
    let mid = garbled.len() / 2;
    garbled[mid..mid + 64].fill(0xAB);
    let bad = dir.join("garbled.mcap");
    std::fs::write(&bad, &garbled).unwrap();
    assert_clear_error(&ec(&["demo", "segments", bad.to_str().unwrap()]), &["garbled.mcap", "corrupt recording"]);
    let text = dir.join("notes.mcap");
    std::fs::write(&text, "not an mcap").unwrap();
    assert_clear_error(&ec(&["demo", "plot", text.to_str().unwrap(), "--out", "/tmp/x.png"]), &["notes.mcap", "not an MCAP file"]);
    assert_clear_error(&ec(&["demo", "segments", "/nonexistent/demo.mcap"]), &["/nonexistent/demo.mcap"]);
}

#[test]
fn demo_record_without_a_mechanism_is_one_clear_line() {
    let out = ec(&["demo", "record", "--scene", "empty", "--out", "/tmp/ec-empty-demo.mcap"]);
    assert_clear_error(&out, &["no mechanism"]);
}

// ---- Reliability: interrupted, killed and corrupted recordings; overwrites; pipes; bad numbers.

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The `<name>.<pid>-<n>.partial` files in `dir`.
fn partials(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "partial")).collect()
}

/// Starts a long recording `ec run` and waits until its partial file holds `bytes`.
fn start_recording(out: &std::path::Path, bytes: u64) -> std::process::Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ec"))
        .args(["run", "--duration", "300", "--render-every", "0", "--record", out.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    loop {
        let size = partials(out.parent().unwrap()).first().and_then(|p| std::fs::metadata(p).ok()).map_or(0, |m| m.len());
        if size >= bytes {
            return child;
        }
        assert!(child.try_wait().unwrap().is_none(), "ec ended before recording {bytes} bytes");
        assert!(std::time::Instant::now() < deadline, "no recording after 60 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

fn wait_with_timeout(mut child: std::process::Child, seconds: u64) -> Output {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(seconds);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            child.kill().unwrap();
            panic!("ec did not exit within {seconds} s of the signal");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn sigint_and_sigterm_finish_the_recording_then_exit_130_and_143() {
    let dir = temp_dir("sigint");
    for (signal, code, name) in [(libc::SIGINT, 130, "SIGINT"), (libc::SIGTERM, 143, "SIGTERM")] {
        let out = dir.join(format!("{name}.mcap"));
        let child = start_recording(&out, 300_000);
        unsafe { libc::kill(child.id() as i32, signal) };
        let result = wait_with_timeout(child, 15);
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(code), "{stderr}");
        assert!(stderr.contains(&format!("interrupted by {name}")) && stderr.contains("was finished"), "{stderr}");
        // In place, complete, with a summary the mcap crate reads, and marked as interrupted.
        assert!(partials(&dir).is_empty(), "{:?}", partials(&dir));
        let bytes = std::fs::read(&out).unwrap();
        assert!(mcap::Summary::read(&bytes).unwrap().is_some());
        let rec = ec_rig::recording::read(&out).unwrap();
        assert!(rec.report.complete && rec.messages.len() > 500, "{:?}", rec.report);
        assert_eq!(rec.metadata["ec.recording"]["ended"], format!("interrupted by {name}"));
    }
    // Without a recording, a signal ends `ec run` at once.
    let child = Command::new(env!("CARGO_BIN_EXE_ec")).args(["run", "--duration", "300"]).stderr(std::process::Stdio::null()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    assert_eq!(wait_with_timeout(child, 5).status.code(), Some(130));
}

#[test]
fn kill_9_leaves_a_partial_file_that_the_readers_recover() {
    let dir = temp_dir("kill9");
    let out = dir.join("killed.mcap");
    let mut child = start_recording(&out, 600_000);
    let pid = child.id();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists(), "a killed recording must not appear under its final name");
    let partial = partials(&dir);
    assert_eq!(partial.len(), 1);
    assert!(partial[0].file_name().unwrap().to_string_lossy().starts_with(&format!("killed.mcap.{pid}-")), "{partial:?}");
    let rec = ec_rig::recording::read(&partial[0]).unwrap();
    assert!(!rec.report.complete && rec.report.cut_off.is_some());
    let states: Vec<_> = rec.messages.iter().filter(|m| m.topic() == "/robot/state").collect();
    assert!(states.len() > 200, "{:?}", rec.report);
    // The ticks are all there up to the cut.
    assert!(states.windows(2).all(|w| w[1].log_time - w[0].log_time == 1_000_000));
    assert!(rec.report.recovery_line().unwrap().starts_with(&format!("recovered {} messages up to t = ", rec.messages.len())));
    let segments = ec(&["demo", "segments", partial[0].to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&segments.stderr);
    assert!(stderr.contains("recovered") && stderr.contains("the file was cut off"), "{stderr}");
}

#[test]
fn a_flipped_byte_inside_a_chunk_is_a_clear_error() {
    let dir = temp_dir("flip");
    let good = dir.join("good.mcap");
    let out = ec(&["run", "--duration", "0.5", "--render-every", "0", "--record", good.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&good).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(summary.chunk_indexes.len() >= 3, "small chunks: {}", summary.chunk_indexes.len());
    let chunk = &summary.chunk_indexes[1];
    for (name, at) in
        [("flipped.mcap", chunk.chunk_start_offset + chunk.chunk_length / 2), ("flipped-end.mcap", chunk.chunk_start_offset + chunk.chunk_length - 20)]
    {
        let mut bad = bytes.clone();
        bad[at as usize] ^= 0x01;
        let path = dir.join(name);
        std::fs::write(&path, &bad).unwrap();
        assert_clear_error(&ec(&["demo", "segments", path.to_str().unwrap()]), &[name, "corrupt recording", "chunk at byte"]);
    }
}

#[test]
fn recording_onto_an_existing_file_needs_force() {
    let dir = temp_dir("force");
    let path = dir.join("reach.mcap");
    let p = path.to_str().unwrap();
    let first = ec(&["run", "--duration", "0.1", "--record", p]);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let before = std::fs::read(&path).unwrap();
    assert_clear_error(&ec(&["run", "--duration", "0.1", "--record", p]), &["--record", "reach.mcap exists", "--force"]);
    assert_eq!(std::fs::read(&path).unwrap(), before, "refused, and untouched");
    assert_clear_error(&ec(&["demo", "record", "--scene", "lock1", "--out", p]), &["--out", "reach.mcap exists", "--force"]);
    let forced = ec(&["run", "--duration", "0.2", "--record", p, "--force"]);
    assert!(forced.status.success(), "{}", String::from_utf8_lossy(&forced.stderr));
    let rec = ec_rig::recording::read(&path).unwrap();
    assert_eq!(rec.messages.iter().filter(|m| m.topic() == "/robot/state").count(), 200);
    assert!(partials(&dir).is_empty());
}

#[test]
fn a_closed_stdout_ends_quietly() {
    for args in [&["kin", "frames"][..], &["msg", "layout"], &["kin", "fk", "--q", READY]] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader); // every write to stdout fails with EPIPE
        let out = Command::new(env!("CARGO_BIN_EXE_ec")).args(args).stdout(writer).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.is_empty(), "{args:?}: {stderr}");
        assert!(matches!(out.status.code(), Some(0) | Some(141)), "{args:?}: {:?}", out.status);
    }
}

#[test]
fn negative_numbers_name_the_option_and_value() {
    assert_clear_error(&ec(&["run", "--seed", "-1"]), &["--seed", "'-1'", "whole number >= 0"]);
    assert_clear_error(&ec(&["run", "--duration", "-1"]), &["--duration", "'-1'", "positive number of seconds"]);
    assert_clear_error(&ec(&["run", "--duration", "nan"]), &["--duration", "'nan'"]);
    assert_clear_error(&ec(&["run", "--render-every", "-5"]), &["--render-every", "'-5'"]);
    assert_clear_error(&ec(&["demo", "record", "--scene", "lock1", "--seed", "-3", "--out", "/tmp/x.mcap"]), &["--seed", "'-3'"]);
    assert_clear_error(&ec(&["demo", "record", "--scene", "lock1", "--demonstrator-seed", "-3", "--out", "/tmp/x.mcap"]), &["--demonstrator-seed", "'-3'"]);
    assert_clear_error(&ec(&["run", "--no-such-option"]), &["--no-such-option"]);
}

#[test]
fn non_finite_finger_is_rejected() {
    for bad in ["nan", "inf", "-inf"] {
        assert_clear_error(&ec(&["kin", "fk", "--q", READY, "--finger", bad]), &["--finger", &format!("'{bad}'"), "finite"]);
    }
    assert!(ec(&["kin", "fk", "--q", READY, "--finger", "0.02"]).status.success());
}

#[test]
fn a_reach_that_does_not_settle_exits_non_zero() {
    let out = ec(&["run", "--target", "0.4,0.1,0.4", "--duration", "0.3", "--json"]);
    assert_error_last_line(&out, &["did not settle", "0.3 s"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["settle_time_s"].is_null());
    // Holding still has nothing to settle.
    assert!(ec(&["run", "--duration", "0.1"]).status.success());
}

#[test]
fn a_bad_argument_exits_2_and_a_missing_or_bad_file_exits_1() {
    let d = std::env::temp_dir().join(format!("ec-cli-codes-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let code = |args: &[&str], expected: i32, needles: &[&str]| {
        let out = ec(args);
        assert_error_last_line(&out, needles);
        assert_eq!(out.status.code(), Some(expected), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    code(&["kin", "fk", "--q", "0,0,0"], 2, &["--q"]);
    code(&["kin", "fk", "--q", READY, "--finger", "-5"], 2, &["--finger", "0.04"]);
    code(&["run", "--target", "0.4,0.1", "--duration", "0.1"], 2, &["--target"]);
    code(&["run", "--target", "2.0,0,0.3", "--duration", "0.1"], 2, &["out of reach"]);
    code(&["run", "--move-base", "1,2", "--duration", "0.1"], 2, &["--move-base"]);
    code(&["run", "--scene", "kitchen", "--duration", "0.1"], 2, &["unknown scene 'kitchen'"]);
    code(&["trials", "open", "--policy", "p.json", "--scene", "lock1", "--n", "0"], 2, &["--n", "0"]);
    code(&["trials", "open", "--policy", "p.json", "--scene", "lock1", "--workers", "0"], 2, &["--workers", "0"]);
    code(&["trials", "open", "--policy", "p.json", "--scene", "lock9", "--n", "1", "--out", d.join("t").to_str().unwrap()], 2, &["lock9"]);
    code(&["augment", "vision", "--demo", "d.mcap", "--out", "x.mcap", "--images", "0"], 2, &["--images"]);
    code(&["augment", "vision", "--demo", "d.mcap", "--out", "x.mcap", "--images", "99999999999"], 2, &["--images", "at most"]);
    code(&["train", "detector", "--dataset", "d.mcap", "--out", "m.pt", "--minutes", "0"], 2, &["--minutes"]);
    code(&["scene", "render", "--scene", "lock1", "--out", d.to_str().unwrap()], 2, &["--out", "is a directory"]);
    // Files: missing or not what they should be.
    code(&["demo", "segments", d.join("nowhere.mcap").to_str().unwrap()], 1, &["nowhere.mcap"]);
    code(&["dataset", "show", d.join("nowhere.mcap").to_str().unwrap(), "--out", d.join("s.png").to_str().unwrap()], 1, &["nowhere.mcap"]);
    let garbage = d.join("garbage.mcap");
    std::fs::write(&garbage, b"not a recording").unwrap();
    code(&["eval", "detector", "--model", d.join("none.pt").to_str().unwrap(), "--dataset", garbage.to_str().unwrap()], 1, &["none.pt"]);
    code(&["dataset", "export", garbage.to_str().unwrap(), "--coco", d.join("coco").to_str().unwrap()], 1, &["garbage.mcap"]);
    // An OS error is said once, not once per error type that carries it.
    for args in
        [&["run", "--duration", "0.1", "--record", "/proc/ec-nowhere/x.mcap"][..], &["policy", "show", "/ec-nowhere.json"], &["demo", "segments", "/etc"]]
    {
        let out = ec(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.matches("(os error").count(), 1, "{args:?}: {stderr}");
    }
}
