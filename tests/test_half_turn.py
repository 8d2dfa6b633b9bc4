"""The half-turn symmetry of a parallel grasp (ec_perception.half_turn), the one fold of a yaw
modulo π in the Python code."""

import math

import pytest

from ec_perception.half_turn import double_angle, from_double_angle, half_turn_error, wrap_half_turn
from ec_perception.messages import Detection


@pytest.mark.parametrize(
    "psi, wrapped",
    [(0.0, 0.0), (1.2, 1.2), (math.pi / 2, math.pi / 2), (-math.pi / 2, math.pi / 2), (2.0, 2.0 - math.pi), (-2.0, math.pi - 2.0), (7.0, 7.0 - 2 * math.pi), (math.pi, 0.0)],
)
def test_a_yaw_wraps_to_the_half_open_half_turn(psi, wrapped):
    assert wrap_half_turn(psi) == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi / 2 < wrap_half_turn(psi) <= math.pi / 2


def test_the_error_is_the_distance_modulo_a_half_turn():
    assert half_turn_error(0.1, math.pi - 0.1) == pytest.approx(0.2)
    assert half_turn_error(0.3, 0.3 + math.pi) == pytest.approx(0.0, abs=1e-12)
    assert half_turn_error(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    assert half_turn_error(-1.0, 1.0) == pytest.approx(math.pi - 2.0)


@pytest.mark.parametrize("psi", [-1.5, -0.4, 0.0, 0.9, 1.5])
def test_the_double_angle_round_trips_and_forgets_the_half_turn(psi):
    assert from_double_angle(*double_angle(psi)) == pytest.approx(psi)
    assert double_angle(psi + math.pi) == pytest.approx(double_angle(psi))
    c, s = double_angle(psi)
    assert from_double_angle(3 * c, 3 * s) == pytest.approx(psi)  # any length
    assert Detection((0, 0, 2, 2), 1.0, c, s).yaw == pytest.approx(psi)
