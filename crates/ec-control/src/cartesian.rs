//! The end-effector view of a robot: Cartesian state in, impedance target out.
//!
//! [`ArmEndEffector`] turns a torque-controlled arm [`Plant`] into a Cartesian plant: each period
//! it computes the TCP pose, twist and the wrench the hand applies (from the wrist sensor, hand
//! weight removed, moment about the TCP), and turns an [`EeCommand`] into joint torques through
//! [`CartesianImpedance`] and the [`TorqueGuard`]. Cartesian controllers (adaptive compliant,
//! PBVS, reaches) are written once against [`EeState`]/[`EeCommand`] and run unchanged on the
//! pure-Rust test plants of [`crate::testing`].

use nalgebra::{Isometry3, Vector3, Vector6};

use crate::control_loop::{CheckedCommand, Plant};
use crate::impedance::{CartesianImpedance, ImpedanceGains};
use crate::robot::{FrameId, RobotModel};
use crate::safety::{SafetyFlags, TorqueGuard};
use crate::wrench::ToolLoad;
use crate::{ArmCommand, ArmState};

/// Cartesian state of the end effector, base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EeState {
    pub time: f64,
    pub pose: Isometry3<f64>,
    /// Linear and angular velocity.
    pub twist: Vector6<f64>,
    /// Wrench the robot applies to the environment (force N, torque N·m about the TCP).
    pub applied: Vector6<f64>,
    pub gripper_width: f64,
}

/// Impedance target of the end effector, base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EeCommand {
    pub setpoint: Isometry3<f64>,
    /// Set-point twist (feeds the damping term).
    pub twist: Vector6<f64>,
    /// Feed-forward wrench the robot applies to the environment.
    pub wrench: Vector6<f64>,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

/// A plant of end-effector states and commands: what the behaviours (augmentation, policies, the
/// visual grasp) drive, over the arm ([`ArmEndEffector`]) or a test plant.
pub trait EePlant: Plant<State = EeState, Command = EeCommand> {}

impl<P: Plant<State = EeState, Command = EeCommand>> EePlant for P {}

impl EeCommand {
    /// Hold `pose` with the gripper at `gripper_width`.
    pub fn hold(pose: Isometry3<f64>, gripper_width: f64, gripper_force: f64) -> Self {
        Self { setpoint: pose, twist: Vector6::zeros(), wrench: Vector6::zeros(), gripper_width, gripper_force }
    }
}

impl CheckedCommand for EeCommand {
    fn is_finite(&self) -> bool {
        let p = &self.setpoint;
        p.translation.vector.iter().chain(p.rotation.coords.iter()).chain(self.twist.iter()).chain(self.wrench.iter()).all(|v| v.is_finite())
            && self.gripper_width.is_finite()
            && self.gripper_force.is_finite()
    }
}

/// The frames and load the adapter needs from the robot model.
#[derive(Debug, Clone)]
pub struct EndEffectorFrames {
    pub tcp: FrameId,
    pub sensor: FrameId,
    pub load: ToolLoad,
}

/// Cartesian view of an arm plant (see the module docs).
pub struct ArmEndEffector<'m, P> {
    plant: P,
    model: &'m RobotModel,
    frames: EndEffectorFrames,
    impedance: CartesianImpedance,
    guard: TorqueGuard,
    state: EeState,
    /// The nullspace posture follows the arm (only damping): the mechanism, not a remembered
    /// configuration, decides where a grasping arm goes.
    pub posture_follows: bool,
    /// Safety flags of the last command.
    pub last_safety: SafetyFlags,
    /// The last joint command sent.
    pub last_command: ArmCommand,
    /// The joints the hand started from: [`crate::ArmReach::joints_for`] also solves from them.
    pub(crate) start_q: crate::JointVector,
}

