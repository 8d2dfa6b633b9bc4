"""Pictures of the world for the docs: ``python -m ec_perception.snapshot --out DIR``.

Writes ``<scene>_overview.png`` (a fixed camera looking at robot and table) and
``<scene>_wrist.png`` (the eye-in-hand camera) with the robot in its ready pose.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402

from .world import CAMERA_NAME, IMAGE_HEIGHT, IMAGE_WIDTH, World  # noqa: E402


def render(world: World, camera, height: int, width: int):
    renderer = mujoco.Renderer(world.model, height, width)
    try:
        renderer.update_scene(world.data, camera=camera)
        return renderer.render()
    finally:
        renderer.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ec_perception.snapshot", description=__doc__)
    parser.add_argument("--scene", default="empty")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    world = World.build(args.scene, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    overview = mujoco.MjvCamera()
    overview.lookat[:] = [0.3, 0.0, 0.25]
    overview.distance, overview.azimuth, overview.elevation = 1.6, 135.0, -25.0
    images = {
        f"{args.scene}_overview.png": render(world, overview, 360, 480),
        f"{args.scene}_wrist.png": render(world, CAMERA_NAME, IMAGE_HEIGHT, IMAGE_WIDTH),
    }
    for name, rgb in images.items():
        cv2.imwrite(str(args.out / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        print(args.out / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
