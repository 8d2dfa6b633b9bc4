"""Building a lock (see ``mechanisms``) into a MuJoCo spec."""

from __future__ import annotations

import mujoco

from .mechanism_parts import GRASP_SOLIMP, GRASP_SOLREF, STIFF_SOLIMP, STIFF_SOLREF, Built, axis_quat, box_geom, quat_from_columns, stiff_joint, yaw_quat
from .mechanism_spec import LockKnob, LockSpec


def build_lock(spec: mujoco.MjSpec, s: LockSpec, pos, yaw: float) -> Built:
    h, sl, k, sp = s.housing, s.slot, s.knob, s.spring
    r, c, cv = sl.pin_radius, sl.clearance, sl.vertical_clearance
    n = s.name
    base = spec.worldbody.add_body(name=f"{n}_base", mocap=True, pos=list(pos), quat=yaw_quat(yaw))
    margin = r + 0.01
    x0, x1 = -margin, sl.travel + cv + margin
    half_y = h.depth / 2
    tp = h.plate_thickness
    z_base = h.base_thickness
    box_geom(base, f"{n}_baseplate", [x0 - 0.01, -half_y, 0.0], [x1 + 0.01, half_y, z_base], h.color)
    z0 = z_base + sl.rest_height  # pin centre at rest
    zj = z0 + sl.lift  # junction (channel axis)
    top = z_base + h.height
    y_plate = (-tp / 2, tp / 2)
    plate = dict(rgba=h.plate_color, friction=[sl.friction, 0.005, 0.0001], solref=STIFF_SOLREF, solimp=STIFF_SOLIMP)
    eps = 0.0005

    housing = base

    def wall(name, xa, xb, za, zb):
        if xb - xa > 1e-6 and zb - za > 1e-6:
            box_geom(housing, f"{n}_{name}", [xa, y_plate[0], za], [xb, y_plate[1], zb], **plate)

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
    spring = dict(springref=0.0, damping=sp.damping, frictionloss=sp.frictionloss)
    stiff_joint(carriage, f"{n}_lift", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1], sl.lift + sl.overshoot, stiffness=sp.lift_stiffness, **spring)
    carriage.add_geom(name=f"{n}_carriage_mass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], mass=0.005, contype=0, conaffinity=0, group=3)
    slider = carriage.add_body(name=f"{n}_slider")
    stiff_joint(slider, f"{n}_slide", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0], sl.travel, stiffness=sp.slide_stiffness, **spring)
    pin_half = tp / 2 + 0.006
    slider.add_geom(
        name=f"{n}_pin",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, pin_half, 0],
        quat=axis_quat("y"),
        rgba=k.stem_color,
        friction=[sl.friction, 0.005, 0.0001],
        mass=0.01,
        solref=STIFF_SOLREF,
        solimp=STIFF_SOLIMP,
    )
    stem_t = 0.008
    y_stem = -(tp / 2 + 0.006 + stem_t / 2)
    knob_z = top - z0 + k.clearance_above_plate  # knob centre, slider frame
    box_geom(slider, f"{n}_stem", [-stem_t / 2, y_stem - stem_t / 2, -r], [stem_t / 2, y_stem + stem_t / 2, knob_z - k.height / 2], k.stem_color, mass=0.01, contype=0, conaffinity=0)
    knob_geom = _knob_geom(slider, f"{n}_knob", k, [0.0, y_stem, knob_z])
    knob_geom.mass = k.mass
    # Grasp frame = the TCP's frame when grasping: z (approach) down, y (finger closing) along the
    # slide, so the fingers push the knob along the channel.
    slider.add_body(name=f"{n}_grasp", pos=[0.0, y_stem, knob_z], quat=quat_from_columns([0, 1, 0], [1, 0, 0], [0, 0, -1]))
    return Built.named(n, "lock", ["lift", "slide"], [sl.lift, sl.travel], k.width, "knob", open_fraction=0.9, notch_depth=sl.notch_depth)


def _knob_geom(body, name: str, k: LockKnob, pos):
    common = dict(name=name, rgba=k.color, friction=[k.friction, 0.02, 0.001], condim=4, pos=pos, solref=GRASP_SOLREF, solimp=GRASP_SOLIMP)
    if k.shape == "box":
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[k.width / 2, k.depth / 2, k.height / 2], **common)
    if k.shape == "cylinder":
        # Axis along y: the fingers close on the round side along x.
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[k.width / 2, k.depth / 2, 0], quat=axis_quat("y"), **common)
    if k.shape == "sphere":
        return body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[k.width / 2, 0, 0], **common)
    return body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[k.width / 2, max(k.depth / 2 - k.width / 2, 0.001), 0], quat=axis_quat("y"), **common)
