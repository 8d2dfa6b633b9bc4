//! Reaching a Cartesian target: a minimum-jerk set point tracked by the impedance controller,
//! every command passed through the [`TorqueGuard`]. [`ReachController::controller`] makes it a
//! [`Controller`] for [`crate::run`].

use nalgebra::{Isometry3, Vector6};

use crate::control_loop::{Control, Controller};
use crate::impedance::{CartesianImpedance, ImpedanceGains, ImpedanceOutput};
use crate::robot::{JointVector, RobotModel};
use crate::safety::{SafetyFlags, TorqueGuard};
use crate::setpoint::MinJerkPose;
use crate::{ArmCommand, ArmState};

/// Tolerances for "settled" (issue: 2 mm / 0.02 rad).
#[derive(Debug, Clone, Copy)]
pub struct SettleTolerance {
    pub position: f64,
    pub orientation: f64,
}

impl Default for SettleTolerance {
    fn default() -> Self {
        Self { position: 0.002, orientation: 0.02 }
    }
}

/// Progress of a reach, reported every tick.
#[derive(Debug, Clone, Copy)]
pub struct ReachStatus {
    pub output: ImpedanceOutput,
    pub setpoint: Isometry3<f64>,
    pub command: ArmCommand,
    pub safety: SafetyFlags,
    /// Distance and angle from the goal (not the moving set point).
    pub position_error: f64,
    pub orientation_error: f64,
    pub settled: bool,
}

#[derive(Debug, Clone)]
pub struct ReachController {
    impedance: CartesianImpedance,
    guard: TorqueGuard,
    trajectory: MinJerkPose,
    start_time: f64,
    tolerance: SettleTolerance,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

impl ReachController {
    /// Default peak speeds of the set point.
    pub const MAX_SPEED: f64 = 0.25;
    pub const MAX_ANGULAR_SPEED: f64 = 1.0;

    pub fn new(model: &RobotModel, frame: crate::FrameId, gains: ImpedanceGains, state: &ArmState, goal: Isometry3<f64>, dt: f64) -> Self {
        let start = model.forward_kinematics(&state.q, frame, 0.5 * state.gripper_width);
        Self {
            impedance: CartesianImpedance::new(gains, frame, state.q),
            guard: TorqueGuard::new(model, dt),
            trajectory: MinJerkPose::new(start, goal, Self::MAX_SPEED, Self::MAX_ANGULAR_SPEED),
            start_time: state.time,
            tolerance: SettleTolerance::default(),
            gripper_width: 0.08,
            gripper_force: 40.0,
        }
    }

    pub fn trajectory(&self) -> &MinJerkPose {
        &self.trajectory
    }

    pub fn posture(&self) -> &JointVector {
        &self.impedance.posture
    }

    /// This reach as a [`Controller`] for [`crate::run`]: each tick's [`ReachStatus`] goes to
    /// `report` (an observer that wants the errors or safety flags reads them from there). It
    /// never stops by itself (holding the goal once there): the loop's tick limit ends it with
    /// [`crate::Event::Timeout`].
    pub fn controller<'a, F: FnMut(&ReachStatus)>(&'a mut self, model: &'a RobotModel, report: F) -> Reach<'a, F> {
        Reach { reach: self, model, report }
    }

    /// Computes the next command for `state`.
    pub fn tick(&mut self, model: &RobotModel, state: &ArmState) -> ReachStatus {
        let t = state.time - self.start_time;
        let setpoint = self.trajectory.at(t);
        let twist = self.trajectory.velocity_at(t);
        let output = self.impedance.compute(model, state, &setpoint, &twist, &Vector6::zeros());
        let (tau, safety) = self.guard.apply(&output.tau, &state.q, &state.dq);
        let goal = self.trajectory.goal();
        let position_error = (goal.translation.vector - output.pose.translation.vector).norm();
        let orientation_error = goal.rotation.angle_to(&output.pose.rotation);
        let settled = position_error < self.tolerance.position && orientation_error < self.tolerance.orientation;
        ReachStatus {
            output,
            setpoint,
            command: ArmCommand { tau, gripper_width: self.gripper_width, gripper_force: self.gripper_force },
            safety,
            position_error,
            orientation_error,
            settled,
        }
    }
}

/// See [`ReachController::controller`].
pub struct Reach<'a, F> {
    reach: &'a mut ReachController,
    model: &'a RobotModel,
    report: F,
}

impl<F: FnMut(&ReachStatus)> Controller<ArmState, ArmCommand> for Reach<'_, F> {
    fn tick(&mut self, state: &ArmState) -> Control<ArmCommand> {
        let status = self.reach.tick(self.model, state);
        (self.report)(&status);
        Control::Command(status.command)
    }
}
