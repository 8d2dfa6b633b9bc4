//! Pose-based visual servoing (after Haviland et al. 2022 and Corke's PBVS): the end effector
//! moves with a velocity proportional to its pose error to a target, speed-capped, integrated into
//! the impedance set point; the target can be refreshed while it runs (a new estimate from the
//! camera) without a jump in the set point.
//!
//! A parallel gripper's grasp is the same under a half turn about its approach axis, so the
//! servo aims at whichever of the two equivalent goals is nearer the hand: it never turns more
//! than π/2 about the approach axis to reach a grasp yaw. The approach axis itself is the target's.

use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::cartesian::{EeCommand, EeState};
use crate::control_loop::{Control, Controller};
use crate::events::{Event, EventMonitor, EventThresholds, MonitorInput};

/// Gains and thresholds of [`Pbvs`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PbvsGains {
    /// Translation error → velocity (1/s).
    pub gain: f64,
    /// Orientation error (yaw about the approach axis, and any tilt of it) → angular velocity (1/s).
    pub yaw_gain: f64,
    /// Speed caps (m/s, rad/s).
    pub max_speed: f64,
    pub max_yaw_rate: f64,
    /// The set point's velocity reaches its cap in no less than this (s): a new estimate or the
    /// start does not kick the hand. Keep `gain · ramp_time < 1`, or the ramp would also limit
    /// the braking near the goal and overshoot it.
    pub ramp_time: f64,
    /// Reached when the hand is this close to the goal (m, rad).
    pub reached_distance: f64,
    pub reached_yaw: f64,
    /// Collision: the filtered applied force rose this much above its value at the start (N).
    pub force_spike: f64,
}

impl Default for PbvsGains {
    /// Gain 2/s (time constant 0.5 s) is an order of magnitude below the impedance's bandwidth
    /// (√(1500/2.5) ≈ 25 rad/s), so the hand tracks the set point without lag oscillations; the
    /// caps (10 cm/s, 0.8 rad/s, as the free-space moves) leave a camera frame sharp at 50 Hz;
    /// 3 mm / 0.03 rad sit well inside a parallel gripper's capture range; 10 N is above the
    /// hand's inertia at these speeds (< 1 N) and the filtered sensor noise, below what moves a
    /// part; a 0.25 s ramp keeps the impedance's overshoot of a velocity step (13 % for a
    /// critically damped step) to a few per cent.
    fn default() -> Self {
        Self { gain: 2.0, yaw_gain: 2.0, max_speed: 0.10, max_yaw_rate: 0.8, ramp_time: 0.25, reached_distance: 0.003, reached_yaw: 0.03, force_spike: 10.0 }
    }
}

/// Within this of each other (rad), the two symmetric goals count as equally near and the servo
/// keeps the side it aimed at before, so a yaw estimate wrapping at ±π/2 does not flip it.
const AMBIGUOUS: f64 = 0.2;

/// Of a grasp `target` and its half turn about the approach axis, the rotation nearer `current`
/// (or, when both are about as near, nearer `previous`).
pub fn symmetric_goal(current: &UnitQuaternion<f64>, target: &UnitQuaternion<f64>, previous: Option<&UnitQuaternion<f64>>) -> UnitQuaternion<f64> {
    let flipped = crate::half_turn::half_turned(target);
    let (a, b) = (current.angle_to(target), current.angle_to(&flipped));
    match previous {
        Some(p) if (a - b).abs() < AMBIGUOUS => {
            if p.angle_to(target) <= p.angle_to(&flipped) {
                *target
            } else {
                flipped
            }
        }
        _ if a <= b => *target,
        _ => flipped,
    }
}

/// The PBVS controller; see the module docs.
#[derive(Debug, Clone)]
pub struct Pbvs {
    pub gains: PbvsGains,
    target: Isometry3<f64>,
    /// The target, or its half turn: what the servo aims at.
    goal: Option<Isometry3<f64>>,
    /// Aim at the target itself, not the nearer of it and its half turn ([`Self::aim_exactly`]).
    exact: bool,
    setpoint: Option<Isometry3<f64>>,
    /// The set point's last velocity (linear, angular).
    velocity: (Vector3<f64>, Vector3<f64>),
    reference_force: Option<Vector3<f64>>,
    last_time: Option<f64>,
    monitor: EventMonitor,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

impl Pbvs {
    pub fn new(target: Isometry3<f64>, gains: PbvsGains, gripper_width: f64) -> Self {
        // Only the force level is watched, on the force relative to the start (see `tick`).
        let thresholds = EventThresholds { force_limit_n: gains.force_spike, torque_limit_nm: f64::INFINITY, ..EventThresholds::default() };
        Self {
            gains,
            target,
            goal: None,
            exact: false,
            setpoint: None,
            velocity: (Vector3::zeros(), Vector3::zeros()),
            reference_force: None,
            last_time: None,
            monitor: EventMonitor::new(thresholds),
            gripper_width,
            gripper_force: 40.0,
        }
    }

