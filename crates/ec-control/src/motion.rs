//! Free-space motions for setting up a grasp: a joint-space move, a Cartesian move, a set point
//! that follows a given path with a feed-forward wrench, closing the gripper and holding. All are
//! [`Controller`]s run by [`crate::run`].

use nalgebra::{Isometry3, Vector6};

use crate::cartesian::{EeCommand, EeState};
use crate::control_loop::{Control, Controller};
use crate::events::Event;
use crate::robot::JointVector;
use crate::setpoint::MinJerkPose;
use crate::{ArmCommand, ArmState};

/// Joint-space minimum-jerk move with joint impedance (and Coriolis compensation), then a short
/// settling; ends with [`Event::Reached`].
#[derive(Debug, Clone)]
pub struct JointMove {
    target: JointVector,
    speed: f64,
    settle: f64,
    start: Option<(f64, JointVector, f64)>,
    pub gripper_width: f64,
    pub gripper_force: f64,
    pub stiffness: [f64; 7],
    pub damping: [f64; 7],
}

impl JointMove {
    /// Peak joint speed `speed` (rad/s).
    pub fn new(target: JointVector, speed: f64, gripper_width: f64) -> Self {
        Self {
            target,
            speed,
            settle: 0.5,
            start: None,
            gripper_width,
            gripper_force: 40.0,
            stiffness: [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
            damping: [50.0, 50.0, 50.0, 50.0, 20.0, 15.0, 5.0],
        }
    }
}

impl Controller<ArmState, ArmCommand> for JointMove {
    fn tick(&mut self, state: &ArmState) -> Control<ArmCommand> {
        let (t0, q0, duration) = *self.start.get_or_insert_with(|| {
            let span = (self.target - state.q).amax();
            (state.time, state.q, (1.875 * span / self.speed).max(0.3))
        });
        let t = state.time - t0;
        if t >= duration + self.settle {
            return Control::Stop(Event::Reached);
        }
        let s_n = (t / duration).clamp(0.0, 1.0);
        let s = s_n.powi(3) * (10.0 - 15.0 * s_n + 6.0 * s_n * s_n);
        let ds = 30.0 * s_n * s_n * (1.0 - s_n).powi(2) / duration;
        let q_d = q0 + (self.target - q0) * s;
        let dq_d = (self.target - q0) * ds;
        let tau = JointVector::from_fn(|i, _| self.stiffness[i] * (q_d[i] - state.q[i]) + self.damping[i] * (dq_d[i] - state.dq[i])) + state.coriolis;
        Control::Command(ArmCommand { tau, gripper_width: self.gripper_width, gripper_force: self.gripper_force })
    }
}

/// Cartesian minimum-jerk move of the end effector to `goal`; ends with [`Event::Reached`] once
/// the set point arrived and the hand is within `tolerance` m (or after `settle` s more).
#[derive(Debug, Clone)]
pub struct PoseMove {
    goal: Isometry3<f64>,
    speed: f64,
    angular_speed: f64,
    trajectory: Option<(f64, MinJerkPose)>,
    pub tolerance: f64,
    pub settle: f64,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

impl PoseMove {
    pub fn new(goal: Isometry3<f64>, speed: f64, gripper_width: f64) -> Self {
        Self { goal, speed, angular_speed: 0.8, trajectory: None, tolerance: 0.002, settle: 0.5, gripper_width, gripper_force: 40.0 }
    }
}

impl Controller<EeState, EeCommand> for PoseMove {
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let (t0, trajectory) = *self.trajectory.get_or_insert_with(|| (state.time, MinJerkPose::new(state.pose, self.goal, self.speed, self.angular_speed)));
        let t = state.time - t0;
        let arrived = t >= trajectory.duration();
        let error = (self.goal.translation.vector - state.pose.translation.vector).norm();
        if arrived && (error < self.tolerance || t >= trajectory.duration() + self.settle) {
            return Control::Stop(Event::Reached);
        }
        Control::Command(EeCommand {
            setpoint: trajectory.at(t),
            twist: trajectory.velocity_at(t),
            wrench: Vector6::zeros(),
            gripper_width: self.gripper_width,
            gripper_force: self.gripper_force,
        })
    }
}

/// Closes the fingers as Franka's grasp() does: at 5 cm/s from `from` (so the first finger to
/// touch does not slam the part), then squeezes with `force` for `squeeze` s, holding `pose`.
#[derive(Debug, Clone)]
pub struct CloseGripper {
    pose: Isometry3<f64>,
    width: f64,
    start: Option<f64>,
    pub speed: f64,
    pub force: f64,
    pub squeeze: f64,
}

impl CloseGripper {
    pub fn new(pose: Isometry3<f64>, from: f64) -> Self {
        Self { pose, width: from, start: None, speed: 0.05, force: 40.0, squeeze: 0.4 }
    }
}

impl Controller<EeState, EeCommand> for CloseGripper {
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let t0 = *self.start.get_or_insert(state.time);
        let closing = self.width / self.speed;
        let t = state.time - t0;
        if t >= closing + self.squeeze {
            return Control::Stop(Event::Reached);
        }
        let width = (self.width - self.speed * t).max(0.0);
        let force = if t < closing { 15.0 } else { self.force };
        Control::Command(EeCommand::hold(self.pose, width, force))
    }
}