impl<'m, P> ArmEndEffector<'m, P>
where
    P: Plant<State = ArmState, Command = ArmCommand>,
{
    pub fn new(plant: P, model: &'m RobotModel, frames: EndEffectorFrames, gains: ImpedanceGains) -> Self {
        let arm = *plant.state();
        let impedance = CartesianImpedance::new(gains, frames.tcp, arm.q);
        let guard = TorqueGuard::new(model, plant.dt());
        let state = Self::measure(model, &frames, &arm);
        Self {
            plant,
            model,
            frames,
            impedance,
            guard,
            state,
            posture_follows: true,
            last_safety: SafetyFlags::default(),
            last_command: ArmCommand::default(),
            start_q: arm.q,
        }
    }

    /// Cartesian state of `arm`.
    pub fn measure(model: &RobotModel, frames: &EndEffectorFrames, arm: &ArmState) -> EeState {
        let finger = 0.5 * arm.gripper_width;
        let kin = model.kinematics(&arm.q, frames.tcp, finger);
        let sensor = model.forward_kinematics(&arm.q, frames.sensor, finger);
        let external = frames.load.external_wrench(&arm.wrench_sensor, &sensor);
        let force: Vector3<f64> = external.fixed_rows::<3>(0).into_owned();
        // Moment about the TCP instead of the sensor origin.
        let torque = external.fixed_rows::<3>(3) + (sensor.translation.vector - kin.pose.translation.vector).cross(&force);
        let mut applied = Vector6::zeros();
        applied.fixed_rows_mut::<3>(0).copy_from(&-force);
        applied.fixed_rows_mut::<3>(3).copy_from(&-torque);
        EeState { time: arm.time, pose: kin.pose, twist: kin.jacobian * arm.dq, applied, gripper_width: arm.gripper_width }
    }

    pub fn inner(&self) -> &P {
        &self.plant
    }

    pub fn inner_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    pub fn into_inner(self) -> P {
        self.plant
    }

    pub fn model(&self) -> &RobotModel {
        self.model
    }

    /// Re-reads the arm's state (after the inner plant was stepped directly).
    pub fn refresh(&mut self) {
        self.state = Self::measure(self.model, &self.frames, self.plant.state());
        self.impedance.posture = self.plant.state().q;
    }

    /// The one way torques leave: through the guard, remembered for recording, then the state
    /// is measured again.
    fn send(&mut self, command: &ArmCommand) -> Result<(), P::Error> {
        let arm = *self.plant.state();
        let (tau, safety) = self.guard.apply(&command.tau, &arm.q, &arm.dq);
        let arm_command = ArmCommand { tau, ..*command };
        self.last_safety = safety;
        self.last_command = arm_command;
        let arm = *self.plant.step(&arm_command)?;
        self.state = Self::measure(self.model, &self.frames, &arm);
        Ok(())
    }

    pub fn set_posture(&mut self, posture: crate::JointVector) {
        self.posture_follows = false;
        self.impedance.posture = posture;
    }

    pub fn frames(&self) -> &EndEffectorFrames {
        &self.frames
    }

    /// The arm in joint space through this adapter's [`TorqueGuard`]: a [`Plant`] of
    /// [`ArmState`]/[`ArmCommand`] for joint-space controllers ([`crate::JointMove`]) that keeps
    /// this adapter's Cartesian state current and shares its torque-rate history.
    pub fn joint_space(&mut self) -> JointSpace<'_, 'm, P> {
        JointSpace { hand: self }
    }
}

/// See [`ArmEndEffector::joint_space`].
pub struct JointSpace<'a, 'm, P> {
    hand: &'a mut ArmEndEffector<'m, P>,
}

impl<'m, P> JointSpace<'_, 'm, P> {
    pub fn hand(&self) -> &ArmEndEffector<'m, P> {
        self.hand
    }
}

impl<P> Plant for JointSpace<'_, '_, P>
where
    P: Plant<State = ArmState, Command = ArmCommand>,
{
    type State = ArmState;
    type Command = ArmCommand;
    type Error = P::Error;

    fn state(&self) -> &ArmState {
        self.hand.plant.state()
    }

    fn step(&mut self, command: &ArmCommand) -> Result<&ArmState, P::Error> {
        self.hand.send(command)?;
        Ok(self.hand.plant.state())
    }

    fn dt(&self) -> f64 {
        self.hand.plant.dt()
    }
}

impl<P> Plant for ArmEndEffector<'_, P>
where
    P: Plant<State = ArmState, Command = ArmCommand>,
{
    type State = EeState;
    type Command = EeCommand;
    type Error = P::Error;

    fn state(&self) -> &EeState {
        &self.state
    }

    fn step(&mut self, command: &EeCommand) -> Result<&EeState, P::Error> {
        let arm = *self.plant.state();
        if self.posture_follows {
            self.impedance.posture = arm.q;
        }
        let out = self.impedance.compute(self.model, &arm, &command.setpoint, &command.twist, &command.wrench);
        self.send(&ArmCommand { tau: out.tau, gripper_width: command.gripper_width, gripper_force: command.gripper_force })?;
        Ok(&self.state)
    }

    fn dt(&self) -> f64 {
        self.plant.dt()
    }
}
