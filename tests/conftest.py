"""Shared fixtures for the Python tests (run with the project venv: ./test.sh)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(ROOT / "py" / "perception"))
EC = ROOT / "target" / "release" / "ec"


@pytest.fixture(scope="session")
def ec_binary() -> Path:
    if not EC.exists():
        pytest.fail(f"{EC} is missing: run ./scripts/setup.sh first")
    return EC


def run_ec(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([str(EC), *args], capture_output=True, text=True, **kwargs)
