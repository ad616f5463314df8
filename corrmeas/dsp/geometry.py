"""Acceleration → rail geometry filter: the regularised inverse of Esveld eq. 2.53.

The geometry under the wheel follows from the axle-box acceleration as
``Y_g = G·Ÿ_w`` with ``G = −H_ÿ`` (positive-up convention, see
:mod:`corrmeas.dynamics.transfer`). At low frequency ``H_ÿ → 1/ω²``: applied as it
stands, G would turn any accelerometer offset or drift into unbounded
displacement. We therefore apply

    G_reg(f) = −H_ÿ(f) · B(f)

where B is a **causal** analog Butterworth high-pass of order ``highpass_order`` (≥ 3,
so that G_reg → 0 at 0 Hz) and corner ``highpass_hz``. Everything in G_reg is causal —
the wheel's double integration, the rail receptance of a passive track, the Hertz
spring and B — so G_reg is realised as a causal FIR filter of ``duration_s`` seconds
(frequency sampling on a 2× longer grid, the tail tapered with a half Hann window):
geometry at time t needs acceleration up to t only, which keeps live latency to the
block cadence. The taps are applied by exact overlap-save streaming
(:class:`corrmeas.dsp.fir.StreamingFIR`).

Relation to the longest wavelength analysed. B passes a frequency with less than 1 %
loss above ``passband_hz`` (≈ 1.9·highpass_hz for order 3). A wavelength λ appears at
f = v/λ, so the band with upper wavelength λ_max is measured without loss only at
speeds v ≥ λ_max·passband_hz — with the defaults (1.5 Hz, order 3) the 300–1000 mm band
needs v ≥ 2.9 m/s (10.4 km/h), the 100–300 mm band 0.9 m/s, the shorter bands less.
:func:`min_speed_ms` gives the figure; slower stretches are marked, not analysed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal
from numpy.typing import NDArray

from corrmeas.dynamics.beam import RailModel
from corrmeas.dynamics.discrete import DiscreteRail, bay_mean_table
from corrmeas.dynamics.transfer import axlebox_transfer
from corrmeas.errors import ConfigError

TransferFn = Callable[[NDArray[np.float64]], NDArray[np.complex128]]


@dataclass(frozen=True)
class GeometryFilterDesign:
    """Parameters of the regularised inverse filter.

    Attributes
    ----------
    fs_hz : float
        Sample rate of the acceleration, Hz.
    highpass_hz : float
        Corner of the causal Butterworth high-pass B, Hz.
    highpass_order : int
        Order of B, >= 3.
    duration_s : float
        FIR length in seconds (the filter's memory).
    """

    fs_hz: float
    highpass_hz: float = 1.5
    highpass_order: int = 3
    duration_s: float = 2.0

    def __post_init__(self) -> None:
        if not (self.fs_hz > 0 and math.isfinite(self.fs_hz)):
            raise ConfigError(f"fs_hz must be > 0, got {self.fs_hz!r}")
        if not (0 < self.highpass_hz < self.fs_hz / 2):
            raise ConfigError(f"highpass_hz must be in (0, fs/2), got {self.highpass_hz!r}")
        if self.highpass_order < 3:
            raise ConfigError(f"highpass_order must be >= 3, got {self.highpass_order!r}")
        if self.duration_s * self.highpass_hz < 2.0:
            raise ConfigError(
                f"duration_s={self.duration_s} too short for highpass_hz={self.highpass_hz}: "
                "need duration_s * highpass_hz >= 2"
            )

    @property
    def taps(self) -> int:
        """FIR length in samples."""
        return round(self.duration_s * self.fs_hz)

    def highpass(self, f: NDArray[np.float64]) -> NDArray[np.complex128]:
        """Frequency response of the causal high-pass B at ``f`` (Hz)."""
        b, a = scipy.signal.butter(
            self.highpass_order, 2 * np.pi * self.highpass_hz, "highpass", analog=True
        )
        _, resp = scipy.signal.freqs(b, a, worN=2 * np.pi * f)
        return np.asarray(resp, dtype=np.complex128)

    @property
    def passband_hz(self) -> float:
        """Lowest frequency at which |B| >= 0.99."""
        # |B|² = r^(2n) / (1 + r^(2n)) for a Butterworth high-pass, r = f/fc
        n = self.highpass_order
        return self.highpass_hz * (0.99**2 / (1 - 0.99**2)) ** (1 / (2 * n))


def min_speed_ms(design: GeometryFilterDesign, longest_wavelength_m: float) -> float:
    """Lowest speed at which ``longest_wavelength_m`` lies in the filter's pass band."""
    return longest_wavelength_m * design.passband_hz


def geometry_transfer(
    rail: RailModel, M_w: float, k_H: float, supports: DiscreteRail | None = None,
    f_max_hz: float = 12800.0,
) -> TransferFn:
    """G(f) = −H_ÿ(f) for a rail model and wheel (Y_g = G·Ÿ_w), for f > 0.

    With ``supports`` (the rail on discrete supports) H_ÿ is the wheel's mean over a bay,
    :func:`corrmeas.dynamics.discrete.bay_mean_transfer`, up to ``f_max_hz``."""
    table = None if supports is None else bay_mean_table(supports, M_w, k_H, f_max_hz)

    def g(f: NDArray[np.float64]) -> NDArray[np.complex128]:
        out = axlebox_transfer(f, rail, M_w, k_H).geometry_per_acceleration
        return out if table is None else out * table.ratio_at(f)

    return g


def design_geometry_fir(g: TransferFn, design: GeometryFilterDesign) -> NDArray[np.float64]:
    """Causal FIR taps (m per m/s² per sample) realising G_reg = G·B.

    Returns ``design.taps`` taps; ``y[n] = Σ_k h[k]·ÿ[n − k]``.
    """
    m = design.taps
    nfft = 2 * m
    f = scipy.fft.rfftfreq(nfft, 1.0 / design.fs_hz)
    resp = np.zeros(f.size, dtype=np.complex128)
    resp[1:] = g(f[1:]) * design.highpass(f[1:])  # G_reg(0) = 0 for order >= 3
    h = scipy.fft.irfft(resp, nfft)
    taps = h[:m].copy()
    n_taper = max(1, m // 10)
    taps[m - n_taper :] *= scipy.signal.windows.hann(2 * n_taper)[n_taper:]
    return taps


def acausal_fraction(g: TransferFn, design: GeometryFilterDesign) -> float:
    """Energy share of the designed response at negative times (checks causality)."""
    m = design.taps
    nfft = 2 * m
    f = scipy.fft.rfftfreq(nfft, 1.0 / design.fs_hz)
    resp = np.zeros(f.size, dtype=np.complex128)
    resp[1:] = g(f[1:]) * design.highpass(f[1:])
    h = scipy.fft.irfft(resp, nfft)
    return float(np.sum(h[m + m // 2 :] ** 2) / np.sum(h**2))


def settle_time_s(taps: NDArray[np.float64], fs_hz: float, f_analysis_hz: float) -> float:
    """Time after which the taps' response above ``f_analysis_hz`` has decayed.

    The smallest t such that the energy of the taps, high-passed (zero-phase,
    4th-order Butterworth magnitude) at ``f_analysis_hz``, beyond t is below 10⁻⁴ of
    its total. After a data gap the
    output is marked invalid for this long: the filter's longer memory lies below
    the frequencies analysed.
    """
    nfft = scipy.fft.next_fast_len(2 * taps.size, real=True)
    spec = scipy.fft.rfft(taps, nfft)
    f = scipy.fft.rfftfreq(nfft, 1.0 / fs_hz)
    r = f / f_analysis_hz
    spec *= r**4 / (1.0 + r**4)
    hp = scipy.fft.irfft(spec, nfft)[: taps.size]
    e = np.cumsum((hp**2)[::-1])[::-1]
    idx = int(np.argmax(e < 1e-4 * e[0])) if np.any(e < 1e-4 * e[0]) else taps.size
    return idx / fs_hz
