//! The scripted demonstrator that plays the human (DESIGN §7), wired to the sidecar and to files.
//! Its planning and strategies are `ec_augment::demonstrator` (it knows the mechanism: it reads the
//! simulator's privileged truth, so it approaches in a near-straight line, grasps, and opens along
//! the mechanism's path with low, inconsistent contact forces); here: the sidecar as its rig
//! ([`SimRig::with_truth`]: truth every step, the camera on request), the recordings and markers, the
//! summaries. Everything is seeded.
//!
//! A demonstration file holds only what a real robot records (joint states, commands, wrench,
//! gripper, camera, markers, the scene's name and seed). The simulator's truth seen while
//! demonstrating (`/privileged/mechanism`) goes to a separate file beside it, [`truth_path`]:
//! `demo.mcap` → `demo.truth.mcap`, for the trial judge and for checking the demonstrator.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::demonstrator::{self, DemonstratorError, GraspSettings, Hand, Marker, MechanismTruth, Observer, Oracle};
use ec_control::{ArmEndEffector, EeCommand, Hold, ImpedanceGains, Interrupt, Plant, RunError, RunLimits};
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;

pub use ec_augment::demonstrator::{Probe, PROBE_SLIDE_FORCE, SIDE_PUSH_FORCE};

use ec_rig::demo_file::TOPIC_MARKER;
use ec_rig::frames::RobotFrames;
use ec_rig::messages::{pose_from_wire, PrivilegedState};
use ec_rig::recorder::Recorder;
use ec_rig::rig::SimRig;
use ec_rig::sidecar::{SessionConfig, SimError, SimSession};

pub const TOPIC_PRIVILEGED: &str = "/privileged/mechanism";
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

/// Records the demonstration and its truth (from [`Marker::ApproachStart`] on), measures the
/// applied force (from [`Marker::GraspClosed`] on) and the grasped part's slip in the fingers.
struct Watch<'r> {
    robot: &'r RobotFrames,
    /// None for probes and planned grasps, which record nothing.
    recorder: Option<Recorder>,
    /// The simulator's truth, in its own file (never in the demonstration).
    truth_recorder: Option<Recorder>,
    recording: bool,
    /// Camera frames written to the recording.
    camera_frames: u32,
    /// The true grasp frame in the TCP frame when the grasp closed; from then on every tick
    /// measures how far the part moved relative to the fingers.
    grasp_in_hand: Option<Isometry3<f64>>,
    max_slip: f64,
    max_slip_angle: f64,
    max_force: f64,
    /// |applied force| of every recorded tick of the opening (for the summary's percentile).
    forces: Vec<f64>,
    /// A recording failed (the loop was interrupted with its message).
    error: Option<ec_rig::recorder::RecordError>,
}

impl<'r> Watch<'r> {
    fn new(robot: &'r RobotFrames, recorders: Option<(Recorder, Recorder)>) -> Self {
        let (recorder, truth_recorder) = recorders.map_or((None, None), |(r, t)| (Some(r), Some(t)));
        Self {
            robot,
            recorder,
            truth_recorder,
            recording: false,
            camera_frames: 0,
            grasp_in_hand: None,
            max_slip: 0.0,
            max_slip_angle: 0.0,
            max_force: 0.0,
            forces: Vec::new(),
            error: None,
        }
    }

    fn fail(&mut self, e: ec_rig::recorder::RecordError) -> Interrupt {
        let message = format!("recording failed: {e}");
        self.error = Some(e);
        Interrupt(message)
    }

    /// The error to report for a demonstrator that stopped.
    fn error_of(&mut self, e: DemonstratorError<SimError>, scene: &str) -> anyhow::Error {
        match e {
            DemonstratorError::NoMechanism => DemoError::NoMechanism(scene.to_string()).into(),
            DemonstratorError::NotGrasped { kind, contacts } => {
                DemoError::Failed(format!("did not grasp the {} (finger contacts {contacts:#b})", kind.name())).into()
            }
            DemonstratorError::Run(RunError::Plant(e)) => e.into(),
            DemonstratorError::Run(RunError::Interrupted(i)) => self.error.take().map_or_else(|| anyhow::anyhow!(i.0), anyhow::Error::from),
            DemonstratorError::Run(e) => e.into(),
        }
    }
}

