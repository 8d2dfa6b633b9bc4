//! A recorded demonstration: the end-effector path with the forces, base frame.

use nalgebra::{Isometry3, Vector6};
use serde::{Deserialize, Serialize};

/// One sample of a demonstrated end-effector trajectory, base frame.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct DemoSample {
    pub time: f64,
    pub pose: Isometry3<f64>,
    /// Wrench the environment exerts on the hand (force, torque), base frame; the demonstrator
    /// applied the opposite.
    pub wrench: Vector6<f64>,
    pub gripper_width: f64,
}

/// A recorded demonstration: the end-effector path with forces.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Demonstration {
    pub samples: Vec<DemoSample>,
}

impl Demonstration {
    /// Length of the end-effector path (m).
    pub fn path_length(&self) -> f64 {
        self.samples.windows(2).map(|w| (w[1].pose.translation.vector - w[0].pose.translation.vector).norm()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn path_length_sums_segments() {
        let at = |x: f64, y: f64| DemoSample {
            time: 0.0,
            pose: Isometry3::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::identity()),
            wrench: Vector6::zeros(),
            gripper_width: 0.0,
        };
        let demo = Demonstration { samples: vec![at(0.0, 0.0), at(0.3, 0.0), at(0.3, 0.4)] };
        assert!((demo.path_length() - 0.7).abs() < 1e-12);
    }
}
