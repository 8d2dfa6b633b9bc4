"""ctypes mirror of ``crates/ec-runtime/src/messages.rs``.

The Rust definitions are the source of truth; ``tests/test_messages.py`` compares names, sizes and
field offsets with ``ec msg layout --json`` so drift fails CI.
"""

import ctypes

ARM_DOF = 7
IMAGE_WIDTH = 320
IMAGE_HEIGHT = 240

# JointCommand.kind
STEP, PING, RESET, SHUTDOWN = 0, 1, 2, 3
# JointCommand.flags
FLAG_RENDER = 1
FLAG_PRIVILEGED = 2
# PrivilegedState.kind
MECH_NONE, MECH_LOCK, MECH_DRAWER = 0, 1, 2
# RobotState.status
STATUS_OK, STATUS_SIM_UNSTABLE, STATUS_BAD_COMMAND = 0, 1, 2


class JointCommand(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("tau", ctypes.c_double * ARM_DOF),
        ("gripper_width", ctypes.c_double),
        ("gripper_force", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "ec::JointCommand"


class RobotState(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("q", ctypes.c_double * ARM_DOF),
        ("dq", ctypes.c_double * ARM_DOF),
        ("tau_measured", ctypes.c_double * ARM_DOF),
        ("wrench_sensor", ctypes.c_double * 6),
        ("gripper_width", ctypes.c_double),
        ("coriolis", ctypes.c_double * ARM_DOF),
        ("status", ctypes.c_uint32),
        ("frame_seq", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "ec::RobotState"


class CameraFrame(ctypes.Structure):
    _fields_ = [
        ("frame_seq", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("fx", ctypes.c_double),
        ("fy", ctypes.c_double),
        ("cx", ctypes.c_double),
        ("cy", ctypes.c_double),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("rgb", ctypes.c_uint8 * (IMAGE_WIDTH * IMAGE_HEIGHT * 3)),
        ("depth", ctypes.c_float * (IMAGE_WIDTH * IMAGE_HEIGHT)),
    ]

    @staticmethod
    def type_name() -> str:
        return "ec::CameraFrame"


SCENE_MOVE_BASE = 1


class SceneCommand(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("dx", ctypes.c_double),
        ("dy", ctypes.c_double),
        ("dyaw", ctypes.c_double),
        ("duration", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "ec::SceneCommand"


class PrivilegedState(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("joint_positions", ctypes.c_double * 2),
        ("travels", ctypes.c_double * 2),
        ("base_pose", ctypes.c_double * 7),
        ("grasp_pose", ctypes.c_double * 7),
        ("grasp_width", ctypes.c_double),
        ("open_fraction", ctypes.c_double),
        ("kind", ctypes.c_uint32),
        ("finger_contacts", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "ec::PrivilegedState"


MESSAGES = (JointCommand, RobotState, CameraFrame, SceneCommand, PrivilegedState)

#: RobotState fields the sidecar fills from MuJoCo's sensordata in one copy, in sensor order.
SENSOR_BLOCK = ("q", "dq", "tau_measured", "wrench_sensor", "gripper_width")


def layouts() -> list[dict]:
    """The same shape as ``ec msg layout --json`` prints."""
    out = []
    for cls in MESSAGES:
        fields = []
        for name, _ in cls._fields_:
            descriptor = getattr(cls, name)
            fields.append({"name": name, "offset": descriptor.offset, "size": descriptor.size})
        out.append(
            {
                "type_name": cls.type_name(),
                "size": ctypes.sizeof(cls),
                "align": ctypes.alignment(cls),
                "fields": fields,
            }
        )
    return out


def service_names(prefix: str) -> dict[str, str]:
    """iceoryx2 service names of one session (must match ``ipc.rs``)."""
    return {
        "command": f"{prefix}/command",
        "state": f"{prefix}/state",
        "camera": f"{prefix}/camera",
        "privileged": f"{prefix}/privileged",
        "scene": f"{prefix}/scene",
    }