impl<'m> Observer<Hand<'m, SimRig<'static>>> for Watch<'_> {
    fn step(&mut self, hand: &Hand<'m, SimRig<'static>>, _command: &EeCommand) -> Result<(), Interrupt> {
        let rig = hand.inner();
        let pose = hand.state().pose;
        if let Some(reference) = self.grasp_in_hand {
            let in_hand = pose.inverse() * pose_from_wire(&truth(rig).grasp_pose);
            self.max_slip = self.max_slip.max((in_hand.translation.vector - reference.translation.vector).norm());
            self.max_slip_angle = self.max_slip_angle.max(in_hand.rotation.angle_to(&reference.rotation));
        }
        if !self.recording {
            return Ok(());
        }
        let Some(recorder) = self.recorder.as_mut() else { return Ok(()) };
        let raw = rig.raw_state();
        let truth = truth(rig);
        let result = (|| {
            recorder.tick(self.robot, rig.command_time(), &hand.last_command, &hand.last_safety, raw, rig.step_frame())?;
            if let Some(truth_recorder) = self.truth_recorder.as_mut().filter(|_| raw.step.is_multiple_of(20)) {
                truth_recorder.json(TOPIC_PRIVILEGED, truth.time, &serde_json::to_value(truth).unwrap_or_default())?;
            }
            Ok(())
        })();
        result.map_err(|e| self.fail(e))?;
        if rig.step_frame().is_some() {
            self.camera_frames += 1;
        }
        let applied = hand.state().applied.fixed_rows::<3>(0).norm();
        self.max_force = self.max_force.max(applied);
        self.forces.push(applied);
        Ok(())
    }

    fn marker(&mut self, hand: &Hand<'m, SimRig<'static>>, marker: Marker) -> Result<(), Interrupt> {
        let t = hand.inner().state().time;
        let stamp = ec_rig::recorder::stamp(t);
        let value = json!({"timestamp": stamp, "name": marker.name(), "time": t});
        let written = [self.recorder.as_mut(), self.truth_recorder.as_mut()].into_iter().flatten().try_for_each(|r| r.json(TOPIC_MARKER, t, &value));
        written.map_err(|e| self.fail(e))?;
        match marker {
            Marker::ApproachStart => self.recording = true,
            Marker::GraspClosed => {
                // From now on, measure the grasped part's motion relative to the fingers, and the
                // forces of the opening.
                self.grasp_in_hand = Some(hand.state().pose.inverse() * pose_from_wire(&truth(hand.inner()).grasp_pose));
                self.max_slip = 0.0;
                self.max_slip_angle = 0.0;
                self.max_force = 0.0;
                self.forces.clear();
            }
            Marker::OpeningDone => {}
        }
        Ok(())
    }
}

/// The truth of a rig made [`SimRig::with_truth`].
fn truth<'a>(rig: &'a SimRig) -> &'a PrivilegedState {
    rig.privileged().expect("the demonstrator's rig fetches the truth every step")
}

/// The demonstrator's hand over a started session.
fn hand<'m>(sim: SimSession, robot: &'m RobotFrames) -> Hand<'m, SimRig<'static>> {
    ArmEndEffector::new(SimRig::new(sim).with_truth(), &robot.model, robot.end_effector(), ImpedanceGains::default())
}

