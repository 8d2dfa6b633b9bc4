"""The versions of the Python packages the project pins, on one line (the report's provenance)."""

from __future__ import annotations

from importlib import metadata

PACKAGES = ("mujoco", "torch", "torchvision", "iceoryx2", "mcap", "numpy", "opencv-python-headless", "pillow")


def line() -> str:
    parts = []
    for name in PACKAGES:
        try:
            parts.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{name} missing")
    return ", ".join(parts)


if __name__ == "__main__":
    print(line())
