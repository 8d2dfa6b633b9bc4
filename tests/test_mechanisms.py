"""Mechanism specs, scenes and their bad input (Python side of the sidecar)."""

import math
import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ec_perception.sim import mechanisms as M
from ec_perception.sim import scenes
from ec_perception.sim.world import World

from conftest import EC

SPECS = M.available()


def test_every_shipped_spec_loads_and_builds():
    assert set(SPECS) == {"lock1", "lock2", "lock3", "drawer1", "drawer2"}
    for name, path in SPECS.items():
        spec = M.load_spec(path)
        assert spec.name == name
        world = World.build(name, 0)
        assert world.scene.mechanism is not None and world.scene.mechanism.kind == spec.kind


def test_lock_variants_differ_as_documented():
    locks = [M.load_spec(SPECS[n]) for n in ("lock1", "lock2", "lock3")]
    lengths = [l.housing.length for l in locks]
    assert max(lengths) / min(lengths) > 1.3  # sizes within ±30 % of lock 1, lock 2 and 3 at the ends
    assert all(l.slot.clearance <= 0.0015 for l in locks)
    assert len({l.knob.shape for l in locks}) == 3 and len({tuple(l.knob.color) for l in locks}) == 3
    assert len({l.slot.lift for l in locks}) == 3 and len({l.slot.travel for l in locks}) == 3


def test_scenes_are_seeded():
    a, b, c = (World.build("lock2:clutter", s) for s in (4, 4, 5))
    assert a.scene.placement == b.scene.placement and a.scene.placement != c.scene.placement
    assert a.scene.distractors == b.scene.distractors and len(a.scene.distractors) >= 4
    assert (a.model.geom_rgba == b.model.geom_rgba).all()
    x, y, yaw = a.scene.placement
    assert scenes.LOCK_REGION["x"][0] <= x <= scenes.LOCK_REGION["x"][1]
    assert scenes.LOCK_REGION["y"][0] <= y <= scenes.LOCK_REGION["y"][1]


def _appearance(world: World) -> dict[str, np.ndarray]:
    """The table, floor (background) and light colours a scene's seed drew."""
    m = world.model
    table, floor = m.geom("table"), m.geom("floor")
    out = {"table_rgba": table.rgba, "floor_rgba": floor.rgba, "ambient": m.vis.headlight.ambient}
    if table.matid[0] >= 0:
        mat = m.mat(table.matid[0])
        tex = m.tex(mat.texid[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)])
        out |= {"texrepeat": mat.texrepeat, "texture": m.tex_data[tex.adr[0] : tex.adr[0] + int(np.prod(tex.width) * np.prod(tex.height) * tex.nchannel[0])]}
    for name in ("light0", "light1"):
        light = m.light(name)
        out |= {f"{name}_pos": light.pos, f"{name}_dir": light.dir, f"{name}_diffuse": light.diffuse}
    return {k: np.array(v, copy=True) for k, v in out.items()}


def test_background_scene_has_no_distractors_and_the_plain_placement():
    plain, background = World.build("drawer1", 3), World.build("drawer1:background", 3)
    assert background.scene.appearance and not background.scene.clutter
    assert background.scene.distractors == []
    bodies = [background.model.body(i).name for i in range(background.model.nbody)]
    assert not [b for b in bodies if b.startswith("distractor")], bodies
    assert background.model.nbody == plain.model.nbody and background.model.nq == plain.model.nq
    assert background.scene.placement == plain.scene.placement
    assert (background.data.qpos == plain.data.qpos).all()


@pytest.mark.parametrize("seed", [3, 8])
def test_background_scene_has_the_clutter_appearance(seed):
    plain, clutter, background = (World.build(s, seed) for s in ("drawer1", "drawer1:clutter", "drawer1:background"))
    assert clutter.scene.distractors and clutter.scene.appearance and clutter.scene.clutter
    assert not plain.scene.appearance
    got, want, base = _appearance(background), _appearance(clutter), _appearance(plain)
    assert "texture" in got and got.keys() == want.keys()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    for key in ("floor_rgba", "ambient", "light0_pos", "light1_pos", "light0_diffuse"):
        assert not np.array_equal(got[key], base[key]), key
    assert "texture" not in base
    # Another seed draws another appearance.
    other = _appearance(World.build("drawer1:background", seed + 1))
    assert not np.array_equal(got["floor_rgba"], other["floor_rgba"])


@pytest.mark.parametrize("scene", ["drawer1:night", "drawer1:background:clutter", "attic:background"])
def test_unknown_scene_suffix_is_a_clear_error(scene):
    with pytest.raises(scenes.UnknownSceneError, match=rf"unknown scene '{scene}'; available scenes: empty, .*':clutter'.*':background'"):
        World.build(scene, 0)
    with pytest.raises(scenes.UnknownSceneError):
        scenes.parse(scene)


