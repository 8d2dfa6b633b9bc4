//! Safety limits applied to every command before it leaves the controller.

use crate::robot::{JointVector, RobotModel, ARM_DOF};

/// Why a command was altered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyFlags {
    /// Some input was NaN or infinite: the command was replaced by a damping-only torque.
    pub non_finite: bool,
    /// At least one torque hit its effort limit.
    pub torque_clamped: bool,
    /// At least one torque change hit the rate limit.
    pub rate_limited: bool,
    /// A joint is beyond its soft limit and a repulsive torque was added.
    pub joint_limit: bool,
}

/// Clamps torques to the URDF effort limits and to a torque rate (as Franka's 1000 N·m/s),
/// pushes back near joint limits, and never lets a non-finite value through.
#[derive(Debug, Clone)]
pub struct TorqueGuard {
    effort: JointVector,
    lower: JointVector,
    upper: JointVector,
    /// Maximum torque change per tick (N·m).
    max_delta: f64,
    /// Width of the soft joint-limit zone (rad) and its stiffness (N·m/rad).
    limit_margin: f64,
    limit_stiffness: f64,
    last: JointVector,
}

impl TorqueGuard {
    pub fn new(model: &RobotModel, dt: f64) -> Self {
        let limits = model.joint_limits();
        Self {
            effort: JointVector::from_fn(|i, _| limits[i].effort),
            lower: JointVector::from_fn(|i, _| limits[i].lower),
            upper: JointVector::from_fn(|i, _| limits[i].upper),
            max_delta: 1000.0 * dt,
            limit_margin: 0.05,
            limit_stiffness: 50.0,
            last: JointVector::zeros(),
        }
    }

    /// Filters `tau` for the robot at `q`, `dq`. The result is always finite.
    pub fn apply(&mut self, tau: &JointVector, q: &JointVector, dq: &JointVector) -> (JointVector, SafetyFlags) {
        let mut flags = SafetyFlags::default();
        let mut out = if tau.iter().all(|v| v.is_finite()) {
            *tau
        } else {
            flags.non_finite = true;
            if dq.iter().all(|v| v.is_finite()) {
                -dq * 5.0
            } else {
                JointVector::zeros()
            }
        };
        for i in 0..ARM_DOF {
            if q[i].is_finite() {
                let below = self.lower[i] + self.limit_margin - q[i];
                let above = q[i] - (self.upper[i] - self.limit_margin);
                if below > 0.0 {
                    out[i] += self.limit_stiffness * below;
                    flags.joint_limit = true;
                } else if above > 0.0 {
                    out[i] -= self.limit_stiffness * above;
                    flags.joint_limit = true;
                }
            }
            let delta = out[i] - self.last[i];
            if delta.abs() > self.max_delta {
                out[i] = self.last[i] + self.max_delta.copysign(delta);
                flags.rate_limited = true;
            }
            if out[i].abs() > self.effort[i] {
                out[i] = self.effort[i].copysign(out[i]);
                flags.torque_clamped = true;
            }
        }
        debug_assert!(out.iter().all(|v| v.is_finite()));
        self.last = out;
        (out, flags)
    }

    /// Forgets the previous command (start of a new session: the robot starts at zero torque).
    pub fn reset(&mut self) {
        self.last = JointVector::zeros();
    }
}

/// The runtime's own limits, like libfranka's reflexes: a policy file or an argument may lower
/// them, never raise them. Values above them are refused when they are loaded
/// ([`RuntimeLimits::check_gains`], [`RuntimeLimits::check_step`], [`RuntimeLimits::check_thresholds`]),
/// and every controller's [`crate::EventMonitor`] aborts when the applied wrench, filtered with
/// `filter_s`, passes `force_n` or `torque_nm`, whatever its own thresholds say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RuntimeLimits {
    /// Filtered applied force (N) and torque (N·m).
    pub force_n: f64,
    pub torque_nm: f64,
    /// The time constant of the guard's wrench filter (s): it ignores impacts of a few ms.
    pub filter_s: f64,
    /// Speed of a compliant motion (m/s, rad/s).
    pub linear_speed: f64,
    pub angular_speed: f64,
    /// How fast the adaptive controller's force loop may move its set point (m/s, rad/s): the
    /// speed at which a hand pushed by a force meets a wall or a stop.
    pub force_loop_speed: f64,
    pub force_loop_angular_speed: f64,
    /// The largest adaptive gains (each field an upper bound; all must be ≥ 0).
    pub gains: crate::AdaptiveGains,
}

