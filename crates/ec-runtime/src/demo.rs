//! The scripted demonstrator that plays the human (DESIGN §7): it knows the mechanism (it reads
//! the simulator's privileged truth), so it approaches in a near-straight line, grasps, and opens
//! along the mechanism's path with low, inconsistent contact forces — a successful demonstration
//! that carries little force information. Everything is seeded.
//!
//! A demonstration file holds only what a real robot records (joint states, commands, wrench,
//! gripper, camera, markers, the scene's name and seed). The simulator's truth seen while
//! demonstrating (`/privileged/mechanism`) goes to a separate file beside it, [`truth_path`]:
//! `demo.mcap` → `demo.truth.mcap`, for the trial judge and for checking the demonstrator.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_control::{ArmCommand, CartesianImpedance, ImpedanceGains, Plant, TorqueGuard};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;

use crate::messages::{mechanism_kind, PrivilegedState};
use crate::recorder::Recorder;
use crate::session::RobotFrames;
use crate::sidecar::{SessionConfig, SimSession};

pub const TOPIC_MARKER: &str = "/demo/marker";
pub const TOPIC_PRIVILEGED: &str = "/privileged/mechanism";
pub const MARKER_APPROACH_START: &str = "approach_start";
pub const MARKER_GRASP_CLOSED: &str = "grasp_closed";
pub const MARKER_OPENING_DONE: &str = "opening_done";

const SCHEMA_MARKER: &str = r#"{"title":"ec.Marker","description":"An event of a demonstration: approach_start, grasp_closed, opening_done.","type":"object","properties":{"timestamp":{"type":"object"},"name":{"type":"string"},"time":{"type":"number"}}}"#;
const SCHEMA_PRIVILEGED: &str = r#"{"title":"ec.PrivilegedState","description":"Simulator truth (never used by policies): mechanism joints, travels, base and true grasp poses, finger contacts.","type":"object"}"#;

#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub session: SessionConfig,
    pub out: PathBuf,
    /// Distance of the start pose from the grasp pose along the approach (m). A drawer's
    /// horizontal approach uses at most 0.15 m: farther back, the wrist would have to sit next
    /// to the robot's own base.
    pub approach_distance: f64,
    /// Camera frames over the approach.
    pub approach_frames: u32,
    /// Seed of the demonstrator's own randomness (speeds, wobble, force noise); the scene's seed
    /// only places the mechanism. Two demonstrator seeds = two people demonstrating one lock.
    pub demonstrator_seed: u64,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self { session: SessionConfig::default(), out: PathBuf::from("demo.mcap"), approach_distance: 0.22, approach_frames: 50, demonstrator_seed: 0 }
    }
}

/// Where `ec demo record --out DIR/NAME.mcap` writes the simulator's truth: `DIR/NAME.truth.mcap`.
pub fn truth_path(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "demo".into());
    out.with_file_name(format!("{stem}.truth.mcap"))
}

#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    pub scene: String,
    pub seed: u64,
    pub demonstrator_seed: u64,
    /// The demonstration: only what a real robot records.
    pub out: PathBuf,
    /// The simulator's truth while demonstrating (`/privileged/mechanism` and the markers).
    pub truth: PathBuf,
    pub opened: bool,
    pub grasped: bool,
    pub progress: f64,
    /// Camera frames actually recorded (RGB + depth pairs).
    pub camera_frames: u32,
    /// The gripper-width reading once the grasp closed (m); the part's width is `part_width_m`.
    pub gripper_width_m: f64,
    pub part_width_m: f64,
    /// Largest displacement of the grasped part relative to the fingers during the opening (m):
    /// the true grasp frame in the TCP frame, against its value when the grasp closed.
    pub max_grasp_slip_m: f64,
    pub duration_s: f64,
    /// Largest force the robot applied to the mechanism while opening it (N); short impacts
    /// (the knob dropping into a notch) dominate it.
    pub max_applied_force_n: f64,
    /// 95th percentile of the applied force while opening (N).
    pub p95_applied_force_n: f64,
}

/// Why a demonstration could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("scene '{0}' has no mechanism to demonstrate (use lock1 … drawer2)")]
    NoMechanism(String),
    #[error("the demonstrator {0}")]
    Failed(String),
}

/// Low, smoothly varying, seeded force the "human" happens to apply (N, base frame).
struct InconsistentForce {
    amplitude: [f64; 3],
    frequency: [f64; 3],
    phase: [f64; 3],
    bias: Vector3<f64>,
}

