"""The MuJoCo world of the sidecar: the emulated Franka torque interface and the wrist camera."""

import math

import mujoco
import numpy as np
import pytest

import ec_runtime
from ec_perception.sim import mechanisms as M
from ec_perception.sim import world as W


@pytest.fixture()
def world():
    return W.World.build("empty")


def test_unknown_scene_lists_available():
    with pytest.raises(W.UnknownSceneError, match=r"unknown scene 'attic'; available scenes: empty"):
        W.World.build("attic")


def test_gravity_is_compensated_inside_the_robot(world):
    m, d = world.model, world.data
    q0 = d.qpos[:7].copy()
    d.ctrl[:7] = 0.0
    for _ in range(1000):
        mujoco.mj_step(m, d)
    assert np.abs(d.qpos[:7] - q0).max() < 1e-9
    # ... as joint torque, so the wrist sensor still carries the hand and fingers: 0.76 kg.
    hand_weight = np.linalg.norm(d.sensordata[21:24])
    assert hand_weight == pytest.approx(0.76 * 9.81, rel=1e-6)


def test_torque_limits_are_the_urdf_efforts(world):
    m, d = world.model, world.data
    assert list(world.effort) == [87, 87, 87, 87, 12, 12, 12]
    d.ctrl[:7] = [500, -500, 0, 0, 100, 0, -100]
    mujoco.mj_step(m, d)
    assert list(d.actuator_force[:7]) == [87, -87, 0, 0, 12, 0, -12]


def test_gripper_closes_to_the_commanded_width(world):
    m, d = world.model, world.data
    d.ctrl[m.actuator("gripper").id] = 0.02
    for _ in range(1500):
        mujoco.mj_step(m, d)
    f0, f1 = world.finger_qpos
    assert d.qpos[f0] + d.qpos[f1] == pytest.approx(0.02, abs=5e-4)
    assert d.qpos[f0] == pytest.approx(d.qpos[f1], abs=1e-4)


def test_camera_follows_the_documented_intrinsics_and_optical_frame():
    """A marker at a known point in front of the camera appears where the pinhole model with the
    URDF's camera pose and fx = fy = 308, cx = 160, cy = 120 puts it."""
    spec = W.build_spec("empty")
    marker = spec.worldbody.add_body(name="marker", mocap=True)
    marker.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.003, 0, 0], rgba=[1, 0, 0, 1], contype=0, conaffinity=0)
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qpos[:7] = W.READY_Q
    mujoco.mj_forward(m, d)
    robot = ec_runtime.RobotModel()
    cam_pos, cam_quat = robot.fk(list(W.READY_Q), "panda_camera_optical_frame")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.array(cam_quat))
    rot = rot.reshape(3, 3)
    renderer = mujoco.Renderer(m, W.IMAGE_HEIGHT, W.IMAGE_WIDTH)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    try:
        for offset in ([0.0, 0.0, 0.35], [0.05, -0.03, 0.30], [-0.06, 0.04, 0.40]):
            point = np.array(cam_pos) + rot @ np.array(offset)
            d.mocap_pos[0] = point
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=W.CAMERA_NAME)
            rgb = renderer.render().astype(int)
            red = (rgb[:, :, 0] > 150) & (rgb[:, :, 1] < 90) & (rgb[:, :, 2] < 90)
            assert red.sum() > 5, f"marker not visible at {offset}"
            v, u = np.argwhere(red).mean(axis=0)
            x, y, z = offset
            # Pixel (i, j) covers [j, j+1) × [i, i+1) of the image plane: centres sit at +0.5.
            assert u == pytest.approx(W.FX * x / z + W.CX - 0.5, abs=0.5)
            assert v == pytest.approx(W.FY * y / z + W.CY - 0.5, abs=0.5)
            renderer.enable_depth_rendering()
            renderer.update_scene(d, camera=W.CAMERA_NAME)
            depth = renderer.render()
            renderer.disable_depth_rendering()
            # Depth along the optical axis at the marker's centre: its front surface.
            assert depth[int(round(v)), int(round(u))] == pytest.approx(z - 0.003, abs=0.002)
    finally:
        renderer.close()


def test_vertical_field_of_view_matches_fy():
    m = W.World.build("empty").model
    fovy = m.cam_fovy[m.camera(W.CAMERA_NAME).id]
    assert W.IMAGE_HEIGHT / 2 / math.tan(math.radians(fovy) / 2) == pytest.approx(W.FY, rel=1e-9)


def grasp_in_place(world: W.World, force: float = 40.0, steps: int = 1500) -> float:
    """The gripper-width reading (m) after closing with ``force`` on the scene's part, with the
    mechanism's base moved so that its grasp frame is the TCP's at the ready pose and the arm held
    there: a grasp without the approach."""
    m, d = world.model, world.data
    mech = world.scene.mechanism
    base, grasp, tcp = (m.body(name).id for name in (mech.base_body, mech.grasp_body, "panda_hand_tcp"))
    frame = lambda body: (d.xmat[body].reshape(3, 3).copy(), d.xpos[body].copy())
    (r_base, p_base), (r_grasp, p_grasp), (r_tcp, p_tcp) = frame(base), frame(grasp), frame(tcp)
    rotation = r_tcp @ r_grasp.T @ r_base
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rotation.flatten())
    mocap = m.body_mocapid[base]
    d.mocap_pos[mocap], d.mocap_quat[mocap] = r_tcp @ (r_grasp.T @ (p_base - p_grasp)) + p_tcp, quat
    mujoco.mj_forward(m, d)
    q0, gripper = d.qpos[:7].copy(), m.actuator("gripper").id
    d.ctrl[gripper] = 0.0
    m.actuator_forcerange[gripper] = (-force, force)
    for _ in range(steps):
        d.ctrl[:7] = 400.0 * (q0 - d.qpos[:7]) - 40.0 * d.qvel[:7]
        mujoco.mj_step(m, d)
    return float(d.sensor("gripper_width").data[0])


@pytest.mark.parametrize("scene", sorted(M.available()))
def test_grasp_contacts_are_stiff(scene):
    """Finger pads and the parts they grasp (knobs, handle bars) carry the slot walls' stiff contact
    parameters, so (README) "while grasping, the gripper reads the part's width within 0.4 mm";
    MuJoCo's default soft contacts let a 40 N grasp sink the fingers 6–15 mm into the part. (The
    reading through the real loop is checked in tests/e2e_mechanisms.rs.)"""
    world = W.World.build(scene, 0)
    m = world.model
    pads = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name in W.FINGER_BODIES and m.geom_contype[g]]
    assert len(pads) == 2
    parts = [m.geom(name).id for name in world.scene.mechanism.grasp_geoms]
    for g in pads + parts:
        name = m.geom(g).name or m.body(m.geom_bodyid[g]).name
        assert list(m.geom_solref[g]) == M.GRASP_SOLREF, name
        assert list(m.geom_solimp[g]) == M.GRASP_SOLIMP, name
    width = grasp_in_place(world)
    assert abs(width - world.scene.mechanism.grasp_width) <= 0.0004, f"{scene}: the gripper reads {width * 1e3:.2f} mm on a {world.scene.mechanism.grasp_width * 1e3:.1f} mm part"
