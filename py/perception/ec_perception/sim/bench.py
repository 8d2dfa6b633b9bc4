"""In-process Python baselines for ``ec bench loop`` and ``ec bench trials``.

* raw MuJoCo: the same model and scene stepped with zero torques;
* Python loop: the same Cartesian impedance law as ec-control, written the way a user would
  (numpy + MuJoCo's own Jacobians), reaching the same target;
* replay (``replay --log FILE``): the commands one trial sent, applied in this process as the
  sidecar applies them, with MuJoCo's steps, the renders and the detector each timed alone: the
  work a trial cannot do without, for its overhead ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import os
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


def replay(scene: str, seed: int, log_path: str, model: str | None, bar_proposals: bool) -> dict:
    """Applies the logged commands (``SimSession::command_log`` as JSON lines) to a world built
    like the sidecar's, timing only MuJoCo's steps, the renders and the detector."""
    from .sidecar import Sidecar

    with open(log_path) as f:
        log = [json.loads(line) for line in f if line.strip()]
    sidecar = Sidecar("replay", scene, seed, None, parent_pid=0, model=model, bar_proposals=bar_proposals)
    sidecar.publish_frame = sidecar.publish_detections = lambda _message: None
    m, d = sidecar.world.model, sidecar.world.data
    clock = time.perf_counter
    times = {"mujoco_s": 0.0, "render_s": 0.0, "inference_s": 0.0, "truth_s": 0.0}
    counts = {"steps": 0, "renders": 0, "detects": 0, "truths": 0}
    render_flag, privileged_flag, detect_flag = 1, 2, 4
    sidecar.publish_privileged = lambda _message: None
    for entry in log:
        if "move_base" in entry:
            c = entry["move_base"]
            sidecar.base_motion.start(c["dx"], c["dy"], c["dyaw"], c["duration"])
            continue
        c = entry["step"]
        sidecar.base_motion.advance()
        d.ctrl[:7] = c["tau"]
        d.ctrl[sidecar.gripper_act] = c["gripper_width"]
        if c["gripper_force"] != sidecar.gripper_force:
            sidecar.gripper_force = c["gripper_force"]
            f = float(min(max(c["gripper_force"], 0.0), 70.0))
            m.actuator_forcerange[sidecar.gripper_act] = (-f, f)
        start = clock()
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)
        times["mujoco_s"] += clock() - start
        sidecar.step_count += 1
        counts["steps"] += 1
        if c["flags"] & privileged_flag:
            start = clock()
            sidecar.publish_truth(0, sidecar.step_count)
            times["truth_s"] += clock() - start
            counts["truths"] += 1
        if c["flags"] & render_flag:
            start = clock()
            sidecar.render(sidecar.step_count)
            times["render_s"] += clock() - start
            counts["renders"] += 1
            if c["flags"] & detect_flag:
                start = clock()
                sidecar.detect()
                times["inference_s"] += clock() - start
                counts["detects"] += 1
    sidecar.close()
    final_q = [float(v) for v in d.qpos[:7]]
    return {**counts, **times, "final_q": final_q}


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        import sys

        argv = sys.argv[1:]
    if argv[:1] == ["replay"]:
        replay_parser = argparse.ArgumentParser(prog="python -m ec_perception.sim.bench replay", description=replay.__doc__)
        replay_parser.add_argument("--scene", required=True)
        replay_parser.add_argument("--seed", type=int, required=True)
        replay_parser.add_argument("--log", required=True, help="the commands, one JSON object per line")
        replay_parser.add_argument("--model", default=None)
        replay_parser.add_argument("--no-bar-proposals", action="store_true")
        a = replay_parser.parse_args(argv[1:])
        os.environ.setdefault("MUJOCO_GL", "egl")
        print(json.dumps(replay(a.scene, a.seed, a.log, a.model, not a.no_bar_proposals)))
        return 0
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
