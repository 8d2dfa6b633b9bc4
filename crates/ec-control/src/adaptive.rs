//! The adaptive compliant controller (DESIGN §4; after Karayiannidis et al., T-RO 2016, and the
//! paper's reference [li23ral]).
//!
//! Given a motion direction m̂ (linear or angular) at a set speed and a force direction f̂ with a
//! magnitude, each period it
//! - measures the force error `e = f_applied − f_d·f̂` in the compliant subspace `P` (across the
//!   motion; all of a block that has no motion but a regulated force);
//! - computes the compliant correction `v_f = α e + β ∫ e dt`;
//! - moves the impedance set point by `v_ref = v_d t̂ − v_f` (the set point may lead the hand by
//!   at most `max_lead` along the motion: a bound on the pushing force at the end of travel);
//! - turns the estimate `t̂ ← normalize(t̂ − γ v_d P v_f dt)` toward the direction the mechanism
//!   admits (arcs of revolute joints are followed);
//! - feeds `f_d·f̂` forward, so the force is there from the first period.
//!
//! The same law acts on rotations (a drawer handle turns about the pull axis). A block with
//! neither motion nor force is held stiffly by the impedance. Events ([`crate::events`]) end it.

use nalgebra::{Isometry3, Matrix3, Unit, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use crate::cartesian::{EeCommand, EeState};
use crate::control_loop::{Control, Controller};
use crate::events::{displacement_along, Event, EventMonitor, EventThresholds, MonitorInput};
use crate::gentle::{ChatterGovernor, ContactWatch, GentleParams, StopRamp};
use crate::limits::{within, LimitError, RUNTIME_LIMITS};

/// A direction of motion or force: linear (translation / force) or angular (rotation / torque
/// about an axis), as a unit vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "axis", rename_all = "snake_case")]
pub enum Direction {
    Linear([f64; 3]),
    Angular([f64; 3]),
}

impl Direction {
    pub fn linear(v: Vector3<f64>) -> Self {
        Direction::Linear(v.normalize().into())
    }

    pub fn angular(v: Vector3<f64>) -> Self {
        Direction::Angular(v.normalize().into())
    }

    pub fn is_linear(&self) -> bool {
        matches!(self, Direction::Linear(_))
    }

    pub fn vector(&self) -> Vector3<f64> {
        match self {
            Direction::Linear(v) | Direction::Angular(v) => Vector3::from(*v),
        }
    }

    /// The same direction seen in another frame: `rotation` maps this frame's coordinates into it.
    pub fn rotated(&self, rotation: &UnitQuaternion<f64>) -> Self {
        let v: [f64; 3] = (rotation * self.vector()).into();
        match self {
            Direction::Linear(_) => Direction::Linear(v),
            Direction::Angular(_) => Direction::Angular(v),
        }
    }

    pub fn negated(&self) -> Self {
        let v: [f64; 3] = (-self.vector()).into();
        match self {
            Direction::Linear(_) => Direction::Linear(v),
            Direction::Angular(_) => Direction::Angular(v),
        }
    }

    /// Angle to another direction of the same kind (rad); π for different kinds.
    pub fn angle_to(&self, other: &Direction) -> f64 {
        if self.is_linear() != other.is_linear() {
            return std::f64::consts::PI;
        }
        self.vector().angle(&other.vector())
    }

    /// As a 6-vector (linear part first) scaled by `magnitude`.
    pub fn wrench(&self, magnitude: f64) -> Vector6<f64> {
        let mut w = Vector6::zeros();
        let v = self.vector() * magnitude;
        match self {
            Direction::Linear(_) => w.fixed_rows_mut::<3>(0).copy_from(&v),
            Direction::Angular(_) => w.fixed_rows_mut::<3>(3).copy_from(&v),
        }
        w
    }
}

/// Gains of the adaptive compliant controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveGains {
    /// Force error → set-point velocity, m/(s·N).
    pub alpha: f64,
    /// Integral of the force error → set-point velocity, m/(s²·N).
    pub beta: f64,
    /// Direction adaptation rate, 1/m (per metre of commanded motion, per m/s of correction).
    pub gamma: f64,
    /// Torque error → set-point angular velocity, rad/(s·N·m).
    pub alpha_rot: f64,
    pub beta_rot: f64,
    pub gamma_rot: f64,
    /// How far the set point may lead the hand along the motion (m, rad): with the impedance's
    /// stiffness this bounds the push at the end of travel (1500 N/m × 4 mm = 6 N; 80 N·m/rad ×
    /// 0.035 rad = 2.8 N·m).
    pub max_lead_m: f64,
    pub max_lead_rad: f64,
    /// Largest set-point offset across the motion (m, rad).
    pub max_offset_m: f64,
    pub max_offset_rad: f64,
    /// During a linear motion the orientation is compliant (torques regulated to zero), so a
    /// door's arc can turn the hand; otherwise it is held.
    pub rotation_follows: bool,
    /// The chatter governor and the ramp-down at stops ([`crate::gentle`]).
    pub gentle: GentleParams,
}

