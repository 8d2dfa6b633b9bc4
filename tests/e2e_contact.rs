//! Contact augmentation and the opening trials through the real loop (Rust runtime + Python
//! MuJoCo sidecar), as a user runs them with `ec`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

mod common;
use common::*;

/// Demonstrations and policies shared by the tests (recorded once per test binary).
struct Fixture {
    lock_demo: PathBuf,
    lock_policy: PathBuf,
    lock_baseline: PathBuf,
    aug_record: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let d = dir("contact", "fixture");
        let lock_demo = record_demo(&d, "lock1", "lock1.mcap");
        let lock_policy = d.join("lock1-aug.json");
        let aug_record = d.join("lock1-aug.mcap");
        ok(ec(&["augment", "contact", "--demo", s(&lock_demo), "--out", s(&lock_policy), "--record", s(&aug_record)]));
        let lock_baseline = d.join("lock1-baseline.json");
        ok(ec(&["augment", "contact", "--demo", s(&lock_demo), "--method", "demonstration", "--out", s(&lock_baseline)]));
        Fixture { lock_demo, lock_policy, lock_baseline, aug_record }
    })
}

fn policy(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn axis(step: &serde_json::Value, key: &str) -> [f64; 3] {
    serde_json::from_value(step[key]["axis"].clone()).unwrap()
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    dot.clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn augmentation_finds_the_channel_and_records_every_hypothesis_test() {
    let f = fixture();
    let p = policy(&f.lock_policy);
    assert_eq!(p["version"], 1);
    assert_eq!(p["kind"], "augmented");
    let steps = p["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 3, "lift, slide, drop");
    // Lift: the force pushes along the next motion (the slide), perpendicular to the lift.
    let (lift, slide) = (axis(&steps[0], "motion"), axis(&steps[1], "motion"));
    assert!((angle_deg(axis(&steps[0], "force"), slide)) < 10.0, "lift force {:?} vs slide {slide:?}", axis(&steps[0], "force"));
    assert!((angle_deg(lift, slide) - 90.0).abs() < 5.0);
    for step in steps {
        assert_eq!(step["fallback"], false, "{step}");
    }
    // Every test is in the provenance and the recording; the first shows the play taken up.
    let tests = p["provenance"]["tests"].as_array().unwrap();
    assert!(tests.len() >= 3);
    let first = &tests[0];
    assert_eq!(first["valid"], true);
    let settling = first["displacement_settling"].as_f64().unwrap();
    let after = first["displacement_after_settling"].as_f64().unwrap();
    assert!(settling > 0.0005, "the vertical slot's play shows while settling: {first}");
    assert!(after.abs() < 0.0015, "{first}");
    // The lift step ended because the pin entered the channel.
    assert_eq!(p["provenance"]["steps"][0]["ended_by"], "constraint_change");
    let reader = Command::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python"))
        .args(["-c", "import sys\nfrom mcap.reader import make_reader\nr = make_reader(open(sys.argv[1], 'rb'))\nprint(sum(1 for _ in r.iter_messages(topics=['/augment/hypothesis'])))", s(&f.aug_record)])
        .output()
        .unwrap();
    assert!(reader.status.success(), "{}", String::from_utf8_lossy(&reader.stderr));
    assert_eq!(String::from_utf8_lossy(&reader.stdout).trim(), tests.len().to_string());
    // The summary is readable.
    let show = ok(ec(&["policy", "show", s(&f.lock_policy)]));
    let text = String::from_utf8_lossy(&show.stdout);
    assert!(text.contains("augmented policy") && text.contains("constraint_change"), "{text}");
}

#[test]
fn the_augmented_policy_opens_locks_it_never_saw_and_runs_resume() {
    let f = fixture();
    let out = dir("contact", "trials");
    let run = |n: &str| {
        ok(ec(&[
            "trials",
            "open",
            "--policy",
            s(&f.lock_policy),
            "--policy",
            s(&f.lock_baseline),
            "--scene",
            "lock2,lock3",
            "--n",
            n,
            "--seed",
            "5",
            "--workers",
            "2",
            "--out",
            s(&out),
            "--json",
        ]))
    };
    let first = json(&run("2"));
    assert_eq!(first["ran"], 8);
    let cells = first["cells"].as_array().unwrap();
    for c in cells.iter().filter(|c| c["method"] == "augmented") {
        assert_eq!(c["successes"], 2, "{c}");
    }
    // Whatever the baseline does, every trial is counted and judged from truth: a success has
    // the slide at 90 % of its travel with the grasp kept, a failure names where at the lock it
    // ended (a later demonstrator may let the baseline succeed; this holds either way).
    for c in cells.iter().filter(|c| c["method"] == "demonstration") {
        let failures: u64 = c["failures"].as_object().unwrap().values().map(|k| k.as_u64().unwrap()).sum();
        assert_eq!(c["successes"].as_u64().unwrap() + failures, 2, "{c}");
    }
    for result in walk(&out.join("results")).iter().map(|p| serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(p).unwrap()).unwrap()) {
        let opened = result["progress"].as_f64().unwrap() >= 0.9 && result["grasp_kept"] == true;
        match result["outcome"].as_str().unwrap() {
            "success" => assert!(opened, "{result}"),
            "failure" => {
                assert!(!opened || result["peak_force_n"].as_f64().unwrap() > 33.0, "{result}");
                let reason = result["reason"].as_str().unwrap();
                let lock_reasons = ["overshoot_above_channel", "stalled_in_channel", "not_lifted_to_channel", "lost_grasp", "force_limit", "timeout"];
                assert!(lock_reasons.contains(&reason), "{result}");
            }
            other => panic!("{other}: {result}"),
        }
    }
    assert!(out.join("table.md").is_file() && out.join("table.csv").is_file() && out.join("summary.json").is_file());
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("| Method | lock2 | lock3 | Avg. |"), "{table}");
    // Resume: one more trial per cell runs, the finished ones are kept.
    let second = json(&run("3"));
    assert_eq!(second["ran"], 4);
    assert_eq!(second["skipped"], 8);
    let recordings = walk(&out.join("recordings"));
    assert_eq!(recordings.iter().filter(|p| p.extension().is_some_and(|e| e == "mcap")).count(), 12);
}

#[test]
fn the_same_seed_gives_the_same_trial_and_recording() {
    let f = fixture();
    let (a, b) = (dir("contact", "det-a"), dir("contact", "det-b"));
    for d in [&a, &b] {
        ok(ec(&["trials", "open", "--policy", s(&f.lock_policy), "--scene", "lock1", "--n", "1", "--seed", "9", "--out", s(d), "--json"]));
    }
    let result = |d: &Path| -> serde_json::Value {
        let files = walk(&d.join("results"));
        serde_json::from_str(&std::fs::read_to_string(&files[0]).unwrap()).unwrap()
    };
    let (ra, rb) = (result(&a), result(&b));
    assert_eq!(ra["outcome"], rb["outcome"]);
    assert_eq!(ra["state_digest"], rb["state_digest"]);
    assert!(!ra["state_digest"].as_str().unwrap().is_empty());
    let mcap = |d: &Path| std::fs::read(walk(&d.join("recordings")).into_iter().find(|p| p.extension().is_some_and(|e| e == "mcap")).unwrap()).unwrap();
    assert!(mcap(&a) == mcap(&b), "recordings differ");
}

#[test]
fn policies_from_three_demonstrators_agree_and_their_baselines_do_not() {
    let f = fixture();
    let d = dir("contact", "invariance");
    let mut policies = vec![policy(&f.lock_policy)];
    let mut baselines = vec![policy(&f.lock_baseline)];
    for seed in ["3", "11"] {
        let demo = d.join(format!("demo{seed}.mcap"));
        ok(ec(&["demo", "record", "--scene", "lock1", "--seed", "0", "--demonstrator-seed", seed, "--out", s(&demo)]));
        let p = d.join(format!("aug{seed}.json"));
        ok(ec(&["augment", "contact", "--demo", s(&demo), "--out", s(&p)]));
        policies.push(policy(&p));
        let b = d.join(format!("base{seed}.json"));
        ok(ec(&["augment", "contact", "--demo", s(&demo), "--method", "demonstration", "--out", s(&b)]));
        baselines.push(policy(&b));
    }
    let reference = policies[0]["steps"].as_array().unwrap();
    let (mut worst_augmented, mut worst_baseline): (f64, f64) = (0.0, 0.0);
    for (p, b) in policies.iter().zip(&baselines).skip(1) {
        let steps = p["steps"].as_array().unwrap();
        assert_eq!(steps.len(), reference.len());
        for (s1, s2) in reference.iter().zip(steps) {
            assert_eq!(s1["motion"]["kind"], s2["motion"]["kind"]);
            worst_augmented = worst_augmented.max(angle_deg(axis(s1, "force"), axis(s2, "force")));
        }
        for (s1, s2) in baselines[0]["steps"].as_array().unwrap().iter().zip(b["steps"].as_array().unwrap()) {
            worst_baseline = worst_baseline.max(angle_deg(axis(s1, "force"), axis(s2, "force")));
        }
    }
    println!("force directions differ by up to {worst_augmented:.1}° (augmented), {worst_baseline:.1}° (baselines)");
    // README: the augmented policies' within 3° of each other.
    assert!(worst_augmented <= 3.0, "augmented force directions differ by {worst_augmented:.1}°");
    // README: the baselines' differ by up to 17.6°.
    assert!(worst_baseline >= 17.0, "the demonstrations' force directions are expected to disagree by ~17.6°, got {worst_baseline:.1}°");
}

#[test]
fn a_drawer_policy_turns_then_pulls_and_transfers_to_the_other_drawer() {
    let d = dir("contact", "drawer");
    let demo = d.join("drawer1.mcap");
    ok(ec(&["demo", "record", "--scene", "drawer1", "--seed", "0", "--out", s(&demo)]));
    let p = d.join("drawer1-aug.json");
    ok(ec(&["augment", "contact", "--demo", s(&demo), "--out", s(&p)]));
    let v = policy(&p);
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 2, "turn, pull");
    assert_eq!(steps[0]["motion"]["kind"], "angular");
    assert_eq!(steps[0]["force"]["kind"], "linear", "the pull is maintained while turning");
    assert!(angle_deg(axis(&steps[0], "motion"), axis(&steps[1], "motion")) < 10.0, "turn about the pull axis");
    assert!(angle_deg(axis(&steps[0], "force"), axis(&steps[1], "motion")) < 10.0);
    assert_eq!(v["provenance"]["steps"][0]["ended_by"], "constraint_change", "the catch's release is a contact-changing event");
    let out = dir("contact", "drawer-trials");
    let r = json(&ok(ec(&[
        "trials",
        "open",
        "--policy",
        s(&p),
        "--scene",
        "drawer1,drawer2",
        "--n",
        "1",
        "--seed",
        "2",
        "--out",
        s(&out),
        "--record-every",
        "0",
        "--json",
    ])));
    for c in r["cells"].as_array().unwrap() {
        assert_eq!(c["successes"], 1, "{c}");
    }
}

