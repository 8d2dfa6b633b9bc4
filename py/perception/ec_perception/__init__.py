"""Perception sidecar of the ec runtime: the simulation (`sim`), the grasp detector (`detector`),
the messages mirrored from Rust and the recovering MCAP reader."""

from pathlib import Path


#: Repository root (``py/perception/ec_perception/__init__.py`` → three levels up), unless the
#: package was installed elsewhere; ``EC_ROOT`` overrides.
def project_root() -> Path:
    import os

    env = os.environ.get("EC_ROOT")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3]