impl Default for AdaptiveGains {
    /// Tuned on the test plants and the simulated locks and drawers (see ARCHITECTURE.md,
    /// "Tuning"): α = 4 mm/s per N lets a free direction run at 2 cm/s under 5 N (clear motion
    /// within the 1 s of a hypothesis test) while a blocked one settles in ~0.15 s; β removes the
    /// steady error of friction; γ = 40 turns a 30° wrong estimate within 2–3 cm of motion.
    fn default() -> Self {
        Self {
            alpha: 0.004,
            beta: 0.004,
            gamma: 2000.0,
            alpha_rot: 0.3,
            beta_rot: 0.2,
            gamma_rot: 20.0,
            max_lead_m: 0.004,
            max_lead_rad: 0.035,
            max_offset_m: 0.012,
            max_offset_rad: 0.25,
            rotation_follows: true,
            gentle: GentleParams::default(),
        }
    }
}

/// The largest adaptive gains a file may ask for: 5× the tuned ones, a set-point lead that the
/// impedance turns into at most the force and torque limits (1500 N/m × 20 mm = 30 N;
/// 80 N·m/rad × 0.05 rad = 4 N·m). Shown stable on the test plants (`tests/adaptive.rs`).
pub const MAX_GAINS: AdaptiveGains = AdaptiveGains {
    alpha: 0.02,
    beta: 0.02,
    gamma: 10_000.0,
    alpha_rot: 1.5,
    beta_rot: 1.0,
    gamma_rot: 100.0,
    max_lead_m: 0.02,
    max_lead_rad: 0.05,
    max_offset_m: 0.05,
    max_offset_rad: 0.5,
    rotation_follows: true,
    gentle: GentleParams {
        chatter_n: 10.0,
        min_speed_fraction: 1.0,
        slow_down_rate: 100.0,
        speed_up_rate: 100.0,
        govern_after_s: 2.0,
        stop_ramp_s: 2.0,
        stop_fraction: 1.0,
        stop_speed_fraction: 1.0,
        stop_after_s: 1.0,
        stop_lead_fraction: 1.0,
        approach_fraction: 1.0,
        lost_contact_motion_fraction: 1.0,
    },
};

