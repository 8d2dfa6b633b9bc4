//! Wrist force/torque compensation: removes the weight of the hand from the raw sensor reading.

use nalgebra::{Isometry3, Vector3, Vector6};

use crate::robot::{FrameId, ModelError, RobotModel};

pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Mass and centre of mass (sensor frame) of everything the wrist sensor carries.
#[derive(Debug, Clone, Copy)]
pub struct ToolLoad {
    pub mass: f64,
    pub com: Vector3<f64>,
}

impl ToolLoad {
    /// The load below `sensor_frame` as the URDF describes it (fingers half open).
    pub fn from_model(model: &RobotModel, sensor_frame: &str) -> Result<(FrameId, Self), ModelError> {
        let frame = model.frame(sensor_frame)?;
        let (mass, com) = model.subtree_mass(frame, 0.02);
        Ok((frame, Self { mass, com }))
    }

    /// Wrench (force, torque) the environment applies to the hand, in the base frame, about the
    /// sensor origin. `raw` is the sensor reading in its own frame (the wrench the flange exerts
    /// on the hand), `sensor_pose` the sensor frame in the base frame.
    pub fn external_wrench(&self, raw: &Vector6<f64>, sensor_pose: &Isometry3<f64>) -> Vector6<f64> {
        // Quasi-static balance of the hand: flange + weight + environment = 0.
        let r = sensor_pose.rotation;
        let weight_sensor = r.inverse() * (GRAVITY * self.mass);
        let force = -raw.fixed_rows::<3>(0) - weight_sensor;
        let torque = -raw.fixed_rows::<3>(3) - self.com.cross(&weight_sensor);
        let mut out = Vector6::zeros();
        out.fixed_rows_mut::<3>(0).copy_from(&(r * force));
        out.fixed_rows_mut::<3>(3).copy_from(&(r * torque));
        out
    }
}
