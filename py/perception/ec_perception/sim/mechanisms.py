"""Mechanisms built from spec files (``assets/mechanisms/*.toml``) into a MuJoCo spec.

Two types, each with variants that differ only in their spec:

* **lock** — a housing lying on the table with a vertical slot plate. A knob, grasped from above,
  sits on a stem whose pin runs in an L-shaped slot: first lifted (a vertical slot that continues
  ``overshoot`` above the junction), then slid sideways through a narrow horizontal channel that
  branches off at the junction (pin clearance ``clearance`` ≤ 1.5 mm), optionally dropping into a
  notch at the end. Lifting without pressing sideways ends above the channel; sliding before the
  junction is blocked. Joints: ``<name>_lift`` (slide, up) and ``<name>_slide`` (slide, along the
  lock's x axis).
* **drawer** — a cabinet with a drawer on a prismatic joint (``<name>_drawer``, pulled along the
  cabinet's −x axis, toward the robot when the cabinet faces it) and a bar handle on a revolute
  joint about the pull axis (``<name>_handle``). A latch on the handle hub sits behind a keeper of
  the cabinet until the handle is turned past ``release_angle`` (≥ 45°): before that, the drawer
  does not slide.

Every mechanism hangs below a mocap body ``<name>_base`` (its pose on the table), so scenes can
place it and the runtime can move it while the robot approaches. Slots and catches are primitive
geoms (MuJoCo collides meshes by their convex hull).

Frames: a lock's frame L has its origin on the table top below the pin's rest position, x along the
slide, z up; a drawer's frame D has its origin on the table top below the handle axis at the
closed drawer front, x pointing into the cabinet (the pull direction is −x), z up.

The parts: ``mechanism_spec`` (the spec types, reading and checking a file), ``lock`` and
``drawer`` (the builders), ``mechanism_parts`` (what the builders share: contact stiffness,
``Built``, geometry helpers).
"""

from __future__ import annotations

import mujoco

from .drawer import build_drawer
from .lock import build_lock
from .mechanism_parts import GRASP_SOLIMP, GRASP_SOLREF, STIFF_SOLIMP, STIFF_SOLREF, Built
from .mechanism_spec import DrawerSpec, LockSpec, SpecError, available, load_spec, spec_dir


def build(spec: mujoco.MjSpec, mech: LockSpec | DrawerSpec, pos, yaw: float) -> Built:
    return (build_lock if mech.kind == "lock" else build_drawer)(spec, mech, pos, yaw)


__all__ = [
    "GRASP_SOLIMP",
    "GRASP_SOLREF",
    "STIFF_SOLIMP",
    "STIFF_SOLREF",
    "Built",
    "DrawerSpec",
    "LockSpec",
    "SpecError",
    "available",
    "build",
    "load_spec",
    "spec_dir",
]
