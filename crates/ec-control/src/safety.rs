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
