"""The Python mirror of the message contract matches the Rust definitions exactly: the ctypes
layouts, the constants, the iceoryx2 service names and the sensor-block order."""

import ast
import ctypes
import json

import pytest

import ec_runtime
from ec_perception import messages

from conftest import ROOT, run_ec

PARTS = ("messages", "constants", "services", "sensor_block")


def both(python: dict, rust: dict, where: str, out: list[str]):
    """(name, Python's, Rust's) for each name both sides have, sorted; a line in ``out`` for each
    name only one side has."""
    for name in sorted(python.keys() | rust.keys()):
        if name in python and name in rust:
            yield name, python[name], rust[name]
        else:
            out.append(f"{where}{name}: only in the {'Rust definitions' if name in rust else 'Python mirror'}")


def value_differences(where: str, python: dict, rust: dict, keys) -> list[str]:
    return [f"{where}.{key}: Rust {rust[key]!r}, Python {python[key]!r}" for key in keys if python[key] != rust[key]]


def layout_differences(python: list[dict], rust: list[dict]) -> list[str]:
    """The check: every difference between the Python mirror's layouts and Rust's, one line each
    naming the message and field."""
    out = []
    by_type, by_field = (lambda ls: {l["type_name"]: l for l in ls}), (lambda l: {f["name"]: f for f in l["fields"]})
    for name, p, r in both(by_type(python), by_type(rust), "", out):
        out += value_differences(name, p, r, ("size", "align"))
        for field, pf, rf in both(by_field(p), by_field(r), f"{name}.", out):
            out += value_differences(f"{name}.{field}", pf, rf, ("offset", "size"))
    return out


def constant_differences(python: dict, rust: dict) -> list[str]:
    """Every difference in the constants, one line each naming ``group.NAME``."""
    out = []
    for group, p, r in both(python, rust, "", out):
        out += value_differences(group, p, r, ("field", "bits"))
        for name, pv, rv in both(p["values"], r["values"], f"{group}.", out):
            if pv != rv:
                out.append(f"{group}.{name}: Rust {rv}, Python {pv}")
    return out


def contract_differences(python: dict, rust: dict) -> list[str]:
    """The whole check: layouts, constants, services (by channel) and the sensor block."""
    out = []
    if sorted(python) != sorted(rust):
        out.append(f"parts: Rust {sorted(rust)}, Python {sorted(python)}")
    out += layout_differences(python.get("messages", []), rust.get("messages", []))
    out += constant_differences(python.get("constants", {}), rust.get("constants", {}))
    p_srv, r_srv = python.get("services", {}), rust.get("services", {})
    if p_srv.get("prefix") != r_srv.get("prefix"):
        out.append(f"services.prefix: Rust {r_srv.get('prefix')!r}, Python {p_srv.get('prefix')!r}")
    p_ch, r_ch = ([c["channel"] for c in s.get("channels", [])] for s in (p_srv, r_srv))
    if p_ch != r_ch:
        out.append(f"services.channels: Rust {r_ch}, Python {p_ch}")
    for p, r in zip(p_srv.get("channels", []), r_srv.get("channels", [])):
        if p != r:
            out.append(f"services.{r['channel']}: Rust {r}, Python {p}")
    p_blk, r_blk = python.get("sensor_block", []), rust.get("sensor_block", [])
    if [f["name"] for f in p_blk] != [f["name"] for f in r_blk]:
        out.append(f"sensor_block order: Rust {[f['name'] for f in r_blk]}, Python {[f['name'] for f in p_blk]}")
    for p, r in zip(p_blk, r_blk):
        if p != r:
            out.append(f"sensor_block.{r['name']}: Rust {r}, Python {p}")
    return out


def test_python_mirror_matches_the_rust_contract(ec_binary):
    rust_cli = json.loads(run_ec("msg", "layout", "--json").stdout)
    rust_module = ec_runtime.message_layouts()
    assert rust_cli == rust_module
    assert sorted(rust_module) == sorted(PARTS)
    assert contract_differences(messages.contract(), rust_module) == []
    assert messages.contract() == rust_module
    # Every constant group Rust has, with values; services under a real session prefix.
    assert set(rust_module["constants"]) >= {"command_kind", "command_flags", "scene_kind", "mechanism_kind", "state_status"}
    prefix = "ec/1234-abcdef"
    rust_prefixed = json.loads(run_ec("msg", "layout", "--json", "--prefix", prefix).stdout)
    assert rust_prefixed == ec_runtime.message_layouts(prefix)
    assert contract_differences(messages.contract(prefix), rust_prefixed) == []
    assert {c["channel"]: c["service"] for c in rust_prefixed["services"]["channels"]} == messages.service_names(prefix)


def test_text_output_names_every_part(ec_binary):
    text = run_ec("msg", "layout").stdout
    for heading in ("messages", "constants", "services (prefix {prefix})", "sensor block"):
        assert heading in text, heading
    for word in ("ec::RobotState", "SHUTDOWN", "PRIVILEGED", "MOVE_BASE", "DRAWER", "BAD_COMMAND", "{prefix}/scene", "wrench_sensor"):
        assert word in text, word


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
    rust = ec_runtime.message_layouts()["messages"]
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