LOCK_NAMES = [n for n, p in SPECS.items() if M.load_spec(p).kind == "lock"]
DRAWER_NAMES = [n for n, p in SPECS.items() if M.load_spec(p).kind == "drawer"]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("name", LOCK_NAMES)
def test_locks_face_the_robot(name):
    """The lock frame's y axis (knob side → slot plate) points away from the robot within ±60°, so
    the canonical grasp frame (x axis away from the robot) is the true one: a grasp yaw known only
    modulo π fixes the lock's orientation."""
    offsets = []
    for seed in range(40):
        world = World.build(name, seed)
        m, d = world.model, world.data
        x, y, yaw = world.scene.placement
        offset = _wrap(yaw - (math.atan2(y, x) - math.pi / 2))
        assert abs(offset) <= math.pi / 3 + 1e-9, (seed, offset)
        offsets.append(offset)
        radial = np.array([x, y, 0.0]) / math.hypot(x, y)
        base = m.body(world.scene.mechanism.base_body).id
        lock_y = d.xmat[base].reshape(3, 3)[:, 1]
        assert lock_y @ radial >= math.cos(math.pi / 3) - 1e-9, seed
        # The knob sits on the robot's side of the slot plate.
        knob = d.geom_xpos[m.geom(world.scene.mechanism.grasp_geoms[0]).id]
        assert (knob - d.xpos[base]) @ lock_y < 0, seed
        # Of the two symmetric grasps, the one whose x axis points away from the robot is the true one.
        grasp = d.xmat[m.body(world.scene.mechanism.grasp_body).id].reshape(3, 3)
        assert grasp[:, 0] @ radial > 0.45, seed
    # The whole ±60° range is used, not one side of it.
    assert min(offsets) < -0.7 and max(offsets) > 0.7


@pytest.mark.parametrize("name", DRAWER_NAMES)
def test_drawers_face_the_robot(name):
    for seed in range(20):
        world = World.build(name, seed)
        x, y, yaw = world.scene.placement
        assert abs(yaw) <= 0.25 and 0.62 <= x <= 0.70, (seed, world.scene.placement)
        base = world.model.body(world.scene.mechanism.base_body).id
        pull = -world.data.xmat[base].reshape(3, 3)[:, 0]  # the drawer slides along the base's −x
        assert pull @ np.array([-1.0, 0.0, 0.0]) > math.cos(0.25) - 1e-9, seed


def write_variant(tmp_path: Path, base: str, edit) -> Path:
    text = SPECS[base].read_text()
    path = tmp_path / f"{base}_bad.toml"
    path.write_text(edit(text))
    return path


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda t: t.replace("clearance = 0.0012", "clearance = 0.0"), "slot.clearance"),
        (lambda t: t.replace("clearance = 0.0012", "clearance = 0.003"), "slot.clearance"),
        (lambda t: t.replace("travel = 0.060", "travel = 0.30"), "slot.travel"),
        (lambda t: t.replace("lift = 0.030", "lift = 0.2"), "slot.lift"),
        (lambda t: t.replace("pin_radius = 0.004", "pin_radius = 0.004\ntravle = 0.05"), "slot.travle"),
        (lambda t: t.replace('shape = "box"', 'shape = "star"'), "knob.shape"),
        (lambda t: t.replace("lift = 0.030", 'lift = "high"'), "slot.lift"),
    ],
)
def test_bad_lock_specs_name_the_file_and_field(tmp_path, edit, field):
    path = write_variant(tmp_path, "lock1", edit)
    with pytest.raises(M.SpecError) as err:
        M.load_spec(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_bad_drawer_spec_names_the_file_and_field(tmp_path):
    path = write_variant(tmp_path, "drawer1", lambda t: t.replace("release_angle = 0.87", "release_angle = 0.5"))
    with pytest.raises(M.SpecError, match=r"handle.release_angle.*45 deg"):
        M.load_spec(path)
    path = write_variant(tmp_path, "drawer1", lambda t: t.replace("travel = 0.18", "travel = 0.10"))
    with pytest.raises(M.SpecError, match=r"drawer.travel: must be >= 0.15"):
        M.load_spec(path)
    # A handle so high that the latch would stand in the cabinet's top panel (the drawer would
    # be built jammed); 1 cm lower it loads.
    path = write_variant(tmp_path, "drawer1", lambda t: t.replace("handle_height = 0.26", "handle_height = 0.29"))
    with pytest.raises(M.SpecError, match=r"drawer.handle_height: 0.29 m puts the latch's top at 0.400 m.*at most 0.275 m"):
        M.load_spec(path)
    path = write_variant(tmp_path, "drawer1", lambda t: t.replace("handle_height = 0.26", "handle_height = 0.27"))
    assert M.load_spec(path).drawer.handle_height == 0.27


def test_not_toml_is_a_clear_error(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("kind = lock [[[")
    with pytest.raises(M.SpecError, match="broken.toml: not valid TOML"):
        M.load_spec(path)


def test_the_cli_reports_a_bad_spec_in_one_line(tmp_path, ec_binary):
    shutil.copy(SPECS["lock1"], tmp_path / "lock1.toml")
    (tmp_path / "mylock.toml").write_text(SPECS["lock1"].read_text().replace('name = "lock1"', 'name = "mylock"').replace("clearance = 0.0012", "clearance = -0.001"))
    out = subprocess.run(
        [str(EC), "scene", "render", "--scene", "mylock", "--out", str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "EC_MECHANISMS_DIR": str(tmp_path)},
    )
    assert out.returncode != 0
    lines = [l for l in out.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, out.stderr
    assert "mylock.toml" in lines[0] and "slot.clearance" in lines[0] and "Traceback" not in out.stderr


def test_scene_render_writes_a_png(tmp_path, ec_binary):
    out = tmp_path / "lock3.png"
    result = subprocess.run([str(EC), "scene", "render", "--scene", "lock3", "--seed", "2", "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.shape == (360, 480, 3) and img.std() > 5
