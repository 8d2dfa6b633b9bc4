//! Physics probes and the privileged grasp: the demonstrator's grasp without a recording, for the
//! physics tests, `ec bench scene` and the opening trials.

use ec_augment::demonstrator::{self, GraspSettings, MechanismTruth};
use ec_control::{ArmEndEffector, Hold, ImpedanceGains, Plant, RunLimits};
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use ec_augment::demonstrator::Probe;

use ec_rig::frames::RobotFrames;
use ec_rig::messages::PrivilegedState;
use ec_rig::sidecar::{SessionConfig, SimSession};

use super::watch::{grasp, truth, Watch};

/// Closed-loop steps per second while holding the scene's grasped knob or handle (fingers in
/// contact), measured over `steps` ticks after the grasp. For `ec bench scene`.
pub fn grasped_steps_per_s(session: &SessionConfig, steps: u64) -> anyhow::Result<f64> {
    let robot = RobotFrames::load(&session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0xBE7C);
    let mut watch = Watch::new(&robot, None);
    let (hand, grasped) = grasp(
        &robot,
        SimSession::start(session)?,
        session,
        &mut watch,
        &mut rng,
        GraspSettings { approach_distance: 0.12, approach_frames: 0, bar_turns: true },
        true,
    )?;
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

/// Physics probes through the real loop (the physics tests): grasp, then a wrong way to
/// open ([`Probe`]). Returns the mechanism's state afterwards.
pub fn probe(session: &SessionConfig, probe: Probe) -> anyhow::Result<ProbeResult> {
    let robot = RobotFrames::load(&session.urdf)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x9B0B);
    let mut watch = Watch::new(&robot, None);
    let (mut hand, grasped) = grasp(
        &robot,
        SimSession::start(session)?,
        session,
        &mut watch,
        &mut rng,
        GraspSettings { approach_distance: 0.15, approach_frames: 0, bar_turns: true },
        false,
    )?;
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

/// Grasps the mechanism of `sim` (started or loaded for `session`) with the privileged planner
/// (no recording).
pub fn establish_grasp(sim: SimSession, session: &SessionConfig, robot: &RobotFrames, seed: u64) -> anyhow::Result<PlannedGrasp> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7A1A);
    let mut watch = Watch::new(robot, None);
    let settings = GraspSettings { approach_distance: 0.15, approach_frames: 0, bar_turns: true };
    // No recording: the truth only where the planner decides on it.
    let (hand, grasped) = grasp(robot, sim, session, &mut watch, &mut rng, settings, true)?;
    let rig = hand.into_inner();
    let truth = *truth(&rig);
    Ok(PlannedGrasp { sim: rig.into_sim(), truth, grasp_pose: grasped.grasp })
}
