//! One full-task trial (Table I "Full task"): the visual grasp of a grasp trial (detector, PBVS,
//! search, the mechanism moved during the approach, clutter as the scene says), then the opening
//! policy in the canonical frame of the grasp that vision made. Nothing privileged reaches the
//! robot after the scene is built; the truth is read only for the recording and the judges.

use std::time::Instant;

use anyhow::Context;
use ec_augment::demonstrator::MechanismTruth;
use ec_augment::judge::{judge_open, OpenEvidence, Outcome, Verdict};
use ec_augment::vision::GraspParams;
use ec_augment::{ContactParams, Phase, Policy};
use ec_control::{ArmCommand, EeCommand, Interrupt, Plant};
use ec_rig::frames::{RobotFrames, CAMERA_FRAME};
use ec_rig::images;
use ec_rig::pool::SidecarPool;
use ec_rig::rig::RenderSchedule;

use super::grasp::{visual_grasp, Hand, VisualGrasp};
use super::open::sim_hold_torque;
use super::types::{Job, PolicyEntry, TrialResult, TrialTiming, TrialsOptions, SCHEMA_POLICY_PHASE};

/// The policy's steps, beside the grasp's phases on `/trial/step`.
pub const TOPIC_POLICY_STEP: &str = "/trial/policy_step";
/// While the policy opens, the wrist camera renders this often for the recording (steps): 5 Hz.
const OPENING_FRAME_EVERY: u64 = 200;

