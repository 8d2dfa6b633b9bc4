"""Sessions through the ec_runtime module and the ec binary: recordings, clean exits."""

import base64
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ec_perception.recording import read_recording

import ec_runtime

from conftest import EC


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def read_mcap(path: Path):
    """Through the project's reader (recovers cut-off files, checks CRCs); same data as make_reader."""
    rec = read_recording(path)
    assert rec.complete
    messages = {topic: [(m.log_time, m.json()) for m in ms] for topic, ms in rec.by_topic.items()}
    return rec.encodings, rec.schemas, messages, rec.metadata


def test_a_recorded_session_reads_back_with_python_mcap(tmp_path):
    path = tmp_path / "reach.mcap"
    summary = ec_runtime.run_session(target=(0.42, 0.08, 0.38, 0.2), duration=1.6, record=str(path), render_every=100)
    assert summary["recording"] == str(path)
    topics, schemas, messages, metadata = read_mcap(path)
    assert set(topics.values()) == {"json"}
    assert schemas["/tf"] == "foxglove.FrameTransform"
    assert schemas["/camera/wrist/rgb"] == "foxglove.RawImage"
    assert schemas["/camera/wrist/depth"] == "foxglove.RawImage"
    assert schemas["/camera/wrist/calibration"] == "foxglove.CameraCalibration"
    assert schemas["/robot/state"] == "ec.RobotState"
    assert schemas["/robot/wrench"] == "ec.Wrench"
    assert metadata["ec.session"]["scene"] == "empty"
    states = messages["/robot/state"]
    assert len(states) == 1600 == len(messages["/robot/command"]) == len(messages["/robot/wrench"])
    # Log times are simulated time, strictly increasing, 1 kHz.
    times = np.array([t for t, _ in states])
    assert np.all(np.diff(times) == 1_000_000)
    # The TCP transforms agree with forward kinematics of the recorded joint angles.
    robot = ec_runtime.RobotModel()
    tcp = [m for _, m in messages["/tf"] if m["child_frame_id"] == "panda_hand_tcp"]
    assert len(tcp) == 1600
    last_state, last_tf = states[-1][1], tcp[-1]
    pos, _ = robot.fk(last_state["q"], "panda_hand_tcp", last_state["gripper_width"] / 2)
    t = last_tf["translation"]
    assert np.allclose(pos, [t["x"], t["y"], t["z"]], atol=1e-12)
    assert np.linalg.norm(np.array(pos) - [0.42, 0.08, 0.38]) < 0.002
    # Images decode to the documented size; depth is metric and finite.
    frames = messages["/camera/wrist/rgb"]
    assert len(frames) == summary["camera_frames"] == 16
    img = frames[0][1]
    rgb = np.frombuffer(base64.b64decode(img["data"]), dtype=np.uint8).reshape(img["height"], img["width"], 3)
    assert rgb.shape == (240, 320, 3) and img["encoding"] == "rgb8" and rgb.std() > 1.0
    dep = messages["/camera/wrist/depth"][0][1]
    depth = np.frombuffer(base64.b64decode(dep["data"]), dtype="<f4").reshape(240, 320)
    assert dep["encoding"] == "32FC1" and np.isfinite(depth).all() and 0.05 < np.median(depth) < 3.0
    calib = messages["/camera/wrist/calibration"][0][1]
    assert calib["K"] == [308.0, 0.0, 160.0, 0.0, 308.0, 120.0, 0.0, 0.0, 1.0]
    # The plain mcap package opens it too (it has its summary).
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == sum(len(v) for v in messages.values())
    # Recording onto it again is refused unless asked for.
    with pytest.raises(FileExistsError, match="overwrite=True"):
        ec_runtime.run_session(duration=0.1, record=str(path))
    again = ec_runtime.run_session(duration=0.1, record=str(path), overwrite=True, render_every=0)
    assert len(read_recording(path).by_topic["/robot/state"]) == again["steps"] == 100


def test_run_session_rejects_bad_input():
    # Every mistake is an ec_runtime.EcError naming the Python argument, not a CLI flag.
    with pytest.raises(ec_runtime.ArgumentError, match="^target: expected"):
        ec_runtime.run_session(target=(0.4, 0.1))
    with pytest.raises(ec_runtime.ArgumentError, match="^target: .*out of reach"):
        ec_runtime.run_session(target=(2.0, 0.0, 0.3))
    with pytest.raises(ec_runtime.ArgumentError, match="^duration: must be a positive number") as e:
        ec_runtime.run_session(duration=-1)
    assert "--" not in str(e.value)
    with pytest.raises(ec_runtime.ArgumentError, match="unknown scene 'nowhere'"):
        ec_runtime.run_session(scene="nowhere", duration=0.1)
    # A folder nobody may write into (root included).
    with pytest.raises(ec_runtime.EcError, match="/proc/ec-nowhere"):
        ec_runtime.run_session(duration=0.1, record="/proc/ec-nowhere/x.mcap")


