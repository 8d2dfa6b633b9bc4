//! Messages between the runtime and the sidecar, defined once here (`#[repr(C)]`, explicit
//! iceoryx2 type names) and mirrored by `ctypes.Structure`s in `py/perception/ec_perception/messages.py`.
//! `ec msg layout` prints the whole contract ([`contract`]: layouts, constants, service names and
//! the sensor-block order); a test compares every part of it with the Python mirror.

use ec_augment::demonstrator::{MechanismKind, MechanismTruth};
use iceoryx2::prelude::ZeroCopySend;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;

pub const ARM_DOF: usize = 7;
pub const IMAGE_WIDTH: usize = 320;
pub const IMAGE_HEIGHT: usize = 240;

/// A module of the constants one message field carries, and `GROUP`: the field, whether the values
/// are bits, each name with its value (the message contract lists them from here).
macro_rules! field_constants {
    ($(#[$doc:meta])* $module:ident for $field:literal, bits: $bits:literal { $($(#[$cdoc:meta])* $name:ident = $value:literal,)* }) => {
        $(#[$doc])*
        pub mod $module {
            $($(#[$cdoc])* pub const $name: u32 = $value;)*
            /// The field, whether the values are bits, every (name, value).
            pub const GROUP: (&str, bool, &[(&str, u32)]) = ($field, $bits, &[$((stringify!($name), $name)),*]);
        }
    };
}

field_constants! {
    /// `JointCommand::kind` values.
    command_kind for "ec::JointCommand.kind", bits: false {
        /// Apply the torques and advance the simulation one control period.
        STEP = 0,
        /// Echo the state without stepping (round-trip measurement).
        PING = 1,
        /// Reset the world to its initial state.
        RESET = 2,
        /// Leave cleanly.
        SHUTDOWN = 3,
        /// Rebuild the world in place from the `LOAD_SCENE` scene command sent just before it
        /// (scene, seed): the answer is the new world's first state, the same as a fresh sidecar's.
        LOAD = 4,
    }
}

field_constants! {
    /// `JointCommand::flags` bits.
    command_flags for "ec::JointCommand.flags", bits: true {
        /// Render the wrist camera after the step and publish a `CameraFrame` before the state.
        RENDER = 1,
        /// Publish the simulator's privileged truth (`PrivilegedState`) before the state.
        PRIVILEGED = 2,
        /// The detect request (with `RENDER`): run the sidecar's detector on the frame it just
        /// rendered and publish `Detections` before the state. The step waits for the detector
        /// (lockstep), so results do not depend on CPU speed.
        DETECT = 4,
        /// With `PING`: render the third-person view of the scene (a fixed camera over the table,
        /// for the reports' clips, never for the robot) and publish it as a `CameraFrame` before
        /// the state. Nothing steps; the physics is untouched.
        VIEW = 8,
    }
}

field_constants! {
    /// `Detections::status` values.
    detections_status for "ec::Detections.status", bits: false {
        OK = 0,
        /// The sidecar was started without a model (`--model`).
        NO_MODEL = 1,
        /// The detector raised; the sidecar's log says why.
        FAILED = 2,
    }
}

/// Most boxes one `Detections` carries (best score first).
pub const MAX_DETECTIONS: usize = 8;

field_constants! {
    /// `SceneCommand::kind` values.
    scene_kind for "ec::SceneCommand.kind", bits: false {
        /// Move the mechanism's base by (dx, dy, dyaw) over `duration` seconds of simulated time,
        /// linearly, starting with the next step (a person nudging the lock while the robot approaches).
        MOVE_BASE = 1,
        /// The scene (`name`, NUL-padded) and `seed` the next `LOAD` command builds.
        LOAD_SCENE = 2,
    }
}

/// Channels of one session; the iceoryx2 service of a channel is `<prefix>/<channel>`
/// ([`service_name`]).
pub mod channel {
    /// `JointCommand`, runtime → sidecar.
    pub const COMMAND: &str = "command";
    /// `RobotState`, sidecar → runtime.
    pub const STATE: &str = "state";
    /// `CameraFrame`, sidecar → runtime.
    pub const CAMERA: &str = "camera";
    /// `PrivilegedState`, sidecar → runtime.
    pub const PRIVILEGED: &str = "privileged";
    /// `SceneCommand`, runtime → sidecar.
    pub const SCENE: &str = "scene";
    /// `Detections`, sidecar → runtime.
    pub const DETECTIONS: &str = "detections";
}

/// The iceoryx2 service name of `channel` in the session named `prefix` (mirrored by
/// `service_names()` in `messages.py`).
pub fn service_name(prefix: &str, channel: &str) -> String {
    format!("{prefix}/{channel}")
}

/// Runtime → sidecar, any time: changes to the world that are not robot commands.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("ec::SceneCommand")]
pub struct SceneCommand {
    pub seq: u64,
    pub kind: u32,
    pub reserved: u32,
    /// Base displacement in the robot base frame (m) and about the vertical (rad).
    pub dx: f64,
    pub dy: f64,
    pub dyaw: f64,
    /// Seconds of simulated time over which the motion happens.
    pub duration: f64,
    /// `LOAD_SCENE`: the scene's seed and its name (UTF-8, NUL-padded).
    pub seed: u64,
    pub name: [u8; SCENE_NAME_BYTES],
}

/// Longest scene name a `LOAD_SCENE` command carries (bytes).
pub const SCENE_NAME_BYTES: usize = 128;

impl Default for SceneCommand {
    fn default() -> Self {
        Self { seq: 0, kind: 0, reserved: 0, dx: 0.0, dy: 0.0, dyaw: 0.0, duration: 0.0, seed: 0, name: [0; SCENE_NAME_BYTES] }
    }
}

field_constants! {
    /// `PrivilegedState::kind` values.
    mechanism_kind for "ec::PrivilegedState.kind", bits: false {
        NONE = 0,
        LOCK = 1,
        DRAWER = 2,
    }
}

field_constants! {
    /// `PrivilegedState::finger_contacts` bits.
    finger_contact for "ec::PrivilegedState.finger_contacts", bits: true {
        /// The left finger touches the grasped part.
        LEFT = 1,
        /// The right finger touches the grasped part.
        RIGHT = 2,
    }
}

field_constants! {
    /// `RobotState::status` values.
    state_status for "ec::RobotState.status", bits: false {
        OK = 0,
        /// The simulation diverged (MuJoCo warning); the state is the last good one.
        SIM_UNSTABLE = 1,
        /// The command could not be applied (non-finite torque reached the sidecar).
        BAD_COMMAND = 2,
    }
}

/// Runtime → sidecar, once per control tick.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ec::JointCommand")]
pub struct JointCommand {
    pub seq: u64,
    pub kind: u32,
    pub flags: u32,
    /// Joint torques on top of the robot's own gravity compensation (N·m).
    pub tau: [f64; ARM_DOF],
    /// Target finger distance (m).
    pub gripper_width: f64,
    /// Maximum grasp force (N).
    pub gripper_force: f64,
}

/// `RobotState` fields the sidecar fills from MuJoCo's `sensordata` with one copy: contiguous, in
/// the order of the sidecar's sensors (`world.py`), all `f64`.
pub const SENSOR_BLOCK: [&str; 5] = ["q", "dq", "tau_measured", "wrench_sensor", "gripper_width"];
/// Number of `f64`s in [`SENSOR_BLOCK`].
pub const SENSOR_BLOCK_LEN: usize = 3 * ARM_DOF + 6 + 1;

/// Sidecar → runtime, once per command.
///
/// The fields of [`SENSOR_BLOCK`] (`q` through `gripper_width`) are contiguous and in the order of
/// the sidecar's MuJoCo sensors, so the sidecar fills them with one copy.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ec::RobotState")]
pub struct RobotState {
    /// `seq` of the command this state answers.
    pub seq: u64,
    /// Simulation steps since the last reset.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    pub q: [f64; ARM_DOF],
    pub dq: [f64; ARM_DOF],
    /// Torques the joint motors applied during the last period, after the robot's limits (N·m,
    /// gravity compensation excluded).
    pub tau_measured: [f64; ARM_DOF],
    /// Wrist F/T in the sensor frame (`panda_ft_sensor`): force (N) and torque (N·m, about the
    /// sensor origin) the flange exerts on the hand. At rest this carries the hand's weight.
    pub wrench_sensor: [f64; 6],
    /// Finger distance (m).
    pub gripper_width: f64,
    /// Coriolis and centrifugal torques c(q, q̇) (N·m).
    pub coriolis: [f64; ARM_DOF],
    pub status: u32,
    /// Sequence number of the latest published camera frame (0 = none yet).
    pub frame_seq: u32,
}

/// Sidecar → runtime, on request: the eye-in-hand RGB-D image (depth registered to colour).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("ec::CameraFrame")]
pub struct CameraFrame {
    pub frame_seq: u64,
    pub step: u64,
    pub time: f64,
    /// Pinhole intrinsics (px).
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major RGB8.
    pub rgb: [u8; IMAGE_WIDTH * IMAGE_HEIGHT * 3],
    /// Row-major metric depth along the optical axis (m).
    pub depth: [f32; IMAGE_WIDTH * IMAGE_HEIGHT],
}

/// Sidecar → runtime, on a detect request: the detector's boxes on camera frame `frame_seq`.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ec::Detections")]
pub struct Detections {
    /// The camera frame the boxes were found on.
    pub frame_seq: u64,
    pub step: u64,
    pub time: f64,
    /// Number of valid entries (≤ [`MAX_DETECTIONS`]).
    pub count: u32,
    /// [`detections_status`].
    pub status: u32,
    /// Detector time for this frame (µs of wall clock; for benchmarks only).
    pub inference_us: u64,
    /// x1, y1, x2, y2 (px) per box.
    pub boxes: [[f32; 4]; MAX_DETECTIONS],
    pub scores: [f32; MAX_DETECTIONS],
    /// The yaw head's (cos 2ψ, sin 2ψ) per box (ψ: finger axis in the image, modulo π).
    pub yaw_cos2: [f32; MAX_DETECTIONS],
    pub yaw_sin2: [f32; MAX_DETECTIONS],
}

/// The JSON Schema of [`PrivilegedState`] in recordings (the demonstration's truth file, the
/// trials' truth topic): the one description of the simulator's truth.
pub const SCHEMA_PRIVILEGED_STATE: &str = r#"{"title":"ec.PrivilegedState","description":"Simulator truth, never seen by a policy: for the scripted demonstrator, the trial judges and checks. Mechanism joints (lock: lift, slide m; drawer: handle rad, drawer m), the travel of each that opening needs, base and true grasp poses in the robot base frame (x, y, z, qw, qx, qy, qz), the grasped part's width (m), the fraction of the last joint's travel that counts as open, kind (0 none, 1 lock, 2 drawer), finger contact bits (1 left, 2 right), a lock's notch depth at the end of the slide (m, 0 none).","type":"object","properties":{"seq":{"type":"integer"},"step":{"type":"integer"},"time":{"type":"number"},"joint_positions":{"type":"array","items":{"type":"number"}},"travels":{"type":"array","items":{"type":"number"}},"base_pose":{"type":"array","items":{"type":"number"}},"grasp_pose":{"type":"array","items":{"type":"number"}},"grasp_width":{"type":"number"},"open_fraction":{"type":"number"},"kind":{"type":"integer"},"finger_contacts":{"type":"integer"},"notch_depth":{"type":"number"}}}"#;

/// Sidecar → runtime, on request: simulator truth. Only the scripted demonstrator and success
/// evaluation read it; policies never see it (it is not part of [`RobotState`]).
#[derive(Debug, Clone, Copy, Default, ZeroCopySend, Serialize)]
#[repr(C)]
#[type_name("ec::PrivilegedState")]
pub struct PrivilegedState {
    pub seq: u64,
    pub step: u64,
    pub time: f64,
    /// Mechanism joints: lock [lift, slide] (m); drawer [handle angle (rad), drawer slide (m)].
    pub joint_positions: [f64; 2],
    /// The travel of each joint that opening needs: lock [lift to the junction, slide travel];
    /// drawer [release angle, drawer travel].
    pub travels: [f64; 2],
    /// Mechanism base pose in the robot base frame: x, y, z, qw, qx, qy, qz.
    pub base_pose: [f64; 7],
    /// The true grasp pose of the TCP (same layout): z along the approach, y along the fingers.
    pub grasp_pose: [f64; 7],
    /// Width of the grasped part between the fingers (m).
    pub grasp_width: f64,
    /// Fraction of the last joint's travel that counts as open (lock 0.9, drawer 0.8).
    pub open_fraction: f64,
    pub kind: u32,
    /// [`finger_contact`] bits: which fingers touch the grasped part.
    pub finger_contacts: u32,
    /// A lock's notch at the end of its slide (m; 0: none): open means the pin dropped into it.
    pub notch_depth: f64,
}

impl CameraFrame {
    /// The pinhole intrinsics the frame was rendered with.
    pub fn intrinsics(&self) -> ec_control::Intrinsics {
        ec_control::Intrinsics { fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy, width: self.width as usize, height: self.height as usize }
    }
}

/// A pose on the wire (x, y, z, qw, qx, qy, qz) as an isometry.
pub fn pose_from_wire(p: &[f64; 7]) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6]));
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation)
}

