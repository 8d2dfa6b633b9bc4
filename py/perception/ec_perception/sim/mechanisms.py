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
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, get_origin, get_type_hints

import mujoco
import numpy as np

from .. import project_root

MAX_LOCK_CLEARANCE = 0.0015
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
KNOB_SHAPES = ("box", "cylinder", "capsule", "sphere")


class SpecError(ValueError):
    """A mechanism spec that cannot be built; the message names the file and the field."""


# -- spec types ------------------------------------------------------------------------------------
Color = list  # [r, g, b, a] in [0, 1]


@dataclass
class LockHousing:
    #: Length of the slot plate along the slide (m); must hold the slide travel plus margins.
    length: float
    #: Height of the slot plate above the base plate (m); must hold the lift plus margins.
    height: float
    #: Depth of the base plate across the slide (m).
    depth: float
    plate_thickness: float = 0.01
    base_thickness: float = 0.012
    color: Color = field(default_factory=lambda: [0.55, 0.57, 0.6, 1.0])
    plate_color: Color = field(default_factory=lambda: [0.45, 0.47, 0.5, 1.0])


@dataclass
class LockSlot:
    pin_radius: float
    #: Junction height above the pin's rest position (m).
    lift: float
    #: How far the vertical slot continues above the junction (m).
    overshoot: float
    #: Slide travel along the channel (m).
    travel: float
    #: Channel height minus pin diameter (m), at most 1.5 mm.
    clearance: float
    #: Vertical slot width minus pin diameter (m).
    vertical_clearance: float = 0.002
    #: 0 = no notch; else the pin drops this far at the end of the channel (m).
    notch_depth: float = 0.0
    #: Coulomb friction between pin and slot.
    friction: float = 0.3
    #: Height of the pin's rest position above the base plate (m).
    rest_height: float = 0.02


@dataclass
class LockSpring:
    #: Return springs (N/m) pulling the pin back down and back along the channel.
    lift_stiffness: float = 30.0
    slide_stiffness: float = 8.0
    damping: float = 2.0
    #: Dry friction of each joint (N).
    frictionloss: float = 0.2


@dataclass
class LockKnob:
    #: "box", "cylinder", "capsule" or "sphere" (diameter = width).
    shape: str
    #: Extent along the lock's x axis: the grasp width (m).
    width: float
    #: Extent along y (m).
    depth: float
    #: Extent along z (m).
    height: float
    #: Height of the knob's centre above the slot plate top (m).
    clearance_above_plate: float = 0.04
    mass: float = 0.05
    friction: float = 1.2
    color: Color = field(default_factory=lambda: [0.8, 0.2, 0.15, 1.0])
    stem_color: Color = field(default_factory=lambda: [0.3, 0.3, 0.32, 1.0])


@dataclass
class LockSpec:
    kind: str
    name: str
    housing: LockHousing
    slot: LockSlot
    knob: LockKnob
    spring: LockSpring = field(default_factory=LockSpring)
    description: str = ""


@dataclass
class DrawerCabinet:
    #: Outer size of the cabinet: depth along x, width along y, height along z (m).
    size: list
    wall: float = 0.015
    color: Color = field(default_factory=lambda: [0.85, 0.83, 0.78, 1.0])


@dataclass
class DrawerBox:
    #: Drawer front: width (y) and height (z) (m); the drawer body fits the cabinet opening.
    front_size: list
    #: Height of the handle axis above the table (m).
    handle_height: float
    #: Prismatic travel (m), at least 0.15.
    travel: float
    front_thickness: float = 0.02
    color: Color = field(default_factory=lambda: [0.7, 0.55, 0.4, 1.0])
    damping: float = 4.0
    frictionloss: float = 1.0


@dataclass
class DrawerHandle:
    #: Bar length (m) and thickness (the grasp width, m).
    length: float
    thickness: float
    #: Distance of the bar in front of the drawer front (m).
    standoff: float = 0.04
    #: Angle of the bar about the pull axis at rest (rad, 0 = horizontal).
    rest_angle: float = 0.0
    #: The latch clears the keeper once the handle has turned this far (rad, ≥ π/4).
    release_angle: float = 0.9
    #: Joint range of the handle from rest (rad).
    max_angle: float = 1.5
    #: Return spring (N·m/rad) and damping (N·m·s/rad) of the handle.
    stiffness: float = 0.3
    damping: float = 0.05
    friction: float = 1.2
    color: Color = field(default_factory=lambda: [0.75, 0.76, 0.78, 1.0])


