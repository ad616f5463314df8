"""Rail on discrete supports: the point receptance along a bay and the wheel's mean transfer.

Esveld (1997), section 3.4.5 and Fig. 17c: on ballasted track the rail is not carried
continuously but by sleepers at a spacing d. Below about half the rail's pinned–pinned
frequency f_pp = (π/d)²·√(EI/m1)/2π (eq. 2.18 for a span pinned at both ends; 1.25 kHz for
the seed's rail on 0.6 m) the continuous double beam of 3.4.4 describes it; around f_pp the
rail between two sleepers resonates, strongly at mid-span and hardly above a sleeper, and
the double beam misses it. Corrugation forms there (the "pinned–pinned" type), so the
inverse filter must be right there.

Point receptance (Floquet sums)
-------------------------------
The rail is an Euler beam with D(k) = EI·(1 + iη_r)·k⁴ − m1·ω² (η_r the rail's loss
factor) on supports at x_j = j·d, each a pad on a sleeper on ballast — the double beam's
per-metre parameters lumped at the support, support stiffness s = d·k_t(ω) with
k_t = A·B/(A + B) of eqs. 2.37–2.39. A harmonic load P at x0 (0 < x0 < d) deflects the
rail by the free beam's Green's function G(x) = (1/2π)∫e^{ikx}/D(k) dk, less what the
supports push back: ``w(x) = P·G(x − x0) − s·Σ_j w(x_j)·G(x − x_j)``. Transformed over
the lattice (Bloch wavenumber κ in the Brillouin zone |κ| ≤ π/d, g_n = 2πn/d) with the
sums ::

    S0(κ)     = Σ_n 1/D(κ + g_n)
    S1(κ, x0) = Σ_n e^{−i(κ+g_n)x0}/D(κ + g_n),   S1'(κ, x0) = S1(−κ, x0)

the support deflections solve ``W(κ) = (P/d)·S1/(1 + k_t·S0)`` and the point receptance is ::

    α(x0) = w(x0)/P = (1/2π) ∫_BZ [S0 − k_t·S1·S1'/(1 + k_t·S0)] dκ

(the free beam's poles cancel in the bracket; the integrand is smooth where damping keeps
the Bloch waves off the real axis; κ → −κ symmetry halves the zone). Averaged over x0 the
product S1·S1' becomes S2 = Σ_n 1/D², which gives the bay-averaged receptance; as d → 0,
S0 → 1/D(κ), S2 → 1/D(κ)² and α → (1/2π)∫dk/(D + k_t), the double beam (2.35).

The sums are closed forms. With the four roots r of r⁴ = m1·ω²/EI*,
``1/(k⁴ − r⁴) = Σ_r 1/(4r³(k − r))``, and for u = κ − r, 0 < x0 < d ::

    Σ_n 1/(u + g_n)                 = (d/2)·cot(u·d/2)
    Σ_n e^{−i·g_n·x0}/(u + g_n)     = (d/2)·e^{iu(x0 − d/2)}/sin(u·d/2)

What the wheel sees (quasi-static in the bay)
---------------------------------------------
With the wheel at x0, eq. 2.53 holds with α(x0) in place of H_r:
H_ÿ(x0) = M_w·[H_w − α(x0) − 1/k_H], and the contact force from a rail wave of amplitude
Y_g is F = −M_w·Y_g/H_ÿ(x0)·… — proportional to 1/H_ÿ(x0). A wheel rolling along the bay
(slowly against the rail's dynamics) thus sees 1/H_ÿ modulated at the sleeper-passing
frequency v/d. Its mean is the part coherent with the rail wave, which an inverse filter
can undo: the wheel's **mean transfer** ::

    H_ÿ,eff = 1/⟨1/H_ÿ(x0)⟩_bay

is the track's H_ÿ for the geometry filter. The modulation's other part is sidebands at
f ± n·v/d — rail waves of other wavelengths heard through the sleepers' passing. No
time-invariant filter can take them out; within a 1/3-octave band they add
``10·log10(⟨|1/H_ÿ|²⟩·|H_ÿ,eff|²)`` dB (≥ 0, the **modulation excess**) to the band's
level. Outside the pinned–pinned region it is below 0.1 dB; around f_pp it reaches
1–2 dB (seed-ballasted). Bands there are reported as support-modulated, with the excess.

The quasi-static mean is validated against the simulator's moving wheel on its own ring
model (``tests/test_shortwaves.py``); it neglects the wheel's travel during the rail's
decay time (Doppler), which smears the pinned–pinned peak at high speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import frequencies, non_negative, positive
from corrmeas.dynamics.beam import DoubleBeam

RAIL_LOSS_FACTOR = 0.02
"""Default loss factor of the rail's bending (hysteretic), dimensionless: rails measure
0.01–0.03 (Thompson, *Railway Noise and Vibration*, 2009, ch. 3)."""

BRILLOUIN_STEP = 0.11
"""Step of the midpoints over half the Brillouin zone (0, π/d) for the κ integral, 1/m
(48 points for 0.6 m: within 0.001 dB of 512 around the pinned–pinned peak)."""

BAY_POSITIONS = 8
"""Wheel positions over half a bay (0, d/2) for the bay means (α is even about d/2)."""

_CHUNK = 512  # frequencies per vectorised block


@dataclass(frozen=True)
class DiscreteRail:
    """Euler rail on discrete supports of spacing ``spacing_m`` (Fig. 17c).

    Parameters
    ----------
    beam : DoubleBeam
        Per-metre parameters (EI, m1, and the pad, sleeper and ballast per metre, lumped
        at each support).
    spacing_m : float
        Support spacing d, m.
    rail_loss_factor : float
        Hysteretic loss factor η_r of the rail's bending, ≥ 0.
    """

    beam: DoubleBeam
    spacing_m: float
    rail_loss_factor: float = RAIL_LOSS_FACTOR

    def __post_init__(self) -> None:
        positive("spacing_m", self.spacing_m)
        non_negative("rail_loss_factor", self.rail_loss_factor)

    def pinned_pinned_hz(self) -> float:
        """Euler pinned–pinned frequency (π/d)²·√(EI/m1)/2π of one bay, Hz."""
        b = self.beam
        return (math.pi / self.spacing_m) ** 2 * math.sqrt(b.EI / b.m1) / (2.0 * math.pi)

    def point_receptance(self, f: ArrayLike, x0_m: ArrayLike) -> NDArray[np.complex128]:
        """α(f, x0), m/N: deflection under a harmonic load at x0 in the bay per unit load.

        ``x0_m`` is taken modulo d; supports at multiples of d. Result shape
        ``f.shape + x0.shape``.
        """
        fa = frequencies(f)
        x = np.mod(np.asarray(x0_m, dtype=np.float64), self.spacing_m)
        # the closed form holds for 0 < x0 < d; a support is the limit from either side
        x = np.clip(x, 1e-9 * self.spacing_m, self.spacing_m * (1 - 1e-9))
        out = np.empty(fa.size * x.size, dtype=np.complex128).reshape(fa.size, x.size)
        flat = fa.ravel()
        for i in range(0, flat.size, _CHUNK):
            out[i : i + _CHUNK] = self._alpha(flat[i : i + _CHUNK], x.ravel())
        return out.reshape(fa.shape + x.shape)

    def bay_positions(self) -> NDArray[np.float64]:
        """The wheel positions over half a bay used for bay means, m."""
        return (np.arange(BAY_POSITIONS) + 0.5) / BAY_POSITIONS * 0.5 * self.spacing_m

    def receptance(self, f: ArrayLike) -> NDArray[np.complex128]:
        """Bay-averaged point receptance ⟨α(x0)⟩, m/N (for comparison with the beams)."""
        return np.asarray(self.point_receptance(f, self.bay_positions()).mean(axis=-1))

    def _alpha(self, f: NDArray[np.float64], x0: NDArray[np.float64]
               ) -> NDArray[np.complex128]:
        b, d = self.beam, self.spacing_m
        w = 2.0 * np.pi * f[:, None, None]  # (nf, 1, 1)
        ei = b.EI * (1.0 + 1j * self.rail_loss_factor)
        a = b.k1 + 1j * b.c1 * w
        bb = -b.m2 * w**2 + b.k2 + 1j * b.c2 * w
        kt = (a * bb / (a + bb))[..., 0]  # (nf, 1)
        q = (b.m1 * w**2 / ei).astype(np.complex128)
        # the four roots of r⁴ = q; at f = 0 a tiny q keeps the partial fractions finite
        q = np.where(np.abs(q) > 0, q, 1e-30)
        roots = q ** 0.25 * np.array([1, 1j, -1, -1j])[None, :, None]  # (nf, 4, 1)
        nk = max(16, math.ceil(math.pi / d / BRILLOUIN_STEP))
        kappa = (np.arange(nk) + 0.5) * (math.pi / d) / nk
        u = kappa[None, None, :] - roots  # (nf, 4, nk)
        c = 1.0 / (4.0 * roots**3 * ei) * (d / 2.0)  # partial-fraction weight · d/2
        inv_s = 1.0 / np.sin(u * d / 2.0)
        s0 = np.sum(c * np.cos(u * d / 2.0) * inv_s, axis=1)  # (nf, nk)
        cs = (c * inv_s)  # (nf, 4, nk)
        out = np.empty((f.size, x0.size), dtype=np.complex128)
        for j, x in enumerate(x0):
            # S1·S1': the Bloch phases e^{∓iκd/2} cancel, leaving the roots' own phases
            ph = np.exp(-1j * roots[:, :, 0] * (x - d / 2))  # (nf, 4)
            s1 = np.einsum("fr,frk->fk", ph, cs)
            s1p = np.einsum("fr,frk->fk", 1.0 / ph, cs)
            integrand = s0 - kt * s1 * s1p / (1.0 + kt * s0)
            out[:, j] = integrand.mean(axis=1) / d  # (1/π)∫_0^{π/d} … dκ
        return out


@dataclass(frozen=True)
class BayMeanTransfer:
    """The wheel's transfer on discrete supports, m per (m/s²), and its modulation.

    Attributes
    ----------
    total : ndarray of complex
        H_ÿ,eff = 1/⟨1/H_ÿ(x0)⟩ over the bay.
    rail : ndarray of complex
        The equivalent rail term M_w·α_eff with ``total = wheel − rail − hertz`` as in
        eq. 2.53 (so that a continuous model is replaced term for term).
    excess_db : ndarray of float
        ``10·log10(⟨|1/H_ÿ|²⟩·|H_ÿ,eff|²)``: what the sleeper-passing modulation adds to a
        band level, dB (≥ 0).
    """

    total: NDArray[np.complex128]
    rail: NDArray[np.complex128]
    excess_db: NDArray[np.float64]


def bay_mean_transfer(f: ArrayLike, rail: DiscreteRail, M_w: float, k_H: float
                      ) -> BayMeanTransfer:
    """H_ÿ,eff(f) = 1/⟨1/H_ÿ(x0)⟩ with H_ÿ(x0) = M_w·[H_w − α(x0) − 1/k_H] (eq. 2.53)."""
    fa = frequencies(f, allow_zero=False)
    M_w, k_H = positive("M_w", M_w), positive("k_H", k_H)
    alpha = rail.point_receptance(fa, rail.bay_positions())  # (…, nx)
    wheel_hertz = 1.0 / (2.0 * np.pi * fa) ** 2 - M_w / k_H  # M_w·H_w − M_w/k_H
    inv = 1.0 / (wheel_hertz[..., None] - M_w * alpha)
    mean_inv = inv.mean(axis=-1)
    total = 1.0 / mean_inv
    power = np.mean(np.abs(inv) ** 2, axis=-1)
    excess = 10.0 * np.log10(np.maximum(power / np.abs(mean_inv) ** 2, 1.0))
    return BayMeanTransfer(total=total, rail=wheel_hertz - total, excess_db=excess)


FINE_STEP_HZ = 2.0
COARSE_STEP_HZ = 10.0
FINE_BAND = (0.3, 3.0)
"""The bay mean is computed every ``FINE_STEP_HZ`` between ``FINE_BAND`` × f_pp (the
pinned–pinned peak is η_r·f_pp ≈ 25 Hz wide) and every ``COARSE_STEP_HZ`` elsewhere; its
ratio to the continuous double beam's H_ÿ, a smooth function, is interpolated between."""


