//! What a torque-controlled arm reports and takes, as a Franka does.

use crate::robot::JointVector;
use nalgebra::Vector6;

/// Proprioceptive state of a torque-controlled arm, as a Franka reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Simulated (or robot) time, s.
    pub time: f64,
    pub q: JointVector,
    pub dq: JointVector,
    /// Measured joint torques (N·m), gravity excluded.
    pub tau_measured: JointVector,
    /// Coriolis and centrifugal torques c(q, q̇) from the robot's model.
    pub coriolis: JointVector,
    /// Raw wrist F/T reading in the sensor frame: force (N), torque (N·m) the flange exerts on the hand.
    pub wrench_sensor: Vector6<f64>,
    /// Distance between the fingers (m).
    pub gripper_width: f64,
}

impl Default for ArmState {
    fn default() -> Self {
        Self {
            time: 0.0,
            q: JointVector::zeros(),
            dq: JointVector::zeros(),
            tau_measured: JointVector::zeros(),
            coriolis: JointVector::zeros(),
            wrench_sensor: Vector6::zeros(),
            gripper_width: 0.0,
        }
    }
}

/// One command to the robot: joint torques on top of gravity compensation, and a gripper target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmCommand {
    pub tau: JointVector,
    /// Target finger distance (m).
    pub gripper_width: f64,
    /// Maximum grasp force (N).
    pub gripper_force: f64,
}

impl Default for ArmCommand {
    fn default() -> Self {
        Self { tau: JointVector::zeros(), gripper_width: 0.08, gripper_force: 40.0 }
    }
}
