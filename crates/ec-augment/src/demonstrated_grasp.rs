//! The grasp a demonstration shows, and taking it again without privileged data: a joint-space
//! move to the demonstration's approach start, the Cartesian approach to the demonstrated grasp
//! pose, close.

use ec_control::{
    run, ArmCommand, ArmEndEffector, ArmState, CloseGripper, EeCommand, EndEffectorFrames, ImpedanceGains, Interrupt, JointMove, JointVector, Plant, PoseMove,
    RobotModel, RunError, RunLimits,
};
use nalgebra::Isometry3;

use crate::demonstration::Demonstration;

/// The approach's speed to the grasp pose (m/s), and the time each part may take (s).
const APPROACH_SPEED: f64 = 0.1;
const TO_START_S: f64 = 20.0;
const APPROACH_S: f64 = 20.0;
const CLOSE_S: f64 = 10.0;
/// The fingers count as still open within this of the widest opening before the grasp (m).
const STILL_OPEN_M: f64 = 1e-3;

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

impl DemonstratedGrasp {
    /// The grasp of `demo`, whose gripper closed at `closed` (s), the approach having started at
    /// `approach_q`. The rule: the pose is the last one before `closed` at which the fingers were
    /// still open (within 1 mm of the widest opening before it): where the person started closing,
    /// before the closing fingers moved the hand; the width is the one the fingers closed to (the
    /// first sample at or after `closed`); the opening is that widest one. None without samples.
    pub fn from_demonstration(demo: &Demonstration, closed: f64, approach_q: JointVector) -> Option<Self> {
        let samples = &demo.samples;
        let closed_sample = samples.iter().find(|s| s.time >= closed - 1e-9).or(samples.last())?;
        let open_width = samples.iter().filter(|s| s.time <= closed).map(|s| s.gripper_width).fold(0.0, f64::max);
        let before_close = samples.iter().rev().filter(|s| s.time <= closed).find(|s| s.gripper_width >= open_width - STILL_OPEN_M).unwrap_or(closed_sample);
        Some(Self { approach_q, open_width, pose: before_close.pose, width: closed_sample.gripper_width })
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstration::DemoSample;
    use nalgebra::{Translation3, UnitQuaternion, Vector6};

    #[test]
    fn the_grasp_is_where_the_fingers_started_closing() {
        // Open 0.08 m while approaching down to z = 0.10, closing from t = 1.0 s (the hand sinks
        // 2 mm as the fingers close on the 30 mm part), closed at t = 1.5 s.
        let samples: Vec<DemoSample> = (0..=20)
            .map(|i| {
                let t = 0.1 * i as f64;
                let z = if t < 1.0 { 0.2 - 0.1 * t } else { 0.1 - 0.004 * (t - 1.0).min(0.5) };
                let width = if t < 1.0 { 0.08 } else { (0.08 - 0.1 * (t - 1.0)).max(0.03) };
                DemoSample {
                    time: t,
                    pose: Isometry3::from_parts(Translation3::new(0.5, 0.0, z), UnitQuaternion::identity()),
                    wrench: Vector6::zeros(),
                    gripper_width: width,
                }
            })
            .collect();
        let demo = Demonstration { samples };
        let g = DemonstratedGrasp::from_demonstration(&demo, 1.5, JointVector::zeros()).unwrap();
        assert!((g.pose.translation.z - 0.1).abs() < 1e-12, "{}", g.pose.translation.z);
        assert!((g.open_width - 0.08).abs() < 1e-12 && (g.width - 0.03).abs() < 1e-12, "{g:?}");
        assert!(DemonstratedGrasp::from_demonstration(&Demonstration::default(), 1.0, JointVector::zeros()).is_none());
    }
}