@dataclass
class DrawerSpec:
    kind: str
    name: str
    cabinet: DrawerCabinet
    drawer: DrawerBox
    handle: DrawerHandle
    description: str = ""


SPEC_TYPES = {"lock": LockSpec, "drawer": DrawerSpec}


# -- loading and validation ------------------------------------------------------------------------
def _convert(path: Path, where: str, hint: Any, value: Any) -> Any:
    if is_dataclass(hint):
        if not isinstance(value, dict):
            raise SpecError(f"{path}: [{where}] must be a table, got {value!r}")
        return _build(path, where, hint, value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SpecError(f"{path}: {where} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise SpecError(f"{path}: {where} must be a string, got {value!r}")
        return value
    if hint is list or get_origin(hint) is list:
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise SpecError(f"{path}: {where} must be a list of numbers, got {value!r}")
        return [float(v) for v in value]
    raise TypeError(f"unsupported spec field type {hint!r}")


def _build(path: Path, where: str, cls, table: dict):
    hints = get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in table:
        if key not in known:
            name = f"{where}.{key}" if where else key
            raise SpecError(f"{path}: unknown field '{name}' (expected one of: {', '.join(sorted(known))})")
    values = {}
    for f in fields(cls):
        name = f"{where}.{f.name}" if where else f.name
        if f.name in table:
            values[f.name] = _convert(path, name, hints[f.name], table[f.name])
    missing = [f.name for f in fields(cls) if f.name not in table and _required(f)]
    if missing:
        name = ", ".join(f"{where}.{m}" if where else m for m in missing)
        raise SpecError(f"{path}: missing field(s) {name}")
    return cls(**values)


def _required(f) -> bool:
    from dataclasses import MISSING

    return f.default is MISSING and f.default_factory is MISSING


def _check(path: Path, ok: bool, field_name: str, message: str) -> None:
    if not ok:
        raise SpecError(f"{path}: {field_name}: {message}")


def _check_color(path: Path, name: str, color: list) -> None:
    _check(path, len(color) == 4 and all(0.0 <= c <= 1.0 for c in color), name, f"expected [r, g, b, a] in 0..1, got {color}")


def _validate_lock(path: Path, s: LockSpec) -> None:
    h, sl, k, sp = s.housing, s.slot, s.knob, s.spring
    for section, obj in (("housing", h), ("slot", sl), ("knob", k)):
        for f in fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, float) and f.name not in ("notch_depth",):
                _check(path, v > 0.0, f"{section}.{f.name}", f"must be > 0, got {v}")
    for f in fields(sp):
        v = getattr(sp, f.name)
        _check(path, v >= 0.0, f"spring.{f.name}", f"must be >= 0, got {v}")
    _check(path, sl.clearance <= MAX_LOCK_CLEARANCE, "slot.clearance", f"must be <= {MAX_LOCK_CLEARANCE} m (a narrow passage), got {sl.clearance}")
    _check(path, sl.notch_depth >= 0.0, "slot.notch_depth", f"must be >= 0, got {sl.notch_depth}")
    _check(path, sl.notch_depth < sl.lift, "slot.notch_depth", f"must be smaller than slot.lift ({sl.lift}), got {sl.notch_depth}")
    margin = sl.pin_radius + 0.01
    needed = sl.travel + sl.vertical_clearance + 2 * margin
    _check(path, needed <= h.length, "slot.travel", f"{sl.travel} m does not fit the housing: travel + margins = {needed:.4f} m > housing.length = {h.length} m")
    top = sl.rest_height + sl.lift + sl.overshoot + sl.pin_radius + 0.008
    _check(path, top <= h.height, "slot.lift", f"{sl.lift} m does not fit the housing: the slot top at {top:.4f} m is above housing.height = {h.height} m")
    _check(path, sl.overshoot > sl.clearance / 2 + 0.001, "slot.overshoot", f"must exceed clearance/2 + 1 mm so that a pure lift passes the channel, got {sl.overshoot}")
    _check(path, k.shape in KNOB_SHAPES, "knob.shape", f"expected one of {', '.join(KNOB_SHAPES)}, got '{k.shape}'")
    _check(path, k.width <= 0.07, "knob.width", f"the gripper opens to 0.08 m; need <= 0.07, got {k.width}")
    for name, color in (("housing.color", h.color), ("housing.plate_color", h.plate_color), ("knob.color", k.color), ("knob.stem_color", k.stem_color)):
        _check_color(path, name, color)


def _validate_drawer(path: Path, s: DrawerSpec) -> None:
    c, d, hd = s.cabinet, s.drawer, s.handle
    _check(path, len(c.size) == 3 and all(v > 0 for v in c.size), "cabinet.size", f"expected [depth, width, height] > 0, got {c.size}")
    _check(path, len(d.front_size) == 2 and all(v > 0 for v in d.front_size), "drawer.front_size", f"expected [width, height] > 0, got {d.front_size}")
    _check(path, d.travel >= 0.15, "drawer.travel", f"must be >= 0.15 m, got {d.travel}")
    _check(path, d.travel <= c.size[0] - 2 * c.wall - 0.03, "drawer.travel", f"{d.travel} m does not fit the cabinet depth {c.size[0]} m")
    _check(path, d.front_size[0] <= c.size[1] - 2 * c.wall and d.front_size[1] <= c.size[2] - 2 * c.wall, "drawer.front_size", f"{d.front_size} does not fit the cabinet opening")
    bottom = d.handle_height - d.front_size[1] / 2
    _check(path, bottom >= c.wall and d.handle_height + d.front_size[1] / 2 <= c.size[2] - c.wall, "drawer.handle_height", f"{d.handle_height} m puts the drawer outside the cabinet")
    _check(path, hd.release_angle >= math.pi / 4, "handle.release_angle", f"must be >= pi/4 (45 deg), got {hd.release_angle}")
    _check(path, hd.max_angle > hd.release_angle + 0.2, "handle.max_angle", f"must exceed release_angle + 0.2 rad, got {hd.max_angle}")
    for name in ("length", "thickness", "standoff", "stiffness", "friction"):
        v = getattr(hd, name)
        _check(path, v > 0, f"handle.{name}", f"must be > 0, got {v}")
    _check(path, hd.thickness <= 0.05, "handle.thickness", f"must be <= 0.05 m to fit the gripper, got {hd.thickness}")
    for name, color in (("cabinet.color", c.color), ("drawer.color", d.color), ("handle.color", hd.color)):
        _check_color(path, name, color)


def load_spec(path: Path) -> LockSpec | DrawerSpec:
    path = Path(path)
    try:
        table = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(f"{path}: no such mechanism spec") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: not valid TOML: {e}") from None
    kind = table.get("kind")
    if kind not in SPEC_TYPES:
        raise SpecError(f"{path}: kind: expected one of {sorted(SPEC_TYPES)}, got {kind!r}")
    spec = _build(path, "", SPEC_TYPES[kind], table)
    (_validate_lock if kind == "lock" else _validate_drawer)(path, spec)
    return spec


def spec_dir() -> Path:
    """``EC_MECHANISMS_DIR`` (your own mechanism specs), else ``assets/mechanisms``."""
    import os

    custom = os.environ.get("EC_MECHANISMS_DIR")
    return Path(custom) if custom else project_root() / "assets" / "mechanisms"


def available() -> dict[str, Path]:
    return {p.stem: p for p in sorted(spec_dir().glob("*.toml"))}


# -- building --------------------------------------------------------------------------------------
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


def _box(body, name: str, lo, hi, rgba, **kw):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=(lo + hi) / 2, size=(hi - lo) / 2, rgba=rgba, **kw)


