"""The sidecar's command loops: the native one (``ec_runtime.SidecarLoop``, the default), which
answers plain steps itself and hands back only what needs Python (render, detect, truth, view,
reset, shutdown), and the same loop in Python (the reference, and the fallback without ``ec_runtime``).
Both answer every command with exactly one ``RobotState``."""

from __future__ import annotations

import ctypes
import glob
import logging
import os
import time

from ..messages import FLAG_DETECT, FLAG_PRIVILEGED, FLAG_RENDER, FLAG_VIEW, LOAD, PING, RESET, SCENE_LOAD, SHUTDOWN, STATUS_BAD_COMMAND, STATUS_OK, STEP
from .doorbell import Doorbell

log = logging.getLogger("ec_perception.sim.sidecar")

#: Poll this long for the next command before sleeping on the doorbell (DESIGN §9: spin briefly,
#: then block): the round trip stays in the microseconds while the runtime is stepping, and on a
#: loaded machine the core is handed over.
SPIN_SECONDS = 0.0001
#: Without a doorbell (a sidecar started by hand): sleep between polls.
IDLE_SLEEP = 0.0002
#: ``ec_runtime.SidecarLoop.run()``'s first value: the runtime went away (else: a command to handle).
LOOP_PARENT_GONE = 1


# -- native ------------------------------------------------------------------------------------------
def run_native(sidecar, loop_class) -> int:
    m, d = sidecar.world.model, sidecar.world.data
    assert d.ctrl.flags.c_contiguous and d.sensordata.flags.c_contiguous
    assert m.nsensordata >= sidecar.world.SENSOR_BLOCK_SIZE
    libs = sorted(glob.glob(os.path.join(os.path.dirname(sidecar.mujoco.__file__), "libmujoco.so*")))
    if not libs:
        log.info("libmujoco not found next to the bindings: stepping in Python")
        return run_python(sidecar)
    loop = loop_class(sidecar.prefix, libs[-1], native_addresses(sidecar), sidecar.parent_pid, sidecar.doorbell_fd)
    assert loop.frame_size == ctypes.sizeof(sidecar.frame)
    sidecar.publish_frame = lambda frame: loop.send_frame(ctypes.addressof(frame))
    sidecar.publish_privileged = lambda p: loop.send_privileged(ctypes.addressof(p))
    sidecar.publish_detections = lambda d: loop.send_detections(ctypes.addressof(d))
    log.info("stepping natively (ec_runtime.SidecarLoop)")
    loop.send_state(0, STATUS_OK)
    while True:
        reason, kind, flags, seq, status = loop.run()
        if reason == LOOP_PARENT_GONE:
            log.info("runtime went away; leaving")
            return 0
        if kind == STEP:  # with RENDER or PRIVILEGED: the step is taken, the rest is ours
            if flags & FLAG_RENDER:
                sidecar.render(loop.step_count)
                loop.frame_seq = sidecar.frame_seq
                if flags & FLAG_DETECT:
                    sidecar.detect()
            if flags & FLAG_PRIVILEGED:
                sidecar.publish_truth(seq, loop.step_count)
            loop.send_state(seq, status)
        elif kind == PING:  # with PRIVILEGED or VIEW (a plain ping is answered natively)
            if flags & FLAG_VIEW:
                sidecar.render_view(loop.step_count)
                loop.frame_seq = sidecar.frame_seq
            if flags & FLAG_PRIVILEGED:
                sidecar.publish_truth(seq, loop.step_count)
            loop.send_state(seq, STATUS_OK)
        elif kind == RESET:
            sidecar.world.reset()
            sidecar.mujoco.mj_step1(m, d)
            loop.reset()
            if flags & FLAG_RENDER:
                sidecar.render(0)
                loop.frame_seq = sidecar.frame_seq
            loop.send_state(seq, STATUS_OK)
        elif kind == LOAD:
            request = loop.take_scene_load()
            loaded = request is not None and sidecar.load(*request)
            if loaded:
                loop.rebind(native_addresses(sidecar))
            elif request is None:
                log.error("LOAD without a LOAD_SCENE scene command before it")
            loop.send_state(seq, STATUS_OK if loaded else STATUS_BAD_COMMAND)
        elif kind == SHUTDOWN:
            log.info("shutdown requested")
            loop.send_state(seq, STATUS_OK)
            return 0
        else:
            log.error("unknown command kind %d", kind)
            loop.send_state(seq, STATUS_BAD_COMMAND)


def native_addresses(sidecar) -> dict[str, int]:
    """Where the native loop finds MuJoCo's model, data and the arrays it reads and writes."""
    m, d = sidecar.world.model, sidecar.world.data
    forcerange = m.actuator_forcerange
    mocap = sidecar.base_motion.mocap
    return {
        "model": m._address,
        "data": d._address,
        "time": mjdata_time_address(d),
        "ctrl": d.ctrl.ctypes.data,
        "gripper_ctrl": d.ctrl.ctypes.data + sidecar.gripper_act * d.ctrl.itemsize,
        "gripper_forcerange": forcerange.ctypes.data + sidecar.gripper_act * forcerange.strides[0],
        "sensordata": d.sensordata.ctypes.data,
        "bias": d.qfrc_bias.ctypes.data,
        "gravcomp": d.qfrc_gravcomp.ctypes.data,
        # 0 = no mechanism to move
        "timestep_us": int(round(m.opt.timestep * 1e6)),
        "mocap_pos": d.mocap_pos.ctypes.data + 24 * mocap if mocap >= 0 else 0,
        "mocap_quat": d.mocap_quat.ctypes.data + 32 * mocap if mocap >= 0 else 0,
    }


def mjdata_time_address(d) -> int:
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


# -- Python --------------------------------------------------------------------------------------
def run_python(sidecar) -> int:
    commands = sidecar.open_python_ports()
    cmd, cmd_addr, cmd_size = sidecar.cmd, sidecar.cmd_addr, sidecar.cmd_size
    send_state, fill_state, apply = sidecar.send_state, sidecar.fill_state, sidecar.apply
    memmove = ctypes.memmove
    clock = time.perf_counter
    bell = Doorbell(sidecar.doorbell_fd) if sidecar.doorbell_fd >= 0 else None
    if bell is not None:
        publish, ring = sidecar.send_state, bell.ring_runtime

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
                if sample is None and os.getppid() != sidecar.parent_pid:
                    log.info("runtime went away; leaving")
                    return 0
        memmove(cmd_addr, sample.payload_ptr, cmd_size)
        del sample
        kind = cmd.kind
        if kind == step:
            status = apply()
            if cmd.flags & render:
                sidecar.render(sidecar.step_count)
                if cmd.flags & FLAG_DETECT:
                    sidecar.detect()
            if cmd.flags & privileged:
                sidecar.publish_truth(cmd.seq, sidecar.step_count)
        elif kind == ping:
            status = ok
            if cmd.flags & FLAG_VIEW:
                sidecar.render_view(sidecar.step_count)
            if cmd.flags & privileged:
                sidecar.publish_truth(cmd.seq, sidecar.step_count)
        elif kind == reset:
            sidecar.reset()
            status = ok
            if cmd.flags & render:
                sidecar.render(0)
        elif kind == LOAD:
            request = None
            while (scene := sidecar.scene_commands.receive()) is not None:
                c = scene.payload().contents
                if c.kind == SCENE_LOAD:
                    request = (c.scene_name(), c.seed)
                del scene
            status = ok if request is not None and sidecar.load(*request) else bad_command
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