impl InconsistentForce {
    /// No force at all (setting up, probes).
    fn none() -> Self {
        Self { amplitude: [0.0; 3], frequency: [1.0; 3], phase: [0.0; 3], bias: Vector3::zeros() }
    }

    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut f = |lo: f64, hi: f64| rng.random_range(lo..hi);
        let bias = Vector3::new(f(-0.6, 0.6), f(-0.6, 0.6), f(-0.4, 0.4));
        Self {
            amplitude: [f(0.2, 1.2), f(0.2, 1.2), f(0.1, 0.8)],
            frequency: [f(0.3, 1.5), f(0.3, 1.5), f(0.3, 1.5)],
            phase: [f(0.0, 6.3), f(0.0, 6.3), f(0.0, 6.3)],
            bias,
        }
    }

    fn at(&self, t: f64) -> Vector3<f64> {
        let w = |i: usize| self.amplitude[i] * (std::f64::consts::TAU * self.frequency[i] * t + self.phase[i]).sin();
        self.bias + Vector3::new(w(0), w(1), w(2))
    }
}

/// Runs impedance control toward a set point each tick and records it.
struct Driver<'a> {
    robot: &'a RobotFrames,
    sim: SimSession,
    impedance: CartesianImpedance,
    guard: TorqueGuard,
    /// None for probes (physics tests), which record nothing.
    recorder: Option<Recorder>,
    /// The simulator's truth, in its own file (never in the demonstration).
    truth_recorder: Option<Recorder>,
    /// Camera frames written to the recording.
    camera_frames: u32,
    /// The true grasp frame in the TCP frame when the grasp closed; from then on every tick
    /// measures how far the part moved relative to the fingers.
    grasp_in_hand: Option<Isometry3<f64>>,
    max_slip: f64,
    max_slip_angle: f64,
    gripper_width: f64,
    gripper_force: f64,
    truth: PrivilegedState,
    max_force: f64,
    /// |applied force| of every recorded tick of the opening (for the summary's percentile).
    forces: Vec<f64>,
    recording: bool,
    /// Once grasped, the posture follows the arm: the nullspace only damps (the mechanism, not a
    /// remembered configuration, decides where the arm goes).
    posture_follows: bool,
    /// The planned configuration after a drawer handle's turn.
    turned_posture: Option<ec_control::JointVector>,
}

