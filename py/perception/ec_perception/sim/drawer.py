"""Building a drawer (see ``mechanisms``) into a MuJoCo spec."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .mechanism_parts import GRASP_SOLIMP, GRASP_SOLREF, STIFF_SOLIMP, STIFF_SOLREF, Built, axis_quat, box_geom, quat_from_columns, rot_x, rot_x_matrix, stiff_joint, yaw_quat
from .mechanism_spec import KEEPER_HI, KEEPER_LO, LATCH_LEN, LATCH_LO, LATCH_WIDTH, DrawerSpec, SpecError, keeper_half_width


def build_drawer(spec: mujoco.MjSpec, s: DrawerSpec, pos, yaw: float) -> Built:
    c, d, hd = s.cabinet, s.drawer, s.handle
    n = s.name
    depth, width, height = c.size
    w = c.wall
    base = spec.worldbody.add_body(name=f"{n}_base", mocap=True, pos=list(pos), quat=yaw_quat(yaw))
    # Cabinet: the front face of the closed drawer is the plane x = 0; the carcass spans x ∈ [0, depth].
    col = dict(rgba=c.color)
    box_geom(base, f"{n}_bottom", [0, -width / 2, 0], [depth, width / 2, w], **col)
    box_geom(base, f"{n}_top", [0, -width / 2, height - w], [depth, width / 2, height], **col)
    box_geom(base, f"{n}_left", [0, -width / 2, w], [depth, -width / 2 + w, height - w], **col)
    box_geom(base, f"{n}_right", [0, width / 2 - w, w], [depth, width / 2, height - w], **col)
    box_geom(base, f"{n}_back", [depth - w, -width / 2 + w, w], [depth, width / 2 - w, height - w], **col)
    fw, fh = d.front_size
    zc = d.handle_height
    # Drawer: front plate (x ∈ [−t, 0]) and a box body behind it.
    drawer = base.add_body(name=f"{n}_drawer_body", pos=[0, 0, 0])
    stiff_joint(drawer, f"{n}_drawer", mujoco.mjtJoint.mjJNT_SLIDE, [-1, 0, 0], d.travel, damping=d.damping, frictionloss=d.frictionloss)
    t = d.front_thickness
    dc = dict(rgba=d.color, mass=0.3)
    box_geom(drawer, f"{n}_front", [-t, -fw / 2, zc - fh / 2], [0, fw / 2, zc + fh / 2], **dc)
    inner = depth - w - 0.02
    side = 0.01
    box_geom(drawer, f"{n}_tray", [0, -fw / 2 + 0.01, zc - fh / 2 + 0.005], [inner, fw / 2 - 0.01, zc - fh / 2 + 0.005 + side], **dc)
    box_geom(drawer, f"{n}_tray_back", [inner - side, -fw / 2 + 0.01, zc - fh / 2 + 0.005], [inner, fw / 2 - 0.01, zc + fh / 2 - 0.02], **dc)
    # Rails keep the drawer from dropping out of the carcass: the tray rests on the bottom panel.
    # Handle: hub through the front, bar in front of it; latch behind the front on the hub.
    handle = drawer.add_body(name=f"{n}_handle_body", pos=[-t - hd.standoff, 0, zc], quat=rot_x(hd.rest_angle))
    stiff_joint(handle, f"{n}_handle", mujoco.mjtJoint.mjJNT_HINGE, [-1, 0, 0], hd.max_angle, stiffness=hd.stiffness, springref=0.0, damping=hd.damping)
    hc = dict(rgba=hd.color)
    handle.add_geom(
        name=f"{n}_hub",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.012, (hd.standoff + t + 0.02) / 2, 0],
        pos=[(hd.standoff + t + 0.02) / 2 - 0.005, 0, 0],
        quat=axis_quat("x"),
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
    handle.add_body(name=f"{n}_grasp", pos=[0, 0, 0], quat=quat_from_columns([0, 1, 0], [0, 0, 1], [1, 0, 0]))
    # Latch: a tongue along the handle's +z behind the front plate; a keeper on the cabinet sits
    # between the front plate's back face (x = 0) and the tongue, in the tongue's sector at rest, so
    # pulling is blocked. Turning the handle swings the tongue out of the keeper's sector; the
    # keeper's half-width is solved so that the tongue clears its inner corner at release_angle.
    latch_lo, latch_len, latch_w = LATCH_LO, LATCH_LEN, LATCH_WIDTH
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
    k_lo, k_hi = KEEPER_LO, KEEPER_HI
    keeper_half = keeper_half_width(hd.release_angle, k_lo, latch_w / 2)
    if math.hypot(keeper_half, k_lo) >= latch_lo + latch_len:
        raise SpecError(f"{s.name}: handle.release_angle: {hd.release_angle} rad needs a keeper wider than the latch reaches")
    # Keeper x ∈ [0.001, 0.004]: 4 mm of play before the tongue (x ≥ 0.008) meets it.
    centre = np.array([0.0025, 0.0, zc]) + rot_x_matrix(hd.rest_angle) @ np.array([0.0, 0.0, (k_lo + k_hi) / 2])
    base.add_geom(
        name=f"{n}_keeper",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=centre,
        quat=rot_x(hd.rest_angle),
        size=[0.0015, keeper_half, (k_hi - k_lo) / 2],
        rgba=[0.3, 0.3, 0.3, 1],
        solref=STIFF_SOLREF,
        solimp=STIFF_SOLIMP,
    )
    return Built.named(n, "drawer", ["handle", "drawer"], [hd.release_angle, d.travel], hd.thickness, "bar", open_fraction=0.8)
