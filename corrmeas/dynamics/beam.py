"""Rail receptance H_r(f): infinite Euler beam on a damped foundation.

Esveld 1997, sections 3.4.3 (single beam, eqs. 2.17–2.34) and 3.4.4 (double
beam, eqs. 2.35–2.39). Harmonic convention ``y = w(x)·exp(i·2πf·t)``.

Single beam
-----------
Rail and track mass m, continuous foundation stiffness k and damping c, all
per metre of rail. With (2.23) the beam equation becomes the static one with a
complex, frequency-dependent foundation modulus (2.24)::

    EI·w'''' + k*·w = 0,     k* = k − m·ω² + i·c·ω

and the point receptance under a load Q at x = 0 (2.25–2.28)::

    H_r = w(0)/Q = 1 / (8·EI·β³),     β⁴ = k* / (4·EI)

β is the principal complex fourth root. For a passive foundation
(c ≥ 0) arg k* ∈ [0, π], so arg β ∈ [0, π/4] and the decaying solution
``w ∝ exp(−β(1±i)x)`` of the boundary conditions (2.19–2.21) exists; the phase of
H_r lies in [−3π/4, 0] and tends to −3π/4 at high frequency, as Esveld (1997) states.
The static value is H_r(0) = L³/(8EI) with L = 1/β(0) = (4EI/k)^(1/4) (2.33).
The natural wavelength is λ_n = |2π/β| (2.34).

Double beam
-----------
Rail (mass m1, bending stiffness EI) on rail pads (k1, c1) on a continuous,
bending-free sleeper layer (mass m2) on ballast (k2, c2), all per metre. The
sleeper layer obeys ``(−m2·ω² + k2 + i·c2·ω)·w2 = (k1 + i·c1·ω)·(w1 − w2)``, i.e.
with A = k1 + i·c1·ω (2.38) and B = −m2·ω² + k2 + i·c2·ω (2.39)::

    w2 = A/(A + B)·w1,   pad force on the rail = A·(w1 − w2) = k_t·w1,
    k_t = A·B/(A + B)                                            (2.37)

so the rail is a single beam of mass m1 on the frequency-dependent foundation
k_t, and (2.35) holds with::

    β⁴ = (k_t − m1·ω²) / (4·EI)

This is the form we use. Esveld's (1997) printed (2.36), ``β⁴ = (k_t² − 4π²f²m1)/(16EI)``,
is dimensionally inconsistent (k_t² has units N²/m⁴, m1·ω² has N/m²) and does
not reduce to the single beam when the sleeper layer is made rigid; the form
above does (B → ∞ gives k_t → A) and its static limit is the series stiffness
k1·k2/(k1 + k2), which the tests check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import frequencies, non_negative, positive


def point_receptance(EI: float, k_dyn: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Point receptance 1/(8·EI·β³) of an infinite Euler beam, β⁴ = k_dyn/(4EI).

    ``k_dyn`` is the complex dynamic stiffness per metre of beam *including* the
    beam's own inertia term (−m·ω²).
    """
    return 1.0 / (8.0 * EI * _beta(EI, k_dyn) ** 3)


def _beta(EI: float, k_dyn: NDArray[np.complex128]) -> NDArray[np.complex128]:
    return np.power(k_dyn.astype(np.complex128) / (4.0 * EI), 0.25)


