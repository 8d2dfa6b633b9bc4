//! Mechanism physics and demonstrations through the real loop (runtime + MuJoCo sidecar).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod common;
use common::serial;

use ec_augment::demonstrator::{Probe, SIDE_PUSH_FORCE};
use ec_augment::segment::angle_between;
use ec_rig::sidecar::SessionConfig;
use ec_runtime::demo::{self, DemoOptions};
use nalgebra::Isometry3;

fn scene(name: &str, seed: u64) -> SessionConfig {
    SessionConfig { scene: name.into(), seed, ..SessionConfig::default() }
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-mech-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

const LOCKS: [&str; 3] = ["lock1", "lock2", "lock3"];
/// A grasp's gripper-width reading is the part's width within this (m) ...
const WIDTH_TOLERANCE: f64 = 0.0015;
/// ... and the part moves less than this relative to the fingers (m).
const MAX_SLIP: f64 = 0.002;

/// Every mechanism spec (`assets/mechanisms/*.toml`, or `EC_MECHANISMS_DIR`), so that a new
/// variant is covered by the grasp tests without editing them.
fn mechanisms() -> Vec<String> {
    let dir = std::env::var_os("EC_MECHANISMS_DIR").map(PathBuf::from).unwrap_or_else(|| ec_rig::env::project_root().join("assets/mechanisms"));
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| {
            let path = e.ok()?.path();
            (path.extension()? == "toml").then(|| path.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    names.sort();
    assert!(names.len() >= 5, "{names:?}");
    names
}

/// Every message of an MCAP file: topic, log time (ns), JSON payload; and every channel's topic.
fn mcap_messages(path: &Path) -> (Vec<(String, u64, serde_json::Value)>, Vec<String>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished recording");
    let channels = summary.channels.values().map(|c| c.topic.clone()).collect();
    let messages = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, serde_json::from_slice(&m.data).unwrap())
        })
        .collect();
    (messages, channels)
}

fn pose7(v: &serde_json::Value) -> Isometry3<f64> {
    ec_rig::messages::pose_from_wire(&serde_json::from_value(v.clone()).unwrap())
}

/// The probe on every lock (scene seed `seed`), one at a time.
fn probe_each_lock(seed: u64, probe: Probe) -> Vec<(&'static str, demo::ProbeResult)> {
    let _guard = serial();
    LOCKS.iter().map(|lock| (*lock, demo::probe(&scene(lock, seed), probe).unwrap())).collect()
}

#[test]
fn sliding_a_lock_before_lifting_does_not_open_it() {
    for (lock, r) in probe_each_lock(1, Probe::SlideBeforeLift) {
        let [lift, slide] = r.end.joint_positions;
        assert!(slide < 0.1 * r.end.travels[1], "{lock}: slid {slide} m of {} before lifting", r.end.travels[1]);
        assert!(lift < 0.005, "{lock}: lift {lift}");
        assert!(!r.end.opened(), "{lock}");
        // Blocked by the slot, not by the knob slipping out of the fingers.
        assert!(r.end.grasped(), "{lock}: lost the knob (finger contacts {:#b})", r.end.finger_contacts);
        assert!(r.max_slip < MAX_SLIP, "{lock}: the knob slipped {:.2} mm in the fingers", r.max_slip * 1e3);
    }
}

#[test]
fn lifting_a_lock_without_sideways_force_overshoots_the_channel() {
    for (lock, r) in probe_each_lock(2, Probe::LiftWithoutSideForce) {
        let [lift, slide] = r.after_first_motion.joint_positions;
        let junction = r.after_first_motion.travels[0];
        // The pin ends above the junction (beyond half the ≤ 1.5 mm clearance), not in the channel.
        assert!(lift > junction + 0.001, "{lock}: lift {lift} m, junction at {junction} m");
        assert!(slide < 0.003, "{lock}: slide {slide}");
        // ... and sliding from up there is blocked (by the slot: the knob is still in the fingers).
        assert!(r.end.joint_positions[1] < 0.1 * r.end.travels[1], "{lock}: slid {} from above the channel", r.end.joint_positions[1]);
        assert!(r.end.grasped() && r.max_slip < MAX_SLIP, "{lock}: contacts {:#b}, slip {:.2} mm", r.end.finger_contacts, r.max_slip * 1e3);
    }
}

#[test]
fn a_drawer_does_not_slide_before_its_handle_turns() {
    let _guard = serial();
    for drawer in ["drawer1", "drawer2"] {
        let r = demo::probe(&scene(drawer, 0), Probe::PullBeforeTurn).unwrap();
        let [angle, slide] = r.end.joint_positions;
        // The catch has 4 mm of play; beyond that the drawer does not move.
        assert!(slide < 0.008, "{drawer}: slid {slide} m with the handle at {angle} rad");
        assert!(r.end.grasped(), "{drawer}: lost the handle");
    }
}