    /// A new estimate of the target: the set point continues from where it is.
    pub fn set_target(&mut self, target: Isometry3<f64>) {
        self.target = target;
        if let (Some(goal), Some(setpoint)) = (self.goal, self.setpoint) {
            self.goal = Some(self.aim(&setpoint, &target, Some(&goal)));
        }
    }

    /// With `exact`, the servo aims at the target itself from now on, not at the nearer of it and
    /// its half turn: for a caller that chose the twin the arm's joints reach (`symmetric_goal`
    /// knows only the hand's rotation).
    pub fn aim_exactly(&mut self, exact: bool) {
        if exact != self.exact {
            self.exact = exact;
            if self.goal.is_some() {
                self.goal = Some(self.aim(&self.setpoint.unwrap_or(self.target), &self.target, None));
            }
        }
    }

    pub fn target(&self) -> &Isometry3<f64> {
        &self.target
    }

    /// What the servo aims at (the target or its half turn), once running.
    pub fn goal(&self) -> Option<&Isometry3<f64>> {
        self.goal.as_ref()
    }

    pub fn setpoint(&self) -> Option<&Isometry3<f64>> {
        self.setpoint.as_ref()
    }

    /// Translation (m) and rotation (rad) error of `pose` to the goal (the nearer symmetric
    /// grasp when not running yet).
    pub fn error(&self, pose: &Isometry3<f64>) -> (f64, f64) {
        let goal = self.goal.unwrap_or_else(|| self.aim(pose, &self.target, None));
        ((goal.translation.vector - pose.translation.vector).norm(), pose.rotation.angle_to(&goal.rotation))
    }

    fn aim(&self, from: &Isometry3<f64>, target: &Isometry3<f64>, previous: Option<&Isometry3<f64>>) -> Isometry3<f64> {
        if self.exact {
            return *target;
        }
        Isometry3::from_parts(target.translation, symmetric_goal(&from.rotation, &target.rotation, previous.map(|p| &p.rotation)))
    }
}

fn capped(v: Vector3<f64>, limit: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > limit {
        v * (limit / n)
    } else {
        v
    }
}

impl Controller<EeState, EeCommand> for Pbvs {
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let dt = self.last_time.map_or(0.0, |t| (state.time - t).max(0.0));
        self.last_time = Some(state.time);
        // A collision is a change of the applied force: a held tool or a calibration offset at
        // the start is not one.
        let force: Vector3<f64> = state.applied.fixed_rows::<3>(0).into_owned();
        let reference = *self.reference_force.get_or_insert(force);
        let mut relative = Vector6::zeros();
        relative.fixed_rows_mut::<3>(0).copy_from(&(force - reference));
        let input = MonitorInput { time: state.time, pose: &state.pose, applied: &relative, motion: None, initial_motion: None, force: None };
        if let Some(event) = self.monitor.update(&input) {
            return Control::Stop(event);
        }
        let goal = match self.goal {
            Some(goal) => goal,
            None => *self.goal.insert(self.aim(&state.pose, &self.target, None)),
        };
        let mut setpoint = *self.setpoint.get_or_insert(state.pose);
        let e_p = goal.translation.vector - state.pose.translation.vector;
        let e_r = (goal.rotation * state.pose.rotation.inverse()).scaled_axis();
        if e_p.norm() < self.gains.reached_distance && e_r.norm() < self.gains.reached_yaw {
            return Control::Stop(Event::Reached);
        }
        // The error is the hand's, the velocity moves the set point: integral action takes up
        // friction and model error, and a blocked hand lets the set point run ahead into a force.
        let g = &self.gains;
        let ramp = g.ramp_time.max(1e-6);
        let (v0, w0) = self.velocity;
        let v = v0 + capped(capped(e_p * g.gain, g.max_speed) - v0, g.max_speed / ramp * dt);
        let w = w0 + capped(capped(e_r * g.yaw_gain, g.max_yaw_rate) - w0, g.max_yaw_rate / ramp * dt);
        self.velocity = (v, w);
        setpoint.translation.vector += v * dt;
        setpoint.rotation = UnitQuaternion::from_scaled_axis(w * dt) * setpoint.rotation;
        self.setpoint = Some(setpoint);
        let mut twist = Vector6::zeros();
        twist.fixed_rows_mut::<3>(0).copy_from(&v);
        twist.fixed_rows_mut::<3>(3).copy_from(&w);
        Control::Command(EeCommand { setpoint, twist, wrench: Vector6::zeros(), gripper_width: self.gripper_width, gripper_force: self.gripper_force })
    }
}
