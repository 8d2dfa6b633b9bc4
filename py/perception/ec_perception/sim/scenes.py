"""Scenes: the table, lights and background, one mechanism placed by a seed, optional clutter.

Scene names: ``empty`` or a mechanism spec name (``lock1`` … ``drawer2``, the files in
``assets/mechanisms``), optionally followed by

* ``:clutter`` — distractor objects on the table and randomised table colour and texture,
  background and lighting;
* ``:background`` — the same randomised appearance (the same random stream: ``drawer1:background``
  and ``drawer1:clutter`` with one seed have the same table, background and lights) but no
  distractors, for trials whose approach a distractor would block (a drawer's horizontal grasp);
* ``:aside`` — ``:clutter`` with the lock placed outside the first view (x ∈ [0.40, 0.55],
  |y| ∈ [0.36, 0.44], either side), where only the grasp's search finds it (locks only).

Every random choice comes from the seed, so a (scene, seed) pair always builds the same world; the
suffix changes neither the mechanism's placement (``:aside`` excepted) nor the appearance a seed draws.

Placement region (robot base frame, metres; the table top is z = 0):

* locks: x ∈ [0.45, 0.60], y ∈ [−0.15, 0.15], facing the robot: yaw = atan2(y, x) − π/2 + U(−π/3, π/3),
  so the lock frame's y axis (from the knob side across the slot plate) points away from the robot
  within ±60° and the knob side is toward it;
* drawers: the cabinet front at x ∈ [0.62, 0.70], y ∈ [−0.08, 0.08], facing the robot within ±0.25 rad.

Why locks face the robot (as the paper's did): a parallel gripper's two grasps are symmetric, so the
grasp yaw that a robot sees (from its own pose or a detector) is known only modulo π. With the lock
facing within ±60° (inside ±90°), the canonical grasp frame — of the two, the one whose x axis
(the lock's y axis) points away from the robot, x·(x, y) > 0 — is always the true one, so the
slide's +x is told from −x without privileged data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from . import mechanisms

#: Locks: "yaw" is the offset from facing the robot (atan2(y, x) − π/2), see the module docstring.
LOCK_REGION = {"x": (0.45, 0.60), "y": (-0.15, 0.15), "yaw": (-math.pi / 3, math.pi / 3)}
#: Drawers: "yaw" is absolute (the cabinet's −x, the pull direction, points at the robot near 0).
DRAWER_REGION = {"x": (0.62, 0.70), "y": (-0.08, 0.08), "yaw": (-0.25, 0.25)}
CLUTTER_SUFFIX = ":clutter"
BACKGROUND_SUFFIX = ":background"
#: A cluttered scene whose lock stands outside the first view (the observation pose sees about
#: y ±0.3 m of the table), where only the search finds it.
ASIDE_SUFFIX = ":aside"
ASIDE_LOCK_REGION = {"x": (0.40, 0.55), "y": (0.36, 0.44), "yaw": (-math.pi / 3, math.pi / 3)}
#: Suffix → (randomised appearance, distractors).
SUFFIXES = {CLUTTER_SUFFIX: (True, True), BACKGROUND_SUFFIX: (True, False), ASIDE_SUFFIX: (True, True)}
N_DISTRACTORS = (4, 7)


class UnknownSceneError(ValueError):
    pass


@dataclass
class SceneInfo:
    name: str
    seed: int
    #: Distractor objects on the table (``:clutter``).
    clutter: bool
    #: Randomised table, background and lights (``:clutter`` and ``:background``).
    appearance: bool
    mechanism: mechanisms.Built | None
    #: Mechanism base pose on the table: x, y, yaw.
    placement: tuple[float, float, float] | None
    distractors: list[str]


def available() -> list[str]:
    return ["empty", *mechanisms.available()]


def describe_available() -> str:
    return (
        f"{', '.join(available())} (append '{CLUTTER_SUFFIX}' for distractors and random appearance, '{BACKGROUND_SUFFIX}' for random appearance only,"
        f" '{ASIDE_SUFFIX}' for a cluttered lock outside the first view)"
    )


def parse(scene: str) -> tuple[str, bool, bool]:
    """``scene`` → (base name, randomised appearance, distractors); unknown names raise
    :class:`UnknownSceneError` listing what exists."""
    base, appearance, clutter = scene, False, False
    for suffix, (suffix_appearance, suffix_clutter) in SUFFIXES.items():
        if scene.endswith(suffix):
            base, appearance, clutter = scene[: -len(suffix)], suffix_appearance, suffix_clutter
            break
    if base not in available():
        raise UnknownSceneError(f"unknown scene '{scene}'; available scenes: {describe_available()}")
    return base, appearance, clutter


def _add_table(spec: mujoco.MjSpec, rng: np.random.Generator | None) -> None:
    """Table top at z = 0 of the robot base frame; floor 0.75 m below. With ``rng`` the colours,
    texture, background and lights are randomised."""
    table_rgba = [0.62, 0.5, 0.38, 1]
    floor_rgba = [0.3, 0.3, 0.32, 1]
    lights = [([0.6, -0.4, 2.0], [-0.2, 0.2, -1.0], 0.7), ([-0.5, 0.6, 1.5], [0.4, -0.3, -1.0], 0.3)]
    table_material = None
    if rng is not None:
        table_rgba = [*rng.uniform(0.25, 0.9, 3), 1.0]
        floor_rgba = [*rng.uniform(0.1, 0.6, 3), 1.0]
        spec.add_texture(
            name="table_tex",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=int(rng.integers(1, 3)),
            rgb1=rng.uniform(0.3, 0.9, 3),
            rgb2=rng.uniform(0.2, 0.8, 3),
            width=256,
            height=256,
        )
        mat = spec.add_material(name="table_mat", texrepeat=[float(rng.uniform(2, 8))] * 2)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table_tex"
        table_material = "table_mat"
        lights = [
            ([*rng.uniform(-0.5, 1.0, 2), float(rng.uniform(1.2, 2.5))], [*rng.uniform(-0.4, 0.4, 2), -1.0], float(rng.uniform(0.4, 0.9))),
            ([*rng.uniform(-0.8, 0.8, 2), float(rng.uniform(1.0, 2.0))], [*rng.uniform(-0.5, 0.5, 2), -1.0], float(rng.uniform(0.1, 0.4))),
        ]
        spec.visual.headlight.ambient = [float(rng.uniform(0.05, 0.3))] * 3
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -0.75], rgba=floor_rgba)
    table = spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.8, 0.8, 0.02],
        pos=[0.45, 0, -0.02],
        rgba=table_rgba if table_material is None else [1, 1, 1, 1],
        friction=[0.8, 0.005, 0.0001],
    )
    if table_material:
        table.material = table_material
    for i, (pos, direction, intensity) in enumerate(lights):
        spec.worldbody.add_light(name=f"light{i}", pos=pos, dir=direction, diffuse=[intensity] * 3)


def _place(rng: np.random.Generator, region: dict) -> tuple[float, float, float]:
    return tuple(float(rng.uniform(*region[k])) for k in ("x", "y", "yaw"))  # type: ignore[return-value]


def facing_yaw(x: float, y: float) -> float:
    """Yaw of a lock at (x, y) whose frame's y axis points straight away from the robot base."""
    return math.atan2(y, x) - math.pi / 2