impl AdaptiveGains {
    /// Each gain in [0, its [`MAX_GAINS`] bound].
    pub fn check_within_bounds(&self) -> Result<(), LimitError> {
        let b = &MAX_GAINS;
        for (name, value, max, unit) in [
            ("alpha", self.alpha, b.alpha, "m/(s·N)"),
            ("beta", self.beta, b.beta, "m/(s²·N)"),
            ("gamma", self.gamma, b.gamma, "1/m"),
            ("alpha_rot", self.alpha_rot, b.alpha_rot, "rad/(s·N·m)"),
            ("beta_rot", self.beta_rot, b.beta_rot, "rad/(s²·N·m)"),
            ("gamma_rot", self.gamma_rot, b.gamma_rot, "1/rad"),
            ("max_lead_m", self.max_lead_m, b.max_lead_m, "m"),
            ("max_lead_rad", self.max_lead_rad, b.max_lead_rad, "rad"),
            ("max_offset_m", self.max_offset_m, b.max_offset_m, "m"),
            ("max_offset_rad", self.max_offset_rad, b.max_offset_rad, "rad"),
            ("gentle.chatter_n", self.gentle.chatter_n, b.gentle.chatter_n, "N"),
            ("gentle.min_speed_fraction", self.gentle.min_speed_fraction, b.gentle.min_speed_fraction, "of the speed"),
            ("gentle.slow_down_rate", self.gentle.slow_down_rate, b.gentle.slow_down_rate, "1/s"),
            ("gentle.speed_up_rate", self.gentle.speed_up_rate, b.gentle.speed_up_rate, "1/s"),
            ("gentle.govern_after_s", self.gentle.govern_after_s, b.gentle.govern_after_s, "s"),
            ("gentle.stop_ramp_s", self.gentle.stop_ramp_s, b.gentle.stop_ramp_s, "s"),
            ("gentle.stop_fraction", self.gentle.stop_fraction, b.gentle.stop_fraction, "of the force"),
            ("gentle.stop_speed_fraction", self.gentle.stop_speed_fraction, b.gentle.stop_speed_fraction, "of the speed"),
            ("gentle.stop_after_s", self.gentle.stop_after_s, b.gentle.stop_after_s, "s"),
            ("gentle.stop_lead_fraction", self.gentle.stop_lead_fraction, b.gentle.stop_lead_fraction, "of the lead"),
            ("gentle.approach_fraction", self.gentle.approach_fraction, b.gentle.approach_fraction, "of the speed bound"),
            ("gentle.lost_contact_motion_fraction", self.gentle.lost_contact_motion_fraction, b.gentle.lost_contact_motion_fraction, "of the speed"),
        ] {
            within(name, value, max, unit, true)?;
        }
        Ok(())
    }
}

/// One exploitation of a contact constraint: move along `motion` while applying `force`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveTask {
    /// None: hold still (a hypothesis test).
    pub motion: Option<Direction>,
    /// m/s for a linear motion, rad/s for an angular one.
    pub speed: f64,
    /// None: compliant without a regulated force.
    pub force: Option<Direction>,
    /// N for a linear force, N·m for an angular one.
    pub force_magnitude: f64,
    /// Stop with [`Event::LengthLimit`] after this much progress along the motion (m or rad).
    pub max_length: f64,
    /// Stop with [`Event::Timeout`] after this long (s).
    pub max_duration: f64,
    pub thresholds: EventThresholds,
    pub gripper_width: f64,
    pub gripper_force: f64,
}

/// The controller; see the module docs.
#[derive(Debug, Clone)]
pub struct AdaptiveCompliant {
    task: AdaptiveTask,
    gains: AdaptiveGains,
    setpoint: Option<Isometry3<f64>>,
    start: Option<Isometry3<f64>>,
    estimate: Vector3<f64>,
    integral: Vector6<f64>,
    last_time: Option<f64>,
    monitor: EventMonitor,
    governor: ChatterGovernor,
    ramp: StopRamp,
    contact: ContactWatch,
    /// The speed this period (the task's, slowed by the governor and the contact watch) and the
    /// motion's time at the task's speed (s): the duration limit counts that, so a slowed motion
    /// may cover its length.
    speed: f64,
    nominal_time: f64,
}

