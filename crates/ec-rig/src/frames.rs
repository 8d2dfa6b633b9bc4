//! The robot model with the frames every part of the runtime uses (sessions, the demonstrator,
//! recordings, trials), and the wrist sensor's load.

use ec_control::{EndEffectorFrames, RobotModel, ToolLoad};
use nalgebra::Isometry3;

pub const TCP_FRAME: &str = "panda_hand_tcp";
pub const SENSOR_FRAME: &str = "panda_ft_sensor";
pub const CAMERA_FRAME: &str = "panda_camera_optical_frame";
pub const BASE_FRAME: &str = "panda_link0";

/// The robot model with the frames every session uses, and the wrist-sensor load.
pub struct RobotFrames {
    pub model: RobotModel,
    pub tcp: ec_control::FrameId,
    pub camera: ec_control::FrameId,
    pub sensor: ec_control::FrameId,
    pub load: ToolLoad,
}

impl RobotFrames {
    pub fn load(urdf: &std::path::Path) -> anyhow::Result<Self> {
        let model = RobotModel::from_urdf_file(urdf, TCP_FRAME)?;
        let tcp = model.frame(TCP_FRAME)?;
        let camera = model.frame(CAMERA_FRAME)?;
        let (sensor, load) = ToolLoad::from_model(&model, SENSOR_FRAME)?;
        Ok(Self { model, tcp, camera, sensor, load })
    }

    pub fn tcp_pose(&self, state: &ec_control::ArmState) -> Isometry3<f64> {
        self.model.forward_kinematics(&state.q, self.tcp, 0.5 * state.gripper_width)
    }

    pub fn camera_pose(&self, state: &ec_control::ArmState) -> Isometry3<f64> {
        self.model.forward_kinematics(&state.q, self.camera, 0.5 * state.gripper_width)
    }

    /// Wrench the environment exerts on the hand (base frame, about the sensor origin).
    pub fn external_wrench(&self, state: &ec_control::ArmState) -> nalgebra::Vector6<f64> {
        let sensor_pose = self.model.forward_kinematics(&state.q, self.sensor, 0.5 * state.gripper_width);
        self.load.external_wrench(&state.wrench_sensor, &sensor_pose)
    }

    /// What the Cartesian adapter ([`ec_control::ArmEndEffector`]) needs.
    pub fn end_effector(&self) -> EndEffectorFrames {
        EndEffectorFrames { tcp: self.tcp, sensor: self.sensor, load: self.load }
    }
}
