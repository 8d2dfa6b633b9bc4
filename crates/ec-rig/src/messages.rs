//! Messages between the runtime and the sidecar, defined once here (`#[repr(C)]`, explicit
//! iceoryx2 type names) and mirrored by `ctypes.Structure`s in `py/perception/ec_perception/messages.py`.
//! `ec msg layout` prints the whole contract ([`contract`]: layouts, constants, service names and
//! the sensor-block order); a test compares every part of it with the Python mirror.

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;
use std::collections::BTreeMap;

pub const ARM_DOF: usize = 7;
pub const IMAGE_WIDTH: usize = 320;
pub const IMAGE_HEIGHT: usize = 240;

/// `JointCommand::kind` values.
pub mod command_kind {
    /// Apply the torques and advance the simulation one control period.
    pub const STEP: u32 = 0;
    /// Echo the state without stepping (round-trip measurement).
    pub const PING: u32 = 1;
    /// Reset the world to its initial state.
    pub const RESET: u32 = 2;
    /// Leave cleanly.
    pub const SHUTDOWN: u32 = 3;
}

/// `JointCommand::flags` bits.
pub mod command_flags {
    /// Render the wrist camera after the step and publish a `CameraFrame` before the state.
    pub const RENDER: u32 = 1;
    /// Publish the simulator's privileged truth (`PrivilegedState`) before the state.
    pub const PRIVILEGED: u32 = 2;
    /// The detect request (with `RENDER`): run the sidecar's detector on the frame it just
    /// rendered and publish `Detections` before the state. The step waits for the detector
    /// (lockstep), so results do not depend on CPU speed.
    pub const DETECT: u32 = 4;
}

/// `Detections::status` values.
pub mod detections_status {
    pub const OK: u32 = 0;
    /// The sidecar was started without a model (`--model`).
    pub const NO_MODEL: u32 = 1;
    /// The detector raised; the sidecar's log says why.
    pub const FAILED: u32 = 2;
}

/// Most boxes one `Detections` carries (best score first).
pub const MAX_DETECTIONS: usize = 8;

/// `SceneCommand::kind` values.
pub mod scene_kind {
    /// Move the mechanism's base by (dx, dy, dyaw) over `duration` seconds of simulated time,
    /// linearly, starting with the next step (a person nudging the lock while the robot approaches).
    pub const MOVE_BASE: u32 = 1;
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
}

/// `PrivilegedState::kind` values.
pub mod mechanism_kind {
    pub const NONE: u32 = 0;
    pub const LOCK: u32 = 1;
    pub const DRAWER: u32 = 2;
}

/// `PrivilegedState::finger_contacts` bits.
pub mod finger_contact {
    /// The left finger touches the grasped part.
    pub const LEFT: u32 = 1;
    /// The right finger touches the grasped part.
    pub const RIGHT: u32 = 2;
}

/// `RobotState::status` values.
pub mod state_status {
    pub const OK: u32 = 0;
    /// The simulation diverged (MuJoCo warning); the state is the last good one.
    pub const SIM_UNSTABLE: u32 = 1;
    /// The command could not be applied (non-finite torque reached the sidecar).
    pub const BAD_COMMAND: u32 = 2;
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
}

impl CameraFrame {
    /// The pinhole intrinsics the frame was rendered with.
    pub fn intrinsics(&self) -> ec_control::Intrinsics {
        ec_control::Intrinsics { fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy, width: self.width as usize, height: self.height as usize }
    }
}

impl PrivilegedState {
    /// Both fingers touch the knob or handle.
    pub fn grasped(&self) -> bool {
        const BOTH: u32 = finger_contact::LEFT | finger_contact::RIGHT;
        self.finger_contacts & BOTH == BOTH
    }

    /// The last joint has moved at least `open_fraction` of its travel.
    pub fn opened(&self) -> bool {
        self.kind != mechanism_kind::NONE && self.joint_positions[1] >= self.open_fraction * self.travels[1]
    }

    /// Progress of the last joint, 0 (closed) to 1 (full travel).
    pub fn progress(&self) -> f64 {
        if self.travels[1] > 0.0 {
            self.joint_positions[1] / self.travels[1]
        } else {
            0.0
        }
    }
}

#[derive(Debug, Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
}

#[derive(Debug, Serialize)]
pub struct MessageLayout {
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<FieldLayout>,
}

macro_rules! layout {
    ($ty:ty, $($field:ident),+ $(,)?) => {{
        let probe = core::mem::MaybeUninit::<$ty>::uninit();
        let _ = &probe;
        MessageLayout {
            // SAFETY: type_name only returns a static string.
            type_name: unsafe { <$ty as ZeroCopySend>::type_name() },
            size: core::mem::size_of::<$ty>(),
            align: core::mem::align_of::<$ty>(),
            fields: vec![$(FieldLayout {
                name: stringify!($field),
                offset: core::mem::offset_of!($ty, $field),
                size: size_of_field(|m: &$ty| &m.$field),
            }),+],
        }
    }};
}

