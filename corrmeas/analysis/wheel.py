"""Wheel-related spectral lines: components at the wheel circumference C and C/n.

A wheel out-of-roundness of order n is a sinusoid of wavelength C/n; a wheel flat
is an impulse train of period C, i.e. a comb of lines at k = n/C. Both are present
wherever the wheel rolls, so they show in (nearly) every section, whereas rail
corrugation is local. Per section the power at each line n/C (±1.5 resolution
lines) is compared with the inter-harmonic background at (n ± ½)/C; a line is
*present* in a section if it exceeds ``wheel.snr_min`` × background, and
*wheel-related* if present in at least ``wheel.presence_min`` of the valid
sections of the run.

Limitation: a rail corrugation exactly at a harmonic of C over most of the run is
indistinguishable from the wheel by this test (see docs/analysis.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.analysis.profile import Profile
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.spectrum import Psd, SectionSpectra, fft_length, periodogram
from corrmeas.analysis.stores import RowStore

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Half-width of a harmonic's power window, in resolution lines (a tone's Hann main
#: lobe holds 99.4 % of its power within ±1.5 lines).
LINE_HALFWIDTH_RES = 1.5


def max_order(circumference_m: float, settings: AnalysisSettings) -> int:
    """Highest harmonic examined: ``floor(C / wheel_shortest_m)``, at least 1."""
    return max(1, math.floor(circumference_m / settings.wheel.shortest_m + 1e-9))


def check_circumference(circumference_m: float, settings: AnalysisSettings) -> float:
    """Validate C against the section length (lines must be resolved)."""
    c = float(circumference_m)
    if not math.isfinite(c) or c <= 0:
        raise AnalysisInputError(
            f"wheel circumference must be finite and > 0, got {circumference_m!r}"
        )
    if settings.spectra.section_m < 2.5 * c:
        raise AnalysisInputError(
            f"spectra.section_m={settings.spectra.section_m} m cannot resolve the harmonics "
            f"of a {c} m wheel; need spectra.section_m >= 2.5 × circumference"
        )
    return c


def harmonic_power(spectrum: Psd | SectionSpectra, circumference_m: float, n_max: int
                   ) -> tuple[FloatArray, FloatArray]:
    """Power at each wheel harmonic and the inter-harmonic background, of one spectrum or
    of every row of a batch of section spectra.

    Parameters
    ----------
    spectrum : Psd or SectionSpectra
        Spectrum of one section (or the whole run), or section spectra (rows).
    circumference_m : float
        Wheel circumference C, m.
    n_max : int
        Highest order.

    Returns
    -------
    power_m2, background_m2 : ndarray, shape (n_max,) or (rows, n_max)
        Power within ±1.5 resolution lines of ``n/C`` for n = 1..n_max, and the
        mean density at ``(n ± ½)/C`` times the same width.
    """
    n = np.arange(1, n_max + 1, dtype=np.float64)
    k = n / circumference_m
    hw = LINE_HALFWIDTH_RES * spectrum.resolution_per_m
    power = spectrum.power_between(k - hw, k + hw)
    hb = 0.5 * spectrum.resolution_per_m
    mids_lo = (n - 0.5) / circumference_m
    mids_hi = (n + 0.5) / circumference_m
    dens = (
        0.5
        * (
            spectrum.power_between(mids_lo - hb, mids_lo + hb)
            + spectrum.power_between(mids_hi - hb, mids_hi + hb)
        )
        / (2.0 * hb)
    )
    return np.maximum(power, 0.0), np.maximum(dens * 2.0 * hw, 0.0)


@dataclass(frozen=True, eq=False)
class WheelLines:
    """Which wheel harmonics are present along the run.

    Attributes
    ----------
    circumference_m : float
    orders : ndarray of int, shape (N,)
        1..N.
    wavelength_m : ndarray, shape (N,)
        ``C/n``, m.
    presence : ndarray, shape (N,)
        Fraction of valid sections in which the line is present.
    median_power_m2 : ndarray, shape (N,)
        Median over the sections of the line power, m².
    related : ndarray of bool, shape (N,)
        Wheel-related lines.
    n_sections : int
        Valid sections examined.
    """

    circumference_m: float
    orders: NDArray[np.int64]
    wavelength_m: FloatArray
    presence: FloatArray
    median_power_m2: FloatArray
    related: BoolArray
    n_sections: int

    @property
    def related_orders(self) -> tuple[int, ...]:
        """The orders n of the wheel-related lines."""
        return tuple(int(o) for o in self.orders[self.related])

    @property
    def wavenumber_per_m(self) -> FloatArray:
        """``n/C``, 1/m."""
        return self.orders / self.circumference_m


def wheel_lines(
    power_m2: FloatArray | RowStore,
    background_m2: FloatArray | RowStore,
    circumference_m: float,
    settings: AnalysisSettings,
) -> WheelLines:
    """Decide which harmonics of C are wheel-related from per-section line powers.

    Parameters
    ----------
    power_m2, background_m2 : ndarray or RowStore, shape (n_sections, N)
        From :func:`harmonic_power` for every valid section of the run.
    circumference_m : float
        C, m.
    settings : AnalysisSettings
        ``wheel.snr_min``, ``wheel.presence_min``, ``wheel.min_sections``.

    Returns
    -------
    WheelLines
        No line is related if there are fewer than ``wheel.min_sections`` sections.
    """
    p = power_m2 if isinstance(power_m2, RowStore) else np.asarray(power_m2, dtype=np.float64)
    b = (background_m2 if isinstance(background_m2, RowStore)
         else np.asarray(background_m2, dtype=np.float64))
    if p.ndim != 2 or p.shape != b.shape:
        raise AnalysisInputError(
            f"power and background must be equal 2-D arrays, got {p.shape}, {b.shape}"
        )
    n_sec, n_ord = p.shape
    orders = np.arange(1, n_ord + 1, dtype=np.int64)
    if n_sec == 0:
        zeros = np.zeros(n_ord)
        return WheelLines(
            circumference_m,
            orders,
            circumference_m / orders,
            zeros,
            zeros.copy(),
            np.zeros(n_ord, dtype=bool),
            0,
        )
    # a few columns at a time: the matrices may be run-length files (RowStore), and
    # every column's mean and median are the same computed alone
    presence = np.empty(n_ord)
    median = np.empty(n_ord)
    for j in range(0, n_ord, 8):
        pj = np.array(p[:, j : j + 8])
        present = pj > settings.wheel.snr_min * np.asarray(b[:, j : j + 8])
        presence[j : j + 8] = present.mean(axis=0)
        median[j : j + 8] = np.median(pj, axis=0)
    related = (presence >= settings.wheel.presence_min) & (n_sec >= settings.wheel.min_sections)
    return WheelLines(
        float(circumference_m),
        orders,
        circumference_m / orders,
        presence,
        median,
        related,
        int(n_sec),
    )


def wheel_lines_from_profile(
    profile: Profile, circumference_m: float, settings: AnalysisSettings | None = None
) -> WheelLines:
    """Wheel-related lines of a whole profile held in memory.

    Cuts the profile into the analysis sections (``spectra.section_m``, 50 % overlap),
    skips sections that are not valid enough, and calls :func:`wheel_lines`.
    """
    settings = settings or AnalysisSettings()
    c = check_circumference(circumference_m, settings)
    n_max = max_order(c, settings)
    m = round(settings.spectra.section_m / profile.dx_m)
    hop = m // 2
    usable = profile.usable
    powers: list[FloatArray] = []
    backs: list[FloatArray] = []
    nfft = fft_length(m, settings.spectra.zero_padding)
    for s in range(0, profile.n_samples - m + 1, hop):
        v = usable[s : s + m]
        if v.mean() < settings.spectra.min_valid_fraction:
            continue
        psd = periodogram(profile.height_m[s : s + m], profile.dx_m, v, nfft=nfft)
        pw, bg = harmonic_power(psd, c, n_max)
        powers.append(pw)
        backs.append(bg)
    shape = (len(powers), n_max)
    return wheel_lines(np.array(powers).reshape(shape), np.array(backs).reshape(shape), c, settings)
