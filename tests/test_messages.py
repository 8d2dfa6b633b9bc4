"""The ctypes mirror of the IPC messages matches the Rust definitions exactly."""

import ctypes
import json

import pytest

import ec_runtime
from ec_perception import messages

from conftest import run_ec


def layout_differences(python: list[dict], rust: list[dict]) -> list[str]:
    """The check: every difference between the Python mirror's layouts and Rust's, one line each
    naming the message and field."""
    out = []
    py_by, rust_by = ({l["type_name"]: l for l in ls} for ls in (python, rust))
    for name in sorted(set(py_by) | set(rust_by)):
        if name not in py_by or name not in rust_by:
            out.append(f"{name}: only in the {'Rust definitions' if name in rust_by else 'Python mirror'}")
            continue
        p, r = py_by[name], rust_by[name]
        for key in ("size", "align"):
            if p[key] != r[key]:
                out.append(f"{name}.{key}: Rust {r[key]}, Python {p[key]}")
        p_fields, r_fields = ({f["name"]: f for f in l["fields"]} for l in (p, r))
        for field in r_fields.keys() - p_fields.keys():
            out.append(f"{name}.{field}: missing from the Python mirror")
        for field in p_fields.keys() - r_fields.keys():
            out.append(f"{name}.{field}: not in the Rust definition")
        for field in r_fields.keys() & p_fields.keys():
            if p_fields[field] != r_fields[field]:
                out.append(f"{name}.{field}: Rust {r_fields[field]}, Python {p_fields[field]}")
    return out


def test_python_mirror_matches_rust_names_sizes_and_offsets(ec_binary):
    rust_cli = json.loads(run_ec("msg", "layout", "--json").stdout)
    rust_module = ec_runtime.message_layouts()
    assert rust_cli == rust_module
    assert layout_differences(messages.layouts(), rust_module) == []
    assert messages.layouts() == rust_module


def _mirror_of(cls, fields):
    """A ctypes message class like ``cls`` (same type name) with the given fields."""
    return type(cls.__name__, (ctypes.Structure,), {"_fields_": fields, "type_name": staticmethod(cls.type_name)})


@pytest.mark.parametrize(
    "corrupt, field",
    [
        # Two fields in the wrong order (same types, so the struct's size does not change).
        (lambda f: [f[1], f[0], *f[2:]], "seq"),
        # A field of the wrong type.
        (lambda f: [(n, ctypes.c_float) if n == "gripper_width" else (n, t) for n, t in f], "gripper_width"),
        # A field left out of the mirror.
        (lambda f: [x for x in f if x[0] != "time"], "time"),
    ],
    ids=["reordered", "wrong-type", "missing"],
)
def test_drift_would_be_caught(monkeypatch, corrupt, field):
    """The real check, on the real Rust layouts, rejects a corrupted copy of the real RobotState
    mirror (and accepts a faithful copy, so it is not failing for another reason)."""
    rust = ec_runtime.message_layouts()
    real, originals = messages.RobotState, messages.MESSAGES
    for fields, drifted in ((list(real._fields_), False), (corrupt(list(real._fields_)), True)):
        mirror = _mirror_of(real, fields)
        monkeypatch.setattr(messages, "MESSAGES", tuple(mirror if c is real else c for c in originals))
        found = layout_differences(messages.layouts(), rust)
        if not drifted:
            assert found == [] and messages.layouts() == rust
            continue
        assert found, f"corrupting {field} went unnoticed"
        assert all(line.startswith("ec::RobotState") for line in found), found
        assert any(field in line for line in found), found
        assert messages.layouts() != rust


def test_sensor_block_is_contiguous_in_robot_state():
    fields = {name: getattr(messages.RobotState, name) for name, _ in messages.RobotState._fields_}
    offset = fields[messages.SENSOR_BLOCK[0]].offset
    for name in messages.SENSOR_BLOCK:
        assert fields[name].offset == offset, name
        offset += fields[name].size