fn size_of_field<T, F>(_: impl Fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

/// Layout of every message, for the drift test against the Python mirror.
pub fn layouts() -> Vec<MessageLayout> {
    vec![
        layout!(JointCommand, seq, kind, flags, tau, gripper_width, gripper_force),
        layout!(RobotState, seq, step, time, q, dq, tau_measured, wrench_sensor, gripper_width, coriolis, status, frame_seq),
        layout!(CameraFrame, frame_seq, step, time, fx, fy, cx, cy, width, height, rgb, depth),
        layout!(SceneCommand, seq, kind, reserved, dx, dy, dyaw, duration),
        layout!(PrivilegedState, seq, step, time, joint_positions, travels, base_pose, grasp_pose, grasp_width, open_fraction, kind, finger_contacts),
        layout!(Detections, frame_seq, step, time, count, status, inference_us, boxes, scores, yaw_cos2, yaw_sin2),
    ]
}

/// One group of named values carried in one message field.
#[derive(Debug, Serialize)]
pub struct ConstantGroup {
    /// `<type name>.<field>` the values go in.
    pub field: &'static str,
    /// `true`: bits that combine; `false`: one value at a time.
    pub bits: bool,
    pub values: BTreeMap<&'static str, u32>,
}

/// One channel of a session.
#[derive(Debug, Serialize)]
pub struct ServiceLayout {
    pub channel: &'static str,
    /// The iceoryx2 service name under the contract's prefix.
    pub service: String,
    pub type_name: &'static str,
    /// `runtime->sidecar` or `sidecar->runtime`.
    pub direction: &'static str,
}

/// The iceoryx2 services of the session named `prefix`.
#[derive(Debug, Serialize)]
pub struct Services {
    pub prefix: String,
    pub channels: Vec<ServiceLayout>,
}

/// A [`SENSOR_BLOCK`] field: where it lies in `RobotState` and where in `sensordata`.
#[derive(Debug, Serialize)]
pub struct SensorField {
    pub name: &'static str,
    /// Byte offset in `RobotState`.
    pub offset: usize,
    /// Index of the field's first value in MuJoCo's `sensordata`.
    pub sensor_index: usize,
    /// Number of `f64`s.
    pub len: usize,
}

/// The whole message contract between runtime and sidecar, printed by `ec msg layout --json` and
/// returned by Python's `ec_runtime.message_layouts()`.
#[derive(Debug, Serialize)]
pub struct Contract {
    pub messages: Vec<MessageLayout>,
    /// By group: `command_kind`, `command_flags`, `scene_kind`, `mechanism_kind`, `finger_contact`,
    /// `state_status`.
    pub constants: BTreeMap<&'static str, ConstantGroup>,
    pub services: Services,
    pub sensor_block: Vec<SensorField>,
}

/// The prefix [`contract`] names services under when none is given.
pub const PREFIX_PLACEHOLDER: &str = "{prefix}";

fn group(field: &'static str, bits: bool, values: &[(&'static str, u32)]) -> ConstantGroup {
    ConstantGroup { field, bits, values: values.iter().copied().collect() }
}

/// Every constant carried in a message field, by group.
pub fn constants() -> BTreeMap<&'static str, ConstantGroup> {
    use command_flags as f;
    use command_kind as k;
    use mechanism_kind as m;
    use state_status as s;
    BTreeMap::from([
        ("command_kind", group("ec::JointCommand.kind", false, &[("STEP", k::STEP), ("PING", k::PING), ("RESET", k::RESET), ("SHUTDOWN", k::SHUTDOWN)])),
        ("command_flags", group("ec::JointCommand.flags", true, &[("RENDER", f::RENDER), ("PRIVILEGED", f::PRIVILEGED), ("DETECT", f::DETECT)])),
        (
            "detections_status",
            group(
                "ec::Detections.status",
                false,
                &[("OK", detections_status::OK), ("NO_MODEL", detections_status::NO_MODEL), ("FAILED", detections_status::FAILED)],
            ),
        ),
        ("scene_kind", group("ec::SceneCommand.kind", false, &[("MOVE_BASE", scene_kind::MOVE_BASE)])),
        ("mechanism_kind", group("ec::PrivilegedState.kind", false, &[("NONE", m::NONE), ("LOCK", m::LOCK), ("DRAWER", m::DRAWER)])),
        ("finger_contact", group("ec::PrivilegedState.finger_contacts", true, &[("LEFT", finger_contact::LEFT), ("RIGHT", finger_contact::RIGHT)])),
        ("state_status", group("ec::RobotState.status", false, &[("OK", s::OK), ("SIM_UNSTABLE", s::SIM_UNSTABLE), ("BAD_COMMAND", s::BAD_COMMAND)])),
    ])
}

