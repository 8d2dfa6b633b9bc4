"""The simulation sidecar: ``python -m ec_perception.sim.sidecar --prefix P --scene NAME``.

Started by the Rust runtime, which owns time: the world advances one control period (1 ms) only
when a ``JointCommand`` arrives, and every command is answered by exactly one ``RobotState``
(lockstep). A command with the RENDER flag also publishes a ``CameraFrame`` before the state; with
DETECT as well (a detect request), the detector loaded from ``--model`` runs on that very frame and
``Detections`` go out before the state too, so the runtime waits for the detector (pixels never
cross the process boundary twice).

The sidecar leaves cleanly on a SHUTDOWN command, when its parent process goes away, or on SIGTERM.
It ignores SIGINT: it shares the runtime's process group, so Ctrl-C in a terminal reaches it too,
and the runtime, which finishes its recordings first, then shuts it down.
Logs go to stderr (the runtime keeps the last lines for its error messages).
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import math
import os
import signal

if __name__ == "__main__":
    # Before the slow imports: a Ctrl-C that reaches the whole process group during start-up must
    # not kill the sidecar either (main() sets it again for callers that import this module).
    signal.signal(signal.SIGINT, signal.SIG_IGN)

import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from ..messages import (  # noqa: E402
    FINGER_LEFT,
    FINGER_RIGHT,
    FLAG_DETECT,
    FLAG_PRIVILEGED,
    FLAG_RENDER,
    MECH_DRAWER,
    MECH_LOCK,
    MECH_NONE,
    PING,
    RESET,
    SCENE_MOVE_BASE,
    SHUTDOWN,
    STATUS_BAD_COMMAND,
    STATUS_OK,
    STATUS_SIM_UNSTABLE,
    STEP,
    DETECTIONS_FAILED,
    DETECTIONS_NO_MODEL,
    DETECTIONS_OK,
    MAX_DETECTIONS,
)

log = logging.getLogger("ec_perception.sim.sidecar")

#: Poll this long for the next command before sleeping on the doorbell (DESIGN §9: spin briefly,
#: then block): the round trip stays in the microseconds while the runtime is stepping, and on a
#: loaded machine the core is handed over.
SPIN_SECONDS = 0.0001
#: Longest single sleep on the doorbell (the parent is checked between sleeps).
SLICE_SECONDS = 0.02
#: Without a doorbell (a sidecar started by hand): sleep between polls.
IDLE_SLEEP = 0.0002
#: ``ec_runtime.SidecarLoop.run()``'s first value: the runtime went away (else: a command to handle).
LOOP_PARENT_GONE = 1

#: Byte offsets in the doorbell page of the runtime's and the sidecar's futex words
#: (``ipc::DOORBELL_OFFSETS``) and CPU hints (``ipc::DOORBELL_CPU_OFFSETS``).
DOORBELL_RUNTIME, DOORBELL_SIDECAR = 0, 64
DOORBELL_RUNTIME_CPU, DOORBELL_SIDECAR_CPU = 128, 192
_SYS_FUTEX = {"x86_64": 202, "aarch64": 98}
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class Doorbell:
    """The runtime's wake-up page (``ec_runtime::ipc::Doorbell``), for the Python loop.

    A waiter sets its word to 1, polls once more and sleeps in ``futex_wait``; the other side clears
    a set word after publishing and wakes it. Python has no fences, so a wake-up can be missed in
    a narrow window: every sleep is bounded (the Rust side sleeps at most 10 ms at a time).
    """

    def __init__(self, fd: int):
        import mmap
        import platform

        number = _SYS_FUTEX.get(platform.machine())
        if number is None:
            raise OSError(f"futex syscall number unknown on {platform.machine()}")
        self._sys_futex = ctypes.c_long(number)
        self._map = mmap.mmap(fd, 4096)
        os.close(fd)
        self._libc = ctypes.CDLL(None, use_errno=True)
        self._syscall = self._libc.syscall
        self._syscall.restype = ctypes.c_long
        self._runtime = ctypes.c_uint32.from_buffer(self._map, DOORBELL_RUNTIME)
        self._sidecar = ctypes.c_uint32.from_buffer(self._map, DOORBELL_SIDECAR)
        self._runtime_cpu = ctypes.c_uint32.from_buffer(self._map, DOORBELL_RUNTIME_CPU)
        self._sidecar_cpu = ctypes.c_uint32.from_buffer(self._map, DOORBELL_SIDECAR_CPU)
        self._getcpu = self._libc.sched_getcpu
        self._runtime_addr = ctypes.addressof(self._runtime)
        self._sidecar_addr = ctypes.addressof(self._sidecar)
        self._timeout = _Timespec(0, int(SLICE_SECONDS * 1e9))

    def ring_runtime(self) -> None:
        """Wakes the runtime if it sleeps (after a state is published)."""
        if self._runtime.value:
            self._runtime.value = 0
            self._syscall(self._sys_futex, ctypes.c_void_p(self._runtime_addr), _FUTEX_WAKE, 1, None, None, 0)

    def worth_spinning(self) -> bool:
        """Notes our CPU; False when the runtime last waited on it (it needs this core to answer)."""
        cpu = self._getcpu() + 1
        self._sidecar_cpu.value = cpu
        return cpu != self._runtime_cpu.value

    def announce(self) -> None:
        """The sidecar is about to sleep: the runtime rings after its next command."""
        self._sidecar.value = 1

    def cancel(self) -> None:
        """Something arrived after ``announce``: no need to be rung."""
        self._sidecar.value = 0

    def sleep(self) -> None:
        """Sleeps until rung or for one slice (call after ``announce`` and one more poll)."""
        self._syscall(self._sys_futex, ctypes.c_void_p(self._sidecar_addr), _FUTEX_WAIT, 1, ctypes.byref(self._timeout), None, 0)
        self._sidecar.value = 0

    def close(self) -> None:
        del self._runtime, self._sidecar, self._runtime_cpu, self._sidecar_cpu
        self._map.close()


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM us when the runtime dies (PR_SET_PDEATHSIG)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


class Sidecar:
    def __init__(self, prefix: str, scene: str, seed: int, urdf: str | None, parent_pid: int, doorbell_fd: int = -1, model: str | None = None):
        import iceoryx2 as iox2
        import mujoco

        from ..messages import CameraFrame, Detections, JointCommand, PrivilegedState, RobotState, SceneCommand, service_names
        from .world import CAMERA_NAME, CX, CY, FX, FY, IMAGE_HEIGHT, IMAGE_WIDTH, World

        self.mujoco = mujoco
        self.parent_pid = parent_pid
        # The native loop maps the doorbell itself; the Python loop opens it when it runs.
        self.doorbell_fd = doorbell_fd
        self.world = World.build(scene, seed, urdf)
        m, d = self.world.model, self.world.data
        assert list(self.world.arm_qpos) == list(range(7)) and list(self.world.arm_dof) == list(range(7))

        # iceoryx2 ports are opened by the loop that runs: this module's Python ports, or the
        # native loop's own (two iceoryx2 instances in one process must not share a service).
        self.prefix = prefix
        self._iox2 = iox2
        self._service_names = service_names(prefix)
        self.commands = self.states = self.frames = self.scene_commands = None
        self._publish_frame = None

        # Fixed buffers and views: the hot loop allocates nothing.
        self.cmd = JointCommand()
        self.cmd_addr = ctypes.addressof(self.cmd)
        self.cmd_size = ctypes.sizeof(JointCommand)
        self.cmd_tau = np.frombuffer(self.cmd.tau, dtype=np.float64)
        self.state = RobotState()
        self.state_addr = ctypes.addressof(self.state)
        self.state_size = ctypes.sizeof(RobotState)
        # q, dq, tau_measured, wrench_sensor, gripper_width: one contiguous view, filled from
        # MuJoCo's sensordata (same order) with a single copy.
        block = self.world.SENSOR_BLOCK_SIZE
        assert m.nsensordata >= block
        self.st_block = np.frombuffer(self.state, dtype=np.float64, count=block, offset=RobotState.q.offset)
        self.st_cor = np.frombuffer(self.state.coriolis, dtype=np.float64)
        self.d_sensor = d.sensordata[:block]
        self.d_bias, self.d_gc = d.qfrc_bias[:7], d.qfrc_gravcomp[:7]
        self.d_ctrl = d.ctrl[:7]
        self.gripper_act = m.actuator("gripper").id
        self.gripper_force = None

        self.frame = CameraFrame()
        self.frame.width, self.frame.height = IMAGE_WIDTH, IMAGE_HEIGHT
        self.frame.fx, self.frame.fy, self.frame.cx, self.frame.cy = FX, FY, CX, CY
        self.frame_rgb = np.frombuffer(self.frame.rgb, dtype=np.uint8).reshape(IMAGE_HEIGHT, IMAGE_WIDTH, 3)
        self.frame_depth = np.frombuffer(self.frame.depth, dtype=np.float32).reshape(IMAGE_HEIGHT, IMAGE_WIDTH)
        self.frame_seq = 0
        self.detections = Detections()
        self._publish_detections = None
        # Loaded before "ready": a wrong or corrupt model file fails the start with its reason.
        self.detector = None
        if model:
            from ..detector.infer import Detector

            self.detector = Detector.load(model)
            log.info("detector loaded: %s (config %s)", model, self.detector.config)
        self._init_privileged(m, PrivilegedState)
        self._init_base_motion(m)
        self.renderer = None
        self.camera_name = CAMERA_NAME
        self.image_size = (IMAGE_HEIGHT, IMAGE_WIDTH)
        self.step_count = 0
        self.unstable = False
        self._step1, self._step2 = mujoco.mj_step1, mujoco.mj_step2
        self._message_types = (JointCommand, RobotState, CameraFrame, PrivilegedState, SceneCommand, Detections)
        mujoco.mj_step1(m, d)

    # -- state -------------------------------------------------------------------------------------
    def _fill_state(self, seq: int, status: int) -> None:
        st = self.state
        st.seq = seq
        st.step = self.step_count
        st.time = self.world.data.time
        self.st_block[:] = self.d_sensor
        np.subtract(self.d_bias, self.d_gc, out=self.st_cor)
        st.status = status
        st.frame_seq = self.frame_seq

    def _init_privileged(self, m, PrivilegedState) -> None:
        self.privileged = PrivilegedState()
        self._publish_privileged = None
        mech = self.world.scene.mechanism
        p = self.privileged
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

    def _init_base_motion(self, m) -> None:
        """The mechanism's base is a mocap body: scene commands move it (linear in x, y, yaw)."""
        mech = self.world.scene.mechanism
        self._mocap = int(m.body_mocapid[m.body(mech.base_body).id]) if mech is not None else -1
        self._motion = None  # (start xyz, start yaw, dx, dy, dyaw, total steps, steps done)

    def _start_base_motion(self, dx: float, dy: float, dyaw: float, duration: float) -> None:
        if self._mocap < 0:
            log.info("scene command ignored: the scene has no mechanism")
            return
        d = self.world.data
        q = d.mocap_quat[self._mocap]
        yaw = 2.0 * math.atan2(q[3], q[0])
        steps = max(1, int(round(duration / self.world.model.opt.timestep)))
        self._motion = (d.mocap_pos[self._mocap].copy(), yaw, dx, dy, dyaw, steps, 0)
        log.info("moving the mechanism base by (%.3f m, %.3f m, %.3f rad) over %.3f s", dx, dy, dyaw, duration)

    def _advance_base_motion(self) -> None:
        start, yaw, dx, dy, dyaw, steps, done = self._motion
        done += 1
        s = min(done / steps, 1.0)
        d = self.world.data
        d.mocap_pos[self._mocap] = start + np.array([s * dx, s * dy, 0.0])
        a = yaw + s * dyaw
        d.mocap_quat[self._mocap] = [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]
        self._motion = None if done >= steps else (start, yaw, dx, dy, dyaw, steps, done)

    def _fill_privileged(self, seq: int, step: int) -> None:
        p, d, m = self.privileged, self.world.data, self.world.model
        p.seq, p.step, p.time = seq, step, d.time
        info = self._mech
        if info is None:
            return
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

    def _send_state(self) -> None:
        # send_copy() without the wrapper's per-call type assertions (checked once at start-up).
        sample = self._loan()
        ctypes.memmove(sample.payload_ptr, self.state_addr, self.state_size)
        sample.assume_init().send()

    def _render(self, step: int) -> None:
        mujoco = self.mujoco
        if self.renderer is None:
            height, width = self.image_size
            self.renderer = mujoco.Renderer(self.world.model, height, width)
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        r = self.renderer
        r.disable_depth_rendering()
        r.update_scene(self.world.data, camera=self.camera_name)
        r.render(out=self.frame_rgb)
        r.enable_depth_rendering()
        r.update_scene(self.world.data, camera=self.camera_name)
        r.render(out=self.frame_depth)
        r.disable_depth_rendering()
        self.frame_seq += 1
        self.frame.frame_seq = self.frame_seq
        self.frame.step = step
        self.frame.time = self.world.data.time
        self._publish_frame(self.frame)

    def _detect(self) -> None:
        """Runs the detector on the frame just rendered and publishes its boxes (a detect request)."""
        out = self.detections
        out.frame_seq, out.step, out.time = self.frame.frame_seq, self.frame.step, self.frame.time
        out.count, out.inference_us = 0, 0
        if self.detector is None:
            out.status = DETECTIONS_NO_MODEL
        else:
            start = time.perf_counter()
            try:
                found = self.detector.detect(self.frame_rgb, self.frame_depth)
            except Exception:  # reported to the runtime; the simulation goes on
                log.exception("detector failed on frame %d", out.frame_seq)
                out.status = DETECTIONS_FAILED
            else:
                out.status = DETECTIONS_OK
                out.count = min(len(found), MAX_DETECTIONS)
                for i, d in enumerate(found[:MAX_DETECTIONS]):
                    out.boxes[i][0], out.boxes[i][1], out.boxes[i][2], out.boxes[i][3] = d.box
                    out.scores[i], out.yaw_cos2[i], out.yaw_sin2[i] = d.score, d.cos2, d.sin2
            out.inference_us = int((time.perf_counter() - start) * 1e6)
        self._publish_detections(out)

    def _apply(self) -> int:
        """Applies the command in ``self.cmd`` and advances one period; returns a status code.

        The step is split as MuJoCo's control-loop pattern: ``mj_step1`` already ran for the current
        state (sensors, bias forces); the command is applied, ``mj_step2`` integrates, and
        ``mj_step1`` prepares the next state, so the published state is the one after the step.
        """
        cmd = self.cmd
        status = STATUS_OK
        if self.scene_commands is not None:
            scene = self.scene_commands.receive()
            if scene is not None:
                c = scene.payload().contents
                if c.kind == SCENE_MOVE_BASE:
                    self._start_base_motion(c.dx, c.dy, c.dyaw, c.duration)
                del scene
        if self._motion is not None:
            self._advance_base_motion()
        tau = self.cmd_tau
        if tau.dot(tau) < math.inf:  # False for NaN and infinities
            # The robot enforces its torque limits (motor ctrl range); copy as is.
            self.d_ctrl[:] = tau
        else:
            self.d_ctrl[:] = 0.0
            status = STATUS_BAD_COMMAND
        m, d = self.world.model, self.world.data
        d.ctrl[self.gripper_act] = cmd.gripper_width
        if cmd.gripper_force != self.gripper_force:
            self.gripper_force = cmd.gripper_force
            f = float(min(max(cmd.gripper_force, 0.0), 70.0))
            m.actuator_forcerange[self.gripper_act] = (-f, f)
        before = d.time
        self._step2(m, d)
        self._step1(m, d)
        self.step_count += 1
        if d.time <= before:
            # MuJoCo resets the data when accelerations blow up (mjWARN_BADQACC).
            self.unstable = True
            log.warning("simulation unstable after t=%.3f s (MuJoCo reset the state)", before)
        return STATUS_SIM_UNSTABLE if (self.unstable and status == STATUS_OK) else status

    def publish_initial(self) -> None:
        self._fill_state(0, STATUS_OK)
        self._send_state()

    # -- loops -------------------------------------------------------------------------------------
    def run(self, stepping: str = "native") -> int:
        """Serves commands until SHUTDOWN or until the runtime goes away.

        ``stepping="native"`` uses the fast path (``ec_runtime.SidecarLoop``) when that module is
        installed, else falls back to ``"python"``: the same loop in Python.
        """
        if stepping == "native":
            try:
                from ec_runtime import SidecarLoop
            except ImportError:
                log.info("ec_runtime not installed: stepping in Python")
            else:
                return self.run_native(SidecarLoop)
        return self.run_python()

    def _native_addresses(self) -> dict[str, int]:
        m, d = self.world.model, self.world.data
        forcerange = m.actuator_forcerange
        return {
            "model": m._address,
            "data": d._address,
            "time": _mjdata_time_address(d),
            "ctrl": d.ctrl.ctypes.data,
            "gripper_ctrl": d.ctrl.ctypes.data + self.gripper_act * d.ctrl.itemsize,
            "gripper_forcerange": forcerange.ctypes.data + self.gripper_act * forcerange.strides[0],
            "sensordata": d.sensordata.ctypes.data,
            "bias": d.qfrc_bias.ctypes.data,
            "gravcomp": d.qfrc_gravcomp.ctypes.data,
            # 0 = no mechanism to move
            "timestep_us": int(round(m.opt.timestep * 1e6)),
            "mocap_pos": d.mocap_pos.ctypes.data + 24 * self._mocap if self._mocap >= 0 else 0,
            "mocap_quat": d.mocap_quat.ctypes.data + 32 * self._mocap if self._mocap >= 0 else 0,
        }

    def run_native(self, loop_class) -> int:
        import glob

        m, d = self.world.model, self.world.data
        assert d.ctrl.flags.c_contiguous and d.sensordata.flags.c_contiguous
        assert m.nsensordata >= self.world.SENSOR_BLOCK_SIZE
        libs = sorted(glob.glob(os.path.join(os.path.dirname(self.mujoco.__file__), "libmujoco.so*")))
        if not libs:
            log.info("libmujoco not found next to the bindings: stepping in Python")
            return self.run_python()
        loop = loop_class(self.prefix, libs[-1], self._native_addresses(), self.parent_pid, self.doorbell_fd)
        assert loop.frame_size == ctypes.sizeof(self.frame)
        self._publish_frame = lambda frame: loop.send_frame(ctypes.addressof(frame))
        self._publish_privileged = lambda p: loop.send_privileged(ctypes.addressof(p))
        self._publish_detections = lambda d: loop.send_detections(ctypes.addressof(d))
        log.info("stepping natively (ec_runtime.SidecarLoop)")
        loop.send_state(0, STATUS_OK)
        while True:
            reason, kind, flags, seq, status = loop.run()
            if reason == LOOP_PARENT_GONE:
                log.info("runtime went away; leaving")
                return 0
            if kind == STEP:  # with RENDER or PRIVILEGED: the step is taken, the rest is ours
                if flags & FLAG_RENDER:
                    self._render(loop.step_count)
                    loop.frame_seq = self.frame_seq
                    if flags & FLAG_DETECT:
                        self._detect()
                if flags & FLAG_PRIVILEGED:
                    self._fill_privileged(seq, loop.step_count)
                    self._publish_privileged(self.privileged)
                loop.send_state(seq, status)
            elif kind == RESET:
                self.world.reset()
                self.mujoco.mj_step1(m, d)
                loop.reset()
                if flags & FLAG_RENDER:
                    self._render(0)
                    loop.frame_seq = self.frame_seq
                loop.send_state(seq, STATUS_OK)
            elif kind == SHUTDOWN:
                log.info("shutdown requested")
                loop.send_state(seq, STATUS_OK)
                return 0
            else:
                log.error("unknown command kind %d", kind)
                loop.send_state(seq, STATUS_BAD_COMMAND)

    def run_python(self) -> int:
        iox2 = self._iox2
        JointCommand, RobotState, CameraFrame, PrivilegedState, SceneCommand, Detections = self._message_types
        iox2.set_log_level(iox2.LogLevel.Error)
        self.node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)

        def service(name: str, payload):
            return self.node.service_builder(iox2.ServiceName.new(self._service_names[name])).publish_subscribe(payload).open_or_create()

        self.commands = service("command", JointCommand).subscriber_builder().create()
        self.states = service("state", RobotState).publisher_builder().create()
        self.frames = service("camera", CameraFrame).publisher_builder().create()
        self._publish_frame = self.frames.send_copy
        self._publish_privileged = service("privileged", PrivilegedState).publisher_builder().create().send_copy
        self.scene_commands = service("scene", SceneCommand).subscriber_builder().create()
        self._publish_detections = service("detections", Detections).publisher_builder().create().send_copy
        self._loan = getattr(self.states, "__loan_uninit")
        probe = self.states.loan_uninit()  # the wrapper's type checks, once
        del probe
        commands = self.commands
        cmd, cmd_addr, cmd_size = self.cmd, self.cmd_addr, self.cmd_size
        send_state, fill_state, apply = self._send_state, self._fill_state, self._apply
        memmove = ctypes.memmove
        clock = time.perf_counter
        bell = Doorbell(self.doorbell_fd) if self.doorbell_fd >= 0 else None
        if bell is not None:
            publish, ring = self._send_state, bell.ring_runtime

            def send_state() -> None:
                publish()
                ring()

        # Module constants as locals: the hot loop looks them up once per command.
        step, ping, reset, shutdown = STEP, PING, RESET, SHUTDOWN
        render, privileged, ok, bad_command = FLAG_RENDER, FLAG_PRIVILEGED, STATUS_OK, STATUS_BAD_COMMAND
        fill_state(0, ok)
        send_state()
        while True:
            sample = commands.receive()
            if sample is None:
                # Spin briefly, then sleep on the doorbell (or between polls) and watch the parent.
                deadline = clock() + (SPIN_SECONDS if bell is None or bell.worth_spinning() else 0.0)
                while sample is None and clock() < deadline:
                    sample = commands.receive()
                while sample is None:
                    if bell is not None:
                        bell.announce()
                        sample = commands.receive()
                        if sample is not None:
                            bell.cancel()
                            break
                        bell.sleep()
                    else:
                        time.sleep(IDLE_SLEEP)
                    sample = commands.receive()
                    if sample is None and os.getppid() != self.parent_pid:
                        log.info("runtime went away; leaving")
                        return 0
            memmove(cmd_addr, sample.payload_ptr, cmd_size)
            del sample
            kind = cmd.kind
            if kind == step:
                status = apply()
                if cmd.flags & render:
                    self._render(self.step_count)
                    if cmd.flags & FLAG_DETECT:
                        self._detect()
                if cmd.flags & privileged:
                    self._fill_privileged(cmd.seq, self.step_count)
                    self._publish_privileged(self.privileged)
            elif kind == ping:
                status = ok
            elif kind == reset:
                self.world.reset()
                self._motion = None
                self.mujoco.mj_step1(self.world.model, self.world.data)
                self.step_count = 0
                self.unstable = False
                status = ok
                if cmd.flags & render:
                    self._render(0)
            elif kind == shutdown:
                log.info("shutdown requested")
                fill_state(cmd.seq, ok)
                send_state()
                return 0
            else:
                log.error("unknown command kind %d", kind)
                status = bad_command
            fill_state(cmd.seq, status)
            send_state()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