impl AdaptiveCompliant {
    pub fn new(task: AdaptiveTask, gains: AdaptiveGains) -> Self {
        let estimate = task.motion.map_or_else(Vector3::zeros, |m| m.vector());
        let monitor = EventMonitor::new(task.thresholds);
        Self {
            task,
            gains,
            setpoint: None,
            start: None,
            estimate,
            integral: Vector6::zeros(),
            last_time: None,
            monitor,
            governor: ChatterGovernor::new(gains.gentle),
            ramp: StopRamp::new(gains.gentle),
            contact: ContactWatch::new(gains.gentle),
            speed: task.speed,
            nominal_time: 0.0,
        }
    }

    pub fn task(&self) -> &AdaptiveTask {
        &self.task
    }

    /// Current estimate of the admitted motion direction (base frame).
    pub fn direction_estimate(&self) -> Option<Direction> {
        self.task.motion.map(|m| if m.is_linear() { Direction::linear(self.estimate) } else { Direction::angular(self.estimate) })
    }

    pub fn monitor(&self) -> &EventMonitor {
        &self.monitor
    }

    /// Pose at the start and how far the hand has moved along the motion since (m or rad).
    pub fn progress(&self, pose: &Isometry3<f64>) -> f64 {
        match (self.start, self.task.motion) {
            (Some(start), Some(m)) => displacement_along(&start, pose, m.is_linear(), &self.estimate),
            _ => 0.0,
        }
    }

    pub fn setpoint(&self) -> Option<&Isometry3<f64>> {
        self.setpoint.as_ref()
    }

    /// The law (see the module docs) on the translation or the rotation block, in its compliant
    /// subspace `p`: the force error, its integral (kept), the correction `v_f`, and when the
    /// motion is in this block the motion along the estimate (fed forward in `twist` too) and the
    /// estimate turned. Returns the set point's velocity `v_ref`.
    fn law(&mut self, linear: bool, p: &Matrix3<f64>, error: &Vector6<f64>, dt: f64, twist: &mut Vector6<f64>) -> Vector3<f64> {
        let (g, speed) = (self.gains, self.speed);
        let (block, alpha, beta, gamma) = if linear { (0, g.alpha, g.beta, g.gamma) } else { (3, g.alpha_rot, g.beta_rot, g.gamma_rot) };
        let e = p * error.fixed_rows::<3>(block);
        let integral = p * (self.integral.fixed_rows::<3>(block).into_owned() + e * dt);
        self.integral.fixed_rows_mut::<3>(block).copy_from(&integral);
        let v_f = p * (e * alpha + integral * beta);
        // The runtime bounds how fast the force loop moves the set point: the speed at which the
        // hand meets a wall or a stop, whatever force the task asks for.
        let bound = if linear { RUNTIME_LIMITS.force_loop_speed } else { RUNTIME_LIMITS.force_loop_angular_speed };
        let bound = if self.task.force.is_some_and(|f| f.is_linear() == linear) { bound * self.contact.approach_fraction() } else { bound };
        let v_f = if v_f.norm() > bound { v_f * (bound / v_f.norm()) } else { v_f };
        let mut v_ref = -v_f;
        if self.task.motion.is_some_and(|m| m.is_linear() == linear) {
            v_ref += self.estimate * speed;
            twist.fixed_rows_mut::<3>(block).copy_from(&(self.estimate * speed));
            let turned = self.estimate - p * v_f * (gamma * speed * dt);
            if turned.norm() > 1e-9 {
                self.estimate = turned.normalize();
            }
        }
        v_ref
    }
}

/// The speed along the regulated force (m/s, rad/s) above which the hand goes with it.
const GIVING_WAY_M_S: f64 = 0.005;
const GIVING_WAY_RAD_S: f64 = 0.05;

/// The force direction whose giving way is a constraint change: across the motion when both are
/// of one kind (motion along the force is just the motion), none when hardly any is left.
fn watched_force(task: &AdaptiveTask) -> Option<(bool, Vector3<f64>)> {
    let f = task.force?;
    let v = match task.motion {
        Some(m) if m.is_linear() == f.is_linear() => f.vector() - m.vector() * f.vector().dot(&m.vector()),
        _ => f.vector(),
    };
    (v.norm() > 0.2).then(|| (f.is_linear(), v.normalize()))
}