#[test]
fn bad_input_is_one_clear_line() {
    let f = fixture();
    let d = dir("contact", "bad");
    let write = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let trials = |policy: &Path, extra: &[&str]| {
        let out = d.join("out");
        let mut args = vec!["trials", "open", "--policy", s(policy), "--scene", "lock1", "--out", s(&out)];
        args.extend_from_slice(if extra.is_empty() { &["--n", "1"] } else { extra });
        ec(&args)
    };
    let malformed = write("malformed.json", "{\"version\": 1, \"kind\": ");
    assert_error_last_line(&trials(&malformed, &[]), &["malformed.json", "not a policy file"]);
    let text = std::fs::read_to_string(&f.lock_policy).unwrap();
    let future = write("future.json", &text.replacen("\"version\": 1", "\"version\": 7", 1));
    assert_error_last_line(&trials(&future, &[]), &["future.json", "version 7"]);
    let kind = write("kind.json", &text.replacen("\"kind\": \"augmented\"", "\"kind\": \"magic\"", 1));
    assert_error_last_line(&trials(&kind, &[]), &["kind.json", "kind", "magic"]);
    assert_error_last_line(&ec(&["policy", "show", s(&kind)]), &["kind.json", "magic"]);
    assert_error_last_line(&trials(&f.lock_policy, &["--n", "0"]), &["--n", "0"]);
    let out = ec(&["trials", "open", "--policy", s(&f.lock_policy), "--scene", "lock9", "--n", "1", "--out", s(&d.join("o2"))]);
    assert_error_last_line(&out, &["lock9", "lock1"]);
    let out = ec(&["trials", "open", "--policy", s(&f.lock_policy), "--scene", "lock1", "--n", "1", "--out", "/proc/ec-cannot-write"]);
    assert_error_last_line(&out, &["--out", "/proc/ec-cannot-write"]);
    // A recording that is not a demonstration: no grasp marker.
    let reach = d.join("reach.mcap");
    ok(ec(&["run", "--duration", "0.2", "--record", s(&reach)]));
    let out = ec(&["augment", "contact", "--demo", s(&reach), "--out", s(&d.join("p.json"))]);
    assert_error_last_line(&out, &["reach.mcap"]);
    // Nothing already there is lost: the policy exists, --out refuses to overwrite it.
    let out = ec(&["augment", "contact", "--demo", s(&f.lock_demo), "--method", "demonstration", "--out", s(&f.lock_baseline)]);
    assert_error_last_line(&out, &["exists", "--force"]);
}