/// The channels of the session named `prefix`.
pub fn services(prefix: &str) -> Services {
    const RUNTIME_TO_SIDECAR: &str = "runtime->sidecar";
    const SIDECAR_TO_RUNTIME: &str = "sidecar->runtime";
    // SAFETY (all): type_name only returns a static string.
    let channels = [
        (channel::COMMAND, unsafe { <JointCommand as ZeroCopySend>::type_name() }, RUNTIME_TO_SIDECAR),
        (channel::STATE, unsafe { <RobotState as ZeroCopySend>::type_name() }, SIDECAR_TO_RUNTIME),
        (channel::CAMERA, unsafe { <CameraFrame as ZeroCopySend>::type_name() }, SIDECAR_TO_RUNTIME),
        (channel::PRIVILEGED, unsafe { <PrivilegedState as ZeroCopySend>::type_name() }, SIDECAR_TO_RUNTIME),
        (channel::SCENE, unsafe { <SceneCommand as ZeroCopySend>::type_name() }, RUNTIME_TO_SIDECAR),
        (channel::DETECTIONS, unsafe { <Detections as ZeroCopySend>::type_name() }, SIDECAR_TO_RUNTIME),
    ];
    Services {
        prefix: prefix.to_string(),
        channels: channels
            .into_iter()
            .map(|(channel, type_name, direction)| ServiceLayout { channel, service: service_name(prefix, channel), type_name, direction })
            .collect(),
    }
}

/// The [`SENSOR_BLOCK`] fields with their place in `RobotState` and in `sensordata`.
pub fn sensor_block() -> Vec<SensorField> {
    let robot_state = layouts().into_iter().find(|l| l.type_name == "ec::RobotState").expect("RobotState layout");
    let mut sensor_index = 0;
    SENSOR_BLOCK
        .iter()
        .map(|&name| {
            let field = robot_state.fields.iter().find(|f| f.name == name).expect("sensor-block field in RobotState");
            let len = field.size / core::mem::size_of::<f64>();
            let out = SensorField { name, offset: field.offset, sensor_index, len };
            sensor_index += len;
            out
        })
        .collect()
}

/// The whole contract, services named under `prefix` (default [`PREFIX_PLACEHOLDER`]).
pub fn contract(prefix: Option<&str>) -> Contract {
    Contract { messages: layouts(), constants: constants(), services: services(prefix.unwrap_or(PREFIX_PLACEHOLDER)), sensor_block: sensor_block() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_no_gaps() {
        for layout in layouts() {
            let covered: usize = layout.fields.iter().map(|f| f.size).sum();
            assert_eq!(covered, layout.size, "{} has padding; the ctypes mirror would drift", layout.type_name);
            let mut end = 0;
            for f in &layout.fields {
                assert_eq!(f.offset, end, "{}.{}", layout.type_name, f.name);
                end += f.size;
            }
        }
    }

    #[test]
    fn sensor_block_is_contiguous_f64s_in_robot_state() {
        let block = sensor_block();
        let robot_state = layouts().into_iter().find(|l| l.type_name == "ec::RobotState").unwrap();
        let first = robot_state.fields.iter().position(|f| f.name == SENSOR_BLOCK[0]).unwrap();
        let names: Vec<_> = robot_state.fields[first..first + SENSOR_BLOCK.len()].iter().map(|f| f.name).collect();
        assert_eq!(names, SENSOR_BLOCK, "the sensor block must be consecutive RobotState fields");
        let mut end = block[0].offset;
        for f in &block {
            assert_eq!(f.offset, end, "{}", f.name);
            end += f.len * 8;
        }
        assert_eq!(block.iter().map(|f| f.len).sum::<usize>(), SENSOR_BLOCK_LEN);
        assert_eq!(core::mem::offset_of!(RobotState, q), block[0].offset);
    }

    #[test]
    fn constants_are_distinct_within_a_group_and_flags_are_single_bits() {
        for (name, group) in constants() {
            let mut values: Vec<u32> = group.values.values().copied().collect();
            values.sort_unstable();
            values.dedup();
            assert_eq!(values.len(), group.values.len(), "{name} has two names for one value");
            if group.bits {
                assert!(values.iter().all(|v| v.count_ones() == 1), "{name}: {values:?}");
            }
            let (ty, field) = group.field.split_once('.').unwrap();
            let layout = layouts().into_iter().find(|l| l.type_name == ty).unwrap_or_else(|| panic!("{name}: {ty}"));
            let f = layout.fields.iter().find(|f| f.name == field).unwrap_or_else(|| panic!("{name}: {field}"));
            assert_eq!(f.size, 4, "{}", group.field);
        }
    }

    #[test]
    fn services_are_named_under_the_prefix() {
        let services = services("ec/1-2");
        let names: Vec<_> = services.channels.iter().map(|c| c.service.as_str()).collect();
        assert_eq!(names, ["ec/1-2/command", "ec/1-2/state", "ec/1-2/camera", "ec/1-2/privileged", "ec/1-2/scene", "ec/1-2/detections"]);
        for c in &services.channels {
            let _: iceoryx2::prelude::ServiceName = c.service.as_str().try_into().expect("a valid iceoryx2 service name");
        }
        let json = serde_json::to_value(contract(None)).unwrap();
        assert_eq!(json["services"]["channels"][0]["service"], "{prefix}/command");
    }
}
