//! The runtime's own limits, like libfranka's reflexes: a policy file or an argument may lower
//! them, never raise them. Values above them are refused when they are loaded (the checks here,
//! [`crate::AdaptiveGains::check_within_bounds`], and `ec_augment::Policy::parse` for a step's
//! thresholds),
//! and every controller's [`crate::EventMonitor`] aborts when the applied wrench, filtered with
//! `filter_s`, passes `force_n` or `torque_nm`, whatever its own thresholds say.
//!
//! A leaf module: the controllers read it, it reads none of them.

/// The limits every controller runs under (see [`RUNTIME_LIMITS`]).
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
}

/// Force and torque as a Panda's default collision reflexes for this work; the speeds are the
/// range the adaptive controller was shown stable in on the test plants (`tests/adaptive.rs`: at
/// these bounds and [`crate::adaptive::MAX_GAINS`], the narrow passage is entered and a wall push
/// is regulated). A 30 N push against a wall with the force loop at 0.12 m/s overshot to 35.6 N
/// filtered; at 0.03 m/s it stays ≤ 32 N.
pub const RUNTIME_LIMITS: RuntimeLimits = RuntimeLimits {
    force_n: 30.0,
    torque_nm: 4.0,
    filter_s: 0.02,
    linear_speed: 0.1,
    angular_speed: 1.0,
    force_loop_speed: 0.03,
    force_loop_angular_speed: 0.5,
};

/// A value outside the runtime's limits: the field, the value and the allowed range.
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

/// `value` finite, in (0, max] — or [0, max] with `zero_ok`.
pub fn within(field: &str, value: f64, max: f64, unit: &str, zero_ok: bool) -> Result<(), LimitError> {
    let low_ok = if zero_ok { value >= 0.0 } else { value > 0.0 };
    if value.is_finite() && low_ok && value <= max {
        return Ok(());
    }
    let low = if zero_ok { "0" } else { "above 0" };
    Err(LimitError { field: field.into(), value, bound: format!("{low} to {max} {unit}").trim_end().to_string() })
}

impl RuntimeLimits {
    /// A compliant motion's speed and the force (linear) or torque it regulates.
    pub fn check_step(&self, linear: bool, speed: f64, force_linear: bool, force_magnitude: f64) -> Result<(), LimitError> {
        let (max_speed, speed_unit) = if linear { (self.linear_speed, "m/s") } else { (self.angular_speed, "rad/s") };
        within("speed", speed, max_speed, speed_unit, false)?;
        let (max_force, force_unit) = if force_linear { (self.force_n, "N") } else { (self.torque_nm, "N·m") };
        within("force_magnitude", force_magnitude, max_force, force_unit, true)
    }
}
