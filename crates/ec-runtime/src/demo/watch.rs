//! The demonstrator's hand over the sidecar and what watches it: the demonstration and truth
//! recordings from the approach on, the applied force of the opening, the part's slip in the fingers.

use ec_augment::demonstrator::{self, DemonstratorError, GraspSettings, Hand, Marker, Observer};
use ec_control::{ArmEndEffector, EeCommand, ImpedanceGains, Interrupt, Plant, RunError};
use nalgebra::Isometry3;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use ec_rig::demo_file::TOPIC_MARKER;
use ec_rig::frames::RobotFrames;
use ec_rig::messages::{pose_from_wire, PrivilegedState};
use ec_rig::recorder::Recorder;
use ec_rig::rig::SimRig;
use ec_rig::sidecar::{SessionConfig, SimError, SimSession};

pub const TOPIC_PRIVILEGED: &str = "/privileged/mechanism";
pub(super) const SCHEMA_MARKER: &str = r#"{"title":"ec.Marker","description":"An event of a demonstration: approach_start, grasp_closed, opening_done.","type":"object","properties":{"timestamp":{"type":"object"},"name":{"type":"string"},"time":{"type":"number"}}}"#;

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("scene '{0}' has no mechanism to demonstrate (use lock1 … drawer2)")]
    NoMechanism(String),
    #[error("the demonstrator {0}")]
    Failed(String),
}

/// Records the demonstration and its truth (from [`Marker::ApproachStart`] on), measures the
/// applied force (from [`Marker::GraspClosed`] on) and the grasped part's slip in the fingers.
pub(super) struct Watch<'r> {
    robot: &'r RobotFrames,
    /// None for probes and planned grasps, which record nothing.
    pub(super) recorder: Option<Recorder>,
    /// The simulator's truth, in its own file (never in the demonstration).
    pub(super) truth_recorder: Option<Recorder>,
    recording: bool,
    /// Camera frames written to the recording.
    pub(super) camera_frames: u32,
    /// The true grasp frame in the TCP frame when the grasp closed; from then on every tick
    /// measures how far the part moved relative to the fingers.
    grasp_in_hand: Option<Isometry3<f64>>,
    pub(super) max_slip: f64,
    pub(super) max_slip_angle: f64,
    pub(super) max_force: f64,
    /// |applied force| of every recorded tick of the opening (for the summary's percentile).
    pub(super) forces: Vec<f64>,
    /// A recording failed (the loop was interrupted with its message).
    error: Option<ec_rig::recorder::RecordError>,
}

impl<'r> Watch<'r> {
    pub(super) fn new(robot: &'r RobotFrames, recorders: Option<(Recorder, Recorder)>) -> Self {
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
    pub(super) fn error_of(&mut self, e: DemonstratorError<SimError>, scene: &str) -> anyhow::Error {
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
pub(super) fn truth<'a>(rig: &'a SimRig) -> &'a PrivilegedState {
    rig.privileged().expect("the demonstrator's rig fetches the truth every step")
}

/// The demonstrator's hand over a started session: the truth with every step, or (`on_demand`,
/// for a workflow that records none) only when the demonstrator decides on it.
pub(super) fn hand<'m>(sim: SimSession, robot: &'m RobotFrames, on_demand: bool) -> Hand<'m, SimRig<'static>> {
    let rig = if on_demand { SimRig::new(sim).with_truth_on_demand() } else { SimRig::new(sim).with_truth() };
    ArmEndEffector::new(rig, &robot.model, robot.end_effector(), ImpedanceGains::default())
}

/// Approaches and grasps the mechanism of `sim` (started or loaded for `session`); `watch`
/// records (if it does) from the approach on.
pub(super) fn grasp<'m>(
    robot: &'m RobotFrames,
    sim: SimSession,
    session: &SessionConfig,
    watch: &mut Watch,
    rng: &mut ChaCha8Rng,
    settings: GraspSettings,
    truth_on_demand: bool,
) -> anyhow::Result<(Hand<'m, SimRig<'static>>, demonstrator::Grasped)> {
    let mut hand = hand(sim, robot, truth_on_demand);
    let grasped = demonstrator::grasp(&mut hand, rng, settings, watch).map_err(|e| watch.error_of(e, &session.scene))?;
    let plan = &grasped.plan;
    tracing::debug!(scene = %session.scene, seed = session.seed, score = plan.score, nominal = plan.nominal_score, variant = ?plan.variant, flipped = plan.flipped, "grasp plan");
    Ok((hand, grasped))
}
