//! Cross-process end-to-end tests: the Rust runtime drives the real Python/MuJoCo sidecar through
//! iceoryx2. Needs the venv (./scripts/setup.sh); run by ./test.sh.

use std::time::{Duration, Instant};

mod common;
use common::serial;

use ec_control::{ArmCommand, Plant};
use ec_rig::session::{self, RunOptions, Target};
use ec_rig::sidecar::{SessionConfig, SimError, SimSession, Stepping};

const READY_TCP: [f64; 3] = [0.3069, 0.0, 0.4869];

fn offset(d: [f64; 3], yaw: f64) -> Target {
    Target { position: [READY_TCP[0] + d[0], READY_TCP[1] + d[1], READY_TCP[2] + d[2]], yaw }
}

fn alive(pid: u32) -> bool {
    // A zombie is gone for our purposes; /proc/<pid>/stat field 3 is the state.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.split_whitespace().nth(2).is_none_or(|s| s != "Z"),
        Err(_) => false,
    }
}

fn signal(pid: u32, sig: &str) {
    let status = std::process::Command::new("kill").args([sig, &pid.to_string()]).status().unwrap();
    assert!(status.success());
}

#[test]
fn reaches_targets_10_to_20_cm_away_and_settles_within_2_s() {
    let _guard = serial();
    let targets = [
        offset([0.10, 0.0, 0.0], 0.0),
        offset([0.0, 0.15, 0.0], 0.0),
        offset([0.0, -0.12, -0.08], 0.3),
        offset([0.12, 0.08, -0.12], -0.4),
        offset([-0.06, 0.0, -0.19], 0.6),
    ];
    for target in targets {
        let options = RunOptions { target: Some(target), duration: 2.5, ..RunOptions::default() };
        let s = session::run(&options).unwrap();
        let distance = (0..3).map(|i| (s.goal_position[i] - s.start_position[i]).powi(2)).sum::<f64>().sqrt();
        assert!((0.099..=0.201).contains(&distance), "test target {target:?} is {distance} m away");
        let settle = s.settle_time_s.unwrap_or_else(|| panic!("{target:?} never settled: {s:?}"));
        assert!(settle < 2.0, "{target:?} settled after {settle} s");
        assert!(s.final_position_error_m < 0.002 && s.final_orientation_error_rad < 0.02, "{s:?}");
        assert!(s.max_deviation_after_settle_m < 0.002, "{s:?}");
    }
}

#[test]
fn holds_still_with_drift_under_1_mm_over_5_s() {
    let _guard = serial();
    let s = session::run(&RunOptions { target: None, duration: 5.0, ..RunOptions::default() }).unwrap();
    assert_eq!(s.steps, 5000);
    assert!(s.max_deviation_after_settle_m < 0.001, "drift {} m", s.max_deviation_after_settle_m);
}

#[test]
fn same_seed_and_inputs_give_identical_state_sequences() {
    let _guard = serial();
    let options = RunOptions { target: Some(offset([0.1, 0.05, -0.05], 0.2)), duration: 0.8, ..RunOptions::default() };
    let a = session::run(&options).unwrap();
    let b = session::run(&options).unwrap();
    assert_eq!(a.state_digest, b.state_digest);
    assert_eq!(a.final_position, b.final_position);
    // The digest does see differences: another target gives another sequence.
    let other = RunOptions { target: Some(offset([0.1, 0.05, -0.04], 0.2)), ..options };
    assert_ne!(session::run(&other).unwrap().state_digest, a.state_digest);
}