def interrupted_session(arguments: str, ready) -> tuple[str, str]:
    """Runs `ec_runtime.run_session(arguments)` in a child Python, sends SIGINT once `ready(proc)`
    returns, and returns what it printed: `KeyboardInterrupt` when the session stopped (at most
    5 s after the signal)."""
    script = f"import ec_runtime\ntry:\n    ec_runtime.run_session({arguments})\n    print('finished')\nexcept KeyboardInterrupt:\n    print('KeyboardInterrupt')\n"
    # SIGINT back to its default in the child: a test run started in the background (`./test.sh &`)
    # inherits it ignored, and Python then never raises KeyboardInterrupt.
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    try:
        ready(proc)
        started = time.time()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert time.time() - started < 5, "Ctrl-C took effect late"
    finally:
        if proc.poll() is None:
            proc.kill()
    return out, err


def test_ctrl_c_stops_a_session_without_a_recording_at_once():
    def sidecar_running(proc):
        deadline = time.time() + 60
        while not children(proc.pid):
            assert time.time() < deadline and proc.poll() is None, "no sidecar started"
            time.sleep(0.1)
        time.sleep(1.0)

    # Without a recording the loop runs at ~80 000 steps/s: 3000 s of simulated time take ~40 s.
    out, err = interrupted_session("duration=3000", sidecar_running)
    assert out.strip() == "KeyboardInterrupt", (out, err)


def children(pid: int) -> list[int]:
    """The children of every thread of `pid` (`run_session` starts its sidecar from a worker
    thread, so the main thread's list alone is empty)."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(p) for p in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return found


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return True
    return state == "Z"


def assert_gone_soon(pid: int, why: str) -> None:
    """The process ``pid`` ends within 2 s."""
    deadline = time.time() + 2.0
    while not gone(pid) and time.time() < deadline:
        time.sleep(0.02)
    assert gone(pid), f"sidecar {pid} still running 2 s after {why}"


def wait_for_recording(proc: subprocess.Popen, folder: Path, name: str) -> None:
    """Until the recording ``name`` being written in ``folder`` holds 300 kB (60 s at most)."""
    deadline = time.time() + 60
    while not any(p.stat().st_size > 300_000 for p in folder.glob(f"{name}.*.partial")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no recording after 60 s"
        time.sleep(0.05)


def assert_finished_after_sigint(path: Path, folder: Path) -> None:
    """The recording a Ctrl-C interrupted is complete, says so, and left no partial file."""
    rec = read_recording(path)
    assert rec.complete and len(rec.by_topic["/robot/state"]) > 200
    assert rec.metadata["ec.recording"]["ended"] == "interrupted by SIGINT"
    assert not list(folder.glob("*.partial"))


def test_the_sidecar_leaves_when_the_runtime_is_killed():
    proc = subprocess.Popen([str(EC), "run", "--duration", "600"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 30
        while not children(proc.pid):
            assert time.time() < deadline, "no sidecar started"
            time.sleep(0.05)
        sidecar = children(proc.pid)[0]
        time.sleep(1.0)  # let it enter the stepping loop
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert_gone_soon(sidecar, "its runtime died")
    finally:
        if proc.poll() is None:
            proc.kill()


def test_ctrl_c_in_run_session_finishes_the_recording_then_raises(tmp_path):
    path = tmp_path / "interrupted.mcap"
    out, err = interrupted_session(f"duration=300, record={str(path)!r}, render_every=0", lambda proc: wait_for_recording(proc, tmp_path, "interrupted.mcap"))
    assert out.strip() == "KeyboardInterrupt", (out, err)
    assert_finished_after_sigint(path, tmp_path)


def test_ctrl_c_in_a_terminal_reaches_the_sidecar_too_and_the_recording_is_finished(tmp_path):
    """A terminal's Ctrl-C signals the whole process group: the sidecar ignores SIGINT, so the
    runtime finishes its recording with the sidecar still answering, then ends it."""
    path = tmp_path / "group.mcap"
    proc = subprocess.Popen(
        [str(EC), "run", "--duration", "300", "--render-every", "0", "--record", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for_recording(proc, tmp_path, "group.mcap")
        (sidecar,) = children(proc.pid)
        ignored = int(next(l for l in Path(f"/proc/{sidecar}/status").read_text().splitlines() if l.startswith("SigIgn:")).split()[1], 16)
        assert ignored & (1 << (signal.SIGINT - 1)), "the sidecar does not ignore SIGINT"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "was finished" in err and "KeyboardInterrupt" not in err, err
    assert_finished_after_sigint(path, tmp_path)
    assert_gone_soon(sidecar, "its runtime ended")
