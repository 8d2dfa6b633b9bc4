"""What the mechanism builders share: contact stiffness, what a built mechanism is called in the
compiled model, and geometry helpers (boxes by their corners, quaternions)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

#: Slots, limits and catches are hard: MuJoCo's default soft constraints (20 ms time constant)
#: let a 100 g part sink centimetres into a wall under a few newtons.
STIFF_SOLREF = [0.002, 1.0]
STIFF_SOLIMP = [0.95, 0.99, 0.0005, 0.5, 2.0]
#: Grasp contacts (knobs, handle bars and, in ``world.py``, the finger pads) are as stiff: with
#: MuJoCo's defaults the 40 N grasp pressed the light fingers 6–12 mm into the part (the
#: gripper-width reading 18.4 mm on lock 1's 30 mm knob), so a grasp held by interlocking
#: geometry instead of friction. Both sides of a contact carry the same values (MuJoCo mixes them).
GRASP_SOLREF = STIFF_SOLREF
GRASP_SOLIMP = STIFF_SOLIMP


@dataclass
class Built:
    """What the sidecar needs to know of a built mechanism (names in the compiled model)."""

    name: str
    kind: str
    base_body: str
    joints: list[str]
    #: Travel of each joint used to judge "open" (m or rad).
    travels: list[float]
    #: Body whose frame is the true grasp pose and the grasp width (m).
    grasp_body: str
    grasp_width: float
    #: Geoms the fingers must touch for "grasped".
    grasp_geoms: list[str]
    #: Fraction of the last joint's travel that counts as open.
    open_fraction: float
    #: A lock's notch at the end of the slide (m; 0: none): open means the pin dropped into it.
    notch_depth: float = 0.0

    @classmethod
    def named(cls, name: str, kind: str, joints: list[str], travels: list[float], grasp_width: float, grasp_geom: str, open_fraction: float, notch_depth: float = 0.0) -> "Built":
        """A mechanism whose base, joints, grasp body and grasp geom are ``<name>_<part>``."""
        return cls(
            name=name,
            kind=kind,
            base_body=f"{name}_base",
            joints=[f"{name}_{j}" for j in joints],
            travels=travels,
            grasp_body=f"{name}_grasp",
            grasp_width=grasp_width,
            grasp_geoms=[f"{name}_{grasp_geom}"],
            open_fraction=open_fraction,
            notch_depth=notch_depth,
        )


def box_geom(body, name: str, lo, hi, rgba, **kw):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=(lo + hi) / 2, size=(hi - lo) / 2, rgba=rgba, **kw)


def stiff_joint(body, name: str, kind: mujoco.mjtJoint, axis: list[float], travel: float, **kw):
    """A joint over [0, travel] whose limits are as hard as the walls (``STIFF_*``)."""
    return body.add_joint(name=name, type=kind, axis=axis, range=[0.0, travel], solref_limit=STIFF_SOLREF, solimp_limit=STIFF_SOLIMP, **kw)


def yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def quat_from_columns(x, y, z) -> list[float]:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.array([x, y, z], dtype=float).T.flatten())
    return list(quat)


def rot_x_matrix(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_x(angle: float) -> list[float]:
    return [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]


def axis_quat(axis: str) -> list[float]:
    """Rotation taking z onto the given axis (for cylinders and capsules)."""
    s = math.sqrt(0.5)
    return {"x": [s, 0.0, s, 0.0], "y": [s, -s, 0.0, 0.0], "z": [1.0, 0.0, 0.0, 0.0]}[axis]