#[test]
fn native_and_python_stepping_give_identical_states_and_images() {
    let _guard = serial();
    let dir = std::env::temp_dir().join(format!("ec-stepping-{}", std::process::id()));
    let run = |stepping: Stepping, name: &str| {
        let options = RunOptions {
            session: SessionConfig { stepping, ..SessionConfig::default() },
            target: Some(offset([0.08, -0.05, -0.06], -0.3)),
            duration: 0.6,
            record: Some(dir.join(name)),
            render_every: 100,
            ..RunOptions::default()
        };
        session::run(&options).unwrap()
    };
    let native = run(Stepping::Native, "native.mcap");
    let python = run(Stepping::Python, "python.mcap");
    assert_eq!(native.state_digest, python.state_digest);
    assert_eq!(native.camera_frames, 6);
    assert_eq!(native.camera_frames, python.camera_frames);
    let images = |path: &std::path::Path| -> Vec<Vec<u8>> {
        let bytes = std::fs::read(path).unwrap();
        mcap::MessageStream::new(&bytes).unwrap().map(|m| m.unwrap()).filter(|m| m.channel.topic == "/camera/wrist/rgb").map(|m| m.data.into_owned()).collect()
    };
    let (a, b) = (images(&dir.join("native.mcap")), images(&dir.join("python.mcap")));
    assert_eq!(a.len(), 6);
    assert!(a == b, "the two stepping paths rendered different images");
}