impl Driver<'_> {
    fn pose(&self) -> Isometry3<f64> {
        self.robot.tcp_pose(self.sim.state())
    }

    /// One tick toward `setpoint` with feed-forward `force` (base frame, applied by the robot).
    fn tick(&mut self, setpoint: &Isometry3<f64>, force: &Vector3<f64>, render: bool) -> anyhow::Result<()> {
        let state = *self.sim.state();
        if self.posture_follows {
            self.impedance.posture = state.q;
        }
        let mut wrench = Vector6::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(force);
        let out = self.impedance.compute(&self.robot.model, &state, setpoint, &Vector6::zeros(), &wrench);
        let (tau, safety) = self.guard.apply(&out.tau, &state.q, &state.dq);
        let command = ArmCommand { tau, gripper_width: self.gripper_width, gripper_force: self.gripper_force };
        let recording = self.recording && self.recorder.is_some();
        let (truth, frame) = self.sim.step_privileged(&command, render && recording)?;
        self.truth = truth;
        if let Some(reference) = self.grasp_in_hand {
            let in_hand = self.pose().inverse() * pose_from(&truth.grasp_pose);
            self.max_slip = self.max_slip.max((in_hand.translation.vector - reference.translation.vector).norm());
            self.max_slip_angle = self.max_slip_angle.max(in_hand.rotation.angle_to(&reference.rotation));
        }
        if let (true, Some(recorder)) = (recording, self.recorder.as_mut()) {
            recorder.tick(self.robot, state.time, &command, &safety, self.sim.raw_state(), frame.as_deref())?;
            if frame.is_some() {
                self.camera_frames += 1;
            }
            if let Some(truth_recorder) = self.truth_recorder.as_mut().filter(|_| self.sim.raw_state().step.is_multiple_of(20)) {
                truth_recorder.json(TOPIC_PRIVILEGED, truth.time, &serde_json::to_value(truth)?)?;
            }
            let applied = -self.robot.external_wrench(self.sim.state()).fixed_rows::<3>(0).into_owned();
            self.max_force = self.max_force.max(applied.norm());
            self.forces.push(applied.norm());
        }
        Ok(())
    }

    fn marker(&mut self, name: &str) -> anyhow::Result<()> {
        let t = self.sim.state().time;
        let stamp = json!({"sec": (t.floor() as u64), "nsec": ((t.fract() * 1e9).round() as u64)});
        let value = json!({"timestamp": stamp, "name": name, "time": t});
        for recorder in [self.recorder.as_mut(), self.truth_recorder.as_mut()].into_iter().flatten() {
            recorder.json(TOPIC_MARKER, t, &value)?;
        }
        Ok(())
    }

    /// From now on, measure the grasped part's motion relative to the fingers.
    fn track_slip(&mut self) {
        self.grasp_in_hand = Some(self.pose().inverse() * pose_from(&self.truth.grasp_pose));
        self.max_slip = 0.0;
        self.max_slip_angle = 0.0;
    }

    /// Moves the set point from the current pose to `goal` along a minimum-jerk path, rendering
    /// `frames` images evenly; `wobble` bends the path sideways (m, zero at both ends).
    fn move_to(&mut self, goal: &Isometry3<f64>, speed: f64, frames: u32, wobble: Vector3<f64>, force: &InconsistentForce) -> anyhow::Result<()> {
        let start = self.pose();
        let trajectory = ec_control::MinJerkPose::new(start, *goal, speed, 0.8);
        let ticks = (trajectory.duration() / self.sim.dt()).ceil() as u64;
        let every = if frames > 0 { (ticks / u64::from(frames)).max(1) } else { u64::MAX };
        let t0 = self.sim.state().time;
        for k in 0..ticks {
            let t = self.sim.state().time - t0;
            let s = (t / trajectory.duration()).clamp(0.0, 1.0);
            let mut setpoint = trajectory.at(t);
            setpoint.translation.vector += wobble * (std::f64::consts::PI * s).sin();
            let render = frames > 0 && k % every == 0 && k / every < u64::from(frames);
            self.tick(&setpoint, &force.at(t), render)?;
        }
        Ok(())
    }

    /// Joint-space minimum-jerk move to `target` (peak speed `speed` rad/s), joint impedance.
    fn move_joints(&mut self, target: &ec_control::JointVector, speed: f64) -> anyhow::Result<()> {
        const K: [f64; 7] = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0];
        const D: [f64; 7] = [50.0, 50.0, 50.0, 50.0, 20.0, 15.0, 5.0];
        let start = self.sim.state().q;
        let span = (target - start).amax();
        let duration = (1.875 * span / speed).max(0.3);
        let dt = self.sim.dt();
        let t0 = self.sim.state().time;
        for _ in 0..((duration + 0.5) / dt) as u64 {
            let state = *self.sim.state();
            let tau_n = ((state.time - t0) / duration).clamp(0.0, 1.0);
            let s = tau_n.powi(3) * (10.0 - 15.0 * tau_n + 6.0 * tau_n * tau_n);
            let ds = 30.0 * tau_n * tau_n * (1.0 - tau_n).powi(2) / duration;
            let q_d = start + (target - start) * s;
            let dq_d = (target - start) * ds;
            let tau = ec_control::JointVector::from_fn(|i, _| K[i] * (q_d[i] - state.q[i]) + D[i] * (dq_d[i] - state.dq[i])) + state.coriolis;
            let (tau, _) = self.guard.apply(&tau, &state.q, &state.dq);
            let command = ArmCommand { tau, gripper_width: self.gripper_width, gripper_force: self.gripper_force };
            let (truth, _) = self.sim.step_privileged(&command, false)?;
            self.truth = truth;
        }
        Ok(())
    }

    /// Closes the fingers the way Franka's grasp() does: at a limited speed (5 cm/s), so the first
    /// finger to touch does not slam the part, then squeezes with the grasp force.
    fn close_gripper(&mut self, setpoint: &Isometry3<f64>) -> anyhow::Result<()> {
        self.gripper_force = 15.0;
        let dt = self.sim.dt();
        while self.gripper_width > 0.0 {
            self.gripper_width = (self.gripper_width - 0.05 * dt).max(0.0);
            self.tick(setpoint, &Vector3::zeros(), false)?;
        }
        self.gripper_force = 40.0;
        self.hold(setpoint, 0.4)
    }

    fn hold(&mut self, setpoint: &Isometry3<f64>, seconds: f64) -> anyhow::Result<()> {
        for _ in 0..(seconds / self.sim.dt()).round() as u64 {
            self.tick(setpoint, &Vector3::zeros(), false)?;
        }
        Ok(())
    }
}

fn pose_from(array: &[f64; 7]) -> Isometry3<f64> {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(array[3], array[4], array[5], array[6]));
    Isometry3::from_parts(Translation3::new(array[0], array[1], array[2]), q)
}

/// A way to grasp: the grasp pose (or the same pose turned 180° about the approach: the gripper
/// is symmetric) with the joint configurations at the start of the approach and at the grasp.
struct GraspPlan {
    grasp: Isometry3<f64>,
    q_start: ec_control::JointVector,
    q_grasp: ec_control::JointVector,
    /// After turning the hand by `turn` (drawers): the posture to steer the turn toward.
    q_turned: Option<ec_control::JointVector>,
}