@dataclass(frozen=True)
class SingleBeam:
    """Euler beam on a continuous damped foundation (Fig. 17a).

    Parameters
    ----------
    EI : float
        Rail bending stiffness, N·m².
    m : float
        Track mass per metre (rail plus participating sleeper mass), kg/m.
    k : float
        Foundation stiffness per metre, N/m².
    c : float
        Foundation damping per metre, N·s/m².
    """

    EI: float
    m: float
    k: float
    c: float

    def __post_init__(self) -> None:
        positive("EI", self.EI)
        positive("m", self.m)
        positive("k", self.k)
        non_negative("c", self.c)

    def dynamic_stiffness(self, f: ArrayLike) -> NDArray[np.complex128]:
        """k* = k − m·ω² + i·c·ω in N/m² (eq. 2.24)."""
        w = 2.0 * np.pi * frequencies(f)
        return self.k - self.m * w**2 + 1j * self.c * w

    def beta(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Complex wavenumber β in 1/m (eq. 2.28)."""
        return _beta(self.EI, self.dynamic_stiffness(f))

    def receptance(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Point receptance H_r(f) in m/N (eq. 2.27)."""
        return point_receptance(self.EI, self.dynamic_stiffness(f))

    def natural_wavelength(self, f: ArrayLike) -> NDArray[np.float64]:
        """Natural wavelength λ_n = |2π/β| in m (eq. 2.34)."""
        return np.abs(2.0 * np.pi / self.beta(f))

    def static_receptance(self) -> float:
        """H_r(0) = 1/(2kL) = L³/(8EI) in m/N (eq. 2.33)."""
        return characteristic_length(self.EI, self.k) ** 3 / (8.0 * self.EI)

    def resonance_hz(self) -> float:
        """Rail-on-foundation natural frequency f_n = sqrt(k/m)/2π in Hz (eq. 2.29)."""
        return math.sqrt(self.k / self.m) / (2.0 * math.pi)


@dataclass(frozen=True)
class DoubleBeam:
    """Rail on pads on a continuous sleeper layer on ballast (Fig. 17b).

    Parameters
    ----------
    EI : float
        Rail bending stiffness, N·m².
    m1 : float
        Rail mass per metre, kg/m.
    m2 : float
        Sleeper mass per metre of rail, kg/m.
    k1, c1 : float
        Rail-pad stiffness (N/m²) and damping (N·s/m²) per metre.
    k2, c2 : float
        Ballast/foundation stiffness (N/m²) and damping (N·s/m²) per metre.
    """

    EI: float
    m1: float
    m2: float
    k1: float
    c1: float
    k2: float
    c2: float

    def __post_init__(self) -> None:
        positive("EI", self.EI)
        positive("m1", self.m1)
        positive("m2", self.m2)
        positive("k1", self.k1)
        positive("k2", self.k2)
        non_negative("c1", self.c1)
        non_negative("c2", self.c2)

    def foundation_stiffness(self, f: ArrayLike) -> NDArray[np.complex128]:
        """k_t = A·B/(A + B) in N/m² (eqs. 2.37–2.39)."""
        w = 2.0 * np.pi * frequencies(f)
        a = self.k1 + 1j * self.c1 * w
        b = -self.m2 * w**2 + self.k2 + 1j * self.c2 * w
        return a * b / (a + b)

    def dynamic_stiffness(self, f: ArrayLike) -> NDArray[np.complex128]:
        """k_t − m1·ω² in N/m²: the rail's dynamic foundation including its inertia."""
        w = 2.0 * np.pi * frequencies(f)
        return self.foundation_stiffness(f) - self.m1 * w**2

    def beta(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Complex wavenumber β in 1/m, β⁴ = (k_t − m1·ω²)/(4EI) (corrected eq. 2.36)."""
        return _beta(self.EI, self.dynamic_stiffness(f))

    def receptance(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Point receptance H_r(f) in m/N (eq. 2.35)."""
        return point_receptance(self.EI, self.dynamic_stiffness(f))

    def natural_wavelength(self, f: ArrayLike) -> NDArray[np.float64]:
        """Natural wavelength λ_n = |2π/β| in m (eq. 2.34 applied to the double beam)."""
        return np.abs(2.0 * np.pi / self.beta(f))

    def static_stiffness(self) -> float:
        """Series stiffness of pad and foundation k1·k2/(k1 + k2) in N/m²."""
        return self.k1 * self.k2 / (self.k1 + self.k2)

    def static_receptance(self) -> float:
        """H_r(0) = L³/(8EI) in m/N with L from the series stiffness."""
        return characteristic_length(self.EI, self.static_stiffness()) ** 3 / (8.0 * self.EI)


RailModel = SingleBeam | DoubleBeam


def characteristic_length(EI: float, k: float) -> float:
    """L = (4EI/k)^(1/4) in m (Fig. 18)."""
    return (4.0 * positive("EI", EI) / positive("k", k)) ** 0.25
