//! One grasp trial (Table I "Grasp"): the sidecar loads the detector, the robot starts at the
//! observation pose, the mechanism is moved by a seeded (dx, dy, dyaw) while the robot looks and
//! approaches, and `ec_augment::vision::execute_grasp` (detector + PBVS + search) grasps and lifts.
//! The judge reads only the simulator's truth; the policy never sees it.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use ec_augment::demonstrator::{MechanismKind, MechanismTruth};
use ec_augment::judge::{judge_grasp, GraspEvidence, GraspFailure};
use ec_augment::vision::{execute_grasp_for, observation_q_at, GraspEstimate, GraspObserver, GraspOutcome, GraspParams, GraspPhase};
use ec_control::half_turn::finger_yaw_error;
use ec_control::{run, ArmEndEffector, EeCommand, ImpedanceGains, Interrupt, JointMove, Look, Plant, RunLimits};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use serde_json::json;

use ec_rig::frames::{RobotFrames, CAMERA_FRAME};
use ec_rig::images::{self, BoxAnnotation};
use ec_rig::messages::{pose_from_wire, PrivilegedState};
use ec_rig::pool::SidecarPool;
use ec_rig::rig::SimRig;
use ec_rig::sidecar::SessionConfig;

use super::observer::{trial_recorder, TrialWatch};
use super::open::sim_hold_torque;
use super::types::{scene_seed, GraspDetails, Job, PolicyEntry, TrialResult, TrialTiming, TrialsOptions, TOPIC_STEP};
use crate::model_card::ModelCard;

/// The hook: the mechanism moves by up to this much (m, m, rad) during the first seconds; a
/// drawer's cabinet turns less (the paper's disturbance: a few cm and ±0.2 rad).
pub const MOVE_RANGE: [f64; 3] = [0.04, 0.04, 0.35];
pub const DRAWER_MOVE_RANGE: [f64; 3] = [0.04, 0.04, 0.2];
pub const MOVE_DURATION_S: f64 = 3.0;
/// The lift after closing (m): short, so a lock's knob stays in its vertical slot.
pub const LIFT_M: f64 = 0.02;

const SCHEMA_GRASP_PHASE: &str = r#"{"title":"ec.GraspPhase","description":"The visual grasp's phase from this time on (observe, search, approach, descend, close, lift).","type":"object","properties":{"timestamp":{"type":"object"},"phase":{"type":"string"}}}"#;
const SCHEMA_GRASP_ESTIMATE: &str = r#"{"title":"ec.GraspEstimate","description":"A grasp pose estimated from one look: the detection's score, the TCP position (m) and orientation (qw, qx, qy, qz) to grasp at, robot base frame.","type":"object","properties":{"timestamp":{"type":"object"},"score":{"type":"number"},"position":{"type":"array","items":{"type":"number"}},"orientation":{"type":"array","items":{"type":"number"}}}}"#;
const TOPIC_ESTIMATE: &str = "/grasp/estimate";

pub(crate) struct Watch<'a> {
    pub trial: TrialWatch<'a>,
    phase: Option<GraspPhase>,
    /// Truth and TCP when the gripper started closing.
    at_close: Option<(PrivilegedState, Isometry3<f64>)>,
}

pub(crate) type Hand<'m, 'r> = ArmEndEffector<'m, SimRig<'r>>;

