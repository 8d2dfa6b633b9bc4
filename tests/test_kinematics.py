"""Rust forward kinematics and Jacobians (ec_runtime, from the URDF) agree with MuJoCo's model
of the same URDF at 200+ random configurations inside the joint limits."""

import numpy as np
import mujoco
import pytest

import ec_runtime
from ec_perception.sim.world import ARM_JOINTS, FINGER_JOINTS, World

N_CONFIGS = 200


@pytest.fixture(scope="module")
def setup():
    robot = ec_runtime.RobotModel()
    world = World.build("empty")
    return robot, world


def quat_angle(a, b):
    """Angle of the rotation between unit quaternions a and b (wxyz), accurate near zero
    (arccos of the dot product is not: it loses half the digits)."""
    inv, rel = np.empty(4), np.empty(4)
    mujoco.mju_negQuat(inv, np.asarray(a, dtype=float))
    mujoco.mju_mulQuat(rel, inv, np.asarray(b, dtype=float))
    return 2.0 * np.arctan2(np.linalg.norm(rel[1:]), abs(rel[0]))


def test_the_rotation_metric_sees_small_angles():
    base = np.array([0.3, -0.5, 0.6, 0.5477225575051661])
    base /= np.linalg.norm(base)
    turn = np.array([np.cos(5e-10), np.sin(5e-10), 0.0, 0.0])  # 1e-9 rad about x
    turned = np.empty(4)
    mujoco.mju_mulQuat(turned, base, turn)
    assert quat_angle(base, turned) == pytest.approx(1e-9, rel=1e-3)
    assert quat_angle(base, -base) == 0.0  # q and −q are the same rotation


def test_fk_and_jacobian_match_mujoco(setup):
    robot, world = setup
    m, d = world.model, world.data
    limits = robot.joint_limits()
    rng = np.random.default_rng(12345)
    frames = robot.frames()
    assert {"panda_link0", "panda_hand_tcp", "panda_ft_sensor", "panda_camera_optical_frame"} <= set(frames)
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    worst = {"pos": 0.0, "rot": 0.0, "jac": 0.0}
    for _ in range(N_CONFIGS):
        q = np.array([rng.uniform(l["lower"], l["upper"]) for l in limits])
        finger = rng.uniform(0.0, 0.04)
        d.qpos[:7] = q
        for name in FINGER_JOINTS:
            d.qpos[m.joint(name).qposadr[0]] = finger
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for frame in frames:
            body = m.body(frame).id
            pos, quat = robot.fk(list(q), frame, finger)
            worst["pos"] = max(worst["pos"], float(np.abs(np.array(pos) - d.xpos[body]).max()))
            worst["rot"] = max(worst["rot"], quat_angle(np.array(quat), d.xquat[body]))
            if frame in ("panda_link0",):
                continue
            jac = np.array(robot.jacobian(list(q), frame, finger))
            mujoco.mj_jacBody(m, d, jacp, jacr, body)
            arm = [m.joint(n).dofadr[0] for n in ARM_JOINTS]
            mj = np.vstack([jacp[:, arm], jacr[:, arm]])
            worst["jac"] = max(worst["jac"], float(np.abs(jac - mj).max()))
    print("worst FK/Jacobian differences vs MuJoCo:", worst)
    assert worst["pos"] < 1e-9, worst
    assert worst["rot"] < 1e-9, worst
    assert worst["jac"] < 1e-8, worst


def test_bad_input_raises_value_errors(setup):
    robot, _ = setup
    with pytest.raises(ValueError, match="expected 7 joint values, got 3"):
        robot.fk([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="unknown frame 'tool0'.*panda_hand_tcp"):
        robot.fk([0.0] * 7, "tool0")
    with pytest.raises(ValueError, match="finite"):
        robot.jacobian([float("nan")] + [0.0] * 6)
    with pytest.raises(ValueError, match="/no/such.urdf"):
        ec_runtime.RobotModel("/no/such.urdf")
