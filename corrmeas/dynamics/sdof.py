"""Single-degree-of-freedom system (Esveld 1997, section 3.2, eqs. 2.3–2.12).

Equation of motion (2.3)::

    m·ẍ + c·ẋ + k·x = F(t)

Conventions used throughout :mod:`corrmeas.dynamics`: harmonic quantities are
written ``x(t) = X·exp(i·ω·t)`` with ω = 2πf (Esveld (1997), eq. 2.17/2.22
convention) and the Fourier transform is ``X(ω) = ∫ x(t)·exp(−i·ω·t) dt``.
With these, the receptance (transfer function from force to displacement) is::

    H(ω) = 1 / (k − m·ω² + i·c·ω)                      (complex form of 2.4–2.5)

whose modulus is Esveld (1997), eq. 2.5, ``(1/k) / sqrt((1 − Ω²/ω_n²)² + (2ζΩ/ω_n)²)``,
with the damping ratio ζ = c / c_cr (2.6) and c_cr = 2·sqrt(k·m) = 2·m·ω_n (2.7).

The unit impulse response (2.9) for an under-damped system (ζ < 1) is::

    h(t) = exp(−ζ·ω_n·t) / (m·ω_d) · sin(ω_d·t),   ω_d = ω_n·sqrt(1 − ζ²),  t ≥ 0

(Esveld (1997) prints ``e^{w(t−τ)}``; the exponent is −ζ·ω_n·(t−τ)), zero for t < 0,
and H is the Fourier transform of h (2.11, 2.12).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import frequencies, non_negative, positive


def natural_frequency_hz(m: float, k: float) -> float:
    """Undamped natural frequency f_n = sqrt(k/m) / 2π in Hz."""
    return math.sqrt(positive("k", k) / positive("m", m)) / (2.0 * math.pi)


def critical_damping(m: float, k: float) -> float:
    """Critical damping c_cr = 2·sqrt(k·m) in N·s/m (eq. 2.7)."""
    return 2.0 * math.sqrt(positive("k", k) * positive("m", m))


def damping_ratio(m: float, c: float, k: float) -> float:
    """Damping ratio ζ = c / c_cr (eq. 2.6), dimensionless."""
    return non_negative("c", c) / critical_damping(m, k)


def receptance(f: ArrayLike, m: float, c: float, k: float) -> NDArray[np.complex128]:
    """Complex receptance X/F in m/N at frequencies ``f`` (Hz) (eqs. 2.4–2.5).

    Parameters
    ----------
    f : array_like
        Frequencies in Hz, >= 0.
    m, c, k : float
        Mass (kg), viscous damping (N·s/m) and stiffness (N/m).

    Examples
    --------
    >>> abs(receptance(0.0, 10.0, 5.0, 1e6))  # static limit 1/k
    1e-06
    """
    fa = frequencies(f)
    m, c, k = positive("m", m), non_negative("c", c), positive("k", k)
    w = 2.0 * np.pi * fa
    return np.asarray(1.0 / (k - m * w**2 + 1j * c * w), dtype=np.complex128)


def receptance_modulus_seed(f: ArrayLike, m: float, c: float, k: float) -> NDArray[np.float64]:
    """Esveld's real-valued form of |H| (eq. 2.5), for cross-checking :func:`receptance`."""
    fa = frequencies(f)
    wn = 2.0 * np.pi * natural_frequency_hz(m, k)
    zeta = damping_ratio(m, c, k)
    r = 2.0 * np.pi * fa / wn
    return (1.0 / k) / np.sqrt((1.0 - r**2) ** 2 + (2.0 * zeta * r) ** 2)


def impulse_response(t: ArrayLike, m: float, c: float, k: float) -> NDArray[np.float64]:
    """Unit impulse response h(t) in m/(N·s) (eq. 2.9), zero for t < 0.

    Under-damped, critically damped and over-damped systems are all handled.
    """
    ta = np.asarray(t, dtype=float)
    m, c, k = positive("m", m), non_negative("c", c), positive("k", k)
    wn = math.sqrt(k / m)
    zeta = c / (2.0 * math.sqrt(k * m))
    tp = np.where(ta > 0.0, ta, 0.0)
    decay = np.exp(-zeta * wn * tp)
    if zeta < 1.0 - 1e-9:
        wd = wn * math.sqrt(1.0 - zeta**2)
        h = decay * np.sin(wd * tp) / (m * wd)
    elif zeta > 1.0 + 1e-9:
        # decay·sinh(wd·t) written as two decaying exponentials (no overflow)
        wd = wn * math.sqrt(zeta**2 - 1.0)
        h = (np.exp((wd - zeta * wn) * tp) - np.exp(-(wd + zeta * wn) * tp)) / (2.0 * m * wd)
    else:
        h = decay * tp / m
    return np.where(ta > 0.0, h, 0.0)
