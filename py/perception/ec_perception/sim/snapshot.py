"""Pictures of a scene: ``python -m ec_perception.sim.snapshot --scene lock2 --seed 3 --out lock2.png``.

``--camera overview`` (default) looks at the mechanism (or the robot in ``empty``) from a fixed
viewpoint; ``--camera wrist`` is the eye-in-hand camera with the robot in its ready pose.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402

from .world import CAMERA_NAME, IMAGE_HEIGHT, IMAGE_WIDTH, UnknownSceneError, World  # noqa: E402


def render(world: World, camera, height: int, width: int):
    renderer = mujoco.Renderer(world.model, height, width)
    try:
        renderer.update_scene(world.data, camera=camera)
        return renderer.render()
    finally:
        renderer.close()


def overview_camera(world: World) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    if world.scene.placement is None:
        cam.lookat[:] = [0.3, 0.0, 0.25]
        cam.distance, cam.azimuth, cam.elevation = 1.6, 135.0, -25.0
    else:
        import math

        x, y, yaw = world.scene.placement
        if world.scene.mechanism is not None and world.scene.mechanism.kind == "drawer":
            # From the robot's side, slightly to the left: the front with its handle.
            cam.lookat[:] = [x + 0.1, y, 0.22]
            cam.distance, cam.azimuth, cam.elevation = 1.0, math.degrees(yaw) - 25.0, -20.0
        else:
            # From the knob's side of the slot plate (the lock's −y side).
            cam.lookat[:] = [x + 0.03 * math.cos(yaw), y + 0.03 * math.sin(yaw), 0.07]
            cam.distance, cam.azimuth, cam.elevation = 0.42, math.degrees(yaw) + 70.0, -25.0
    return cam


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ec_perception.sim.snapshot", description=__doc__)
    parser.add_argument("--scene", default="empty")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--camera", choices=["overview", "wrist"], default="overview")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    args = parser.parse_args(argv)
    try:
        world = World.build(args.scene, args.seed)
    except (UnknownSceneError, ValueError) as e:  # SpecError is a ValueError
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.camera == "wrist":
        rgb = render(world, CAMERA_NAME, IMAGE_HEIGHT, IMAGE_WIDTH)
    else:
        rgb = render(world, overview_camera(world), 360, 480)
    if args.out.parent:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        print(f"error: cannot write {args.out} (expected a .png path in a writable folder)", file=sys.stderr)
        return 2
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