impl<'m, 'r> GraspObserver<Hand<'m, 'r>> for Watch<'_> {
    fn step(&mut self, plant: &Hand<'m, 'r>, _command: &EeCommand, _phase: GraspPhase) -> Result<(), Interrupt> {
        let sim = plant.inner().sim();
        let raw = *sim.raw_state();
        self.trial.check(&raw, plant.state().applied.fixed_rows::<3>(0).norm())?;
        self.trial.record_view(plant.inner())?;
        self.trial.record_tick(&raw, &plant.last_command, &plant.last_safety, sim.truth().copied())
    }

    fn phase(&mut self, plant: &Hand<'m, 'r>, phase: GraspPhase) -> Result<(), Interrupt> {
        self.phase = Some(phase);
        let time = plant.state().time;
        if phase == GraspPhase::Close && self.at_close.is_none() {
            if let Some(t) = plant.inner().sim().truth() {
                self.at_close = Some((*t, plant.state().pose));
            }
        }
        let name = serde_json::to_value(phase).unwrap_or_default();
        self.trial.record(|rec| rec.json(TOPIC_STEP, time, &json!({"timestamp": ec_rig::recorder::stamp(time), "phase": name})))
    }

    fn look(&mut self, plant: &Hand<'m, 'r>, look: &Look, estimate: Option<&GraspEstimate>) -> Result<(), Interrupt> {
        let Some(frame) = plant.inner().last_frame() else { return Ok(()) };
        let mut boxes: Vec<BoxAnnotation> = look
            .detections
            .iter()
            .map(|d| BoxAnnotation {
                corners: images::box_corners(&d.bbox),
                caption: format!("{:.2} yaw {:.0}°", d.score, d.yaw().to_degrees()),
                color: if d.score >= 0.5 { [1.0, 0.2, 0.2, 1.0] } else { [1.0, 0.8, 0.2, 0.8] },
            })
            .collect();
        boxes.truncate(3);
        let time = look.time;
        let estimate_json = estimate.map(|e| {
            let (t, q) = (e.pose.translation.vector, e.pose.rotation.quaternion());
            json!({"timestamp": ec_rig::recorder::stamp(time), "score": e.score, "position": [t.x, t.y, t.z], "orientation": [q.w, q.i, q.j, q.k]})
        });
        self.trial.record(|rec| {
            images::record_png_frame(rec, time, CAMERA_FRAME, frame)?;
            rec.json(images::TOPIC_ANNOTATIONS, time, &images::annotations(time, &boxes))?;
            if let Some(e) = &estimate_json {
                rec.json(TOPIC_ESTIMATE, time, e)?;
            }
            Ok(())
        })
    }
}

/// A grasp-parameter file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum GraspParamsError {
    #[error("--grasp-params: cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("--grasp-params: {path}: {message} (fields: those of `GraspParams`, e.g. {{\"min_range\": 0.12, \"yaw\": {{\"source\": \"head\"}}}})")]
    Invalid { path: PathBuf, message: String },
}

/// JSON objects merged: `patch`'s fields replace `base`'s, recursively.
fn merge(base: &mut serde_json::Value, patch: &serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge(slot, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, p) => *b = p.clone(),
    }
}

/// The grasp trial's parameters: the defaults with a short lift, the fields of `file` (if any)
/// over them, then what the model card knows of the demonstration (the grasp's depth below the
/// visible surface, the gripper width, the learned yaw prior).
pub fn grasp_params(file: Option<&Path>, card: &ModelCard) -> Result<GraspParams, GraspParamsError> {
    let mut params = GraspParams { lift_height: LIFT_M, ..GraspParams::default() };
    let mut advance_given = false;
    if let Some(path) = file {
        let text = std::fs::read_to_string(path).map_err(|e| GraspParamsError::Read { path: path.into(), message: e.to_string() })?;
        let invalid = |message: String| GraspParamsError::Invalid { path: path.into(), message };
        let patch: serde_json::Value = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        let mut value = serde_json::to_value(params).map_err(|e| invalid(e.to_string()))?;
        merge(&mut value, &patch);
        params = serde_json::from_value(value).map_err(|e| invalid(e.to_string()))?;
        advance_given = patch.pointer("/search/advance").is_some();
    }
    params.below_surface = card.grasp_below_surface;
    params.yaw.prior = card.yaw_prior;
    params.knob_prior = card.knob_prior;
    if let Some(pose) = card.grasp_pose {
        let [_, _, _, qw, qx, qy, qz] = pose;
        let approach = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz)) * Vector3::z();
        params.approach = [approach.x, approach.y, approach.z];
        params.demonstrated_grasp = Some(pose);
        params.observation_roll = card.roll_centre;
        // A level approach observes as close as the arm allows already: its search scans there.
        if !params.frame().is_top_down() && !advance_given {
            params.search.advance = 0.0;
        }
    }
    if card.grasp_width > 0.0 {
        params.yaw.grasp_width = card.grasp_width;
    }
    params.validate().map_err(|e| GraspParamsError::Invalid { path: file.map(Path::to_path_buf).unwrap_or_default(), message: e.to_string() })?;
    Ok(params)
}

/// A visual grasp that has run (or stopped): what the grasp trial judges and the full task goes
/// on from.
pub(crate) struct VisualGrasp<'a> {
    pub hand: Hand<'a, 'a>,
    pub watch: Watch<'a>,
    pub session: SessionConfig,
    /// The truth at the observation pose, before the mechanism moved.
    pub start_truth: PrivilegedState,
    pub moved: [f64; 3],
    /// Simulated time when the grasp started.
    pub t0: f64,
    pub outcome: GraspOutcome,
}