fn children(pid: u32) -> Vec<u32> {
    let out = Command::new("pgrep").args(["-P", &pid.to_string()]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| l.trim().parse().ok()).collect()
}

fn results_in(out: &Path) -> usize {
    walk(&out.join("results")).iter().filter(|p| p.extension().is_some_and(|e| e == "json")).count()
}

#[test]
fn ctrl_c_keeps_finished_trials_and_a_killed_sidecar_is_errored_not_failed() {
    let f = fixture();
    let out = dir("contact", "interrupt");
    let args = ["trials", "open", "--policy", s(&f.lock_policy), "--scene", "lock1", "--n", "6", "--seed", "3", "--out", s(&out), "--json"];
    // Ctrl-C once two trials are done.
    let child = Command::new(env!("CARGO_BIN_EXE_ec")).args(args).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let start = std::time::Instant::now();
    while results_in(&out) < 2 && start.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let done = child.wait_with_output().unwrap();
    assert_eq!(done.status.code(), Some(130), "{}", String::from_utf8_lossy(&done.stderr));
    let finished = results_in(&out);
    assert!((2..6).contains(&finished), "{finished} trials finished");
    // The table left behind is the finished trials': its cell counts them all.
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let successes = summary["cells"][0]["successes"].as_u64().unwrap();
    assert_eq!(summary["cells"][0]["n"].as_u64().unwrap() as usize, finished, "{summary}");
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains(&format!("({successes}/{finished}) |")), "{table}");

    // Resume, and kill the sidecar of the first trial that starts: that trial is errored, the
    // runner starts a new sidecar for the next one.
    let child = Command::new(env!("CARGO_BIN_EXE_ec")).args(args).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let start = std::time::Instant::now();
    let mut killed = false;
    while !killed && start.elapsed().as_secs() < 60 {
        if let Some(sidecar) = children(child.id()).first() {
            // Soon: an opening trial takes well under a second of wall time on a quiet machine,
            // so a later kill can miss it (the runner has moved on to the next sidecar).
            std::thread::sleep(std::time::Duration::from_millis(200));
            unsafe { libc::kill(*sidecar as i32, libc::SIGKILL) };
            killed = true;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(killed);
    let done = child.wait_with_output().unwrap();
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));
    let report = json(&done);
    assert_eq!(report["skipped"].as_u64().unwrap() as usize, finished);
    let cell = &report["cells"][0];
    assert_eq!(cell["errored"], 1, "{cell}");
    assert_eq!(cell["n"].as_u64().unwrap() + 1, 6, "{cell}");
}