/// Of the two symmetric grasps, the one whose start, grasp and (for drawers) turned-handle
/// configurations stay farthest from the joint limits. `turn` (rad) is how far the opening turns
/// the hand about the approach axis.
fn plan_grasp(robot: &RobotFrames, q: &ec_control::JointVector, grasp: &Isometry3<f64>, approach_distance: f64, turn: f64) -> GraspPlan {
    let flipped = grasp * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    let score_of = |sol: &ec_control::IkSolution| {
        let reach_penalty = if sol.converged() { 0.0 } else { 10.0 + sol.position_error * 100.0 + sol.orientation_error };
        sol.limit_margin - reach_penalty
    };
    // Seeds: the current arm, elbow-up postures facing the target (both wrist turns), then
    // random restarts inside the multistart.
    let facing = grasp.translation.y.atan2(grasp.translation.x);
    let seeds = [
        *q,
        ec_control::JointVector::from([facing, 0.1, 0.0, -2.0, 0.0, 2.1, 0.785]),
        ec_control::JointVector::from([facing, 0.1, 0.0, -2.0, 0.0, 2.1, -0.785]),
        ec_control::JointVector::from([facing, -0.3, 0.0, -2.3, 0.0, 2.0, 2.0]),
        ec_control::JointVector::from([facing, -0.3, 0.0, -2.3, 0.0, 2.0, -2.0]),
    ];
    let evaluate = |pose: &Isometry3<f64>| {
        let axis = pose.rotation * Vector3::z();
        let start = Isometry3::from_parts(Translation3::from(pose.translation.vector - axis * approach_distance), pose.rotation);
        let mut best: Option<(f64, GraspPlan)> = None;
        for (k, seed) in seeds.iter().enumerate() {
            let at_start = if k == 0 {
                robot.model.inverse_kinematics_multistart(seed, robot.tcp, &start, 0.0, 12, 0x1C)
            } else {
                robot.model.inverse_kinematics(seed, robot.tcp, &start, 0.0)
            };
            let at_grasp = robot.model.inverse_kinematics(&at_start.q, robot.tcp, pose, 0.0);
            let mut value = score_of(&at_start).min(score_of(&at_grasp));
            let mut q_turned = None;
            if turn != 0.0 {
                let handle_axis = Unit::new_normalize(-axis);
                let turned = Isometry3::from_parts(pose.translation, UnitQuaternion::from_axis_angle(&handle_axis, turn) * pose.rotation);
                let at_turned = robot.model.inverse_kinematics(&at_grasp.q, robot.tcp, &turned, 0.0);
                value = value.min(score_of(&at_turned));
                q_turned = Some(at_turned.q);
            }
            if best.as_ref().is_none_or(|(v, _)| value > *v) {
                best = Some((value, GraspPlan { grasp: *pose, q_start: at_start.q, q_grasp: at_grasp.q, q_turned }));
            }
        }
        best.expect("at least one seed")
    };
    let (a, plan_a) = evaluate(grasp);
    let (b, plan_b) = evaluate(&flipped);
    if b > a {
        plan_b
    } else {
        plan_a
    }
}