def _mjdata_time_address(d) -> int:
    """Address of ``mjData.time``. The bindings expose no pointer to scalars, so the field is
    found by value: a unique number is written and the struct is scanned 8 bytes at a time (never
    past the field), then the match is confirmed with a second value."""
    saved = d.time
    base = d._address
    try:
        d.time = 7.291845637211e37
        for offset in range(0, 1 << 21, 8):
            if ctypes.c_double.from_address(base + offset).value == d.time:
                d.time = -3.14159e-33
                if ctypes.c_double.from_address(base + offset).value == d.time:
                    return base + offset
                d.time = 7.291845637211e37
        raise RuntimeError("mjData.time not found")
    finally:
        d.time = saved


def main(argv: list[str] | None = None) -> int:
    # First of all: Ctrl-C in the terminal signals the whole process group, runtime and sidecar;
    # the runtime finishes its files, then ends the sidecar (SHUTDOWN, SIGTERM or its own exit).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parser = argparse.ArgumentParser(prog="python -m ec_perception.sim.sidecar", description=__doc__)
    parser.add_argument("--prefix", required=True, help="iceoryx2 service-name prefix of the session")
    parser.add_argument("--scene", default="empty")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--urdf", default=None)
    parser.add_argument("--parent-pid", type=int, default=os.getppid())
    parser.add_argument(
        "--doorbell-fd",
        type=int,
        default=-1,
        help="inherited fd of the runtime's wake-up page (without it: poll and sleep)",
    )
    parser.add_argument("--expect-iceoryx2", default=None, help="iceoryx2 version the runtime was built with")
    parser.add_argument(
        "--stepping",
        choices=["native", "python"],
        default="native",
        help="answer step commands in the native loop of ec_runtime (default) or in Python",
    )
    parser.add_argument("--model", default=None, help="grasp detector file (ec train detector) for detect requests")
    args = parser.parse_args(argv)
    if args.expect_iceoryx2:
        from importlib.metadata import PackageNotFoundError, version

        try:
            have = version("iceoryx2")
        except PackageNotFoundError:
            have = None
        if have != args.expect_iceoryx2:
            print(
                f"error: iceoryx2 version mismatch: the runtime uses {args.expect_iceoryx2}, the Python environment has {have or 'none'} (fix: pip install iceoryx2=={args.expect_iceoryx2})",
                file=sys.stderr,
            )
            return 3
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="sidecar %(levelname)s %(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    os.environ.setdefault("MUJOCO_GL", "egl")
    _die_with_parent()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))

    from .world import UnknownSceneError

    try:
        sidecar = Sidecar(args.prefix, args.scene, args.seed, args.urdf, args.parent_pid, args.doorbell_fd, args.model)
    except (UnknownSceneError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    log.info("ready: scene=%s seed=%d prefix=%s", args.scene, args.seed, args.prefix)
    try:
        code = sidecar.run(args.stepping)
    finally:
        sidecar.close()
    # torch's interpreter teardown takes seconds; nothing is left to clean up.
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