/// Holds `pose` for `duration` s; ends with [`Event::Reached`].
#[derive(Debug, Clone)]
pub struct Hold {
    command: EeCommand,
    duration: f64,
    start: Option<f64>,
}

impl Hold {
    pub fn new(pose: Isometry3<f64>, duration: f64, gripper_width: f64, gripper_force: f64) -> Self {
        Self { command: EeCommand::hold(pose, gripper_width, gripper_force), duration, start: None }
    }
}

impl Controller<EeState, EeCommand> for Hold {
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let t0 = *self.start.get_or_insert(state.time);
        if state.time - t0 >= self.duration {
            return Control::Stop(Event::Reached);
        }
        Control::Command(self.command)
    }
}

/// Follows a set point given as a function of the time since the first tick (s), with the
/// feed-forward wrench the robot applies (base frame) from the same function, for `duration` s;
/// ends with [`Event::Reached`]. The set-point twist is zero: the impedance damps the hand's own
/// velocity. The scripted demonstrator's approach (a minimum-jerk path bent by a wobble, with a
/// person's inconsistent force on top) is one.
pub struct FollowSetpoint<F> {
    path: F,
    duration: f64,
    start: Option<f64>,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

impl<F> FollowSetpoint<F>
where
    F: FnMut(f64) -> (Isometry3<f64>, Vector6<f64>),
{
    pub fn new(duration: f64, gripper_width: f64, gripper_force: f64, path: F) -> Self {
        Self { path, duration, start: None, gripper_width, gripper_force }
    }

    pub fn duration(&self) -> f64 {
        self.duration
    }
}

impl<F> Controller<EeState, EeCommand> for FollowSetpoint<F>
where
    F: FnMut(f64) -> (Isometry3<f64>, Vector6<f64>),
{
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let t0 = *self.start.get_or_insert(state.time);
        let t = state.time - t0;
        // `duration / dt` ticks rounded up (a nanosecond of slack for the clock's rounding).
        if t >= self.duration - 1e-9 {
            return Control::Stop(Event::Reached);
        }
        let (setpoint, wrench) = (self.path)(t);
        Control::Command(EeCommand { setpoint, twist: Vector6::zeros(), wrench, gripper_width: self.gripper_width, gripper_force: self.gripper_force })
    }
}

/// A path for [`FollowSetpoint`]: along `trajectory`, bent sideways by `wobble · sin(π s)` (zero
/// at both ends, s the normalised time), with `wrench(t)` on top.
pub fn min_jerk_path(
    trajectory: MinJerkPose,
    wobble: nalgebra::Vector3<f64>,
    mut wrench: impl FnMut(f64) -> Vector6<f64>,
) -> impl FnMut(f64) -> (Isometry3<f64>, Vector6<f64>) {
    let duration = trajectory.duration();
    move |t: f64| {
        let s = (t / duration).clamp(0.0, 1.0);
        let mut setpoint = trajectory.at(t);
        setpoint.translation.vector += wobble * (std::f64::consts::PI * s).sin();
        (setpoint, wrench(t))
    }
}