/// The grasp part of a grasp or full-task trial: the sidecar with the detector, the observation
/// pose, the seeded hook moving the mechanism, the recording (`topics` added to the grasp's), and
/// `execute_grasp`. `time_limit_s` bounds the whole trial's simulated time.
#[allow(clippy::too_many_arguments)]
pub(crate) fn visual_grasp<'a>(
    options: &TrialsOptions,
    sidecars: &mut SidecarPool,
    robot: &'a RobotFrames,
    entry: &PolicyEntry,
    params: &GraspParams,
    job: &Job,
    topics: &[(&'static str, &str, &str)],
    time_limit_s: f64,
    opening: &[ec_augment::PlannedMotion],
) -> anyhow::Result<VisualGrasp<'a>> {
    let seed = scene_seed(options.seed, job.index);
    let session = SessionConfig {
        scene: job.scene.clone(),
        seed,
        urdf: options.urdf.clone(),
        model: Some(entry.path.clone()),
        bar_proposals: params.bar_proposals,
        inference_threads: Some(options.detector_threads()),
        ..SessionConfig::default()
    };
    let mut sim = sidecars.take(&session)?;
    let q_obs = observation_q_at(&robot.model, robot.tcp, &params.observation_pose())?;
    let dt = sim.dt();
    run(&mut sim, &mut JointMove::new(q_obs, 1.0, 0.08), RunLimits::seconds(20.0, dt), |_, _| Ok(())).context("moving to the observation pose")?;
    sim.watch_truth(10);
    let (start_truth, _) = sim.step_privileged(&ec_control::ArmCommand { tau: sim_hold_torque(&sim), gripper_width: 0.08, gripper_force: 20.0 }, false)?;
    // The hook: seeded, the same for every method (paired comparison).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x686f_6f6b);
    let range = if MechanismTruth::from(&start_truth).kind == MechanismKind::Drawer { DRAWER_MOVE_RANGE } else { MOVE_RANGE };
    let moved = range.map(|r| rng.random_range(-r..=r));
    sim.move_base(moved[0], moved[1], moved[2], MOVE_DURATION_S)?;

    let mut all_topics = vec![(TOPIC_STEP, "ec.GraspPhase", SCHEMA_GRASP_PHASE), (TOPIC_ESTIMATE, "ec.GraspEstimate", SCHEMA_GRASP_ESTIMATE)];
    all_topics.extend_from_slice(topics);
    let mut recorder = trial_recorder(options, entry, job, seed, "model", &all_topics)?;
    if let Some(r) = recorder.as_mut() {
        images::add_image_topics(r)?;
    }
    let t0 = sim.state().time;
    let mut seeing = SimRig::new(sim).with_eyes(robot);
    if recorder.is_some() {
        seeing.set_view_every(options.view_every);
    }
    let mut hand = ArmEndEffector::new(seeing, &robot.model, robot.end_effector(), ImpedanceGains::default());
    hand.set_posture(q_obs);
    let trial = TrialWatch::new(robot, recorder, options.record_every, time_limit_s, t0, dt);
    let mut watch = Watch { trial, phase: None, at_close: None };
    let outcome = execute_grasp_for(&mut hand, params, opening, &mut watch);
    let outcome = match outcome {
        Ok(o) => o,
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Interrupted(_))) if watch.trial.timed_out() => GraspOutcome {
            reached: false,
            phase_failed: watch.phase,
            reason: Some(GraspFailure::Timeout),
            looks: 0,
            estimates: 0,
            searched: false,
            yaw_believable: 0,
            yaw_jumps_rejected: 0,
            position_jumps_rejected: 0,
            yaw_unverified: 0,
            targets_dropped: 0,
            final_estimate: None,
            held: nalgebra::Isometry3::identity(),
            final_pose: hand.state().pose,
            gripper_width: hand.state().gripper_width,
            duration: hand.state().time - t0,
        },
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Interrupted(_))) => return Err(watch.trial.interruption()),
        Err(ec_augment::vision::GraspError::Run(ec_control::RunError::Plant(e))) => {
            return Err(anyhow::Error::new(e).context("the sidecar failed during the trial"))
        }
        Err(e) => return Err(anyhow::anyhow!("{e}")),
    };
    Ok(VisualGrasp { hand, watch, session, start_truth, moved, t0, outcome })
}

impl VisualGrasp<'_> {
    pub fn summary(&self) -> GraspSummary<'_> {
        GraspSummary { watch: &self.watch, outcome: &self.outcome, moved: self.moved, counts: self.hand.inner().counts }
    }
}

/// What the grasp's judge and result read of a visual grasp.
pub(crate) struct GraspSummary<'w> {
    watch: &'w Watch<'w>,
    outcome: &'w GraspOutcome,
    moved: [f64; 3],
    counts: ec_rig::rig::LookCounts,
}