#[test]
fn the_scripted_demonstrator_opens_every_lock_and_drawer_with_a_grasp_that_holds() {
    let _guard = serial();
    // Scene seed 1 places both drawers nearly facing the robot, where a square grasp of the bar
    // needs joint 5 beyond its limit: the demonstrator holds the bar turned about the finger axis
    // (`ec_augment::demonstrator::BAR_TURNS`).
    let mut runs: Vec<(String, u64)> = mechanisms().into_iter().enumerate().map(|(i, name)| (name, [0, 2, 3][i % 3])).collect();
    runs.extend([("lock2", 1), ("drawer1", 3), ("drawer1", 1), ("drawer2", 1)].map(|(name, seed)| (name.to_string(), seed)));
    for (name, seed) in runs {
        let options = DemoOptions { session: scene(&name, seed), out: temp(&format!("{name}-{seed}.mcap")), ..DemoOptions::default() };
        let summary = demo::record(&options).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert!(summary.opened && summary.grasped, "{name}: {summary:?}");
        // Low contact forces, as a person who knows the mechanism opens it.
        assert!(summary.p95_applied_force_n < 5.0, "{name}: {summary:?}");
        let file = ec_rig::demo_file::read(&summary.out).unwrap();
        assert!(file.markers.contains_key("grasp_closed") && file.markers.contains_key("opening_done"));

        // The demonstration holds only what a real robot records: no simulator truth.
        let (messages, channels) = mcap_messages(&summary.out);
        assert!(!channels.iter().any(|t| t.starts_with("/privileged")), "{name}: channels {channels:?}");
        assert!(!messages.iter().any(|(t, ..)| t.starts_with("/privileged")), "{name}");
        // The camera frames are counted in the file, not copied from the request.
        let count = |topic: &str| messages.iter().filter(|(t, ..)| t == topic).count();
        assert_eq!((count("/camera/wrist/rgb"), count("/camera/wrist/depth")), (50, 50), "{name}");
        assert_eq!(summary.camera_frames, 50, "{name}");

        // The truth lies beside it: privileged states and the markers, nothing else.
        assert_eq!(summary.truth, demo::truth_path(&summary.out));
        assert!(summary.truth.to_string_lossy().ends_with(&format!("{name}-{seed}.truth.mcap")));
        let (truth, _) = mcap_messages(&summary.truth);
        assert!(truth.iter().all(|(t, ..)| t == demo::TOPIC_PRIVILEGED || t == ec_rig::demo_file::TOPIC_MARKER), "{name}");
        let truth: BTreeMap<u64, &serde_json::Value> = truth.iter().filter(|(t, ..)| t == demo::TOPIC_PRIVILEGED).map(|(_, time, v)| (*time, v)).collect();
        assert!(truth.len() > 100, "{name}: {} privileged states", truth.len());

        // While grasping, the gripper reads the part's width (fingers on its surface, not inside it),
        // and the part does not move in the fingers through the opening.
        let part_width = truth.values().next().unwrap()["grasp_width"].as_f64().unwrap();
        let opening = file.opening();
        let (lo, hi) = opening.samples.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| (lo.min(s.gripper_width), hi.max(s.gripper_width)));
        assert!(
            (lo - part_width).abs() <= WIDTH_TOLERANCE && (hi - part_width).abs() <= WIDTH_TOLERANCE,
            "{name}: gripper width {:.2}–{:.2} mm on a {:.1} mm part",
            lo * 1e3,
            hi * 1e3,
            part_width * 1e3
        );
        let in_hand: Vec<Isometry3<f64>> =
            opening.samples.iter().filter_map(|s| truth.get(&((s.time * 1e9).round() as u64)).map(|v| s.pose.inverse() * pose7(&v["grasp_pose"]))).collect();
        assert!(in_hand.len() > 100, "{name}: {} joined samples", in_hand.len());
        let slip = in_hand.iter().map(|p| (p.translation.vector - in_hand[0].translation.vector).norm()).fold(0.0, f64::max);
        assert!(slip < MAX_SLIP, "{name}: the part slipped {:.2} mm in the fingers while opening", slip * 1e3);
        assert!((summary.max_grasp_slip_m - slip).abs() < 5e-4, "{name}: summary says {} m, the files {slip} m", summary.max_grasp_slip_m);
    }
}

