//! The grasp a demonstration shows, and taking it again without privileged data: a joint-space
//! move to the demonstration's approach start, the Cartesian approach to the demonstrated grasp
//! pose, close.

use ec_control::{
    run, ArmCommand, ArmEndEffector, ArmState, CloseGripper, EeCommand, EndEffectorFrames, ImpedanceGains, Interrupt, JointMove, JointVector, Plant, PoseMove,
    RobotModel, RunError, RunLimits,
};
use nalgebra::Isometry3;

/// The approach's speed to the grasp pose (m/s), and the time each part may take (s).
const APPROACH_SPEED: f64 = 0.1;
const TO_START_S: f64 = 20.0;
const APPROACH_S: f64 = 20.0;
const CLOSE_S: f64 = 10.0;

/// What taking a demonstrated grasp needs: where the approach started, how wide the fingers were
/// open, where they closed and how far.
#[derive(Debug, Clone, Copy)]
pub struct DemonstratedGrasp {
    /// Joint configuration at the approach start (kinesthetic teaching records it).
    pub approach_q: JointVector,
    /// Gripper opening during the approach (m).
    pub open_width: f64,
    /// TCP pose of the grasp (base frame).
    pub pose: Isometry3<f64>,
    /// Width of the grasped part between the fingers (m).
    pub width: f64,
}

/// Why taking the grasp stopped.
#[derive(Debug, thiserror::Error)]
pub enum TakeGraspError<E: std::error::Error + 'static> {
    #[error("moving to the demonstration's approach start: {0}")]
    ToStart(RunError<E>),
    #[error("approaching the demonstrated grasp pose: {0}")]
    Approach(RunError<E>),
    #[error("closing the gripper: {0}")]
    Close(RunError<E>),
}

/// Takes `grasp` with `arm`: joint move to the approach start, pose move to the grasp, close. The
/// hand's posture follows the arm from then on. `observe` sees every step of the approach and the
/// closing.
pub fn take_demonstrated_grasp<'m, P>(
    mut arm: P,
    model: &'m RobotModel,
    frames: EndEffectorFrames,
    grasp: &DemonstratedGrasp,
    mut observe: impl FnMut(&ArmEndEffector<'m, P>, &EeCommand) -> Result<(), Interrupt>,
) -> Result<ArmEndEffector<'m, P>, TakeGraspError<P::Error>>
where
    P: Plant<State = ArmState, Command = ArmCommand>,
{
    let dt = arm.dt();
    let mut to_start = JointMove::new(grasp.approach_q, 1.0, grasp.open_width);
    run(&mut arm, &mut to_start, RunLimits::seconds(TO_START_S, dt), |_, _| Ok(())).map_err(TakeGraspError::ToStart)?;
    let mut hand = ArmEndEffector::new(arm, model, frames, ImpedanceGains::default());
    hand.set_posture(grasp.approach_q);
    let mut approach = PoseMove::new(grasp.pose, APPROACH_SPEED, grasp.open_width);
    run(&mut hand, &mut approach, RunLimits::seconds(APPROACH_S, dt), &mut observe).map_err(TakeGraspError::Approach)?;
    let mut close = CloseGripper::new(grasp.pose, grasp.open_width);
    run(&mut hand, &mut close, RunLimits::seconds(CLOSE_S, dt), &mut observe).map_err(TakeGraspError::Close)?;
    hand.posture_follows = true;
    Ok(hand)
}