/// The domain's view of the sidecar's truth (grasped, opened and progress are defined there).
impl From<&PrivilegedState> for MechanismTruth {
    fn from(p: &PrivilegedState) -> Self {
        MechanismTruth {
            time: p.time,
            kind: match p.kind {
                mechanism_kind::LOCK => MechanismKind::Lock,
                mechanism_kind::DRAWER => MechanismKind::Drawer,
                _ => MechanismKind::None,
            },
            joint_positions: p.joint_positions,
            travels: p.travels,
            base_pose: pose_from_wire(&p.base_pose),
            grasp_pose: pose_from_wire(&p.grasp_pose),
            grasp_width: p.grasp_width,
            open_fraction: p.open_fraction,
            finger_contacts: p.finger_contacts,
            notch_depth: p.notch_depth,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_truth_schema_names_every_field_recorded() {
        let schema: serde_json::Value = serde_json::from_str(SCHEMA_PRIVILEGED_STATE).unwrap();
        let mut described: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        let value = serde_json::to_value(PrivilegedState::default()).unwrap();
        let mut recorded: Vec<&String> = value.as_object().unwrap().keys().collect();
        described.sort();
        recorded.sort();
        assert_eq!(described, recorded);
    }

    #[test]
    fn the_truth_converts_to_the_domain_type() {
        let p = PrivilegedState {
            kind: mechanism_kind::DRAWER,
            joint_positions: [0.5, 0.1],
            travels: [0.87, 0.18],
            base_pose: [0.6, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            grasp_pose: [0.6, 0.0, 0.26, 0.5, 0.5, 0.5, 0.5],
            open_fraction: 0.8,
            finger_contacts: finger_contact::LEFT | finger_contact::RIGHT,
            ..PrivilegedState::default()
        };
        let t = MechanismTruth::from(&p);
        assert_eq!(t.kind, MechanismKind::Drawer);
        // 0.1 m of a 0.18 m travel: grasped, not yet open (0.8 of the travel is 0.144 m).
        assert_eq!((t.grasped(), t.opened()), (true, false));
        assert!((t.progress() - 0.1 / 0.18).abs() < 1e-12);
        assert!((t.grasp_pose.rotation * nalgebra::Vector3::z() - nalgebra::Vector3::x()).norm() < 1e-12);
        assert!(!MechanismTruth::from(&PrivilegedState { finger_contacts: finger_contact::LEFT, ..p }).grasped());
    }
}