#[test]
fn every_grasp_reads_the_part_width_and_holds_a_5n_sideways_push() {
    let _guard = serial();
    for name in mechanisms() {
        let r = demo::probe(&scene(&name, 1), Probe::SidePush).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let part = r.end.grasp_width;
        eprintln!(
            "{name}: gripper width {:.2} mm on {:.1} mm, push {:.2} N, slip {:.2} mm / {:.2}°",
            r.gripper_width * 1e3,
            part * 1e3,
            r.push_force,
            r.max_slip * 1e3,
            r.max_slip_angle.to_degrees()
        );
        assert!((r.gripper_width - part).abs() <= WIDTH_TOLERANCE, "{name}: gripper width {:.2} mm on a {:.1} mm part", r.gripper_width * 1e3, part * 1e3);
        // The push really reached the part (the mechanism resists it; the hand barely moves) ...
        assert!(r.push_force > 0.9 * SIDE_PUSH_FORCE, "{name}: pushed with only {:.2} N", r.push_force);
        // ... and the part stayed where the fingers hold it.
        assert!(r.end.grasped(), "{name}: lost the part (finger contacts {:#b})", r.end.finger_contacts);
        assert!(r.max_slip < MAX_SLIP, "{name}: slipped {:.2} mm under a {} N push", r.max_slip * 1e3, SIDE_PUSH_FORCE);
    }
}

#[test]
fn two_demonstrators_give_the_same_segments_and_different_forces() {
    let _guard = serial();
    let mut runs = Vec::new();
    for demonstrator_seed in [0, 7] {
        let options = DemoOptions {
            session: scene("lock1", 0),
            out: temp(&format!("lock1-person{demonstrator_seed}.mcap")),
            demonstrator_seed,
            ..DemoOptions::default()
        };
        let summary = demo::record(&options).unwrap();
        let file = ec_rig::demo_file::read(&summary.out).unwrap();
        let segments = ec_augment::segment(&file.opening(), &Default::default()).unwrap();
        runs.push((file, segments));
    }
    let (a, b) = (&runs[0].1, &runs[1].1);
    assert_eq!(a.len(), 3, "lift, slide, drop into the notch: {a:#?}");
    assert_eq!(a.len(), b.len());
    for (sa, sb) in a.iter().zip(b) {
        let angle = angle_between(&sa.direction, &sb.direction).to_degrees();
        assert!(angle < 10.0, "directions differ by {angle:.1}°: {sa:?} vs {sb:?}");
    }
    // The force profiles differ: compare the applied force over the first 3 s of each opening.
    let profile = |file: &ec_rig::demo_file::DemoFile| -> Vec<nalgebra::Vector3<f64>> {
        file.opening().samples.iter().step_by(10).take(300).map(|s| -s.wrench.fixed_rows::<3>(0)).collect()
    };
    let (pa, pb) = (profile(&runs[0].0), profile(&runs[1].0));
    let rms = (pa.iter().zip(&pb).map(|(x, y)| (x - y).norm_squared()).sum::<f64>() / pa.len() as f64).sqrt();
    assert!(rms > 0.2, "force profiles differ by only {rms:.3} N rms");
}

#[test]
fn the_runtime_can_move_a_mechanism_during_an_approach() {
    use ec_control::{ArmCommand, Plant};
    use ec_rig::sidecar::{SimSession, Stepping};
    let _guard = serial();
    let mut finals = Vec::new();
    for stepping in [Stepping::Native, Stepping::Python] {
        let mut sim = SimSession::start(&SessionConfig { stepping, ..scene("lock2", 3) }).unwrap();
        let hold = ArmCommand::default();
        let (before, _) = sim.step_privileged(&hold, false).unwrap();
        sim.move_base(0.04, -0.03, 0.5, 0.8).unwrap();
        let mut mid = None;
        for k in 0..1000 {
            let (truth, _) = sim.step_privileged(&hold, false).unwrap();
            if k == 399 {
                mid = Some(truth);
            }
        }
        let (after, _) = sim.step_privileged(&hold, false).unwrap();
        assert!(sim.state().time > 1.0);
        sim.shutdown().unwrap();
        let yaw = |p: &[f64; 7]| 2.0 * p[6].atan2(p[3]);
        assert!((after.base_pose[0] - before.base_pose[0] - 0.04).abs() < 1e-9, "{:?} → {:?}", before.base_pose, after.base_pose);
        assert!((after.base_pose[1] - before.base_pose[1] + 0.03).abs() < 1e-9);
        let turned = (yaw(&after.base_pose) - yaw(&before.base_pose) - 0.5 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        assert!(turned.abs() < 1e-9, "turned by {turned} too much");
        // Half way through the motion the base is half way, and the knob rides along.
        let mid = mid.unwrap();
        assert!((mid.base_pose[0] - before.base_pose[0] - 0.02).abs() < 1e-3, "{:?}", mid.base_pose);
        let knob_moved = ((after.grasp_pose[0] - before.grasp_pose[0]).powi(2) + (after.grasp_pose[1] - before.grasp_pose[1]).powi(2)).sqrt();
        assert!(knob_moved > 0.03, "the knob moved only {knob_moved} m");
        finals.push(after.grasp_pose);
    }
    assert_eq!(finals[0], finals[1], "native and Python stepping move the base identically");
}