/// Starts a session, approaches and grasps the mechanism; `watch` records (if it does) from the
/// approach on.
fn grasp<'m>(
    robot: &'m RobotFrames,
    session: &SessionConfig,
    watch: &mut Watch,
    rng: &mut ChaCha8Rng,
    settings: GraspSettings,
) -> anyhow::Result<(Hand<'m, SimRig<'static>>, demonstrator::Grasped)> {
    let mut hand = hand(SimSession::start(session)?, robot);
    let grasped = demonstrator::grasp(&mut hand, rng, settings, watch).map_err(|e| watch.error_of(e, &session.scene))?;
    let plan = &grasped.plan;
    tracing::debug!(scene = %session.scene, seed = session.seed, score = plan.score, nominal = plan.nominal_score, variant = ?plan.variant, flipped = plan.flipped, "grasp plan");
    Ok((hand, grasped))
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
    let mut watch = Watch::new(&robot, Some((recorder, truth_recorder)));
    let settings = GraspSettings { approach_distance: options.approach_distance, approach_frames: options.approach_frames, bar_turns: true };
    let (mut hand, grasped) = grasp(&robot, &options.session, &mut watch, &mut rng, settings)?;
    let gripper_width = hand.state().gripper_width;
    let t_start = hand.state().time;
    let opened = demonstrator::open(&mut hand, &grasped, &mut rng, &mut watch).map_err(|e| watch.error_of(e, &options.session.scene))?;
    let truth = hand.inner().truth();
    let duration = hand.state().time - t_start;
    let max_force = watch.max_force;
    let mut forces = std::mem::take(&mut watch.forces);
    forces.sort_by(|a, b| a.total_cmp(b));
    let p95_force = forces.get(forces.len() * 95 / 100).copied().unwrap_or(0.0);
    let (camera_frames, max_slip) = (watch.camera_frames, watch.max_slip);
    hand.into_inner().into_sim().shutdown()?;
    let out = watch.recorder.take().expect("recording").finish().context("finishing the demonstration recording")?;
    let truth_out = watch.truth_recorder.take().expect("recording").finish().context("finishing the truth recording")?;
    if !opened {
        anyhow::bail!(DemoError::Failed(format!(
            "did not open the {}: progress {:.0} % (recording kept at {})",
            truth.kind.name(),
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
    let mut watch = Watch::new(&robot, None);
    let (hand, grasped) = grasp(&robot, session, &mut watch, &mut rng, GraspSettings { approach_distance: 0.12, approach_frames: 0, bar_turns: true })?;
    // Plain steps from here (no truth): a fresh Cartesian adapter over the session, posture
    // following the arm as the grasp left it.
    let sim = hand.into_inner().into_sim();
    let mut hand = ArmEndEffector::new(sim, &robot.model, robot.end_effector(), ImpedanceGains::default());
    let mut holding = Hold::new(grasped.grasp, f64::INFINITY, 0.0, demonstrator::GRASP_FORCE);
    let t = std::time::Instant::now();
    ec_control::run(&mut hand, &mut holding, RunLimits { max_ticks: steps }, |_, _| Ok(()))?;
    let rate = steps as f64 / t.elapsed().as_secs_f64();
    hand.into_inner().shutdown()?;
    Ok(rate)
}

/// What a probe saw: the state after its first motion and at the end, and how the grasp held.
#[derive(Debug, Clone, Copy)]
pub struct ProbeResult {
    pub after_first_motion: MechanismTruth,
    pub end: MechanismTruth,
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

/// Physics probes through the real loop (the issue's physics tests): grasp, then a wrong way to
/// open ([`Probe`]). Returns the mechanism's state afterwards.
pub fn probe(session: &SessionConfig, probe: Probe) -> anyhow::Result<ProbeResult> {
    let robot = RobotFrames::load(&session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x9B0B);
    let mut watch = Watch::new(&robot, None);
    let (mut hand, grasped) = grasp(&robot, session, &mut watch, &mut rng, GraspSettings { approach_distance: 0.15, approach_frames: 0, bar_turns: true })?;
    let gripper_width = hand.state().gripper_width;
    let outcome = demonstrator::probe(&mut hand, &grasped, probe, &mut watch).map_err(|e| watch.error_of(e, &session.scene))?;
    hand.into_inner().into_sim().shutdown()?;
    Ok(ProbeResult {
        after_first_motion: outcome.after_first_motion,
        end: outcome.end,
        gripper_width,
        max_slip: watch.max_slip,
        max_slip_angle: watch.max_slip_angle,
        push_force: outcome.push_force,
    })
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
    let mut watch = Watch::new(robot, None);
    let settings = GraspSettings { approach_distance: 0.15, approach_frames: 0, bar_turns: true };
    let (hand, grasped) = grasp(robot, session, &mut watch, &mut rng, settings)?;
    let rig = hand.into_inner();
    let truth = *truth(&rig);
    Ok(PlannedGrasp { sim: rig.into_sim(), truth, grasp_pose: grasped.grasp })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ec_rig::demo_file::{MARKER_APPROACH_START, MARKER_GRASP_CLOSED, MARKER_OPENING_DONE};

    #[test]
    fn marker_names_are_the_demonstrators() {
        assert_eq!(Marker::ApproachStart.name(), MARKER_APPROACH_START);
        assert_eq!(Marker::GraspClosed.name(), MARKER_GRASP_CLOSED);
        assert_eq!(Marker::OpeningDone.name(), MARKER_OPENING_DONE);
    }
}
