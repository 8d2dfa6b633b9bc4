"""In-process Python baselines for ``ec bench loop``.

* raw MuJoCo: the same model and scene stepped with zero torques;
* Python loop: the same Cartesian impedance law as ec-control, written the way a user would
  (numpy + MuJoCo's own Jacobians), reaching the same target.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import mujoco
import numpy as np

from .world import World

TCP_BODY = "panda_hand_tcp"


def raw_steps_per_s(world: World, steps: int) -> float:
    m, d = world.model, world.data
    world.reset()
    d.ctrl[:7] = 0.0
    for _ in range(200):
        mujoco.mj_step(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def target_pose(x: float, y: float, z: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Gripper pointing down, turned by yaw about base z (the same as ``Target::pose`` in Rust)."""
    down = np.array([0.0, 1.0, 0.0, 0.0])  # 180° about x (w, x, y, z)
    turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, turn, down)
    return np.array([x, y, z]), quat


class PythonImpedance:
    """τ = Jᵀ(K e − D v) + N(q)(posture) + c(q, q̇): the ec-control law, in numpy."""

    def __init__(self, world: World, kt=1500.0, kr=80.0, mass=2.5, inertia=0.05, kn=10.0):
        self.m, self.d = world.model, world.data
        self.body = self.m.body(TCP_BODY).id
        self.k = np.array([kt] * 3 + [kr] * 3)
        self.damp = np.array([2 * math.sqrt(kt * mass)] * 3 + [2 * math.sqrt(kr * inertia)] * 3)
        self.kn, self.dn = kn, 2 * math.sqrt(kn)
        self.posture = self.d.qpos[:7].copy()
        self.jacp = np.zeros((3, self.m.nv))
        self.jacr = np.zeros((3, self.m.nv))
        self.effort = world.effort

    def torque(self, pos_d: np.ndarray, quat_d: np.ndarray) -> np.ndarray:
        m, d = self.m, self.d
        mujoco.mj_jacBody(m, d, self.jacp, self.jacr, self.body)
        jac = np.vstack([self.jacp[:, :7], self.jacr[:, :7]])
        q, dq = d.qpos[:7], d.qvel[:7]
        err = np.empty(6)
        err[:3] = pos_d - d.xpos[self.body]
        quat = d.xquat[self.body]
        qerr = np.empty(4)
        conj = np.empty(4)
        mujoco.mju_negQuat(conj, quat)
        mujoco.mju_mulQuat(qerr, quat_d, conj)
        mujoco.mju_quat2Vel(err[3:], qerr, 1.0)
        wrench = self.k * err - self.damp * (jac @ dq)
        jjt = jac @ jac.T + 1e-6 * np.eye(6)
        pinv_t = np.linalg.solve(jjt, jac)
        projector = np.eye(7) - jac.T @ pinv_t
        posture = self.kn * (self.posture - q) - self.dn * dq
        coriolis = d.qfrc_bias[:7] - d.qfrc_gravcomp[:7]
        tau = jac.T @ wrench + projector @ posture + coriolis
        return np.clip(tau, -self.effort, self.effort)


def python_loop_steps_per_s(world: World, steps: int) -> float:
    world.reset()
    ctrl = PythonImpedance(world)
    pos_d, quat_d = target_pose(0.45, 0.1, 0.35, 0.3)
    m, d = world.model, world.data
    for _ in range(200):
        d.ctrl[:7] = ctrl.torque(pos_d, quat_d)
        mujoco.mj_step(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        d.ctrl[:7] = ctrl.torque(pos_d, quat_d)
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ec_perception.sim.bench", description=__doc__)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--scene", default="empty")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    world = World.build(args.scene)
    result = {
        "raw_mujoco_steps_per_s": raw_steps_per_s(world, args.steps),
        "python_loop_steps_per_s": python_loop_steps_per_s(world, args.steps),
    }
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v:.0f}" for k, v in result.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
