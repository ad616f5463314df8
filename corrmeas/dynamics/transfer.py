"""Wheel receptance and the axle-box transfer function H_ÿ (Esveld 1997, 3.5.2).

Sign convention (stated once, here and in ``docs/dynamics.md``)
----------------------------------------------------------------
All vertical quantities are positive **up**: the wheel (axle-box) displacement
y_w and acceleration ÿ_w, the rail deflection y_r and the rail geometry y_g
(a bump is positive, a dip — weld, joint, squat — is negative). The contact
force F (compression of the Hertz spring) is positive when it pushes the wheel
up and the rail down.

Derivation (eqs. 2.42–2.53 with the signs Esveld (1997) drops)
---------------------------------------------------------
The rail surface under the wheel is at y_r + y_g; the dynamic compression of
the linearised Hertz spring is therefore (cf. 2.45)::

    F = k_H·(y_g + y_r − y_w)

Newton for the wheel (2.42), M_w·ÿ_w = F, gives with y = Y·exp(iωt)
``Y_w = −F/(M_w·ω²) = −H_w·F`` where H_w = 1/(M_w·ω²) (2.44, Esveld's (1997)
magnitude). The rail is pushed *down* by F: ``Y_r = −H_r·F`` with H_r the
rail's point receptance (2.25/2.35). Substituting in the contact law::

    Y_g = F/k_H + Y_w − Y_r = −[H_w − H_r − 1/k_H]·F                (2.49, signed)

and with F = M_w·Ÿ_w::

    Y_g = −M_w·[H_w − H_r − 1/k_H]·Ÿ_w = −H_ÿ·Ÿ_w                   (2.52, signed)
    H_ÿ = M_w·[H_w − H_r − 1/k_H]                                   (2.53)

Esveld (1997) writes Y_g = +H_ÿ·Ÿ_w; the magnitude is the same, the sign is not.
Check: at low frequency H_ÿ → M_w·H_w = 1/ω², so Ÿ_w = −ω²·Y_g — the wheel
follows the geometry, as it must. :attr:`AxleboxTransfer.geometry_per_acceleration`
is the signed factor −H_ÿ that the measurement multiplies the acceleration
spectrum by.

The three contributions, each in m per (m/s²)
---------------------------------------------
wheel ``M_w·H_w = 1/ω²``; rail ``M_w·H_r``; Hertz ``M_w/k_H``. Esveld's (1997)
Fig. 23 plots their moduli with the modulus of H_ÿ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import frequencies, positive
from corrmeas.dynamics.beam import RailModel


def wheel_receptance(f: ArrayLike, M_w: float) -> NDArray[np.float64]:
    """Wheel receptance magnitude H_w = 1/(M_w·(2πf)²) in m/N (eq. 2.44), f > 0."""
    w = 2.0 * np.pi * frequencies(f, allow_zero=False)
    return 1.0 / (positive("M_w", M_w) * w**2)


@dataclass(frozen=True)
class AxleboxTransfer:
    """H_ÿ(f) and its three contributions, complex, in m per (m/s²).

    ``total = wheel − rail − hertz`` (eq. 2.53).
    """

    f_hz: NDArray[np.float64]
    wheel: NDArray[np.complex128]
    rail: NDArray[np.complex128]
    hertz: NDArray[np.complex128]

    @property
    def total(self) -> NDArray[np.complex128]:
        """H_ÿ = M_w·[H_w − H_r − 1/k_H] (eq. 2.53)."""
        return self.wheel - self.rail - self.hertz

    @property
    def geometry_per_acceleration(self) -> NDArray[np.complex128]:
        """Signed factor G with Y_g = G·Ÿ_w, G = −H_ÿ (positive-up convention)."""
        return -self.total


def axlebox_transfer(
    f: ArrayLike, rail: RailModel, M_w: float, k_H: float
) -> AxleboxTransfer:
    """Axle-box acceleration → rail geometry transfer function (eq. 2.53).

    Parameters
    ----------
    f : array_like
        Frequencies in Hz, > 0 (H_ÿ grows as 1/ω² towards 0 Hz).
    rail : SingleBeam or DoubleBeam
        Rail model supplying H_r(f).
    M_w : float
        Unsprung mass per wheel, kg.
    k_H : float
        Linearised Hertzian contact stiffness, N/m.

    Examples
    --------
    >>> from corrmeas.dynamics.presets import load_track
    >>> t = axlebox_transfer([10.0], load_track("seed-ballasted").double, 350.0, 1.4e9)
    >>> bool(abs(abs(t.total[0]) * (2 * np.pi * 10.0) ** 2 - 1.0) < 0.05)
    True
    """
    fa = frequencies(f, allow_zero=False)
    M_w = positive("M_w", M_w)
    k_H = positive("k_H", k_H)
    wheel = (M_w * wheel_receptance(fa, M_w)).astype(np.complex128)
    rail_c = M_w * rail.receptance(fa)
    hertz = np.full(fa.shape, M_w / k_H, dtype=np.complex128)
    return AxleboxTransfer(f_hz=fa, wheel=wheel, rail=rail_c, hertz=hertz)
