"""Perception sidecar of the ec runtime: MuJoCo world, rendering, messages mirrored from Rust."""

from pathlib import Path

#: Repository root (``py/perception/ec_perception/__init__.py`` → three levels up), unless the
#: package was installed elsewhere; ``EC_ROOT`` overrides.
def project_root() -> Path:
    import os

    env = os.environ.get("EC_ROOT")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3]
