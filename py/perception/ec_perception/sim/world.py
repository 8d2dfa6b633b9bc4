"""The MuJoCo world: the Panda from ``assets/robots/panda/panda.urdf`` on a table, plus a scene.

The robot is imported from the same URDF the Rust runtime reads, then completed with ``MjSpec``:
torque actuators, gravity compensation applied as joint torques (as Franka's firmware does, so the
wrist sensor still feels the hand's weight), a force-limited parallel gripper, the wrist F/T
sensor and the eye-in-hand camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .. import messages, project_root
from . import mechanisms, scenes

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
FINGER_BODIES = ["panda_leftfinger", "panda_rightfinger"]
#: Franka's "ready" pose: TCP ~0.31 m in front of the base, 0.49 m above the table, pointing down.
READY_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
CONTROL_DT = 0.001
#: Camera intrinsics documented in panda.urdf (D435-like colour camera at 320×240).
IMAGE_WIDTH, IMAGE_HEIGHT = 320, 240
FX = FY = 308.0
CX, CY = 160.0, 120.0
CAMERA_NAME = "wrist"
#: Gripper: a position servo on the finger distance with a force limit set per command.
GRIPPER_KP = 2000.0
GRIPPER_KV = 60.0
GRIPPER_MAX_FORCE = 70.0
#: Reflected rotor inertia per arm joint (kg·m²), a value typical for Panda-sized harmonic drives.
ARMATURE = 0.1


UnknownSceneError = scenes.UnknownSceneError


def default_urdf() -> Path:
    return project_root() / "assets" / "robots" / "panda" / "panda.urdf"


def build_spec(scene: str = "empty", seed: int = 0, urdf: Path | None = None) -> mujoco.MjSpec:
    return build_scene(scene, seed, urdf)[0]


def build_scene(scene: str = "empty", seed: int = 0, urdf: Path | None = None) -> tuple[mujoco.MjSpec, scenes.SceneInfo]:
    scenes.parse(scene)  # unknown names fail before any work
    urdf = Path(urdf) if urdf else default_urdf()
    if not urdf.is_file():
        raise FileNotFoundError(f"URDF not found: {urdf}")
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.option.timestep = CONTROL_DT
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Grasps hold: elliptic friction cones with a high impedance ratio make friction stiff, so a
    # grasped knob does not creep out of the fingers under a steady load (MuJoCo's soft contacts
    # otherwise let it slide slowly). Measured through the loop with the stiff grasp contacts:
    # impratio 10 let lock 3's ball creep 2.9 mm under a 20 N pull plus a 20 N push and lock 2's
    # knob 1.2 mm through an opening; 100 keeps both under 0.35 mm, at no measurable step cost.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 100.0
    spec.visual.global_.offwidth = max(IMAGE_WIDTH, 640)
    spec.visual.global_.offheight = max(IMAGE_HEIGHT, 480)
    spec.visual.quality.shadowsize = 0

    for body in spec.bodies:
        if body.name.startswith("panda_"):
            body.gravcomp = 1.0
    for geom in spec.geoms:
        # The URDF's <visual> elements import as group-1 geoms that collide with nothing; its
        # <collision> elements collide with the world but not with each other (contype 1,
        # conaffinity 0).
        if geom.contype == 0 and geom.conaffinity == 0:
            continue
        geom.contype, geom.conaffinity = 1, 0
        geom.friction = [1.0, 0.005, 0.0001]
    for name in FINGER_BODIES:
        # Finger pads as stiff as the knobs and handles they grasp (mechanisms.GRASP_SOLREF).
        for geom in spec.body(name).geoms:
            if geom.contype or geom.conaffinity:
                geom.solref = mechanisms.GRASP_SOLREF
                geom.solimp = mechanisms.GRASP_SOLIMP
    for name in ARM_JOINTS:
        joint = spec.joint(name)
        joint.actgravcomp = True  # gravity compensation arrives as joint torque, like Franka's
        joint.armature = ARMATURE
    # The URDF's mimic joint already couples the fingers (MuJoCo imports it as a joint equality).
    # Franka's fingers share one drive: the coupling is rigid. With MuJoCo's default (soft)
    # equality, a grasped handle pushed along the closing direction shifted both fingers 10 mm
    # off centre, so the coupling is as stiff as the grasp contacts.
    for eq in spec.equalities:
        if eq.type == mujoco.mjtEq.mjEQ_JOINT and {eq.name1, eq.name2} == set(FINGER_JOINTS):
            eq.solref = mechanisms.GRASP_SOLREF
            eq.solimp = mechanisms.GRASP_SOLIMP
    width = spec.add_tendon(name="gripper_width")
    for name in FINGER_JOINTS:
        width.wrap_joint(name, 1.0)

    for name in ARM_JOINTS:
        joint = spec.joint(name)
        # The URDF's <limit effort> arrives as the joint's actuator force range; it becomes the
        # motor's ctrl range (the robot clamps commands) and the joint itself is left unlimited so
        # that gravity compensation, added through the actuator, is never clipped.
        effort = float(joint.actfrcrange[1])
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(name=f"motor_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-effort, effort]
    grip = spec.add_actuator(name="gripper", target="gripper_width", trntype=mujoco.mjtTrn.mjTRN_TENDON)
    grip.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    grip.gainprm[0] = GRIPPER_KP
    grip.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    grip.biasprm[:3] = [0.0, -GRIPPER_KP, -GRIPPER_KV]
    grip.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.ctrlrange = [0.0, 0.08]
    grip.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.forcerange = [-GRIPPER_MAX_FORCE, GRIPPER_MAX_FORCE]

    hand = spec.body("panda_hand")
    # The sensor frame is panda_ft_sensor; the hand is rotated −45° about z from it, so the site
    # turns back by +45° to report in sensor axes.
    hand.add_site(name="ft_site", pos=[0, 0, 0], quat=[math.cos(math.pi / 8), 0, 0, math.sin(math.pi / 8)])
    # Sensor order = messages.SENSOR_BLOCK (RobotState's q, dq, tau_measured, wrench_sensor,
    # gripper_width, contiguous): one copy of sensordata[:SENSOR_BLOCK_LEN] fills it.
    joint, obj_joint = mujoco.mjtSensor, mujoco.mjtObj.mjOBJ_JOINT
    for name in ARM_JOINTS:
        spec.add_sensor(name=f"q_{name}", type=joint.mjSENS_JOINTPOS, objtype=obj_joint, objname=name)
    for name in ARM_JOINTS:
        spec.add_sensor(name=f"dq_{name}", type=joint.mjSENS_JOINTVEL, objtype=obj_joint, objname=name)
    for name in ARM_JOINTS:
        spec.add_sensor(
            name=f"tau_{name}",
            type=joint.mjSENS_ACTUATORFRC,
            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
            objname=f"motor_{name}",
        )
    site = mujoco.mjtObj.mjOBJ_SITE
    spec.add_sensor(name="ft_force", type=joint.mjSENS_FORCE, objtype=site, objname="ft_site")
    spec.add_sensor(name="ft_torque", type=joint.mjSENS_TORQUE, objtype=site, objname="ft_site")
    spec.add_sensor(name="gripper_width", type=joint.mjSENS_TENDONPOS, objtype=mujoco.mjtObj.mjOBJ_TENDON, objname="gripper_width")
    fovy = math.degrees(2 * math.atan(IMAGE_HEIGHT / 2 / FY))
    # MuJoCo cameras look along −z with y up; the optical frame looks along +z with y down.
    spec.body("panda_camera_optical_frame").add_camera(name=CAMERA_NAME, quat=[0, 1, 0, 0], fovy=fovy)

    info = scenes.apply(spec, scene, seed)
    return spec, info


@dataclass
class World:
    """A compiled world with index helpers used by the sidecar and the benchmarks."""

    model: mujoco.MjModel
    data: mujoco.MjData
    scene: scenes.SceneInfo
    arm_qpos: np.ndarray
    arm_dof: np.ndarray
    finger_qpos: np.ndarray
    effort: np.ndarray

    @classmethod
    def build(cls, scene: str = "empty", seed: int = 0, urdf: Path | None = None) -> "World":
        spec, info = build_scene(scene, seed, urdf)
        model = spec.compile()
        arm_qpos = np.array([model.joint(n).qposadr[0] for n in ARM_JOINTS])
        arm_dof = np.array([model.joint(n).dofadr[0] for n in ARM_JOINTS])
        finger_qpos = np.array([model.joint(n).qposadr[0] for n in FINGER_JOINTS])
        motors = [model.actuator(f"motor_{n}").id for n in ARM_JOINTS]
        effort = model.actuator_ctrlrange[motors, 1].copy()
        world = cls(model, mujoco.MjData(model), info, arm_qpos, arm_dof, finger_qpos, effort)
        world.reset()
        return world

    def reset(self, q: np.ndarray | None = None, gripper_width: float = 0.08) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.arm_qpos] = READY_Q if q is None else q
        self.data.qpos[self.finger_qpos] = gripper_width / 2
        self.data.ctrl[self.model.actuator("gripper").id] = gripper_width
        mujoco.mj_forward(self.model, self.data)

    #: Number of sensordata values that mirror RobotState's sensor block (messages.SENSOR_BLOCK).
    SENSOR_BLOCK_SIZE = messages.SENSOR_BLOCK_LEN
