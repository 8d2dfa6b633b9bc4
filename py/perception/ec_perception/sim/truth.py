"""The mechanism in the sidecar beyond what a robot sees: its truth, published as a
``PrivilegedState`` only when the runtime asks (the demonstrator and the trial judges), and the
motion of its base that scene commands start."""

from __future__ import annotations

import logging
import math

import numpy as np

from ..messages import FINGER_LEFT, FINGER_RIGHT, MECH_DRAWER, MECH_LOCK, MECH_NONE, PrivilegedState

log = logging.getLogger("ec_perception.sim.sidecar")


class MechanismTruth:
    """The scene's mechanism as a ``PrivilegedState``: joint positions, true base and grasp poses,
    which fingers touch the part (kind ``MECH_NONE`` in a scene without one)."""

    def __init__(self, world):
        m = world.model
        self.world = world
        self.state = PrivilegedState()
        mech = world.scene.mechanism
        p = self.state
        if mech is None:
            p.kind = MECH_NONE
            self._mech = None
            return
        p.kind = MECH_LOCK if mech.kind == "lock" else MECH_DRAWER
        p.travels[0], p.travels[1] = mech.travels
        p.grasp_width = mech.grasp_width
        p.open_fraction = mech.open_fraction
        fingers = [m.body(n).id for n in ("panda_leftfinger", "panda_rightfinger")]
        self._mech = {
            "qpos": [int(m.joint(j).qposadr[0]) for j in mech.joints],
            "base": m.body(mech.base_body).id,
            "grasp": m.body(mech.grasp_body).id,
            "grasp_geoms": {m.geom(g).id for g in mech.grasp_geoms},
            "finger_bodies": fingers,
        }

    def fill(self, seq: int, step: int) -> PrivilegedState:
        """The state now, stamped with the command's ``seq`` and the ``step``."""
        p, d, m = self.state, self.world.data, self.world.model
        p.seq, p.step, p.time = seq, step, d.time
        info = self._mech
        if info is None:
            return p
        p.joint_positions[0] = d.qpos[info["qpos"][0]]
        p.joint_positions[1] = d.qpos[info["qpos"][1]]
        for target, body in ((p.base_pose, info["base"]), (p.grasp_pose, info["grasp"])):
            target[0:3] = d.xpos[body]
            target[3:7] = d.xquat[body]
        contacts = 0
        geoms = info["grasp_geoms"]
        left, right = info["finger_bodies"]
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            other = g2 if g1 in geoms else g1 if g2 in geoms else None
            if other is None:
                continue
            body = m.geom_bodyid[other]
            contacts |= FINGER_LEFT if body == left else FINGER_RIGHT if body == right else 0
        p.finger_contacts = contacts
        return p


class BaseMotion:
    """The mechanism's base is a mocap body: scene commands move it (linear in x, y, yaw)."""

    def __init__(self, world):
        m = world.model
        mech = world.scene.mechanism
        self.world = world
        #: The base's mocap index; −1: the scene has no mechanism to move.
        self.mocap = int(m.body_mocapid[m.body(mech.base_body).id]) if mech is not None else -1
        self._motion = None  # (start xyz, start yaw, dx, dy, dyaw, total steps, steps done)

    def start(self, dx: float, dy: float, dyaw: float, duration: float) -> None:
        if self.mocap < 0:
            log.info("scene command ignored: the scene has no mechanism")
            return
        d = self.world.data
        q = d.mocap_quat[self.mocap]
        yaw = 2.0 * math.atan2(q[3], q[0])
        steps = max(1, int(round(duration / self.world.model.opt.timestep)))
        self._motion = (d.mocap_pos[self.mocap].copy(), yaw, dx, dy, dyaw, steps, 0)
        log.info("moving the mechanism base by (%.3f m, %.3f m, %.3f rad) over %.3f s", dx, dy, dyaw, duration)

    def advance(self) -> None:
        """One control period of the motion under way, if any."""
        if self._motion is None:
            return
        start, yaw, dx, dy, dyaw, steps, done = self._motion
        done += 1
        s = min(done / steps, 1.0)
        d = self.world.data
        d.mocap_pos[self.mocap] = start + np.array([s * dx, s * dy, 0.0])
        a = yaw + s * dyaw
        d.mocap_quat[self.mocap] = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        self._motion = None if done >= steps else (start, yaw, dx, dy, dyaw, steps, done)

    def stop(self) -> None:
        self._motion = None