def build_lock(spec: mujoco.MjSpec, s: LockSpec, pos, yaw: float) -> Built:
    h, sl, k, sp = s.housing, s.slot, s.knob, s.spring
    r, c, cv = sl.pin_radius, sl.clearance, sl.vertical_clearance
    n = s.name
    base = spec.worldbody.add_body(name=f"{n}_base", mocap=True, pos=list(pos), quat=_yaw_quat(yaw))
    margin = r + 0.01
    x0, x1 = -margin, sl.travel + cv + margin
    half_y = h.depth / 2
    tp = h.plate_thickness
    z_base = h.base_thickness
    _box(base, f"{n}_baseplate", [x0 - 0.01, -half_y, 0.0], [x1 + 0.01, half_y, z_base], h.color)
    z0 = z_base + sl.rest_height  # pin centre at rest
    zj = z0 + sl.lift  # junction (channel axis)
    top = z_base + h.height
    y_plate = (-tp / 2, tp / 2)
    plate = dict(rgba=h.plate_color, friction=[sl.friction, 0.005, 0.0001], solref=STIFF_SOLREF, solimp=STIFF_SOLIMP)
    eps = 0.0005

    housing = base

    def wall(name, xa, xb, za, zb):
        if xb - xa > 1e-6 and zb - za > 1e-6:
            _box(housing, f"{n}_{name}", [xa, y_plate[0], za], [xb, y_plate[1], zb], **plate)

    # Blocks that form the L-slot (pin centre moves in x ∈ [0, travel], z ∈ [z0, zj + overshoot]).
    wall("below_vertical", x0, cv + r, z_base, z0 - r - eps)
    wall("left_of_vertical", x0, -r - eps, z0 - r - eps, top)
    wall("above_vertical", -r - eps, cv + r, zj + sl.overshoot + r + eps, top)
    notch = sl.notch_depth > 0
    lower_end = (sl.travel - c - r) if notch else x1  # the notch is as narrow as the channel
    wall("below_channel", cv + r, lower_end, z_base, zj - r - c / 2)  # blocks sliding before the junction
    if notch:
        wall("notch_floor", lower_end, x1, z_base, zj - sl.notch_depth - r - eps)
    wall("above_channel", cv + r, x1, zj + r + c / 2, top)  # blocks sliding after an overshoot
    wall("channel_end", sl.travel + r + eps, x1, zj - r - c / 2 if not notch else zj - sl.notch_depth - r - eps, zj + r + c / 2)

    # The moving part: pin through the plate, a stem in front of it, the knob on top.
    # MuJoCo never collides a body with its parent (the geoms welded to it included), so the pin
    # sits two joints below the base: a carriage that lifts, and the slider that slides on it.
    carriage = base.add_body(name=f"{n}_carriage", pos=[0.0, 0.0, z0])
    carriage.add_joint(
        name=f"{n}_lift",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[0, 0, 1],
        range=[0.0, sl.lift + sl.overshoot],
        stiffness=sp.lift_stiffness,
        springref=0.0,
        damping=sp.damping,
        frictionloss=sp.frictionloss,
        solref_limit=STIFF_SOLREF,
        solimp_limit=STIFF_SOLIMP,
    )
    carriage.add_geom(name=f"{n}_carriage_mass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], mass=0.005, contype=0, conaffinity=0, group=3)
    slider = carriage.add_body(name=f"{n}_slider")
    slider.add_joint(
        name=f"{n}_slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[1, 0, 0],
        range=[0.0, sl.travel],
        stiffness=sp.slide_stiffness,
        springref=0.0,
        damping=sp.damping,
        frictionloss=sp.frictionloss,
        solref_limit=STIFF_SOLREF,
        solimp_limit=STIFF_SOLIMP,
    )
    pin_half = tp / 2 + 0.006
    slider.add_geom(
        name=f"{n}_pin",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, pin_half, 0],
        quat=_axis_quat("y"),
        rgba=k.stem_color,
        friction=[sl.friction, 0.005, 0.0001],
        mass=0.01,
        solref=STIFF_SOLREF,
        solimp=STIFF_SOLIMP,
    )
    stem_t = 0.008
    y_stem = -(tp / 2 + 0.006 + stem_t / 2)
    knob_z = top - z0 + k.clearance_above_plate  # knob centre, slider frame
    _box(slider, f"{n}_stem", [-stem_t / 2, y_stem - stem_t / 2, -r], [stem_t / 2, y_stem + stem_t / 2, knob_z - k.height / 2], k.stem_color, mass=0.01, contype=0, conaffinity=0)
    knob_geom = _knob_geom(slider, f"{n}_knob", k, [0.0, y_stem, knob_z])
    knob_geom.mass = k.mass
    # Grasp frame = the TCP's frame when grasping: z (approach) down, y (finger closing) along the
    # slide, so the fingers push the knob along the channel.
    slider.add_body(name=f"{n}_grasp", pos=[0.0, y_stem, knob_z], quat=_quat_from_columns([0, 1, 0], [1, 0, 0], [0, 0, -1]))
    return Built(
        name=n,
        kind="lock",
        base_body=f"{n}_base",
        joints=[f"{n}_lift", f"{n}_slide"],
        travels=[sl.lift, sl.travel],
        grasp_body=f"{n}_grasp",
        grasp_width=k.width,
        grasp_geoms=[f"{n}_knob"],
        open_fraction=0.9,
    )


