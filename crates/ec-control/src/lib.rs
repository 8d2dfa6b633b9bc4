//! ec-control: robot model from URDF (forward kinematics, Jacobians), Cartesian impedance control,
//! the adaptive compliant controller, contact events, set-point generation, safety limits, the
//! [`Plant`] trait and the one control loop [`run`].
//!
//! No IO here: the runtime drives a [`Plant`] over IPC; tests drive the pure-Rust plants of
//! [`testing`].

pub mod adaptive;
pub mod cartesian;
pub mod control_loop;
pub mod events;
pub mod grasp;
pub mod half_turn;
pub mod ik;
pub mod impedance;
pub mod motion;
pub mod pbvs;
pub mod reach;
pub mod robot;
pub mod safety;
pub mod setpoint;
pub mod testing;
pub mod vision;
pub mod wrench;

pub use adaptive::{AdaptiveCompliant, AdaptiveGains, AdaptiveTask, Direction};
pub use cartesian::{ArmEndEffector, EeCommand, EeState, EndEffectorFrames, JointSpace};
pub use control_loop::{run, run_quiet, CheckedCommand, Control, Controller, Interrupt, Plant, RunError, RunLimits, RunOutcome};
pub use events::{Event, EventMonitor, EventThresholds};
pub use grasp::{plan_grasp, GraspPlan, GraspRequest};
pub use ik::IkSolution;
pub use impedance::{CartesianImpedance, ImpedanceGains, ImpedanceOutput};
pub use motion::{min_jerk_path, CloseGripper, FollowSetpoint, Hold, JointMove, PoseMove};
pub use pbvs::{symmetric_goal, Pbvs, PbvsGains};
pub use reach::{Reach, ReachController, ReachStatus};
pub use robot::{FrameId, Jacobian, JointVector, ModelError, RobotModel, ARM_DOF};
pub use safety::{SafetyFlags, TorqueGuard};
pub use setpoint::MinJerkPose;
pub use vision::{Detection, Eye, Intrinsics, Look};
pub use wrench::ToolLoad;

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