@pytest.mark.parametrize(
    "corrupt, expected",
    [
        # A value changed in the mirror (the sidecar would render when asked for truth).
        (lambda m: setattr(m, "FLAG_RENDER", 2), "command_flags.RENDER"),
        # Two command kinds swapped.
        (lambda m: (setattr(m, "RESET", 3), setattr(m, "SHUTDOWN", 2)), "command_kind.RESET"),
        # A status the mirror does not know.
        (
            lambda m: m.CONSTANT_GROUPS.__setitem__("state_status", (*m.CONSTANT_GROUPS["state_status"][:2], {"OK": "STATUS_OK", "SIM_UNSTABLE": "STATUS_SIM_UNSTABLE"})),
            "state_status.BAD_COMMAND",
        ),
        # A group that Rust does not have.
        (lambda m: m.CONSTANT_GROUPS.__setitem__("gripper_mode", ("ec::JointCommand.flags", False, {"OPEN": "STEP"})), "gripper_mode"),
    ],
    ids=["value", "swapped", "missing", "extra-group"],
)
def test_constant_drift_would_be_caught(monkeypatch, corrupt, expected):
    """The real check, on the real Rust constants, rejects a mirror with one constant corrupted."""
    rust = ec_runtime.message_layouts()
    assert contract_differences(messages.contract(), rust) == []
    monkeypatch.setattr(messages, "CONSTANT_GROUPS", dict(messages.CONSTANT_GROUPS))
    for name in ("FLAG_RENDER", "RESET", "SHUTDOWN"):
        monkeypatch.setattr(messages, name, getattr(messages, name))
    corrupt(messages)
    found = contract_differences(messages.contract(), rust)
    assert found, f"corrupting {expected} went unnoticed"
    assert any(line.startswith(expected) for line in found), found
    assert messages.contract() != rust


def test_service_and_sensor_block_drift_would_be_caught(monkeypatch):
    rust = ec_runtime.message_layouts()
    channels = dict(messages.CHANNELS)
    monkeypatch.setattr(messages, "CHANNELS", {("cam" if k == "camera" else k): v for k, v in channels.items()})
    assert any(line.startswith("services.channels") for line in contract_differences(messages.contract(), rust))
    monkeypatch.setattr(messages, "CHANNELS", channels)
    block = messages.SENSOR_BLOCK
    monkeypatch.setattr(messages, "SENSOR_BLOCK", (block[1], block[0], *block[2:]))
    assert any(line.startswith("sensor_block order") for line in contract_differences(messages.contract(), rust))


def test_sensor_block_is_contiguous_in_robot_state():
    fields = {name: getattr(messages.RobotState, name) for name, _ in messages.RobotState._fields_}
    offset = fields[messages.SENSOR_BLOCK[0]].offset
    for name in messages.SENSOR_BLOCK:
        assert fields[name].offset == offset, name
        offset += fields[name].size
    assert messages.SENSOR_BLOCK_LEN * 8 == offset - fields[messages.SENSOR_BLOCK[0]].offset


def test_world_sensors_are_in_sensor_block_order():
    """The MuJoCo sensors the sidecar copies from lie in sensordata where the contract says."""
    from ec_perception.sim.world import World

    model = World.build().model
    assert World.SENSOR_BLOCK_SIZE == messages.SENSOR_BLOCK_LEN <= model.nsensordata
    by_index = {}
    for i in range(model.nsensor):
        for k in range(model.sensor_dim[i]):
            by_index[model.sensor_adr[i] + k] = model.sensor(i).name
    sensor_prefix = {"q": "q_", "dq": "dq_", "tau_measured": "tau_", "wrench_sensor": "ft_", "gripper_width": "gripper_width"}
    for f in ec_runtime.message_layouts()["sensor_block"]:
        names = [by_index[i] for i in range(f["sensor_index"], f["sensor_index"] + f["len"])]
        assert all(n.startswith(sensor_prefix[f["name"]]) for n in names), (f, names)


def sidecar_modules() -> dict[str, ast.Module]:
    """``sim/sidecar.py`` and the ``sim`` modules it imports, directly or through others, that use
    the message mirror."""
    sim = ROOT / "py/perception/ec_perception/sim"
    found, todo = {}, ["sidecar"]
    while todo:
        name = todo.pop()
        if name in found or not (sim / f"{name}.py").exists():
            continue
        found[name] = tree = ast.parse((sim / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                todo += [node.module] if node.module else [a.name for a in node.names]
    uses_messages = lambda tree: any(isinstance(n, ast.ImportFrom) and n.level == 2 and n.module == "messages" for n in ast.walk(tree))
    return {name: tree for name, tree in found.items() if uses_messages(tree)}


def test_sidecar_uses_the_mirrored_names_not_literals():
    """No ``kind == 0``, ``flags & 1``, ``status = 2`` or ``send_state(seq, 0)`` in the sidecar."""
    modules = sidecar_modules()
    assert {"sidecar", "loops", "truth", "detector_host"} <= set(modules)
    watched = {"kind", "flags", "status", "reason", "finger_contacts", "contacts"}

    def name(node) -> str | None:
        return node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None

    def literal(node, zero_ok: bool = False) -> bool:
        return isinstance(node, ast.Constant) and type(node.value) is int and not (zero_ok and node.value == 0)

    def offending(node) -> bool:
        if isinstance(node, ast.Compare):
            return name(node.left) in watched and any(map(literal, node.comparators))
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitAnd):
            return name(node.left) in watched and literal(node.right)
        if isinstance(node, (ast.Assign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            # A bit mask may start empty (0); anything else must be named.
            zero_ok = any(name(t) == "contacts" for t in targets)
            return any(name(t) in watched for t in targets) and any(literal(n, zero_ok) for n in ast.walk(node.value))
        if isinstance(node, ast.Call) and name(node.func) in {"send_state", "fill_state"}:
            return len(node.args) >= 2 and literal(node.args[1])
        return False

    found = [f"{module}.py line {n.lineno}: {ast.unparse(n)}" for module, tree in modules.items() for n in ast.walk(tree) if offending(n)]
    assert not found, found