fn projector(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() - v * v.transpose()
}

impl Controller<EeState, EeCommand> for AdaptiveCompliant {
    fn tick(&mut self, state: &EeState) -> Control<EeCommand> {
        let start_pose = *self.start.get_or_insert(state.pose);
        let dt = self.last_time.map_or(0.0, |t| (state.time - t).max(0.0));
        self.last_time = Some(state.time);
        let task = self.task;
        let g = self.gains;
        let linear_motion = task.motion.filter(|m| m.is_linear());

        // The regulated force lives across the motion: a component along it would only push the
        // motion on.
        let keep = self.ramp.fraction();
        let mut desired = task.force.map_or_else(Vector6::zeros, |f| f.wrench(task.force_magnitude));
        if let Some(m) = task.motion {
            let block = if m.is_linear() { 0 } else { 3 };
            let along = m.vector() * desired.fixed_rows::<3>(block).dot(&m.vector());
            let across = desired.fixed_rows::<3>(block) - along;
            desired.fixed_rows_mut::<3>(block).copy_from(&across);
        }
        desired *= keep;
        // Out of contact across the motion (the wall it pressed gave way: a junction, a notch),
        // the motion slows and its lead shrinks, so the force carries the hand across before the
        // motion carries it past, and the set point follows slowly, so the hand lands softly.
        let magnitude_squared = desired.norm_squared();
        let (measured, giving_way) = if magnitude_squared > 1e-12 {
            let along_force = state.twist.dot(&desired) / magnitude_squared.sqrt();
            let moving = if task.force.is_some_and(|f| f.is_linear()) { GIVING_WAY_M_S } else { GIVING_WAY_RAD_S };
            (state.applied.dot(&desired) / magnitude_squared, along_force > moving)
        } else {
            (1.0, false)
        };
        self.contact.update(measured, giving_way, dt);
        let contact = self.contact.motion_fraction();

        // Linear motions only: a drawer handle's turn chattered as much at a fifth of its speed
        // (its grip, not its speed, made it). Not while the step starts (its force builds up and
        // the stall window needs the speed).
        let governed = linear_motion.is_some() && self.nominal_time >= g.gentle.govern_after_s;
        let fraction = contact * if governed { self.governor.update(state.applied.fixed_rows::<3>(0).norm(), dt) } else { 1.0 };
        self.speed = task.speed * fraction;
        self.nominal_time += fraction * dt;

        // Events first: a controller that stops sends nothing more.
        let motion = task.motion.map(|m| (m.is_linear(), self.estimate, self.speed));
        let input = MonitorInput {
            time: state.time,
            pose: &state.pose,
            applied: &state.applied,
            motion,
            initial_motion: task.motion.map(|m| m.vector()),
            force: watched_force(&task),
        };
        if let Some(event) = self.monitor.update(&input) {
            return Control::Stop(event);
        }
        if self.nominal_time >= task.max_duration {
            return Control::Stop(Event::Timeout);
        }
        if let Some(m) = task.motion {
            if displacement_along(&start_pose, &state.pose, m.is_linear(), &self.estimate) >= task.max_length {
                return Control::Stop(Event::LengthLimit);
            }
        }

        let error = state.applied - desired;
        let angular_motion = task.motion.filter(|m| !m.is_linear());
        let linear_force = task.force.is_some_and(|f| f.is_linear());
        let angular_force = task.force.filter(|f| !f.is_linear());

        let mut setpoint = *self.setpoint.get_or_insert(state.pose);
        let mut twist = Vector6::zeros();

        // Translation.
        let p_lin = match (linear_motion, linear_force) {
            (Some(_), _) => projector(&self.estimate),
            (None, true) => Matrix3::identity(),
            (None, false) => Matrix3::zeros(),
        };
        let v_ref = self.law(true, &p_lin, &error, dt, &mut twist);
        setpoint.translation.vector += v_ref * dt;
        // Bound the set point's lead along the motion and its offset across it.
        let offset = setpoint.translation.vector - state.pose.translation.vector;
        let (along, across) = match linear_motion {
            Some(_) => (self.estimate * offset.dot(&self.estimate), offset - self.estimate * offset.dot(&self.estimate)),
            None => (Vector3::zeros(), offset),
        };
        let lead = along.dot(&self.estimate);
        // A stop: the hand still along the motion under the full lead's push, once the step is
        // under way; it lasts until the hand moves again.
        let under_way = self.nominal_time >= g.gentle.stop_after_s;
        let (gs, speed) = (g.gentle, task.speed);
        let stop_of = |block: usize, estimate: &Vector3<f64>, lead_fraction: f64| {
            let v = state.twist.fixed_rows::<3>(block).dot(estimate);
            (under_way && v < gs.stop_speed_fraction * speed && lead_fraction >= gs.stop_lead_fraction, v > 3.0 * gs.stop_speed_fraction * speed)
        };
        let (mut stopped, mut moving) = if linear_motion.is_some() { stop_of(0, &self.estimate, lead / g.max_lead_m) } else { (false, false) };
        let max_lead = g.max_lead_m * keep * contact;
        let along = if lead > max_lead {
            // Blocked: no feed-forward velocity either, or damping would push on.
            twist.fixed_rows_mut::<3>(0).fill(0.0);
            self.estimate * max_lead
        } else {
            along
        };
        let across = if across.norm() > g.max_offset_m { across * (g.max_offset_m / across.norm()) } else { across };
        if linear_motion.is_some() || linear_force {
            setpoint.translation.vector = state.pose.translation.vector + along + across;
        }

        // Rotation.
        // A linear motion lets the hand's orientation follow the mechanism (an arc turns it);
        // holding still keeps it.
        let p_ang = match (angular_motion, angular_force) {
            (Some(_), _) => projector(&self.estimate),
            (None, Some(f)) => f.vector() * f.vector().transpose(),
            (None, None) if linear_motion.is_some() && g.rotation_follows => Matrix3::identity(),
            (None, None) => Matrix3::zeros(),
        };
        let w_ref = self.law(false, &p_ang, &error, dt, &mut twist);
        if p_ang != Matrix3::zeros() {
            setpoint.rotation = UnitQuaternion::from_scaled_axis(w_ref * dt) * setpoint.rotation;
            let offset = (setpoint.rotation * state.pose.rotation.inverse()).scaled_axis();
            let axis = angular_motion.map(|_| self.estimate);
            let along = axis.map_or(0.0, |a| offset.dot(&a));
            let across = axis.map_or(offset, |a| offset - a * along);
            if angular_motion.is_some() {
                (stopped, moving) = stop_of(3, &self.estimate, along / g.max_lead_rad);
            }
            let max_lead = g.max_lead_rad * keep * if angular_motion.is_some() { contact } else { 1.0 };
            if along > max_lead {
                twist.fixed_rows_mut::<3>(3).fill(0.0);
            }
            let along = along.min(max_lead);
            let across = if across.norm() > g.max_offset_rad { across * (g.max_offset_rad / across.norm()) } else { across };
            let bounded = axis.map_or(Vector3::zeros(), |a| a * along) + across;
            setpoint.rotation = UnitQuaternion::from_scaled_axis(bounded) * state.pose.rotation;
        }
        self.ramp.update(stopped, moving, dt);
        self.setpoint = Some(setpoint);
        Control::Command(EeCommand { setpoint, twist, wrench: desired, gripper_width: task.gripper_width, gripper_force: task.gripper_force })
    }
}

/// A unit vector helper for callers building tasks.
pub fn unit(v: Vector3<f64>) -> Unit<Vector3<f64>> {
    Unit::new_normalize(v)
}
