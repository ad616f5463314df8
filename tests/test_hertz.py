"""Hertzian contact spring, eqs. 2.40–2.41."""

import numpy as np
import pytest

from corrmeas.dynamics import hertz
from corrmeas.errors import PhysicsInputError

LOAD_7_5_T = 7500.0 * 9.80665


@pytest.mark.parametrize(("state", "expected"), [("new", 1.4e9), ("worn", 1.6e9)])
def test_seed_values_for_1m_wheel_at_7_5_t(state, expected):
    """Seed 3.5.1: k_H ≈ 1.4e9 N/m (new) and 1.6e9 N/m (old) for D = 1 m, 7.5 t."""
    assert hertz.k_hertz(1.0, LOAD_7_5_T, state) == pytest.approx(expected, rel=0.01)


def test_linearisation_is_the_derivative_of_the_contact_law():
    c_h = hertz.hertz_constant(0.92, "new")
    y0 = hertz.static_compression(c_h, LOAD_7_5_T)
    dy = 1e-9
    slope = (hertz.contact_force(c_h, y0 + dy) - hertz.contact_force(c_h, y0 - dy)) / (2 * dy)
    assert slope == pytest.approx(hertz.linearised_stiffness(c_h, LOAD_7_5_T), rel=1e-6)
    assert hertz.contact_force(c_h, y0) == pytest.approx(LOAD_7_5_T, rel=1e-12)


def test_static_compression_is_tens_of_micrometres():
    y0 = hertz.static_compression(hertz.hertz_constant(1.0), LOAD_7_5_T)
    # k_H = 3/2 F / y, so y = 1.5·F/k_H ≈ 79 µm for Esveld's case
    assert y0 == pytest.approx(1.5 * LOAD_7_5_T / 1.4e9, rel=0.01)


def test_contact_loss_gives_zero_force():
    c_h = hertz.hertz_constant(1.0)
    f = hertz.contact_force(c_h, np.array([-1e-5, 0.0, 1e-5]))
    assert f[0] == 0.0
    assert f[1] == 0.0
    assert f[2] > 0.0


def test_smaller_wheel_is_softer():
    """Jenkins's radius exponents: a smaller wheel gives a smaller k_H."""
    assert hertz.k_hertz(0.66, LOAD_7_5_T) < hertz.k_hertz(1.0, LOAD_7_5_T)


@pytest.mark.parametrize("d", [0.0, -1.0, float("nan")])
def test_bad_diameter(d):
    with pytest.raises(PhysicsInputError, match="wheel_diameter_m"):
        hertz.hertz_constant(d)


def test_bad_state():
    with pytest.raises(PhysicsInputError, match="wheel state"):
        hertz.hertz_constant(1.0, "rusty")  # type: ignore[arg-type]
