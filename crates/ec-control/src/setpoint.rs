//! Set-point generation: a minimum-jerk pose interpolation from a start pose to a goal.

use nalgebra::{Isometry3, Translation3};

/// Minimum-jerk interpolation in position and slerp in orientation, with one duration chosen from
/// peak speed limits.
#[derive(Debug, Clone, Copy)]
pub struct MinJerkPose {
    start: Isometry3<f64>,
    goal: Isometry3<f64>,
    duration: f64,
}

impl MinJerkPose {
    /// Peak translational speed `max_speed` (m/s) and rotational speed `max_angular_speed` (rad/s);
    /// the minimum-jerk profile peaks at 1.875× its mean speed.
    pub fn new(start: Isometry3<f64>, goal: Isometry3<f64>, max_speed: f64, max_angular_speed: f64) -> Self {
        let distance = (goal.translation.vector - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&goal.rotation);
        let duration = (1.875 * distance / max_speed).max(1.875 * angle / max_angular_speed).max(0.2);
        Self { start, goal, duration }
    }

    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn goal(&self) -> &Isometry3<f64> {
        &self.goal
    }

    /// Set point at time `t` (s) since the start.
    pub fn at(&self, t: f64) -> Isometry3<f64> {
        let tau = (t / self.duration).clamp(0.0, 1.0);
        let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let p = self.start.translation.vector.lerp(&self.goal.translation.vector, s);
        let r = self.start.rotation.slerp(&self.goal.rotation, s);
        Isometry3::from_parts(Translation3::from(p), r)
    }
}