#[test]
fn stiff_sideways_impedance_does_not_carry_the_pin_into_the_channel_force_regulation_does() {
    // The same augmented policy at 4 N, once with its force regulation (admittance) and once with
    // it switched off (α = β = 0: the 1500 N/m impedance holds the hand sideways and only the 4 N
    // feed-forward pushes).
    let f = fixture();
    let d = dir("contact", "stiff");
    let mut p = policy(&f.lock_policy);
    for step in p["steps"].as_array_mut().unwrap() {
        step["force_magnitude"] = serde_json::json!(4.0);
    }
    let regulated = d.join("regulated.json");
    std::fs::write(&regulated, serde_json::to_string_pretty(&p).unwrap()).unwrap();
    p["gains"]["alpha"] = serde_json::json!(0.0);
    p["gains"]["beta"] = serde_json::json!(0.0);
    let stiff = d.join("stiff.json");
    std::fs::write(&stiff, serde_json::to_string_pretty(&p).unwrap()).unwrap();
    let out = d.join("trials");
    let r = json(&ok(ec(&[
        "trials",
        "open",
        "--policy",
        s(&regulated),
        "--policy",
        s(&stiff),
        "--scene",
        "lock1",
        "--n",
        "1",
        "--seed",
        "1",
        "--out",
        s(&out),
        "--record-every",
        "0",
        "--json",
    ])));
    let cells = r["cells"].as_array().unwrap();
    let cell = |name: &str| cells.iter().find(|c| c["policy"].as_str().unwrap().ends_with(name)).unwrap().clone();
    assert_eq!(cell("regulated.json")["successes"], 1, "{}", cell("regulated.json"));
    let stiff_cell = cell("stiff.json");
    assert_eq!(stiff_cell["successes"], 0, "{stiff_cell}");
    assert!(stiff_cell["failures"].get("overshoot_above_channel").is_some(), "{stiff_cell}");
}