def _knob_geom(body, name: str, k: LockKnob, pos):
    common = dict(name=name, rgba=k.color, friction=[k.friction, 0.02, 0.001], condim=4, pos=pos, solref=GRASP_SOLREF, solimp=GRASP_SOLIMP)
    if k.shape == "box":
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[k.width / 2, k.depth / 2, k.height / 2], **common)
    if k.shape == "cylinder":
        # Axis along y: the fingers close on the round side along x.
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[k.width / 2, k.depth / 2, 0], quat=_axis_quat("y"), **common)
    if k.shape == "sphere":
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[k.width / 2, 0, 0], **common)
    return body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[k.width / 2, max(k.depth / 2 - k.width / 2, 0.001), 0], quat=_axis_quat("y"), **common)


def build_drawer(spec: mujoco.MjSpec, s: DrawerSpec, pos, yaw: float) -> Built:
    c, d, hd = s.cabinet, s.drawer, s.handle
    n = s.name
    depth, width, height = c.size
    w = c.wall
    base = spec.worldbody.add_body(name=f"{n}_base", mocap=True, pos=list(pos), quat=_yaw_quat(yaw))
    # Cabinet: the front face of the closed drawer is the plane x = 0; the carcass spans x ∈ [0, depth].
    col = dict(rgba=c.color)
    _box(base, f"{n}_bottom", [0, -width / 2, 0], [depth, width / 2, w], **col)
    _box(base, f"{n}_top", [0, -width / 2, height - w], [depth, width / 2, height], **col)
    _box(base, f"{n}_left", [0, -width / 2, w], [depth, -width / 2 + w, height - w], **col)
    _box(base, f"{n}_right", [0, width / 2 - w, w], [depth, width / 2, height - w], **col)
    _box(base, f"{n}_back", [depth - w, -width / 2 + w, w], [depth, width / 2 - w, height - w], **col)
    fw, fh = d.front_size
    zc = d.handle_height
    # Drawer: front plate (x ∈ [−t, 0]) and a box body behind it.
    drawer = base.add_body(name=f"{n}_drawer_body", pos=[0, 0, 0])
    drawer.add_joint(
        name=f"{n}_drawer",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[-1, 0, 0],
        range=[0.0, d.travel],
        damping=d.damping,
        frictionloss=d.frictionloss,
        solref_limit=STIFF_SOLREF,
        solimp_limit=STIFF_SOLIMP,
    )
    t = d.front_thickness
    dc = dict(rgba=d.color, mass=0.3)
    _box(drawer, f"{n}_front", [-t, -fw / 2, zc - fh / 2], [0, fw / 2, zc + fh / 2], **dc)
    inner = depth - w - 0.02
    side = 0.01
    _box(drawer, f"{n}_tray", [0, -fw / 2 + 0.01, zc - fh / 2 + 0.005], [inner, fw / 2 - 0.01, zc - fh / 2 + 0.005 + side], **dc)
    _box(drawer, f"{n}_tray_back", [inner - side, -fw / 2 + 0.01, zc - fh / 2 + 0.005], [inner, fw / 2 - 0.01, zc + fh / 2 - 0.02], **dc)
    # Rails keep the drawer from dropping out of the carcass: the tray rests on the bottom panel.
    # Handle: hub through the front, bar in front of it; latch behind the front on the hub.
    handle = drawer.add_body(name=f"{n}_handle_body", pos=[-t - hd.standoff, 0, zc], quat=_rot_x(hd.rest_angle))
    handle.add_joint(
        name=f"{n}_handle",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[-1, 0, 0],
        range=[0.0, hd.max_angle],
        stiffness=hd.stiffness,
        springref=0.0,
        damping=hd.damping,
        solref_limit=STIFF_SOLREF,
        solimp_limit=STIFF_SOLIMP,
    )
    hc = dict(rgba=hd.color)
    handle.add_geom(
        name=f"{n}_hub",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.012, (hd.standoff + t + 0.02) / 2, 0],
        pos=[(hd.standoff + t + 0.02) / 2 - 0.005, 0, 0],
        quat=_axis_quat("x"),
        mass=0.05,
        contype=0,
        conaffinity=0,
        **hc,
    )
    handle.add_geom(
        name=f"{n}_bar",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hd.thickness / 2, hd.length / 2, hd.thickness / 2],
        friction=[hd.friction, 0.02, 0.001],
        condim=4,
        mass=0.05,
        solref=GRASP_SOLREF,
        solimp=GRASP_SOLIMP,
        **hc,
    )
    # Grasp frame = the TCP's frame when grasping: z (approach) into the cabinet, y (finger
    # closing direction) across the bar.
    handle.add_body(name=f"{n}_grasp", pos=[0, 0, 0], quat=_quat_from_columns([0, 1, 0], [0, 0, 1], [1, 0, 0]))
    # Latch: a tongue along the handle's +z behind the front plate; a keeper on the cabinet sits
    # between the front plate's back face (x = 0) and the tongue, in the tongue's sector at rest, so
    # pulling is blocked. Turning the handle swings the tongue out of the keeper's sector; the
    # keeper's half-width is solved so that the tongue clears its inner corner at release_angle.
    latch_lo, latch_len, latch_w = 0.02, 0.08, 0.012
    latch_x = hd.standoff + t + 0.012  # tongue centre behind the front plate, handle frame
    handle.add_geom(
        name=f"{n}_latch",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.004, latch_w / 2, latch_len / 2],
        pos=[latch_x, 0, latch_lo + latch_len / 2],
        mass=0.02,
        rgba=[0.3, 0.3, 0.3, 1],
        solref=STIFF_SOLREF,
        solimp=STIFF_SOLIMP,
    )
    k_lo = 0.03
    k_hi = latch_lo + latch_len + 0.01
    keeper_half = _keeper_half_width(hd.release_angle, k_lo, latch_w / 2)
    if math.hypot(keeper_half, k_lo) >= latch_lo + latch_len:
        raise SpecError(f"{s.name}: handle.release_angle: {hd.release_angle} rad needs a keeper wider than the latch reaches")
    # Keeper x ∈ [0.001, 0.004]: 4 mm of play before the tongue (x ≥ 0.008) meets it.
    centre = np.array([0.0025, 0.0, zc]) + _rot_x_matrix(hd.rest_angle) @ np.array([0.0, 0.0, (k_lo + k_hi) / 2])
    base.add_geom(
        name=f"{n}_keeper",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=centre,
        quat=_rot_x(hd.rest_angle),
        size=[0.0015, keeper_half, (k_hi - k_lo) / 2],
        rgba=[0.3, 0.3, 0.3, 1],
        solref=STIFF_SOLREF,
        solimp=STIFF_SOLIMP,
    )
    return Built(
        name=n,
        kind="drawer",
        base_body=f"{n}_base",
        joints=[f"{n}_handle", f"{n}_drawer"],
        travels=[hd.release_angle, d.travel],
        grasp_body=f"{n}_grasp",
        grasp_width=hd.thickness,
        grasp_geoms=[f"{n}_bar"],
        open_fraction=0.8,
    )


