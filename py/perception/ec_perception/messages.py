"""ctypes mirror of ``crates/ec-runtime/src/messages.rs``.

The Rust definitions are the source of truth; ``tests/test_messages.py`` compares the whole
contract (:func:`contract`: names, sizes and field offsets, the constants, the service names and
the sensor-block order) with ``ec msg layout --json`` so drift in any of them fails CI.
Beside the wire structs: :class:`Detection`, one box of a ``Detections`` as Python code uses it.
"""

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass

from .half_turn import from_double_angle

ARM_DOF = 7
IMAGE_WIDTH = 320
IMAGE_HEIGHT = 240

# JointCommand.kind (Rust: command_kind)
STEP, PING, RESET, SHUTDOWN, LOAD = 0, 1, 2, 3, 4
# JointCommand.flags (Rust: command_flags)
FLAG_RENDER = 1
FLAG_PRIVILEGED = 2
FLAG_DETECT = 4
FLAG_VIEW = 8
# Detections.status (Rust: detections_status)
DETECTIONS_OK, DETECTIONS_NO_MODEL, DETECTIONS_FAILED = 0, 1, 2
#: Most boxes one Detections carries (Rust: MAX_DETECTIONS).
MAX_DETECTIONS = 8
# SceneCommand.kind (Rust: scene_kind)
SCENE_MOVE_BASE, SCENE_LOAD = 1, 2
#: Longest scene name a LOAD_SCENE command carries (Rust: SCENE_NAME_BYTES).
SCENE_NAME_BYTES = 128
# PrivilegedState.kind (Rust: mechanism_kind)
MECH_NONE, MECH_LOCK, MECH_DRAWER = 0, 1, 2
# PrivilegedState.finger_contacts bits (Rust: finger_contact)
FINGER_LEFT, FINGER_RIGHT = 1, 2
# RobotState.status (Rust: state_status)
STATUS_OK, STATUS_SIM_UNSTABLE, STATUS_BAD_COMMAND = 0, 1, 2

#: Rust constant group → (message field, bits?, {Rust name: name of the constant in this module}).
CONSTANT_GROUPS = {
    "command_kind": ("ec::JointCommand.kind", False, {"STEP": "STEP", "PING": "PING", "RESET": "RESET", "SHUTDOWN": "SHUTDOWN", "LOAD": "LOAD"}),
    "command_flags": ("ec::JointCommand.flags", True, {"RENDER": "FLAG_RENDER", "PRIVILEGED": "FLAG_PRIVILEGED", "DETECT": "FLAG_DETECT", "VIEW": "FLAG_VIEW"}),
    "detections_status": (
        "ec::Detections.status",
        False,
        {"OK": "DETECTIONS_OK", "NO_MODEL": "DETECTIONS_NO_MODEL", "FAILED": "DETECTIONS_FAILED"},
    ),
    "scene_kind": ("ec::SceneCommand.kind", False, {"MOVE_BASE": "SCENE_MOVE_BASE", "LOAD_SCENE": "SCENE_LOAD"}),
    "mechanism_kind": ("ec::PrivilegedState.kind", False, {"NONE": "MECH_NONE", "LOCK": "MECH_LOCK", "DRAWER": "MECH_DRAWER"}),
    "finger_contact": ("ec::PrivilegedState.finger_contacts", True, {"LEFT": "FINGER_LEFT", "RIGHT": "FINGER_RIGHT"}),
    "state_status": (
        "ec::RobotState.status",
        False,
        {"OK": "STATUS_OK", "SIM_UNSTABLE": "STATUS_SIM_UNSTABLE", "BAD_COMMAND": "STATUS_BAD_COMMAND"},
    ),
}


class _Message(ctypes.Structure):
    """A message of ``messages.rs``: iceoryx2 knows it by the Rust type name, ``ec::<class name>``."""

    @classmethod
    def type_name(cls) -> str:
        return f"ec::{cls.__name__}"


class JointCommand(_Message):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("tau", ctypes.c_double * ARM_DOF),
        ("gripper_width", ctypes.c_double),
        ("gripper_force", ctypes.c_double),
    ]


class RobotState(_Message):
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


class CameraFrame(_Message):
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


class SceneCommand(_Message):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("dx", ctypes.c_double),
        ("dy", ctypes.c_double),
        ("dyaw", ctypes.c_double),
        ("duration", ctypes.c_double),
        ("seed", ctypes.c_uint64),
        ("name", ctypes.c_uint8 * SCENE_NAME_BYTES),
    ]

    def scene_name(self) -> str:
        """The ``LOAD_SCENE`` name (NUL-padded UTF-8)."""
        return bytes(self.name).split(b"\0", 1)[0].decode("utf-8", errors="replace")


