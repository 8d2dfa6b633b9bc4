//! The message contract as data (`ec msg layout`, Python's `message_layouts`): the layouts of
//! the wire structs, the constant groups, the service names and the sensor block, so the ctypes
//! mirror can be checked against it.

use std::collections::BTreeMap;

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use crate::messages::*;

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
        layout!(SceneCommand, seq, kind, reserved, dx, dy, dyaw, duration, seed, name),
        layout!(
            PrivilegedState,
            seq,
            step,
            time,
            joint_positions,
            travels,
            base_pose,
            grasp_pose,
            grasp_width,
            open_fraction,
            kind,
            finger_contacts,
            notch_depth
        ),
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
    let groups = [
        ("command_kind", command_kind::GROUP),
        ("command_flags", command_flags::GROUP),
        ("detections_status", detections_status::GROUP),
        ("scene_kind", scene_kind::GROUP),
        ("mechanism_kind", mechanism_kind::GROUP),
        ("finger_contact", finger_contact::GROUP),
        ("state_status", state_status::GROUP),
    ];
    groups.into_iter().map(|(name, (field, bits, values))| (name, group(field, bits, values))).collect()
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
