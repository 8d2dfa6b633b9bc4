//! Mechanism physics and demonstrations through the real loop (runtime + MuJoCo sidecar).

use std::sync::Mutex;

use ec_augment::segment::angle_between;
use ec_runtime::demo::{self, DemoOptions, Probe};
use ec_runtime::sidecar::SessionConfig;

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn scene(name: &str, seed: u64) -> SessionConfig {
    SessionConfig { scene: name.into(), seed, ..SessionConfig::default() }
}

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ec-mech-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

const LOCKS: [&str; 3] = ["lock1", "lock2", "lock3"];

#[test]
fn sliding_a_lock_before_lifting_does_not_open_it() {
    let _guard = serial();
    for lock in LOCKS {
        let r = demo::probe(&scene(lock, 1), Probe::SlideBeforeLift).unwrap();
        let [lift, slide] = r.end.joint_positions;
        assert!(slide < 0.1 * r.end.travels[1], "{lock}: slid {slide} m of {} before lifting", r.end.travels[1]);
        assert!(lift < 0.005, "{lock}: lift {lift}");
        assert!(!r.end.opened(), "{lock}");
    }
}

#[test]
fn lifting_a_lock_without_sideways_force_overshoots_the_channel() {
    let _guard = serial();
    for lock in LOCKS {
        let r = demo::probe(&scene(lock, 2), Probe::LiftWithoutSideForce).unwrap();
        let [lift, slide] = r.after_first_motion.joint_positions;
        let junction = r.after_first_motion.travels[0];
        // The pin ends above the junction (beyond half the ≤ 1.5 mm clearance), not in the channel.
        assert!(lift > junction + 0.001, "{lock}: lift {lift} m, junction at {junction} m");
        assert!(slide < 0.003, "{lock}: slide {slide}");
        // ... and sliding from up there is blocked.
        assert!(r.end.joint_positions[1] < 0.1 * r.end.travels[1], "{lock}: slid {} from above the channel", r.end.joint_positions[1]);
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
fn the_scripted_demonstrator_opens_every_lock_and_drawer() {
    let _guard = serial();
    for (name, seed) in [("lock1", 0), ("lock1", 3), ("lock2", 1), ("lock3", 2), ("drawer1", 0), ("drawer1", 2), ("drawer2", 2)] {
        let options = DemoOptions { session: scene(name, seed), out: temp(&format!("{name}.mcap")), ..DemoOptions::default() };
        let summary = demo::record(&options).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        assert!(summary.opened && summary.grasped, "{name}: {summary:?}");
        // Low contact forces, as a person who knows the mechanism opens it.
        assert!(summary.p95_applied_force_n < 5.0, "{name}: {summary:?}");
        assert_eq!(summary.camera_frames, 50);
        let file = ec_runtime::demo_file::read(&summary.out).unwrap();
        assert!(file.markers.contains_key("grasp_closed") && file.markers.contains_key("opening_done"));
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
        let file = ec_runtime::demo_file::read(&summary.out).unwrap();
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
    let profile = |file: &ec_runtime::demo_file::DemoFile| -> Vec<nalgebra::Vector3<f64>> {
        file.opening().samples.iter().step_by(10).take(300).map(|s| -s.wrench.fixed_rows::<3>(0)).collect()
    };
    let (pa, pb) = (profile(&runs[0].0), profile(&runs[1].0));
    let rms = (pa.iter().zip(&pb).map(|(x, y)| (x - y).norm_squared()).sum::<f64>() / pa.len() as f64).sqrt();
    assert!(rms > 0.2, "force profiles differ by only {rms:.3} N rms");
}

#[test]
fn the_runtime_can_move_a_mechanism_during_an_approach() {
    use ec_control::{ArmCommand, Plant};
    use ec_runtime::sidecar::{SimSession, Stepping};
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
