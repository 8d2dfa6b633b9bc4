"""The ctypes mirror of the IPC messages matches the Rust definitions exactly."""

import json

import ec_runtime
from ec_perception import messages

from conftest import run_ec


def test_python_mirror_matches_rust_names_sizes_and_offsets(ec_binary):
    rust_cli = json.loads(run_ec("msg", "layout", "--json").stdout)
    rust_module = ec_runtime.message_layouts()
    assert rust_cli == rust_module
    assert messages.layouts() == rust_module


def test_drift_would_be_caught():
    # Sanity check of the comparison itself: a reordered mirror differs.
    layouts = messages.layouts()
    fields = layouts[1]["fields"]
    swapped = [dict(f) for f in fields]
    swapped[3]["offset"], swapped[4]["offset"] = swapped[4]["offset"], swapped[3]["offset"]
    assert swapped != fields


def test_sensor_block_is_contiguous_in_robot_state():
    fields = {name: getattr(messages.RobotState, name) for name, _ in messages.RobotState._fields_}
    offset = fields[messages.SENSOR_BLOCK[0]].offset
    for name in messages.SENSOR_BLOCK:
        assert fields[name].offset == offset, name
        offset += fields[name].size
