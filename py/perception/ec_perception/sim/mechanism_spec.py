"""Mechanism spec files (``assets/mechanisms/*.toml``): the spec types of both mechanism types,
reading a file into them and the checks that name the file and the field of a spec that cannot be
built."""

from __future__ import annotations

import copy
import functools
import math
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, get_origin, get_type_hints

from .. import project_root

MAX_LOCK_CLEARANCE = 0.0015
KNOB_SHAPES = ("box", "cylinder", "capsule", "sphere")


class SpecError(ValueError):
    """A mechanism spec that cannot be built; the message names the file and the field."""


# -- spec types ------------------------------------------------------------------------------------
Color = list  # [r, g, b, a] in [0, 1]


def rgba(r: float, g: float, b: float, a: float = 1.0) -> Any:
    """A spec's default colour (a fresh list for every spec)."""
    return field(default_factory=lambda: [r, g, b, a])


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
    color: Color = rgba(0.55, 0.57, 0.6)
    plate_color: Color = rgba(0.45, 0.47, 0.5)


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
    color: Color = rgba(0.8, 0.2, 0.15)
    stem_color: Color = rgba(0.3, 0.3, 0.32)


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
    color: Color = rgba(0.85, 0.83, 0.78)


@dataclass
class DrawerBox:
    #: Drawer front: width (y) and height (z) (m); the drawer body fits the cabinet opening.
    front_size: list
    #: Height of the handle axis above the table (m).
    handle_height: float
    #: Prismatic travel (m), at least 0.15.
    travel: float
    front_thickness: float = 0.02
    color: Color = rgba(0.7, 0.55, 0.4)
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
    color: Color = rgba(0.75, 0.76, 0.78)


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


#: A drawer's latch (handle frame, m, along the handle's +z from the hub): the tongue from
#: LATCH_LO up LATCH_LEN, LATCH_WIDTH wide; the keeper on the cabinet from KEEPER_LO to KEEPER_HI.
LATCH_LO, LATCH_LEN, LATCH_WIDTH = 0.02, 0.08, 0.012
KEEPER_LO, KEEPER_HI = 0.03, LATCH_LO + LATCH_LEN + 0.01


def keeper_half_width(release: float, inner: float, tongue_half: float) -> float:
    """Half-width h of a keeper whose inner corner (h, inner) a tongue of half-width
    `tongue_half`, turning about the axis, just clears at angle `release`:
    atan2(h, inner) + asin(tongue_half / |(h, inner)|) = release (bisection; monotonic in h)."""
    lo, hi = 1e-4, 1.0
    for _ in range(60):
        h = 0.5 * (lo + hi)
        angle = math.atan2(h, inner) + math.asin(min(1.0, tongue_half / math.hypot(h, inner)))
        lo, hi = (h, hi) if angle < release else (lo, h)
    return 0.5 * (lo + hi)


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
    # The keeper stands KEEPER_HI above the hub, turned by the rest angle: under the carcass's
    # top panel, or the drawer is built jammed (a handle 0.29 m up in a 0.40 m cabinet did not
    # turn for the demonstrator at all).
    keeper_half = keeper_half_width(hd.release_angle, KEEPER_LO, LATCH_WIDTH / 2)
    latch_top = d.handle_height + KEEPER_HI * abs(math.cos(hd.rest_angle)) + keeper_half * abs(math.sin(hd.rest_angle))
    panel = c.size[2] - c.wall
    _check(
        path,
        latch_top <= panel,
        "drawer.handle_height",
        f"{d.handle_height} m puts the latch's top at {latch_top:.3f} m, into the cabinet's top panel (from {panel:.3f} m): "
        f"at most {d.handle_height - (latch_top - panel):.3f} m, or a taller cabinet.size",
    )
    _check(path, hd.max_angle > hd.release_angle + 0.2, "handle.max_angle", f"must exceed release_angle + 0.2 rad, got {hd.max_angle}")
    for name in ("length", "thickness", "standoff", "stiffness", "friction"):
        v = getattr(hd, name)
        _check(path, v > 0, f"handle.{name}", f"must be > 0, got {v}")
    _check(path, hd.thickness <= 0.05, "handle.thickness", f"must be <= 0.05 m to fit the gripper, got {hd.thickness}")
    for name, color in (("cabinet.color", c.color), ("drawer.color", d.color), ("handle.color", hd.color)):
        _check_color(path, name, color)


@functools.lru_cache(maxsize=64)
def _parsed(path: Path, mtime_ns: int, size: int) -> LockSpec | DrawerSpec:
    """A spec file parsed once per version of it (a sidecar rebuilds scenes in place, many per second)."""
    return _parse(path)


def load_spec(path: Path) -> LockSpec | DrawerSpec:
    path = Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise SpecError(f"{path}: no such mechanism spec") from None
    # A copy: callers may change their spec (variants) without changing the cached one.
    return copy.deepcopy(_parsed(path, stat.st_mtime_ns, stat.st_size))


def _parse(path: Path) -> LockSpec | DrawerSpec:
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