#[test]
fn a_killed_sidecar_is_reported_within_1_s_with_its_log() {
    let _guard = serial();
    let mut sim = SimSession::start(&SessionConfig::default()).unwrap();
    sim.step(&ArmCommand::default()).unwrap();
    let pid = sim.sidecar_pid().unwrap();
    signal(pid, "-KILL");
    let t = Instant::now();
    let err = loop {
        match sim.step(&ArmCommand::default()) {
            Ok(_) => assert!(t.elapsed() < Duration::from_secs(1), "still stepping after the kill"),
            Err(e) => break e,
        }
    };
    assert!(t.elapsed() < Duration::from_secs(1), "detected after {:?}", t.elapsed());
    assert!(matches!(err, SimError::Died { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("exited") && text.contains("ready: scene=empty"), "{text}");
}

#[test]
fn a_hung_sidecar_is_reported_within_about_1_s_and_never_left_running() {
    let _guard = serial();
    let mut sim = SimSession::start(&SessionConfig::default()).unwrap();
    let pid = sim.sidecar_pid().unwrap();
    signal(pid, "-STOP");
    let t = Instant::now();
    let err = sim.step(&ArmCommand::default()).unwrap_err();
    let waited = t.elapsed();
    assert!(matches!(err, SimError::Unresponsive { .. }), "{err}");
    assert!(waited >= Duration::from_millis(900) && waited < Duration::from_millis(1500), "{waited:?}");
    drop(sim);
    assert!(!alive(pid), "sidecar {pid} still running after the session was dropped");
}

#[test]
fn shutdown_leaves_no_sidecar_behind() {
    let _guard = serial();
    let sim = SimSession::start(&SessionConfig::default()).unwrap();
    let pid = sim.sidecar_pid().unwrap();
    assert!(alive(pid));
    sim.shutdown().unwrap();
    assert!(!alive(pid));
}

#[test]
fn two_sessions_on_one_machine_do_not_cross() {
    let _guard = serial();
    let mut a = SimSession::start(&SessionConfig::default()).unwrap();
    let mut b = SimSession::start(&SessionConfig::default()).unwrap();
    assert_ne!(a.prefix(), b.prefix());
    let push = ArmCommand { tau: ec_control::JointVector::from([5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ..ArmCommand::default() };
    let hold = ArmCommand::default();
    for _ in 0..200 {
        a.step(&push).unwrap();
        b.step(&hold).unwrap();
    }
    let (qa, qb) = (a.state().q[0], b.state().q[0]);
    assert!(qa > 0.01, "pushed joint 1 moved {qa}");
    assert!(qb.abs() < 1e-6, "held session moved {qb}");
    assert_eq!(a.raw_state().step, 200);
    assert_eq!(b.raw_state().step, 200);
}

#[test]
fn torque_limits_and_non_finite_commands_are_handled_by_the_robot() {
    let _guard = serial();
    let mut sim = SimSession::start(&SessionConfig::default()).unwrap();
    // Bypassing the runtime's guard: the robot itself clamps to the URDF effort limits.
    let huge = ArmCommand { tau: ec_control::JointVector::from([500.0, 0.0, 0.0, 0.0, 50.0, 0.0, 0.0]), ..ArmCommand::default() };
    sim.step(&huge).unwrap();
    let tau = sim.raw_state().tau_measured;
    assert!((tau[0] - 87.0).abs() < 1e-9 && (tau[4] - 12.0).abs() < 1e-9, "{tau:?}");
    let nan = ArmCommand { tau: ec_control::JointVector::from([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ..ArmCommand::default() };
    sim.step(&nan).unwrap();
    assert_eq!(sim.raw_state().status, ec_rig::messages::state_status::BAD_COMMAND);
    assert!(sim.raw_state().tau_measured.iter().all(|t| *t == 0.0));
}

#[test]
fn wrist_sensor_reads_the_hand_weight_and_compensation_removes_it() {
    let _guard = serial();
    let mut sim = SimSession::start(&SessionConfig::default()).unwrap();
    for _ in 0..10 {
        sim.step(&ArmCommand::default()).unwrap();
    }
    let model = ec_control::RobotModel::from_urdf_file(ec_rig::env::default_urdf(), "panda_hand_tcp").unwrap();
    let (frame, load) = ec_control::ToolLoad::from_model(&model, "panda_ft_sensor").unwrap();
    let state = *sim.state();
    let raw = state.wrench_sensor;
    let force = raw.fixed_rows::<3>(0).norm();
    assert!((force - load.mass * 9.81).abs() < 0.05, "reading {force} N, hand weighs {} N", load.mass * 9.81);
    let pose = model.forward_kinematics(&state.q, frame, 0.5 * state.gripper_width);
    let external = load.external_wrench(&raw, &pose);
    assert!(external.fixed_rows::<3>(0).norm() < 0.05 && external.fixed_rows::<3>(3).norm() < 0.01, "{external}");
}

#[test]
fn stale_shared_memory_of_a_killed_run_is_cleaned_at_start() {
    let _guard = serial();
    let count = || {
        std::fs::read_dir("/dev/shm").map(|d| d.filter_map(Result::ok).filter(|e| e.file_name().to_string_lossy().starts_with("iox2_")).count()).unwrap_or(0)
    };
    let before = count();
    // A whole `ec run` killed hard, runtime and sidecar both, so neither can clean up.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ec"))
        .args(["run", "--duration", "600"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let children = format!("/proc/{0}/task/{0}/children", child.id());
    let deadline = Instant::now() + Duration::from_secs(30);
    let sidecar = loop {
        let listed = std::fs::read_to_string(&children).unwrap_or_default();
        if let Some(pid) = listed.split_whitespace().next() {
            if count() >= before + 9 {
                break pid.parse::<u32>().unwrap();
            }
        }
        assert!(Instant::now() < deadline, "the run did not start");
        std::thread::sleep(Duration::from_millis(50));
    };
    signal(sidecar, "-STOP"); // so that its death signal cannot make it clean up either
    child.kill().unwrap();
    child.wait().unwrap();
    signal(sidecar, "-KILL");
    while alive(sidecar) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let stale = count();
    assert!(stale > before, "the killed run left nothing to clean ({before} → {stale})");
    let sim = SimSession::start(&SessionConfig::default()).unwrap();
    sim.shutdown().unwrap();
    let after = count();
    assert!(after <= before, "stale iceoryx2 files remain: {before} before, {stale} after the kill, {after} after a clean run");
}

#[test]
fn two_sessions_with_the_camera_beside_a_cpu_bound_process_finish_without_timeouts() {
    // The trial runner's situation on 2 cores: 2 workers, each a session rendering the wrist camera
    // of a cluttered scene (the first render compiles the GL state), plus one more CPU-bound
    // process. No step may fail through timing.
    let _guard = serial();
    let _competitor = ec_runtime::bench::CompetingProcess::start().unwrap();
    let t = Instant::now();
    let workers: Vec<_> = (0..2u64)
        .map(|seed| {
            std::thread::spawn(move || -> Result<(u64, u32, Duration), SimError> {
                let config = SessionConfig { scene: "lock1:clutter".into(), seed, ..SessionConfig::default() };
                let mut sim = SimSession::start(&config)?;
                let hold = ArmCommand::default();
                let (mut frames, mut slowest) = (0, Duration::ZERO);
                for step in 0..4000 {
                    let t = Instant::now();
                    if step % 100 == 0 {
                        frames += u32::from(sim.step_rendered(&hold)?.is_some());
                    } else {
                        sim.step(&hold)?;
                    }
                    slowest = slowest.max(t.elapsed());
                }
                sim.reset()?;
                let steps = sim.raw_state().step;
                sim.shutdown()?;
                Ok((steps, frames, slowest))
            })
        })
        .collect();
    for (i, worker) in workers.into_iter().enumerate() {
        let (steps, frames, slowest) = worker.join().unwrap().unwrap_or_else(|e| panic!("session {i}: {e}"));
        eprintln!("session {i}: 4000 steps, {frames} frames, slowest step {slowest:?}");
        assert_eq!((steps, frames), (0, 40), "session {i}");
    }
    assert!(t.elapsed() < Duration::from_secs(30), "took {:?}", t.elapsed());
}

/// A fixed 0.6 s run through `sim`: a joint-space wiggle, the gripper closing, a base nudge,
/// truth every 50 steps and a render every 100. Returns a digest of every state, truth and image.
fn scripted_run(sim: &mut SimSession) -> u64 {
    scripted_run_viewed(sim, None).0
}

/// [`scripted_run`], with the third-person view fetched every `view_every` steps (their colour
/// returned, not digested).
fn scripted_run_viewed(sim: &mut SimSession, view_every: Option<u32>) -> (u64, Vec<Vec<u8>>) {
    use std::hash::Hasher;
    let mut digest = session::Fnv::default();
    let mut views = Vec::new();
    sim.move_base(0.01, -0.005, 0.02, 0.3).unwrap();
    for k in 0..600u32 {
        if view_every.is_some_and(|n| k % n == 0) {
            views.push(sim.fetch_view().unwrap().expect("a view").rgb.to_vec());
        }
        let t = f64::from(k) * 1e-3;
        let wiggle = ec_control::JointVector::from_fn(|i, _| 2.0 * (5.0 * t + i as f64).sin());
        let command = ArmCommand { tau: sim.state().coriolis + wiggle, gripper_width: 0.02, gripper_force: 20.0 };
        if k % 100 == 99 {
            let frame = sim.step_rendered(&command).unwrap().expect("a frame");
            digest.write(&frame.rgb);
            digest.write(bytemuck_f32(&frame.depth));
        } else if k % 50 == 49 {
            let (truth, _) = sim.step_privileged(&command, false).unwrap();
            for v in truth.joint_positions.iter().chain(&truth.base_pose).chain(&truth.grasp_pose) {
                digest.write_u64(v.to_bits());
            }
        } else {
            sim.step(&command).unwrap();
        }
        digest.write_state(sim.raw_state());
    }
    (digest.finish(), views)
}

#[test]
fn the_third_person_view_renders_the_scene_and_changes_nothing_of_the_run() {
    let _guard = serial();
    for stepping in [Stepping::Native, Stepping::Python] {
        let config = SessionConfig { scene: "lock1:clutter".into(), seed: 5, stepping, ..SessionConfig::default() };
        let mut plain = SimSession::start(&config).unwrap();
        let expected = scripted_run(&mut plain);
        let wrist = plain.step_rendered(&ArmCommand::default()).unwrap().expect("a frame").rgb.to_vec();
        plain.shutdown().unwrap();
        let mut viewed = SimSession::start(&config).unwrap();
        let (digest, views) = scripted_run_viewed(&mut viewed, Some(100));
        viewed.shutdown().unwrap();
        assert_eq!(digest, expected, "{stepping:?}: the views changed the states, the truth or the wrist images");
        assert_eq!(views.len(), 6);
        let spread = |rgb: &[u8]| rgb.iter().map(|&v| f64::from(v)).fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        for view in &views {
            let (lo, hi) = spread(view);
            assert!(hi - lo > 100.0, "{stepping:?}: a view without contrast ({lo}..{hi})");
            assert_ne!(view, &wrist, "{stepping:?}: the view is the wrist camera's");
        }
        assert_ne!(views.first(), views.last(), "{stepping:?}: the arm moved, the view did not change");
    }
}

fn bytemuck_f32(values: &[f32]) -> &[u8] {
    // SAFETY: f32 has no padding; the slice covers exactly the values' bytes.
    unsafe { std::slice::from_raw_parts(values.as_ptr() as *const u8, std::mem::size_of_val(values)) }
}

#[test]
fn a_scene_rebuilt_in_place_equals_a_fresh_sidecar_byte_for_byte() {
    let _guard = serial();
    for stepping in [Stepping::Native, Stepping::Python] {
        let config = |scene: &str, seed| SessionConfig { scene: scene.into(), seed, stepping, ..SessionConfig::default() };
        let mut fresh = SimSession::start(&config("lock1:clutter", 5)).unwrap();
        let expected = scripted_run(&mut fresh);
        fresh.shutdown().unwrap();

        // Another scene first, stepped, rendered and nudged, then the same scene in place.
        let mut reused = SimSession::start(&config("drawer1:background", 2)).unwrap();
        let other = scripted_run(&mut reused);
        assert_ne!(other, expected, "the digest tells scenes apart ({stepping:?})");
        let t = Instant::now();
        reused.load("lock1:clutter", 5).unwrap();
        let load_s = t.elapsed().as_secs_f64();
        assert_eq!(reused.raw_state().step, 0);
        assert_eq!(scripted_run(&mut reused), expected, "{stepping:?}: rebuilt in place differs from a fresh sidecar");
        // Another seed of the same scene is another world.
        reused.load("lock1:clutter", 6).unwrap();
        assert_ne!(scripted_run(&mut reused), expected);

        // A scene that cannot be built is refused with its name; the session goes on.
        let err = reused.load("lock9", 0).unwrap_err();
        assert!(matches!(err, SimError::LoadFailed { .. }), "{err}");
        assert!(err.to_string().contains("lock9"), "{err}");
        reused.load("lock1:clutter", 5).unwrap();
        assert_eq!(scripted_run(&mut reused), expected, "{stepping:?}: after a refused load");
        reused.shutdown().unwrap();
        eprintln!("{stepping:?}: load in place {:.1} ms", load_s * 1e3);
    }
}

#[test]
fn a_pool_rebuilds_in_place_for_the_same_process_settings_and_starts_a_sidecar_otherwise() {
    let _guard = serial();
    let mut pool = ec_rig::pool::SidecarPool::new(true);
    let config = |scene: &str, seed| SessionConfig { scene: scene.into(), seed, ..SessionConfig::default() };
    let first = pool.take(&config("lock1", 1)).unwrap();
    let pid = first.sidecar_pid().unwrap();
    pool.give_back(&config("lock1", 1), first);
    // Another scene and seed, the same process settings: the same sidecar, rebuilt.
    let second = pool.take(&config("drawer2", 4)).unwrap();
    assert_eq!(second.sidecar_pid(), Some(pid));
    assert_eq!((pool.started, pool.loaded), (1, 1));
    pool.give_back(&config("drawer2", 4), second);
    // Other process settings (Python stepping): a sidecar of its own.
    let python = SessionConfig { stepping: Stepping::Python, ..config("lock2", 0) };
    let third = pool.take(&python).unwrap();
    assert_ne!(third.sidecar_pid(), Some(pid));
    assert_eq!(pool.started, 2);
    // A held sidecar that died is replaced, not reused.
    pool.give_back(&python, third);
    signal(pid, "-KILL");
    std::thread::sleep(Duration::from_millis(100));
    let fourth = pool.take(&config("lock1", 2)).unwrap();
    assert_ne!(fourth.sidecar_pid(), Some(pid));
    assert_eq!(pool.started, 3);
    // A scene that cannot be built is an error, whatever is held.
    pool.give_back(&config("lock1", 2), fourth);
    assert!(matches!(pool.take(&config("lock9", 0)), Err(SimError::LoadFailed { .. })));
}
