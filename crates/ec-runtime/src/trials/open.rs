//! One opening trial (Table I "Open"): the privileged planner grasps (the same for every
//! method), the policy opens, the judge reads the truth.

use std::time::Instant;

use ec_augment::demonstrator::MechanismTruth;
use ec_augment::judge::{judge_open, OpenEvidence};
use ec_augment::{ContactParams, Phase, Policy};
use ec_control::{ArmCommand, ArmEndEffector, EeCommand, ImpedanceGains, Interrupt, Plant};
use ec_rig::frames::RobotFrames;
use ec_rig::pool::SidecarPool;
use ec_rig::sidecar::{SessionConfig, SimError, SimSession};

use super::observer::{trial_recorder, TrialWatch};
use super::types::{scene_seed, Job, PolicyEntry, TrialResult, TrialTiming, TrialsOptions, SCHEMA_POLICY_PHASE, TOPIC_STEP};

pub(crate) fn run_trial(
    options: &TrialsOptions,
    sidecars: &mut SidecarPool,
    robot: &RobotFrames,
    entry: &PolicyEntry,
    policy: &Policy,
    job: &Job,
) -> anyhow::Result<TrialResult> {
    let wall = Instant::now();
    let seed = scene_seed(options.seed, job.index);
    let session = SessionConfig { scene: job.scene.clone(), seed, urdf: options.urdf.clone(), ..SessionConfig::default() };
    let planned = crate::demo::establish_grasp(sidecars.take(&session)?, &session, robot, seed)?;
    let mut sim = planned.sim;
    sim.watch_truth(10);
    let recorder = trial_recorder(options, entry, job, seed, "policy", &[(TOPIC_STEP, "ec.PolicyPhase", SCHEMA_POLICY_PHASE)])?;
    let t0 = sim.state().time;
    let dt = sim.dt();
    let mut hand = ArmEndEffector::new(sim, &robot.model, robot.end_effector(), ImpedanceGains::default());
    let mut watch = TrialWatch::new(robot, recorder, options.record_every, options.time_limit_s, t0, dt);
    let mut max_first = planned.truth.joint_positions[0];
    let mut last_phase: Option<Phase> = None;
    let mut observe = |p: &ArmEndEffector<SimSession>, _c: &EeCommand, phase: &Phase| -> Result<(), Interrupt> {
        let sim = p.inner();
        let raw = sim.raw_state();
        let applied = p.state().applied.fixed_rows::<3>(0).norm();
        watch.check(raw, applied)?;
        watch.forces.update(phase, raw.time, applied);
        let truth = sim.truth().copied();
        if let Some(t) = truth {
            max_first = max_first.max(t.joint_positions[0]);
        }
        watch.record_phase(TOPIC_STEP, &mut last_phase, phase, raw.time)?;
        watch.record_tick(raw, &p.last_command, &p.last_safety, truth)
    };
    let gripper_force = ContactParams::default().gripper_force;
    let outcome = ec_augment::execute(&mut hand, policy, gripper_force, 0.3, &mut observe);
    let execution = watch.execution(outcome)?;
    let sim_time = hand.state().time - t0;
    let judging = Instant::now();
    let recording_before = watch.recording_s;
    let mut sim = hand.into_inner();
    let sidecar_times = sim.times;
    // The judge's last look: one more watched step.
    sim.watch_truth(1);
    let hold = ArmCommand { tau: sim_hold_torque(&sim), gripper_width: 0.0, gripper_force };
    let truth = sim.step_privileged(&hold, false).map(|(t, _)| t).map_err(|e: SimError| anyhow::Error::new(e).context("reading the final state"))?;
    sidecars.give_back(&session, sim);
    let recording = watch.finish_recording()?;
    max_first = max_first.max(truth.joint_positions[0]);
    let truth = MechanismTruth::from(&truth);
    let verdict = judge_open(&OpenEvidence {
        truth,
        max_first_joint: max_first,
        peak_force_n: watch.peak_force,
        aborted_by: execution.as_ref().and_then(|e| e.aborted_by),
        timed_out: watch.timed_out(),
        last_event: execution.as_ref().and_then(|e| e.steps.last()).map(|s| s.ended_by),
    });
    let judging_s = judging.elapsed().as_secs_f64() - (watch.recording_s - recording_before);
    Ok(TrialResult {
        outcome: verdict.outcome(),
        reason: verdict.reason(),
        progress: truth.progress(),
        max_first_joint: max_first,
        peak_force_n: watch.peak_force,
        grasp_kept: truth.grasped(),
        aborted_by: execution.as_ref().and_then(|e| e.aborted_by),
        steps: execution.map(|e| e.steps).unwrap_or_default(),
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        recording,
        state_digest: watch.digest(),
        forces: Some(watch.forces.figures()),
        timing: Some(TrialTiming::new(wall.elapsed().as_secs_f64(), sidecar_times, watch.recording_s, judging_s)),
        ..TrialResult::of(options, entry, job)
    })
}

/// Coriolis only: one tick of "do nothing" (the robot compensates gravity).
pub(crate) fn sim_hold_torque(sim: &SimSession) -> ec_control::JointVector {
    sim.state().coriolis
}