impl GraspSummary<'_> {
    /// How the grasp went, for the result; `lifted`: the first joint's rise since the start (m).
    pub fn details(&self, params: &GraspParams, lifted: f64) -> GraspDetails {
        let counts = self.counts;
        let xyz = |v: Vector3<f64>| [v.x, v.y, v.z];
        let (position_error_m, position_error_xyz, estimate_error_xyz, yaw_error_deg) = match &self.watch.at_close {
            Some((t, tcp)) => {
                let true_grasp = pose_from_wire(&t.grasp_pose);
                let error = tcp.translation.vector - true_grasp.translation.vector;
                let estimate_error = self.outcome.final_estimate.map(|e| xyz(e.translation.vector - true_grasp.translation.vector));
                (Some(error.norm()), Some(xyz(error)), estimate_error, Some(finger_yaw_error(tcp, &true_grasp).to_degrees()))
            }
            None => (None, None, None, None),
        };
        let outcome = &self.outcome;
        GraspDetails {
            looks: outcome.looks,
            estimates: outcome.estimates,
            searched: outcome.searched,
            moved: self.moved,
            position_error_m,
            position_error_xyz,
            estimate_error_xyz,
            yaw_error_deg,
            lifted_m: lifted,
            detector_failures: counts.detector_failures,
            mean_inference_ms: if counts.detect_requests > 0 { counts.inference_us as f64 / counts.detect_requests as f64 / 1000.0 } else { 0.0 },
            yaw_believable: outcome.yaw_believable,
            yaw_jumps_rejected: outcome.yaw_jumps_rejected,
            position_jumps_rejected: outcome.position_jumps_rejected,
            yaw_unverified: outcome.yaw_unverified,
            targets_dropped: outcome.targets_dropped,
            held_turn_rad: outcome.held.rotation.scaled_axis().y,
            params: Some(*params),
        }
    }

    /// The grasp judge's verdict on `truth` (the state after the grasp).
    pub fn verdict(&self, truth: &PrivilegedState, details: &GraspDetails) -> ec_augment::judge::Verdict<GraspFailure> {
        judge_grasp(&GraspEvidence {
            loop_failure: self.outcome.reason,
            truth: MechanismTruth::from(truth),
            lifted_m: details.lifted_m,
            position_error_m: details.position_error_m,
            yaw_error_deg: details.yaw_error_deg,
            timed_out: self.watch.trial.timed_out(),
        })
    }
}

pub(crate) fn run_grasp_trial(
    options: &TrialsOptions,
    sidecars: &mut SidecarPool,
    robot: &RobotFrames,
    entry: &PolicyEntry,
    params: &GraspParams,
    job: &Job,
) -> anyhow::Result<TrialResult> {
    let wall = Instant::now();
    let grasped = visual_grasp(options, sidecars, robot, entry, params, job, &[], options.time_limit_s, &[])?;
    let sim_time = grasped.hand.state().time - grasped.t0;
    let judging = Instant::now();
    let VisualGrasp { hand, mut watch, session, start_truth, moved, outcome, .. } = grasped;
    let recording_before = watch.trial.recording_s;
    let seeing = hand.into_inner();
    let counts = seeing.counts;
    let mut sim = seeing.into_sim();
    let sidecar_times = sim.times;
    let hold = ec_control::ArmCommand { tau: sim_hold_torque(&sim), gripper_width: 0.0, gripper_force: params.close_force };
    let (truth, _) = sim.step_privileged(&hold, false).context("reading the final state")?;
    sidecars.give_back(&session, sim);
    let recording = watch.trial.finish_recording()?;
    let lifted = truth.joint_positions[0] - start_truth.joint_positions[0];
    let grasped = GraspSummary { watch: &watch, outcome: &outcome, moved, counts };
    let details = grasped.details(params, lifted);
    let verdict = grasped.verdict(&truth, &details);
    let final_truth = MechanismTruth::from(&truth);
    let judging_s = judging.elapsed().as_secs_f64() - (watch.trial.recording_s - recording_before);
    Ok(TrialResult {
        outcome: verdict.outcome(),
        reason: verdict.reason(),
        progress: final_truth.progress(),
        max_first_joint: truth.joint_positions[0],
        peak_force_n: watch.trial.peak_force,
        grasp_kept: final_truth.grasped(),
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        recording,
        state_digest: watch.trial.digest(),
        grasp: Some(details),
        timing: Some(TrialTiming::new(wall.elapsed().as_secs_f64(), sidecar_times, watch.trial.recording_s, judging_s)),
        ..TrialResult::of(options, entry, job)
    })
}