/// A full-task reason: the phase that failed and its judge's reason (`grasp:collision`,
/// `open:stalled`).
fn phase_reason(phase: &str, reason: Option<String>) -> Option<String> {
    reason.map(|r| format!("{phase}:{r}"))
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run_task_trial(
    options: &TrialsOptions,
    sidecars: &mut SidecarPool,
    robot: &RobotFrames,
    entry: &PolicyEntry,
    params: &GraspParams,
    policy: &Policy,
    job: &Job,
) -> anyhow::Result<TrialResult> {
    let wall = Instant::now();
    let topics = [(TOPIC_POLICY_STEP, "ec.PolicyPhase", SCHEMA_POLICY_PHASE)];
    // The grasp is chosen for the opening the policy will make from it (the joints' margin).
    let opening = policy.planned_motions();
    let mut grasped = visual_grasp(options, sidecars, robot, entry, params, job, &topics, options.time_limit_s, &opening)?;
    // The judge's look after the grasp (a truth request, no step: the robot's run is unchanged).
    let after_grasp = grasped.hand.inner_mut().sim_mut().fetch_truth().context("reading the state after the grasp")?;
    let lifted = after_grasp.joint_positions[0] - grasped.start_truth.joint_positions[0];
    let summary = grasped.summary();
    let details = summary.details(params, lifted);
    let grasp_verdict = summary.verdict(&after_grasp, &details);
    let grasp_peak = grasped.watch.trial.peak_force;

    // The robot goes on only on what it knows: its grasp loop ended without a failure.
    let opening = if grasped.outcome.reason.is_none() { Some(open(&mut grasped, policy)?) } else { None };

    let judging = Instant::now();
    let VisualGrasp { hand, mut watch, session, t0, .. } = grasped;
    let recording_before = watch.trial.recording_s;
    let sim_time = hand.state().time - t0;
    let mut sim = hand.into_inner().into_sim();
    let sidecar_times = sim.times;
    sim.watch_truth(1);
    let hold = ArmCommand { tau: sim_hold_torque(&sim), gripper_width: 0.0, gripper_force: ContactParams::default().gripper_force };
    let (truth, _) = sim.step_privileged(&hold, false).context("reading the final state")?;
    sidecars.give_back(&session, sim);
    let recording = watch.trial.finish_recording()?;
    let final_truth = MechanismTruth::from(&truth);
    let opened = opening.is_some();
    let (outcome, reason, steps, aborted_by, max_first) = match opening {
        None => (grasp_verdict.outcome(), phase_reason("grasp", grasp_verdict.reason()), Vec::new(), None, truth.joint_positions[0]),
        Some(o) => {
            let max_first = o.max_first_joint.max(truth.joint_positions[0]);
            let verdict = judge_open(&OpenEvidence {
                truth: final_truth,
                max_first_joint: max_first,
                peak_force_n: o.peak_force_n,
                aborted_by: o.execution.as_ref().and_then(|e| e.aborted_by),
                timed_out: o.timed_out,
                last_event: o.execution.as_ref().and_then(|e| e.steps.last()).map(|s| s.ended_by),
            });
            let aborted_by = o.execution.as_ref().and_then(|e| e.aborted_by);
            let steps = o.execution.map(|e| e.steps).unwrap_or_default();
            match (verdict, grasp_verdict) {
                (Verdict::Success, _) => (Outcome::Success, None, steps, aborted_by, max_first),
                // A grasp off the demonstrated one that did not open: the grasp failed.
                (_, Verdict::Failure(_)) => (Outcome::Failure, phase_reason("grasp", grasp_verdict.reason()), steps, aborted_by, max_first),
                (_, Verdict::Success) => (Outcome::Failure, phase_reason("open", verdict.reason()), steps, aborted_by, max_first),
            }
        }
    };
    let judging_s = judging.elapsed().as_secs_f64() - (watch.trial.recording_s - recording_before);
    Ok(TrialResult {
        outcome,
        reason,
        progress: final_truth.progress(),
        max_first_joint: max_first,
        peak_force_n: watch.trial.peak_force.max(grasp_peak),
        grasp_kept: final_truth.grasped(),
        steps,
        aborted_by,
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        recording,
        state_digest: watch.trial.digest(),
        forces: opened.then(|| watch.trial.forces.figures()),
        grasp: Some(details),
        timing: Some(TrialTiming::new(wall.elapsed().as_secs_f64(), sidecar_times, watch.trial.recording_s, judging_s)),
        ..TrialResult::of(options, entry, job)
    })
}

/// What the opening phase leaves for the judge.
struct Opening {
    execution: Option<ec_augment::Execution>,
    /// The filtered force's peak during the opening alone (the grasp's is judged as a collision).
    peak_force_n: f64,
    max_first_joint: f64,
    timed_out: bool,
}

/// The policy from the grasp vision made, watched like an opening trial, with the wrist camera
/// recorded at [`OPENING_FRAME_EVERY`].
fn open(grasped: &mut VisualGrasp<'_>, policy: &Policy) -> anyhow::Result<Opening> {
    let VisualGrasp { hand, watch, outcome, .. } = grasped;
    let held = outcome.held;
    let watch = &mut watch.trial;
    watch.peak_force = 0.0;
    let recording = watch.recorder.is_some();
    if recording {
        hand.inner_mut().set_schedule(RenderSchedule::Every(OPENING_FRAME_EVERY));
    }
    let mut max_first = f64::NEG_INFINITY;
    let mut last_phase: Option<Phase> = None;
    let mut observe = |p: &Hand<'_, '_>, _c: &EeCommand, phase: &Phase| -> Result<(), Interrupt> {
        let rig = p.inner();
        let raw = *rig.raw_state();
        let applied = p.state().applied.fixed_rows::<3>(0).norm();
        watch.check(&raw, applied)?;
        watch.forces.update(phase, raw.time, applied);
        let truth = rig.sim().truth().copied();
        if let Some(t) = truth {
            max_first = max_first.max(t.joint_positions[0]);
        }
        watch.record_phase(TOPIC_POLICY_STEP, &mut last_phase, phase, raw.time)?;
        if let Some(frame) = rig.step_frame() {
            watch.record(|rec| images::record_png_frame(rec, raw.time, CAMERA_FRAME, frame))?;
        }
        watch.record_view(rig)?;
        watch.record_tick(&raw, &p.last_command, &p.last_safety, truth)
    };
    let gripper_force = ContactParams::default().gripper_force;
    let outcome = ec_augment::execute_held(hand, policy, &held, gripper_force, 0.3, &mut observe);
    hand.inner_mut().set_schedule(RenderSchedule::Never);
    let execution = watch.execution(outcome)?;
    Ok(Opening { execution, peak_force_n: watch.peak_force, max_first_joint: max_first, timed_out: watch.timed_out() })
}