/// The limits every controller runs under. Force and torque as a Panda's default collision
/// reflexes for this work; the speeds and gains are the range the adaptive controller was shown
/// stable in on the test plants (`tests/adaptive.rs`: at these bounds against a stiff wall and
/// along a stiff channel): 5× the tuned gains, a set-point lead that the impedance turns into at
/// most the force and torque limits (1500 N/m × 20 mm = 30 N; 80 N·m/rad × 0.05 rad = 4 N·m).
pub const RUNTIME_LIMITS: RuntimeLimits = RuntimeLimits {
    force_n: 30.0,
    torque_nm: 4.0,
    filter_s: 0.02,
    linear_speed: 0.1,
    angular_speed: 1.0,
    force_loop_speed: 0.03,
    force_loop_angular_speed: 0.5,
    gains: crate::AdaptiveGains {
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
    },
};

/// A value outside the runtime's limits: the field, the value and the limit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is outside the runtime's limit ({bound}); a file or an argument may only lower the runtime's limits")]
pub struct LimitError {
    pub field: String,
    pub value: f64,
    pub bound: String,
}

impl LimitError {
    /// The message without the field's name.
    pub fn reason(&self) -> String {
        format!("{} is outside the runtime's limit ({}); a file or an argument may only lower the runtime's limits", self.value, self.bound)
    }
}

fn within(field: &str, value: f64, max: f64, unit: &str, zero_ok: bool) -> Result<(), LimitError> {
    let low_ok = if zero_ok { value >= 0.0 } else { value > 0.0 };
    if value.is_finite() && low_ok && value <= max {
        return Ok(());
    }
    let low = if zero_ok { "0" } else { "above 0" };
    Err(LimitError { field: field.into(), value, bound: format!("{low} to {max} {unit}").trim_end().to_string() })
}

impl RuntimeLimits {
    /// The adaptive gains: each in [0, its bound].
    pub fn check_gains(&self, g: &crate::AdaptiveGains) -> Result<(), LimitError> {
        let b = &self.gains;
        for (name, value, max, unit) in [
            ("alpha", g.alpha, b.alpha, "m/(s·N)"),
            ("beta", g.beta, b.beta, "m/(s²·N)"),
            ("gamma", g.gamma, b.gamma, "1/m"),
            ("alpha_rot", g.alpha_rot, b.alpha_rot, "rad/(s·N·m)"),
            ("beta_rot", g.beta_rot, b.beta_rot, "rad/(s²·N·m)"),
            ("gamma_rot", g.gamma_rot, b.gamma_rot, "1/rad"),
            ("max_lead_m", g.max_lead_m, b.max_lead_m, "m"),
            ("max_lead_rad", g.max_lead_rad, b.max_lead_rad, "rad"),
            ("max_offset_m", g.max_offset_m, b.max_offset_m, "m"),
            ("max_offset_rad", g.max_offset_rad, b.max_offset_rad, "rad"),
        ] {
            within(name, value, max, unit, true)?;
        }
        Ok(())
    }

    /// A compliant motion's speed and the force (linear) or torque it regulates.
    pub fn check_step(&self, linear: bool, speed: f64, force_linear: bool, force_magnitude: f64) -> Result<(), LimitError> {
        let (max_speed, speed_unit) = if linear { (self.linear_speed, "m/s") } else { (self.angular_speed, "rad/s") };
        within("speed", speed, max_speed, speed_unit, false)?;
        let (max_force, force_unit) = if force_linear { (self.force_n, "N") } else { (self.torque_nm, "N·m") };
        within("force_magnitude", force_magnitude, max_force, force_unit, true)
    }

    /// An event monitor's safety thresholds (and the contact watch's levels).
    pub fn check_thresholds(&self, t: &crate::EventThresholds) -> Result<(), LimitError> {
        within("thresholds.force_limit_n", t.force_limit_n, self.force_n, "N", false)?;
        within("thresholds.torque_limit_nm", t.torque_limit_nm, self.torque_nm, "N·m", false)?;
        for (name, value) in [
            ("thresholds.force_filter_s", t.force_filter_s),
            ("thresholds.min_duration_s", t.min_duration_s),
            ("thresholds.settle_s", t.settle_s),
            ("thresholds.stall_window_s", t.stall_window_s),
        ] {
            within(name, value, 10.0, "s", true)?;
        }
        if let Some(c) = &t.contact {
            within("thresholds.contact.gain_n", c.gain_n, self.force_n, "N", true)?;
            within("thresholds.contact.lose_n", c.lose_n, self.force_n, "N", true)?;
        }
        Ok(())
    }
}