class PrivilegedState(_Message):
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
        ("notch_depth", ctypes.c_double),
    ]


class Detections(_Message):
    _fields_ = [
        ("frame_seq", ctypes.c_uint64),
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("count", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("inference_us", ctypes.c_uint64),
        ("boxes", (ctypes.c_float * 4) * MAX_DETECTIONS),
        ("scores", ctypes.c_float * MAX_DETECTIONS),
        ("yaw_cos2", ctypes.c_float * MAX_DETECTIONS),
        ("yaw_sin2", ctypes.c_float * MAX_DETECTIONS),
    ]

    def set_boxes(self, found: Sequence["Detection"]) -> None:
        """``count`` and the per-box arrays from ``found`` (best first; at most MAX_DETECTIONS)."""
        self.count = min(len(found), MAX_DETECTIONS)
        for i, d in enumerate(found[:MAX_DETECTIONS]):
            self.boxes[i][0], self.boxes[i][1], self.boxes[i][2], self.boxes[i][3] = d.box
            self.scores[i], self.yaw_cos2[i], self.yaw_sin2[i] = d.score, d.cos2, d.sin2


@dataclass(frozen=True, slots=True)
class Detection:
    """One grasp box: what the detector returns and one entry of a ``Detections``."""

    box: tuple[float, float, float, float]  # x1, y1, x2, y2 (px)
    score: float
    cos2: float  # cos 2ψ
    sin2: float  # sin 2ψ

    @property
    def yaw(self) -> float:
        """The finger axis ψ (rad, (−π/2, π/2]) in the camera frame."""
        return from_double_angle(self.cos2, self.sin2)

    @property
    def center(self) -> tuple[float, float]:
        return ((self.box[0] + self.box[2]) / 2, (self.box[1] + self.box[3]) / 2)


MESSAGES = (JointCommand, RobotState, CameraFrame, SceneCommand, PrivilegedState, Detections)

#: RobotState fields the sidecar fills from MuJoCo's sensordata in one copy, in sensor order
#: (``world.py`` adds the sensors in this order).
SENSOR_BLOCK = ("q", "dq", "tau_measured", "wrench_sensor", "gripper_width")


def sensor_block() -> list[dict]:
    """The SENSOR_BLOCK fields: byte offset in RobotState, first index in sensordata, f64 count."""
    out, index = [], 0
    for name in SENSOR_BLOCK:
        descriptor = getattr(RobotState, name)
        count = descriptor.size // ctypes.sizeof(ctypes.c_double)
        out.append({"name": name, "offset": descriptor.offset, "sensor_index": index, "len": count})
        index += count
    return out


#: Number of f64s the sensor block holds (MuJoCo sensordata values that mirror it).
SENSOR_BLOCK_LEN = sum(f["len"] for f in sensor_block())


def layouts() -> list[dict]:
    """The message layouts: ``contract()["messages"]``, the same as ``ec msg layout --json``'s."""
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


def constants() -> dict[str, dict]:
    """The constants by Rust group, from this module's names (the same shape as Rust's)."""
    import sys

    module = sys.modules[__name__]
    return {group: {"field": field, "bits": bits, "values": {rust: getattr(module, ours) for rust, ours in names.items()}} for group, (field, bits, names) in sorted(CONSTANT_GROUPS.items())}


#: Channel of a session → (message type, direction); its service is ``<prefix>/<channel>``.
CHANNELS = {
    "command": (JointCommand, "runtime->sidecar"),
    "state": (RobotState, "sidecar->runtime"),
    "camera": (CameraFrame, "sidecar->runtime"),
    "privileged": (PrivilegedState, "sidecar->runtime"),
    "scene": (SceneCommand, "runtime->sidecar"),
    "detections": (Detections, "sidecar->runtime"),
}

#: The prefix :func:`contract` names services under when none is given (as Rust's).
PREFIX_PLACEHOLDER = "{prefix}"


def service_names(prefix: str) -> dict[str, str]:
    """iceoryx2 service names of one session, by channel (must match ``messages.rs``)."""
    return {channel: f"{prefix}/{channel}" for channel in CHANNELS}


def services(prefix: str) -> dict:
    names = service_names(prefix)
    return {
        "prefix": prefix,
        "channels": [{"channel": channel, "service": names[channel], "type_name": cls.type_name(), "direction": direction} for channel, (cls, direction) in CHANNELS.items()],
    }


def contract(prefix: str | None = None) -> dict:
    """The same object as ``ec msg layout --json`` prints and ``ec_runtime.message_layouts()``
    returns: ``{"messages", "constants", "services", "sensor_block"}``."""
    return {
        "messages": layouts(),
        "constants": constants(),
        "services": services(PREFIX_PLACEHOLDER if prefix is None else prefix),
        "sensor_block": sensor_block(),
    }
