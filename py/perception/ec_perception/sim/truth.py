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
        p.notch_depth = mech.notch_depth
        fingers = [m.body(n).id for n in ("panda_leftfinger", "panda_rightfinger")]
        # Lookups over geoms and cached views, so that a watched step costs a few µs (numpy
        # calls on these small arrays cost more than plain Python on lists).
        finger_bit = [0] * m.ngeom
        for geom, body in enumerate(m.geom_bodyid.tolist()):
            finger_bit[geom] = FINGER_LEFT if body == fingers[0] else FINGER_RIGHT if body == fingers[1] else 0
        d = world.data
        self._mech = {
            "qpos": [int(m.joint(j).qposadr[0]) for j in mech.joints][:2],
            "base": m.body(mech.base_body).id,
            "grasp": m.body(mech.grasp_body).id,
            "part": frozenset(m.geom(g).id for g in mech.grasp_geoms),
            "finger_bit": finger_bit,
        }
        self._views = (d.qpos, d.xpos, d.xquat)
        self._joints = np.frombuffer(p.joint_positions, dtype=np.float64)
        self._base = np.frombuffer(p.base_pose, dtype=np.float64)
        self._grasp = np.frombuffer(p.grasp_pose, dtype=np.float64)

    def fill(self, seq: int, step: int) -> PrivilegedState:
        """The state now, stamped with the command's ``seq`` and the ``step``."""
        p, d = self.state, self.world.data
        p.seq, p.step, p.time = seq, step, d.time
        info = self._mech
        if info is None:
            return p
        qpos, xpos, xquat = self._views
        self._joints[:] = qpos[info["qpos"]]
        base, grasp = info["base"], info["grasp"]
        self._base[:3], self._base[3:] = xpos[base], xquat[base]
        self._grasp[:3], self._grasp[3:] = xpos[grasp], xquat[grasp]
        contacts = 0
        if d.ncon:
            # A finger touches the part: one geom of a contact is the part's, the other a finger's.
            part, finger_bit = info["part"], info["finger_bit"]
            for g1, g2 in d.contact.geom.tolist():
                on1, on2 = g1 in part, g2 in part
                if on1 != on2:
                    contacts |= finger_bit[g2 if on1 else g1]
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