def _place_lock(rng: np.random.Generator, aside: bool = False) -> tuple[float, float, float]:
    x, y, offset = _place(rng, ASIDE_LOCK_REGION if aside else LOCK_REGION)
    if aside and rng.uniform() < 0.5:
        y = -y  # either side of the robot
    return x, y, facing_yaw(x, y) + offset


def _add_distractors(spec: mujoco.MjSpec, rng: np.random.Generator, keep_out: tuple[float, float, float] | None) -> list[str]:
    """Free-standing boxes, cylinders and spheres on the table, away from the mechanism and the
    robot base."""
    names = []
    count = int(rng.integers(N_DISTRACTORS[0], N_DISTRACTORS[1] + 1))
    attempts = 0
    while len(names) < count and attempts < 200:
        attempts += 1
        x, y = float(rng.uniform(0.25, 0.75)), float(rng.uniform(-0.4, 0.4))
        if math.hypot(x, y) < 0.25:
            continue
        if keep_out is not None and math.hypot(x - keep_out[0], y - keep_out[1]) < 0.16:
            continue
        kind = int(rng.integers(0, 3))
        size = rng.uniform(0.015, 0.035, 3)
        name = f"distractor{len(names)}"
        body = spec.worldbody.add_body(name=name, pos=[x, y, float(size[2]) + 0.001], quat=[math.cos(a := float(rng.uniform(0, math.pi))), 0, 0, math.sin(a)])
        body.add_freejoint()
        rgba = [*rng.uniform(0.05, 0.95, 3), 1.0]
        geom_type = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE)[kind]
        geom_size = [size[0], size[1], size[2]] if kind == 0 else [size[0], size[2], 0] if kind == 1 else [size[2], 0, 0]
        body.add_geom(name=f"{name}_geom", type=geom_type, size=geom_size, rgba=rgba, mass=0.1)
        names.append(name)
    return names


def apply(spec: mujoco.MjSpec, scene: str, seed: int) -> SceneInfo:
    """Adds table, lights, the scene's mechanism and clutter to ``spec`` (which holds the robot)."""
    base, appearance, clutter = parse(scene)
    rng = np.random.default_rng([seed, 0xEC])
    appearance_rng = np.random.default_rng([seed, 0xEC, 1]) if appearance else None
    _add_table(spec, appearance_rng)
    built, placement = None, None
    if base != "empty":
        spec_path = mechanisms.available()[base]
        mech = mechanisms.load_spec(spec_path)
        aside = scene.endswith(ASIDE_SUFFIX)
        if aside and mech.kind != "lock":
            raise UnknownSceneError(f"'{scene}': '{ASIDE_SUFFIX}' places a lock outside the first view; a drawer stands in front of the robot")
        placement = _place_lock(rng, aside) if mech.kind == "lock" else _place(rng, DRAWER_REGION)
        x, y, yaw = placement
        built = mechanisms.build(spec, mech, [x, y, 0.0], yaw)
    distractors = _add_distractors(spec, np.random.default_rng([seed, 0xEC, 2]), placement) if clutter else []
    return SceneInfo(name=scene, seed=seed, clutter=clutter, appearance=appearance, mechanism=built, placement=placement, distractors=distractors)