#[test]
fn notch_impacts_in_a_recorded_demonstration_do_not_fire_the_force_limit() {
    use ec_control::events::{EventMonitor, MonitorInput};
    use ec_control::{Event, EventThresholds};
    let f = fixture();
    let demo = ec_rig::demo_file::read(&f.lock_demo).unwrap();
    let opening = demo.opening();
    let mut monitor = EventMonitor::new(EventThresholds::default());
    let mut raw_peak: f64 = 0.0;
    for sample in &opening.samples {
        let applied = -sample.wrench;
        raw_peak = raw_peak.max(applied.fixed_rows::<3>(0).norm());
        let event = monitor.update(&MonitorInput { time: sample.time, pose: &sample.pose, applied: &applied, motion: None, initial_motion: None, force: None });
        assert_ne!(event, Some(Event::ForceLimit), "at t = {:.3} s (raw peak so far {raw_peak:.1} N)", sample.time);
    }
    println!("raw peak {raw_peak:.1} N, filtered peak {:.1} N", monitor.peak_force);
    // README: the notch and channel make 10–45 N spikes of a few milliseconds; filtered (20 ms)
    // they stay below the 30 N limit.
    assert!(raw_peak > 15.0, "the demonstration has impact spikes: {raw_peak:.1} N");
    assert!(monitor.peak_force < EventThresholds::default().force_limit_n, "filtered peak {:.1} N", monitor.peak_force);
    // A sustained push of the same size does fire.
    let pose = opening.samples[0].pose;
    let push = nalgebra::Vector6::new(0.0, 0.0, raw_peak.max(35.0), 0.0, 0.0, 0.0);
    let fired = (0..200).any(|k| {
        monitor.update(&MonitorInput { time: 100.0 + k as f64 * 0.001, pose: &pose, applied: &push, motion: None, initial_motion: None, force: None })
            == Some(Event::ForceLimit)
    });
    assert!(fired);
}

#[test]
fn a_demonstration_without_motion_has_no_segments_and_is_refused() {
    use ec_rig::demo_file::{MARKER_APPROACH_START, MARKER_GRASP_CLOSED, MARKER_OPENING_DONE, TOPIC_MARKER};
    use ec_rig::messages::RobotState;
    use ec_rig::recorder::Recorder;
    let d = dir("contact", "still");
    let path = d.join("still.mcap");
    let robot = ec_rig::frames::RobotFrames::load(&ec_rig::env::default_urdf()).unwrap();
    let meta = [("scene".to_string(), "lock1".to_string()), ("seed".to_string(), "0".to_string())].into_iter().collect();
    let mut rec = Recorder::create(&path, &meta).unwrap();
    rec.add_topic(TOPIC_MARKER, "ec.Marker", r#"{"type":"object"}"#).unwrap();
    let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    for k in 0..200u64 {
        let t = k as f64 * 0.001;
        let raw = RobotState { step: k, time: t, q, gripper_width: 0.03, ..RobotState::default() };
        rec.tick(&robot, t, &ec_control::ArmCommand::default(), &ec_control::SafetyFlags::default(), &raw, None).unwrap();
        for (name, at) in [(MARKER_APPROACH_START, 0), (MARKER_GRASP_CLOSED, 20), (MARKER_OPENING_DONE, 199)] {
            if k == at {
                rec.json(TOPIC_MARKER, t, &serde_json::json!({"name": name, "time": t})).unwrap();
            }
        }
    }
    rec.finish().unwrap();
    let out = ec(&["augment", "contact", "--demo", s(&path), "--method", "demonstration", "--out", s(&d.join("p.json"))]);
    assert_error_last_line(&out, &["still.mcap", "no segments"]);
    assert!(!d.join("p.json").exists(), "nothing written");
}
