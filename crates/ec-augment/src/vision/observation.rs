//! The observation pose every grasp trial starts from: the TCP 0.5 m above the table in front of
//! the robot, pointing down, fingers across the robot's x axis (the camera sees about
//! 0.55 × 0.4 m of table).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use ec_control::{FrameId, JointVector, RobotModel};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::error::VisionError;

/// The observation pose's TCP position (base frame, m).
pub const OBSERVATION_TCP: [f64; 3] = [0.5, 0.0, 0.5];
/// The arm's ready configuration, where the IK starts (the branch every trial uses).
const READY: [f64; 7] = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];
/// The finger opening the IK plans with (m).
const OPENING: f64 = 0.04;

/// The observation pose of the TCP.
pub fn observation_pose() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(OBSERVATION_TCP[0], OBSERVATION_TCP[1], OBSERVATION_TCP[2]), UnitQuaternion::from_euler_angles(PI, 0.0, 0.0))
}

/// The observation pose's joints: IK for [`observation_pose`] of frame `tcp` from [`READY`].
pub fn observation_q(model: &RobotModel, tcp: FrameId) -> Result<JointVector, VisionError> {
    let ready = model.joint_vector(&READY).map_err(|_| VisionError::Unreachable { what: "the ready pose (the model has other joints)" })?;
    let solution = model.inverse_kinematics(&ready, tcp, &observation_pose(), OPENING);
    if !solution.converged() {
        return Err(VisionError::Unreachable { what: "the observation pose" });
    }
    Ok(solution.q)
}
