//! Set-point generation: a minimum-jerk pose interpolation from a start pose to a goal.

use nalgebra::{Isometry3, Translation3, Vector6};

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

    /// Set-point twist (linear, angular; base frame) at time `t`, the derivative of [`Self::at`].
    pub fn velocity_at(&self, t: f64) -> Vector6<f64> {
        if !(0.0..self.duration).contains(&t) {
            return Vector6::zeros();
        }
        let tau = t / self.duration;
        let ds = 30.0 * tau * tau * (1.0 - tau).powi(2) / self.duration;
        let linear = (self.goal.translation.vector - self.start.translation.vector) * ds;
        let angular = (self.goal.rotation * self.start.rotation.inverse()).scaled_axis() * ds;
        let mut out = Vector6::zeros();
        out.fixed_rows_mut::<3>(0).copy_from(&linear);
        out.fixed_rows_mut::<3>(3).copy_from(&angular);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn velocity_is_the_derivative_of_the_pose() {
        let start = Isometry3::identity();
        let goal = Isometry3::from_parts(Translation3::new(0.1, -0.2, 0.05), UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7));
        let traj = MinJerkPose::new(start, goal, 0.25, 1.0);
        let h = 1e-6;
        for i in 1..10 {
            let t = traj.duration() * i as f64 / 10.0;
            let (a, b) = (traj.at(t), traj.at(t + h));
            let v = traj.velocity_at(t);
            let lin = (b.translation.vector - a.translation.vector) / h;
            let ang = (b.rotation * a.rotation.inverse()).scaled_axis() / h;
            assert!((lin - v.fixed_rows::<3>(0)).norm() < 1e-5);
            assert!((ang - v.fixed_rows::<3>(3)).norm() < 1e-5);
        }
        assert_eq!(traj.at(traj.duration() + 1.0), goal);
        assert!(traj.duration() >= 1.875 * 0.229 / 0.25);
    }
}
