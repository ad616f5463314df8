"""Hertzian wheel/rail contact spring (Esveld 1997, section 3.5.1, eqs. 2.40–2.41).

Non-linear contact law (2.40) and its linearisation about the static load (2.41)::

    F   = C_H · y^(3/2)                      y: compression (m), F: force (N)
    k_H = dF/dy = 3/2 · C_H^(2/3) · F^(1/3)

The Hertz constant C_H (N/m^(3/2)) depends on the wheel radius and on the
wheel profile. Following Jenkins et al. (1974), Esveld's reference [15], the
compression is written ``y = G · F^(2/3)`` with a flexibility coefficient
``G = G0 · R^p`` (R wheel radius in m), so that ``C_H = G^(-3/2)`` and
``k_H = 3/2 · F^(1/3) / G``. We keep Jenkins's radius exponents
(p = −0.115 for new, coned wheels; p = −0.149 for worn wheels) and calibrate
``G0`` so that a 1 m wheel under a 7.5 t static wheel load gives the values
Esveld (1997) quotes: k_H = 1.4·10⁹ N/m for new and 1.6·10⁹ N/m for worn ("old") wheels.

Note: Jenkins's coefficients as usually quoted (G0 = 3.86·10⁻⁸ new, 4.57·10⁻⁸
worn, m/N^(2/3)) give 1.50·10⁹ and 1.24·10⁹ N/m for that case, i.e. the worn
wheel *softer*; Esveld (1997) reports it stiffer (a worn, more conformal profile has
a larger contact patch). We follow Esveld (1997), which this project is built on.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import positive
from corrmeas.errors import PhysicsInputError

WheelState = Literal["new", "worn"]

STANDARD_GRAVITY = 9.80665  # m/s²

# Calibration point quoted by Esveld (1997) (section 3.5.1).
_REF_DIAMETER_M = 1.0
_REF_LOAD_N = 7500.0 * STANDARD_GRAVITY
SEED_K_HERTZ = {"new": 1.4e9, "worn": 1.6e9}  # N/m
JENKINS_RADIUS_EXPONENT = {"new": -0.115, "worn": -0.149}


def _flexibility_g0(state: WheelState) -> float:
    r_ref = _REF_DIAMETER_M / 2.0
    g_ref = 1.5 * _REF_LOAD_N ** (1.0 / 3.0) / SEED_K_HERTZ[state]
    return g_ref / r_ref ** JENKINS_RADIUS_EXPONENT[state]


def _check_state(state: str) -> WheelState:
    if state not in SEED_K_HERTZ:
        raise PhysicsInputError(f"wheel state must be 'new' or 'worn', got {state!r}")
    return state  # type: ignore[return-value]


def hertz_constant(wheel_diameter_m: float, state: WheelState = "new") -> float:
    """Hertz constant C_H in N/m^(3/2) for a wheel of the given diameter (eq. 2.40).

    Parameters
    ----------
    wheel_diameter_m : float
        Running-circle diameter in m, > 0.
    state : {"new", "worn"}
        Wheel profile state.

    Examples
    --------
    >>> c = hertz_constant(1.0, "new")
    >>> round(linearised_stiffness(c, 7500 * 9.80665) / 1e9, 3)
    1.4
    """
    d = positive("wheel_diameter_m", wheel_diameter_m)
    st = _check_state(state)
    g = _flexibility_g0(st) * (d / 2.0) ** JENKINS_RADIUS_EXPONENT[st]
    return g ** (-1.5)


def contact_force(c_hertz: float, compression_m: ArrayLike) -> NDArray[np.float64]:
    """Contact force F = C_H·y^(3/2) in N (eq. 2.40); zero where contact is lost (y <= 0)."""
    c = positive("C_H", c_hertz)
    y = np.asarray(compression_m, dtype=float)
    return c * np.where(y > 0.0, y, 0.0) ** 1.5


def static_compression(c_hertz: float, load_n: float) -> float:
    """Compression y = (F/C_H)^(2/3) in m under a static load F (inverse of eq. 2.40)."""
    return (positive("load_n", load_n) / positive("C_H", c_hertz)) ** (2.0 / 3.0)


def linearised_stiffness(c_hertz: float, load_n: float) -> float:
    """Linearised contact stiffness k_H = 3/2·C_H^(2/3)·F^(1/3) in N/m (eq. 2.41)."""
    c = positive("C_H", c_hertz)
    f = positive("load_n", load_n)
    return 1.5 * c ** (2.0 / 3.0) * f ** (1.0 / 3.0)


def k_hertz(wheel_diameter_m: float, wheel_load_n: float, state: WheelState = "new") -> float:
    """Linearised contact stiffness in N/m for a wheel diameter (m) and static wheel load (N)."""
    k = linearised_stiffness(hertz_constant(wheel_diameter_m, state), wheel_load_n)
    if not math.isfinite(k):
        raise PhysicsInputError("k_H is not finite for these inputs")
    return k
