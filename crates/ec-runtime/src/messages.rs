//! Messages between the runtime and the sidecar, defined once here (`#[repr(C)]`, explicit
//! iceoryx2 type names) and mirrored by `ctypes.Structure`s in `py/perception/ec_perception/messages.py`.
//! `ec msg layout` prints the layout below; a test compares it with the Python mirror.

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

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
}

/// `SceneCommand::kind` values.
pub mod scene_kind {
    /// Move the mechanism's base by (dx, dy, dyaw) over `duration` seconds of simulated time,
    /// linearly, starting with the next step (a person nudging the lock while the robot approaches).
    pub const MOVE_BASE: u32 = 1;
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

/// Sidecar → runtime, once per command.
///
/// `q` through `gripper_width` are contiguous and in the order of the sidecar's MuJoCo sensors,
/// so the sidecar fills them with one copy.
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
    /// Bit 0: the left finger touches the grasped part; bit 1: the right finger does.
    pub finger_contacts: u32,
}

impl PrivilegedState {
    /// Both fingers touch the knob or handle.
    pub fn grasped(&self) -> bool {
        self.finger_contacts & 3 == 3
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
        layout!(
            RobotState, seq, step, time, q, dq, tau_measured, wrench_sensor, gripper_width, coriolis, status,
            frame_seq
        ),
        layout!(CameraFrame, frame_seq, step, time, fx, fy, cx, cy, width, height, rgb, depth),
        layout!(SceneCommand, seq, kind, reserved, dx, dy, dyaw, duration),
        layout!(
            PrivilegedState, seq, step, time, joint_positions, travels, base_pose, grasp_pose, grasp_width, open_fraction,
            kind, finger_contacts
        ),
    ]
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
}
