"""The half-turn symmetry of a parallel grasp: yaws ψ and ψ + π are the same grasp.

The one place the Python code folds a yaw modulo π (Rust: ``ec_augment::vision::label::
wrap_half_turn``). A yaw travels as its double angle (cos 2ψ, sin 2ψ), which the symmetry leaves
unchanged (the detector's yaw head, ``Detections``); it comes back as a yaw in (−π/2, π/2].
"""

from __future__ import annotations

import math


def wrap_half_turn(psi: float) -> float:
    """ψ wrapped to (−π/2, π/2]."""
    psi = math.fmod(psi + math.pi / 2, math.pi)
    if psi <= 0:
        psi += math.pi
    return psi - math.pi / 2


def half_turn_error(a: float, b: float) -> float:
    """|a − b| modulo π (rad, in [0, π/2]): how far apart two grasp yaws are."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def double_angle(psi: float) -> tuple[float, float]:
    """(cos 2ψ, sin 2ψ): the yaw as the symmetry leaves it."""
    return math.cos(2 * psi), math.sin(2 * psi)


def from_double_angle(cos2: float, sin2: float) -> float:
    """The yaw ψ in (−π/2, π/2] whose double angle is (cos2, sin2) (any length)."""
    return math.atan2(sin2, cos2) / 2


__all__ = ["double_angle", "from_double_angle", "half_turn_error", "wrap_half_turn"]