def build(spec: mujoco.MjSpec, mech: LockSpec | DrawerSpec, pos, yaw: float) -> Built:
    return (build_lock if mech.kind == "lock" else build_drawer)(spec, mech, pos, yaw)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _keeper_half_width(release: float, inner: float, tongue_half: float) -> float:
    """Half-width h of a keeper whose inner corner (h, inner) a tongue of half-width
    `tongue_half`, turning about the axis, just clears at angle `release`:
    atan2(h, inner) + asin(tongue_half / |(h, inner)|) = release (bisection; monotonic in h)."""
    lo, hi = 1e-4, 1.0
    for _ in range(60):
        h = 0.5 * (lo + hi)
        angle = math.atan2(h, inner) + math.asin(min(1.0, tongue_half / math.hypot(h, inner)))
        lo, hi = (h, hi) if angle < release else (lo, h)
    return 0.5 * (lo + hi)


def _quat_from_columns(x, y, z) -> list[float]:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.array([x, y, z], dtype=float).T.flatten())
    return list(quat)


def _rot_x_matrix(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_x(angle: float) -> list[float]:
    return [math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0]


def _axis_quat(axis: str) -> list[float]:
    """Rotation taking z onto the given axis (for cylinders and capsules)."""
    s = math.sqrt(0.5)
    return {"x": [s, 0.0, s, 0.0], "y": [s, -s, 0.0, 0.0], "z": [1.0, 0.0, 0.0, 0.0]}[axis]
