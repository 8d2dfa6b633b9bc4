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

import numpy as np  # noqa: E402

# None of these imports MuJoCo: it is imported once main() has chosen the GL backend.
from ..messages import SCENE_MOVE_BASE, STATUS_BAD_COMMAND, STATUS_OK, STATUS_SIM_UNSTABLE  # noqa: E402
from .detector_host import DetectorHost  # noqa: E402
from .loops import run_native, run_python  # noqa: E402
from .truth import BaseMotion, MechanismTruth  # noqa: E402

log = logging.getLogger("ec_perception.sim.sidecar")


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM us when the runtime dies (PR_SET_PDEATHSIG)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)
    except OSError:
        pass


#: Room for geoms in the rendered scene: the scenes have ~45 (clutter included); MuJoCo's default
#: of 10 000 costs ~25 ms to allocate with every scene rebuilt in place.
RENDER_MAX_GEOM = 1000
#: The third-person view of the reports' clips: a free camera (look-at point in the robot base
#: frame (m), distance (m), azimuth and elevation (deg)) behind the robot, to its left, looking
#: past it at the mechanism's region, the clutter and a drawer's front.
VIEW_CAMERA = ((0.4, 0.0, 0.25), 1.7, 300.0, -25.0)


def swap_renderer_model(renderer, model) -> None:
    """Points a ``mujoco.Renderer`` at another model in its GL context: a new scene and render
    context (textures, buffers: ~10 ms) instead of a new GL context and renderer (~150 ms with the
    first draw). Uses the renderer's private fields (mujoco 4.0, pinned); a test checks that the
    images equal those of a fresh renderer, byte for byte."""
    mujoco = sys.modules["mujoco"]
    flags = renderer._scene.flags.copy()
    renderer._gl_context.make_current()
    renderer._mjr_context.free()
    renderer._model = model
    renderer._scene = mujoco.MjvScene(model=model, maxgeom=RENDER_MAX_GEOM)
    renderer._scene.flags[:] = flags
    renderer._mjr_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, renderer._mjr_context)
    renderer._mjr_context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR


class Sidecar:
    """The world, its fixed message buffers and what each request does to them: step, render,
    detect, truth, reset. The loops (``loops.py``) receive the commands and send the answers."""

    def __init__(self, prefix: str, scene: str, seed: int, urdf: str | None, parent_pid: int, doorbell_fd: int = -1, model: str | None = None, bar_proposals: bool = True, threads: int | None = None):
        import iceoryx2 as iox2
        import mujoco

        from ..messages import CameraFrame, Detections, JointCommand, PrivilegedState, RobotState, SceneCommand, service_names
        from .world import CAMERA_NAME, CX, CY, FX, FY, IMAGE_HEIGHT, IMAGE_WIDTH, World

        self.mujoco = mujoco
        self.parent_pid = parent_pid
        # The native loop maps the doorbell itself; the Python loop opens it when it runs.
        self.doorbell_fd = doorbell_fd
        self.urdf = urdf
        # iceoryx2 ports are opened by the loop that runs: this module's Python ports, or the
        # native loop's own (two iceoryx2 instances in one process must not share a service).
        self.prefix = prefix
        self._iox2 = iox2
        self._service_names = service_names(prefix)
        self.commands = self.states = self.frames = self.scene_commands = None
        self.publish_frame = self.publish_privileged = self.publish_detections = None

        # Fixed buffers and views: the hot loop allocates nothing.
        self.cmd = JointCommand()
        self.cmd_addr = ctypes.addressof(self.cmd)
        self.cmd_size = ctypes.sizeof(JointCommand)
        self.cmd_tau = np.frombuffer(self.cmd.tau, dtype=np.float64)
        self.state = RobotState()
        self.state_addr = ctypes.addressof(self.state)
        self.state_size = ctypes.sizeof(RobotState)
        self.frame = CameraFrame()
        self.frame.width, self.frame.height = IMAGE_WIDTH, IMAGE_HEIGHT
        self.frame.fx, self.frame.fy, self.frame.cx, self.frame.cy = FX, FY, CX, CY
        self.frame_rgb = np.frombuffer(self.frame.rgb, dtype=np.uint8).reshape(IMAGE_HEIGHT, IMAGE_WIDTH, 3)
        self.frame_depth = np.frombuffer(self.frame.depth, dtype=np.float32).reshape(IMAGE_HEIGHT, IMAGE_WIDTH)
        self.frame_seq = 0
        self.detector_host = DetectorHost(model, bar_proposals, threads)
        self.renderer = None
        self.camera_name = CAMERA_NAME
        self.view_camera = None
        self.image_size = (IMAGE_HEIGHT, IMAGE_WIDTH)
        self._step1, self._step2 = mujoco.mj_step1, mujoco.mj_step2
        self._message_types = (JointCommand, RobotState, CameraFrame, PrivilegedState, SceneCommand, Detections)
        self.bind(World.build(scene, seed, urdf))

    def bind(self, world) -> None:
        """Makes ``world`` the one the requests act on, in the state a fresh sidecar starts in:
        the same for a new process and for a scene rebuilt in place (``load``; a test compares)."""
        self.world = world
        m, d = world.model, world.data
        assert list(world.arm_qpos) == list(range(7)) and list(world.arm_dof) == list(range(7))
        # q, dq, tau_measured, wrench_sensor, gripper_width: one contiguous view, filled from
        # MuJoCo's sensordata (same order) with a single copy.
        block = world.SENSOR_BLOCK_SIZE
        assert m.nsensordata >= block
        self.st_block = np.frombuffer(self.state, dtype=np.float64, count=block, offset=type(self.state).q.offset)
        self.st_cor = np.frombuffer(self.state.coriolis, dtype=np.float64)
        self.d_sensor = d.sensordata[:block]
        self.d_bias, self.d_gc = d.qfrc_bias[:7], d.qfrc_gravcomp[:7]
        self.d_ctrl = d.ctrl[:7]
        self.gripper_act = m.actuator("gripper").id
        self.gripper_force = None
        self.truth = MechanismTruth(world)
        self.base_motion = BaseMotion(world)
        if self.renderer is not None:
            swap_renderer_model(self.renderer, m)
        self.frame_seq = 0
        self.step_count = 0
        self.unstable = False
        self.mujoco.mj_step1(m, d)

    def load(self, scene: str, seed: int) -> bool:
        """Rebuilds the world in place (a ``LOAD`` command); False, with the old world kept and the
        reason logged as ``error: ...``, when the scene cannot be built."""
        from .world import UnknownSceneError, World

        try:
            world = World.build(scene, seed, self.urdf)
        except (UnknownSceneError, FileNotFoundError, ValueError) as e:
            # The runtime shows a log line that starts with "error: " as the reason.
            print(f"error: cannot load scene {scene!r}: {e}", file=sys.stderr)
            return False
        self.bind(world)
        log.info("loaded: scene=%s seed=%d", scene, seed)
        return True

    # -- requests ----------------------------------------------------------------------------------
    def fill_state(self, seq: int, status: int) -> None:
        st = self.state
        st.seq = seq
        st.step = self.step_count
        st.time = self.world.data.time
        self.st_block[:] = self.d_sensor
        np.subtract(self.d_bias, self.d_gc, out=self.st_cor)
        st.status = status
        st.frame_seq = self.frame_seq

    def send_state(self) -> None:
        # send_copy() without the wrapper's per-call type assertions (checked once at start-up).
        sample = self._loan()
        ctypes.memmove(sample.payload_ptr, self.state_addr, self.state_size)
        sample.assume_init().send()

    def render_ready(self) -> None:
        """The renderer, made on the first render (a sidecar that never renders opens no GL)."""
        mujoco = self.mujoco
        if self.renderer is None:
            height, width = self.image_size
            self.renderer = mujoco.Renderer(self.world.model, height, width, max_geom=RENDER_MAX_GEOM)
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False

    def render(self, step: int) -> None:
        self.render_ready()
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
        self.publish_frame(self.frame)

    def render_view(self, step: int) -> None:
        """Renders the third-person view (:data:`VIEW_CAMERA`) into the frame's colour and
        publishes it (a ``PING`` with ``VIEW``): for the reports' clips, never for the robot. The
        depth is left as the last wrist render's; the runtime records only the colour."""
        mujoco = self.mujoco
        self.render_ready()
        if self.view_camera is None:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = VIEW_CAMERA
            self.view_camera = cam
        r = self.renderer
        r.disable_depth_rendering()
        r.update_scene(self.world.data, camera=self.view_camera)
        r.render(out=self.frame_rgb)
        self.frame_seq += 1
        self.frame.frame_seq = self.frame_seq
        self.frame.step = step
        self.frame.time = self.world.data.time
        self.publish_frame(self.frame)

    def detect(self) -> None:
        """Runs the detector on the frame just rendered and publishes its boxes (a detect request)."""
        self.publish_detections(self.detector_host.detect(self.frame, self.frame_rgb, self.frame_depth))

    def publish_truth(self, seq: int, step: int) -> None:
        self.publish_privileged(self.truth.fill(seq, step))

    def apply(self) -> int:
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
                    self.base_motion.start(c.dx, c.dy, c.dyaw, c.duration)
                del scene
        self.base_motion.advance()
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

    def reset(self) -> None:
        """The Python loop's RESET (the native loop resets its own counters)."""
        self.world.reset()
        self.base_motion.stop()
        self.mujoco.mj_step1(self.world.model, self.world.data)
        self.step_count = 0
        self.unstable = False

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
                return run_native(self, SidecarLoop)
        return run_python(self)

    def open_python_ports(self):
        """The Python loop's iceoryx2 ports; returns the command subscriber."""
        iox2 = self._iox2
        JointCommand, RobotState, CameraFrame, PrivilegedState, SceneCommand, Detections = self._message_types
        iox2.set_log_level(iox2.LogLevel.Error)
        self.node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)

        def service(name: str, payload):
            return self.node.service_builder(iox2.ServiceName.new(self._service_names[name])).publish_subscribe(payload).open_or_create()

        self.commands = service("command", JointCommand).subscriber_builder().create()
        self.states = service("state", RobotState).publisher_builder().create()
        self.frames = service("camera", CameraFrame).publisher_builder().create()
        self.publish_frame = self.frames.send_copy
        self.publish_privileged = service("privileged", PrivilegedState).publisher_builder().create().send_copy
        self.scene_commands = service("scene", SceneCommand).subscriber_builder().create()
        self.publish_detections = service("detections", Detections).publisher_builder().create().send_copy
        self._loan = getattr(self.states, "__loan_uninit")
        probe = self.states.loan_uninit()  # the wrapper's type checks, once
        del probe
        return self.commands

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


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
    parser.add_argument("--no-bar-proposals", action="store_true", help="never add bar proposals where a bar handle's model finds nothing")
    parser.add_argument("--threads", type=int, default=None, help="threads for the detector's inference (default: torch's, one per core)")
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
        sidecar = Sidecar(args.prefix, args.scene, args.seed, args.urdf, args.parent_pid, args.doorbell_fd, args.model, not args.no_bar_proposals, args.threads)
    except UnknownSceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2  # a usage mistake: `ec` exits 2 too
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    log.info("ready: scene=%s seed=%d prefix=%s", args.scene, args.seed, args.prefix)
    try:
        code = sidecar.run(args.stepping)
    except SystemExit as e:  # SIGTERM (the runtime died): leave now, not after torch's teardown
        code = e.code if isinstance(e.code, int) else 0
    finally:
        sidecar.close()
    # torch's interpreter teardown takes seconds; nothing is left to clean up.
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