@dataclass(frozen=True, eq=False)
class BayMeanTable:
    """The bay mean on a grid: H_ÿ,eff/H_ÿ(double beam) and the modulation excess."""

    f_hz: NDArray[np.float64]
    ratio: NDArray[np.complex128]
    excess_db: NDArray[np.float64]

    def ratio_at(self, f: NDArray[np.float64]) -> NDArray[np.complex128]:
        """H_ÿ,eff/H_ÿ,double at ``f`` (1 outside the grid), interpolated."""
        re = np.interp(f, self.f_hz, self.ratio.real, left=1.0, right=1.0)
        im = np.interp(f, self.f_hz, self.ratio.imag, left=0.0, right=0.0)
        return re + 1j * im

    def excess_at(self, f: NDArray[np.float64]) -> NDArray[np.float64]:
        """The modulation excess at ``f``, dB (0 outside the grid)."""
        return np.interp(f, self.f_hz, self.excess_db, left=0.0, right=0.0)

    def band_excess_db(self, wavelength_m: NDArray[np.float64], speed_ms: float
                       ) -> NDArray[np.float64]:
        """The excess in each 1/3-octave band centred at ``wavelength_m`` at ``speed_ms``,
        dB: the band's power mean of the excess over its frequencies (a rail spectrum
        locally flat over a band, which the sleeper-passing sidebands f ± n·v/d span)."""
        lam = np.asarray(wavelength_m, dtype=np.float64)
        u = np.linspace(-0.5, 0.5, 64)  # across the band in octave thirds
        f = speed_ms / lam[:, None] * 10.0 ** (0.1 * u[None, :])
        return np.asarray(10.0 * np.log10(np.mean(10.0 ** (self.excess_at(f) / 10.0),
                                                  axis=1)))

    def label(self, threshold_db: float) -> dict[str, object]:
        """The table as plain data for an output's metadata (where the excess exceeds
        0.01 dB), with the span above ``threshold_db``."""
        keep = self.excess_db > 0.01
        span = self.modulated_hz(threshold_db)
        return {"f_hz": [round(float(x), 3) for x in self.f_hz[keep]],
                "excess_db": [round(float(x), 4) for x in self.excess_db[keep]],
                "threshold_db": threshold_db,
                "modulated_hz": list(span) if span else None,
                "max_excess_db": round(float(self.excess_db.max()), 3)}

    @classmethod
    def from_label(cls, label: dict[str, object]) -> BayMeanTable | None:
        """The excess part of a table from :meth:`label` (ratio unknown: 1); None if the
        label holds none."""
        f, ex = label.get("f_hz"), label.get("excess_db")
        if not isinstance(f, list) or not isinstance(ex, list) or not f or len(f) != len(ex):
            return None
        fa = np.asarray(f, dtype=np.float64)
        return cls(f_hz=fa, ratio=np.ones(fa.size, complex),
                   excess_db=np.asarray(ex, dtype=np.float64))

    def modulated_hz(self, threshold_db: float) -> tuple[float, float] | None:
        """The frequency span where the excess is above ``threshold_db``; None if nowhere."""
        above = np.flatnonzero(self.excess_db > threshold_db)
        if not above.size:
            return None
        return float(self.f_hz[above[0]]), float(self.f_hz[above[-1]])