/// Starts a session, approaches and grasps the mechanism; `recorder` (if any) records from the
/// approach on. Returns the driver holding the grasp and the grasp pose.
fn grasp<'a>(
    robot: &'a RobotFrames,
    session: &SessionConfig,
    recorders: Option<(Recorder, Recorder)>,
    rng: &mut ChaCha8Rng,
    approach_distance: f64,
    approach_frames: u32,
) -> anyhow::Result<(Driver<'a>, Isometry3<f64>)> {
    let sim = SimSession::start(session)?;
    let state0 = *sim.state();
    let (recorder, truth_recorder) = recorders.map_or((None, None), |(r, t)| (Some(r), Some(t)));
    let mut driver = Driver {
        robot,
        impedance: CartesianImpedance::new(ImpedanceGains::default(), robot.tcp, state0.q),
        guard: TorqueGuard::new(&robot.model, sim.dt()),
        sim,
        recorder,
        truth_recorder,
        camera_frames: 0,
        grasp_in_hand: None,
        max_slip: 0.0,
        max_slip_angle: 0.0,
        gripper_width: 0.08,
        gripper_force: 40.0,
        truth: PrivilegedState { open_fraction: 1.0, ..PrivilegedState::default() },
        max_force: 0.0,
        forces: Vec::new(),
        recording: false,
        posture_follows: false,
        turned_posture: None,
    };
    let here = driver.pose();
    driver.tick(&here, &Vector3::zeros(), false)?;
    let truth = driver.truth;
    if truth.kind == mechanism_kind::NONE {
        return Err(DemoError::NoMechanism(session.scene.clone()).into());
    }
    let turn = if truth.kind == mechanism_kind::DRAWER { truth.travels[0] + 0.2 } else { 0.0 };
    let approach_distance = if truth.kind == mechanism_kind::DRAWER { approach_distance.min(0.15) } else { approach_distance };
    let plan = plan_grasp(robot, &driver.sim.state().q, &pose_from(&truth.grasp_pose), approach_distance, turn);
    let grasp = plan.grasp;
    driver.turned_posture = plan.q_turned;
    let approach_axis = grasp.rotation * Vector3::z();
    let start = Isometry3::from_parts(Translation3::from(grasp.translation.vector - approach_axis * approach_distance), grasp.rotation);
    let calm = InconsistentForce::none();

    // Setting up (not part of the demonstration): to the start configuration in joint space,
    // gripper open; then hold the start pose with the grasp configuration as nullspace posture.
    driver.gripper_width = (truth.grasp_width + 0.04).min(0.08);
    driver.move_joints(&plan.q_start, 1.0)?;
    driver.impedance.posture = plan.q_grasp;
    driver.hold(&start, 0.4)?;

    // The demonstration: near-straight approach with the camera on, ~50 frames, no rotation.
    driver.recording = true;
    driver.marker(MARKER_APPROACH_START)?;
    let sideways = approach_axis.cross(&Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
    let wobble = if sideways.norm() > 1e-6 { sideways.normalize() * rng.random_range(0.002..0.006) } else { Vector3::zeros() };
    driver.move_to(&grasp, rng.random_range(0.16..0.22), approach_frames, wobble, &calm)?;
    driver.hold(&grasp, 0.2)?;
    driver.close_gripper(&grasp)?;
    if !driver.truth.grasped() {
        anyhow::bail!(DemoError::Failed(format!("did not grasp the {} (finger contacts {:#b})", mechanism_name(truth.kind), driver.truth.finger_contacts)));
    }
    driver.marker(MARKER_GRASP_CLOSED)?;
    driver.track_slip();
    driver.posture_follows = true;
    Ok((driver, grasp))
}

/// Records one demonstration of the scene's mechanism.
pub fn record(options: &DemoOptions) -> anyhow::Result<DemoSummary> {
    let robot = RobotFrames::load(&options.session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(options.demonstrator_seed ^ 0xDE30);
    let mut meta = BTreeMap::new();
    meta.insert("scene".into(), options.session.scene.clone());
    meta.insert("seed".into(), options.session.seed.to_string());
    meta.insert("kind".into(), "demonstration".into());
    meta.insert("demonstrator_seed".into(), options.demonstrator_seed.to_string());
    let mut recorder = Recorder::create(&options.out, &meta)?;
    recorder.add_topic(TOPIC_MARKER, "ec.Marker", SCHEMA_MARKER)?;
    let truth_out = truth_path(&options.out);
    meta.insert("kind".into(), "truth".into());
    meta.insert("demonstration".into(), options.out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
    let mut truth_recorder = Recorder::create(&truth_out, &meta)?;
    truth_recorder.add_topic(TOPIC_MARKER, "ec.Marker", SCHEMA_MARKER)?;
    truth_recorder.add_topic(TOPIC_PRIVILEGED, "ec.PrivilegedState", SCHEMA_PRIVILEGED)?;
    let (mut driver, grasp_pose) =
        grasp(&robot, &options.session, Some((recorder, truth_recorder)), &mut rng, options.approach_distance, options.approach_frames)?;
    let gripper_width = driver.sim.raw_state().gripper_width;
    let t_start = driver.sim.state().time;
    driver.max_force = 0.0; // the summary reports the forces of the opening
    driver.forces.clear();
    let force = InconsistentForce::new(&mut rng);
    let opened = match driver.truth.kind {
        mechanism_kind::LOCK => open_lock(&mut driver, &grasp_pose, &mut rng, &force)?,
        _ => open_drawer(&mut driver, &grasp_pose, &mut rng, &force)?,
    };
    let truth = driver.truth;
    if opened {
        driver.marker(MARKER_OPENING_DONE)?;
    }
    let duration = driver.sim.state().time - t_start;
    let max_force = driver.max_force;
    let mut forces = std::mem::take(&mut driver.forces);
    forces.sort_by(|a, b| a.total_cmp(b));
    let p95_force = forces.get(forces.len() * 95 / 100).copied().unwrap_or(0.0);
    let (camera_frames, max_slip) = (driver.camera_frames, driver.max_slip);
    let Driver { sim, recorder, truth_recorder, .. } = driver;
    sim.shutdown()?;
    let out = recorder.expect("recording").finish().context("finishing the demonstration recording")?;
    let truth_out = truth_recorder.expect("recording").finish().context("finishing the truth recording")?;
    if !opened {
        anyhow::bail!(DemoError::Failed(format!(
            "did not open the {}: progress {:.0} % (recording kept at {})",
            mechanism_name(truth.kind),
            100.0 * truth.progress(),
            out.display()
        )));
    }
    Ok(DemoSummary {
        scene: options.session.scene.clone(),
        seed: options.session.seed,
        demonstrator_seed: options.demonstrator_seed,
        out,
        truth: truth_out,
        opened,
        grasped: truth.grasped(),
        progress: truth.progress(),
        camera_frames,
        gripper_width_m: gripper_width,
        part_width_m: truth.grasp_width,
        max_grasp_slip_m: max_slip,
        duration_s: duration,
        max_applied_force_n: max_force,
        p95_applied_force_n: p95_force,
    })
}

/// Closed-loop steps per second while holding the scene's grasped knob or handle (fingers in
/// contact), measured over `steps` ticks after the grasp. For `ec bench scene`.
pub fn grasped_steps_per_s(session: &SessionConfig, steps: u64) -> anyhow::Result<f64> {
    let robot = RobotFrames::load(&session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0xBE7C);
    let (mut driver, grasp_pose) = grasp(&robot, session, None, &mut rng, 0.12, 0)?;
    let t = std::time::Instant::now();
    for _ in 0..steps {
        let state = *driver.sim.state();
        let out = driver.impedance.compute(&robot.model, &state, &grasp_pose, &Vector6::zeros(), &Vector6::zeros());
        let (tau, _) = driver.guard.apply(&out.tau, &state.q, &state.dq);
        driver.sim.step(&ArmCommand { tau, gripper_width: 0.0, gripper_force: 40.0 })?;
    }
    let rate = steps as f64 / t.elapsed().as_secs_f64();
    let Driver { sim, .. } = driver;
    sim.shutdown()?;
    Ok(rate)
}

/// Physics probes through the real loop (the issue's physics tests): grasp, then a wrong way to
/// open. Each returns the mechanism's state afterwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    /// Lock: push the knob along the slide with [`PROBE_SLIDE_FORCE`] before lifting it.
    SlideBeforeLift,
    /// Lock: lift well past the junction without any sideways force, then push along the slide
    /// with [`PROBE_SLIDE_FORCE`].
    LiftWithoutSideForce,
    /// Drawer: pull without turning the handle.
    PullBeforeTurn,
    /// Any mechanism: from the grasp, push sideways with [`SIDE_PUSH_FORCE`] — along the grasp
    /// frame's ±x (across the fingers' faces, the direction a grasp slips in) and ±y (the closing
    /// direction) in turn, 0.6 s each, ramped in 0.2 s.
    SidePush,
}

/// The sideways push of [`Probe::SidePush`] (N).
pub const SIDE_PUSH_FORCE: f64 = 5.0;
/// How hard the lock probes push the knob along the slide (N): 20× what carries a free knob along
/// the channel (return spring ≤ 0.8 N over the travel, 0.2 N friction), and well inside what the
/// 40 N grasp holds along its closing direction (up to 80 N before the leading finger lets go).
pub const PROBE_SLIDE_FORCE: f64 = 20.0;

/// What a probe saw: the state after its first motion and at the end, and how the grasp held.
#[derive(Debug, Clone, Copy)]
pub struct ProbeResult {
    pub after_first_motion: PrivilegedState,
    pub end: PrivilegedState,
    /// The gripper-width reading once the grasp closed (m); compare with `end.grasp_width`.
    pub gripper_width: f64,
    /// Largest displacement (m) and turn (rad) of the grasped part relative to the fingers
    /// after the grasp closed: the true grasp frame in the TCP frame, against its first value.
    pub max_slip: f64,
    pub max_slip_angle: f64,
    /// [`Probe::SidePush`]: the smallest, over the push directions, of the mean rise of the force
    /// the hand applied along the push while at full strength (N); zero for the other probes.
    pub push_force: f64,
}

pub fn probe(session: &SessionConfig, probe: Probe) -> anyhow::Result<ProbeResult> {
    let robot = RobotFrames::load(&session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x9B0B);
    let (mut driver, grasp_pose) = grasp(&robot, session, None, &mut rng, 0.15, 0)?;
    let gripper_width = driver.sim.raw_state().gripper_width;
    let calm = InconsistentForce::none();
    let base = pose_from(&driver.truth.base_pose);
    let lift = driver.truth.travels[0];
    let slide_axis = base.rotation * Vector3::x();
    let shifted = |pose: &Isometry3<f64>, d: Vector3<f64>| Isometry3::from_parts(Translation3::from(pose.translation.vector + d), pose.rotation);
    let result = match probe {
        Probe::SlideBeforeLift => {
            let (_, pushed) = push(&mut driver, &grasp_pose, &slide_axis, PROBE_SLIDE_FORCE)?;
            (pushed, pushed, 0.0)
        }
        Probe::LiftWithoutSideForce => {
            let up = shifted(&grasp_pose, Vector3::z() * (lift + 0.02));
            driver.move_to(&up, 0.03, 0, Vector3::zeros(), &calm)?;
            driver.hold(&up, 0.3)?;
            let first = driver.truth;
            let (_, pushed) = push(&mut driver, &up, &slide_axis, PROBE_SLIDE_FORCE)?;
            (first, pushed, 0.0)
        }
        Probe::PullBeforeTurn => {
            let approach = grasp_pose.rotation * Vector3::z();
            // 3 cm against the stiff impedance is a ~45 N pull: hard, but within the grasp's friction.
            let out = shifted(&grasp_pose, -approach * 0.03);
            driver.move_to(&out, 0.04, 0, Vector3::zeros(), &calm)?;
            driver.hold(&out, 0.3)?;
            let first = driver.truth;
            (first, first, 0.0)
        }
        Probe::SidePush => {
            let mut weakest = f64::INFINITY;
            let mut first = None;
            for axis in [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y()] {
                let direction = grasp_pose.rotation * axis;
                weakest = weakest.min(push(&mut driver, &grasp_pose, &direction, SIDE_PUSH_FORCE)?.0);
                first.get_or_insert(driver.truth);
            }
            (first.expect("four pushes"), driver.truth, weakest)
        }
    };
    let (after_first_motion, end, push_force) = result;
    let (max_slip, max_slip_angle) = (driver.max_slip, driver.max_slip_angle);
    let Driver { sim, .. } = driver;
    sim.shutdown()?;
    Ok(ProbeResult { after_first_motion, end, gripper_width, max_slip, max_slip_angle, push_force })
}

/// Pushes along `direction` with `force` (N, feed-forward, ramped up and down in 0.2 s, 0.6 s at
/// full strength), holding the set point `at` across it. Returns how much the force the hand
/// applies along `direction` (from the wrist sensor) rose at full strength over what it was just
/// before (holding a grasp may already load the part a little: the set point is not exactly where
/// the mechanism holds the part), and the truth at the end of full strength.
fn push(driver: &mut Driver, at: &Isometry3<f64>, direction: &Vector3<f64>, force: f64) -> anyhow::Result<(f64, PrivilegedState)> {
    let dt = driver.sim.dt();
    let (ramp, full) = ((0.2 / dt).round() as u64, (0.6 / dt).round() as u64);
    let applied = |driver: &Driver| -driver.robot.external_wrench(driver.sim.state()).fixed_rows::<3>(0).dot(direction);
    // Compliant along the push (the set point follows the hand along it), stiff across it: the
    // part gets the whole push wherever the mechanism's play lets it go. First without pushing,
    // so that the set point's preload along the push is gone from the reference.
    let follow = |driver: &Driver| {
        let mut setpoint = *at;
        setpoint.translation.vector += direction * (driver.pose().translation.vector - at.translation.vector).dot(direction);
        setpoint
    };
    let (mut before, mut n_before) = (0.0, 0u64);
    for k in 0..(2 * ramp) {
        driver.tick(&follow(driver), &Vector3::zeros(), false)?;
        if k >= ramp {
            before += applied(driver);
            n_before += 1;
        }
    }
    let (mut sum, mut n, mut pushed) = (0.0, 0u64, driver.truth);
    for k in 0..(2 * ramp + full) {
        let level = if k < ramp { k as f64 / ramp as f64 } else if k < ramp + full { 1.0 } else { (2 * ramp + full - k) as f64 / ramp as f64 };
        driver.tick(&follow(driver), &(direction * force * level), false)?;
        if k >= ramp + full / 3 && k < ramp + full {
            // Past the transient.
            sum += applied(driver);
            n += 1;
            pushed = driver.truth;
        }
    }
    driver.hold(at, 0.3)?;
    Ok((sum / n as f64 - before / n_before as f64, pushed))
}

fn mechanism_name(kind: u32) -> &'static str {
    match kind {
        mechanism_kind::LOCK => "lock",
        mechanism_kind::DRAWER => "drawer",
        _ => "mechanism",
    }
}

/// Lift to the junction (servoing on the true lift), slide along the channel, let the knob drop
/// into the notch if there is one.
fn open_lock(driver: &mut Driver, grasp: &Isometry3<f64>, rng: &mut ChaCha8Rng, force: &InconsistentForce) -> anyhow::Result<bool> {
    let base = pose_from(&driver.truth.base_pose);
    let slide_axis = base.rotation * Vector3::x();
    let lift_target = driver.truth.travels[0];
    let travel = driver.truth.travels[1];
    let dt = driver.sim.dt();
    let mut setpoint = *grasp;
    let t0 = driver.sim.state().time;
    let lift_speed = rng.random_range(0.015..0.03);
    // Lift: raise the set point until the pin is at the junction, then hold it there.
    let mut settled = 0;
    for _ in 0..(6.0 / dt) as u64 {
        let error = lift_target - driver.truth.joint_positions[0];
        let step = (error * 4.0).clamp(-lift_speed, lift_speed) * dt;
        setpoint.translation.vector.z += step;
        driver.tick(&setpoint, &force.at(driver.sim.state().time - t0), false)?;
        settled = if error.abs() < 0.0002 { settled + 1 } else { 0 };
        if settled > 100 {
            break;
        }
    }
    // Slide, keeping the pin on the channel axis with the same servo.
    let slide_speed = rng.random_range(0.02..0.04);
    let mut at_end = 0;
    for _ in 0..(8.0 / dt) as u64 {
        let lift_error = lift_target - driver.truth.joint_positions[0];
        setpoint.translation.vector.z += (lift_error * 4.0).clamp(-0.01, 0.01) * dt;
        let remaining = travel - driver.truth.joint_positions[1];
        setpoint.translation.vector += slide_axis * (remaining * 3.0).clamp(-slide_speed, slide_speed) * dt;
        driver.tick(&setpoint, &force.at(driver.sim.state().time - t0), false)?;
        // At the end and settled there (the hand too), before letting the knob drop.
        at_end = if remaining < 0.0002 { at_end + 1 } else { 0 };
        if at_end > 250 {
            break;
        }
    }
    // Let the knob drop into the notch (if any): keep the slide servo on the channel end and lower
    // until the hand feels the notch floor (or the channel floor) push back.
    for _ in 0..(1.5 / dt) as u64 {
        setpoint.translation.vector.z -= 0.01 * dt;
        let remaining = travel - driver.truth.joint_positions[1];
        setpoint.translation.vector += slide_axis * (remaining * 3.0).clamp(-0.01, 0.01) * dt;
        driver.tick(&setpoint, &force.at(driver.sim.state().time - t0), false)?;
        let pushed_up = driver.robot.external_wrench(driver.sim.state())[2];
        if pushed_up > 1.5 {
            break;
        }
    }
    driver.hold(&setpoint, 0.3)?;
    Ok(driver.truth.opened())
}

/// Turn the handle past its release angle (about the approach axis), then pull along it.
fn open_drawer(driver: &mut Driver, grasp: &Isometry3<f64>, rng: &mut ChaCha8Rng, force: &InconsistentForce) -> anyhow::Result<bool> {
    let approach = grasp.rotation * Vector3::z();
    // The handle joint turns about the cabinet's −x axis, which is the approach direction reversed.
    let handle_axis = Unit::new_normalize(-approach);
    let release = driver.truth.travels[0];
    let travel = driver.truth.travels[1];
    let dt = driver.sim.dt();
    let mut setpoint = *grasp;
    let t0 = driver.sim.state().time;
    let turn_speed: f64 = rng.random_range(0.4..0.7);
    // Steer the arm's redundancy toward the planned turned configuration while turning.
    if let Some(q) = driver.turned_posture {
        driver.posture_follows = false;
        driver.impedance.posture = q;
    }
    for _ in 0..(6.0 / dt) as u64 {
        let remaining = release + 0.12 - driver.truth.joint_positions[0];
        if remaining < 0.0 {
            break;
        }
        let step = UnitQuaternion::from_axis_angle(&handle_axis, turn_speed.min(remaining * 4.0 + 0.05) * dt);
        setpoint.rotation = step * setpoint.rotation;
        // Knowing the catch, the demonstrator does not pull while turning.
        let noise = force.at(driver.sim.state().time - t0);
        let noise = noise - approach * noise.dot(&approach).min(0.0);
        driver.tick(&setpoint, &noise, false)?;
    }
    driver.posture_follows = true;
    let pull_speed: f64 = rng.random_range(0.04..0.07);
    for _ in 0..(10.0 / dt) as u64 {
        let remaining = 0.95 * travel - driver.truth.joint_positions[1];
        if remaining < 0.0 {
            break;
        }
        setpoint.translation.vector -= approach * pull_speed.min(remaining * 3.0 + 0.005) * dt;
        driver.tick(&setpoint, &force.at(driver.sim.state().time - t0), false)?;
    }
    driver.hold(&setpoint, 0.3)?;
    Ok(driver.truth.opened())
}

/// A grasp established by the privileged planner for a trial (the same for every method: only
/// the policy's opening is evaluated).
pub struct PlannedGrasp {
    pub sim: SimSession,
    /// Truth when the grasp closed.
    pub truth: PrivilegedState,
    pub grasp_pose: Isometry3<f64>,
}

/// Starts `session` and grasps its mechanism with the privileged planner (no recording).
pub fn establish_grasp(session: &SessionConfig, robot: &RobotFrames, seed: u64) -> anyhow::Result<PlannedGrasp> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7A1A);
    let (driver, grasp_pose) = grasp(robot, session, None, &mut rng, 0.15, 0)?;
    let Driver { sim, truth, .. } = driver;
    Ok(PlannedGrasp { sim, truth, grasp_pose })
}