_TABLES: dict[tuple[DiscreteRail, float, float, float], BayMeanTable] = {}


def bay_mean_table(rail: DiscreteRail, M_w: float, k_H: float, f_max_hz: float
                   ) -> BayMeanTable:
    """:func:`bay_mean_transfer` against the double beam on a grid to ``f_max_hz``
    (computed once per rail, wheel and band; about 0.3 s)."""
    from corrmeas.dynamics.transfer import axlebox_transfer

    key = (rail, float(M_w), float(k_H), float(f_max_hz))
    if key in _TABLES:
        return _TABLES[key]
    fpp = rail.pinned_pinned_hz()
    lo, hi = FINE_BAND[0] * fpp, min(FINE_BAND[1] * fpp, f_max_hz)
    f = np.unique(np.r_[np.arange(COARSE_STEP_HZ, lo, COARSE_STEP_HZ),
                        np.arange(lo, hi, FINE_STEP_HZ),
                        np.arange(hi, f_max_hz + COARSE_STEP_HZ, COARSE_STEP_HZ)])
    mean = bay_mean_transfer(f, rail, M_w, k_H)
    cont = axlebox_transfer(f, rail.beam, M_w, k_H).total
    table = BayMeanTable(f_hz=f, ratio=mean.total / cont, excess_db=mean.excess_db)
    if len(_TABLES) > 32:
        _TABLES.clear()
    _TABLES[key] = table
    return table


def support_table(roughness: object) -> BayMeanTable | None:
    """The modulation excess a run's ``roughness`` label states (its
    ``support_modulation``), or None (continuous support, or an older output)."""
    if not isinstance(roughness, dict):
        return None
    label = roughness.get("support_modulation")
    return BayMeanTable.from_label(label) if isinstance(label, dict) else None


def median_speed_ms(speed_ms: NDArray[np.floating] | None, usable: NDArray[np.bool_]
                    ) -> float | None:
    """The median speed over the usable samples, m/s (None if there is none)."""
    if speed_ms is None:
        return None
    s = np.asarray(speed_ms, dtype=np.float64)[usable]
    s = s[np.isfinite(s) & (s > 0)]
    return float(np.median(s)) if s.size else None
