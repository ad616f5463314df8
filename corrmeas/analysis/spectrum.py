"""Spectra: Hann periodograms, Welch averages, 1/3-octave roughness levels, sections.

Conventions: wavenumber ``k`` in 1/m (cycles per metre, k = 1/λ); one-sided power
spectral density in m²/(1/m) = m³, normalised so that its integral is the mean
square of the (window-weighted) record (Parseval).

Roughness level (EN 15610 / ISO 3095 style): ``L = 10·lg(r_rms²/r0²)``, r0 = 1 µm,
in base-ten 1/3-octave bands centred at ``10^(m/10)`` 1/m with edges
``10^((m ± 0.5)/10)``. A band's power is the integral of the PSD over the band;
each PSD line stands for the interval ±Δk/2 around it and a line straddling a band
edge is shared between the two bands in proportion to its overlap (Method A,
Annex C redistribution).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import NamedTuple, overload

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike, NDArray
from scipy.signal import windows

from corrmeas.analysis.errors import AnalysisInputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

R0_M = 1e-6
"""Reference roughness r0 = 1 µm."""


@dataclass(frozen=True, eq=False)
class Psd:
    """One-sided power spectral density on a uniform wavenumber grid.

    Attributes
    ----------
    wavenumber_per_m : ndarray
        Line wavenumbers ``i·dk``, 1/m.
    density_m3 : ndarray
        PSD, m²/(1/m).
    dk_per_m : float
        Line spacing (smaller than the resolution when zero-padded), 1/m.
    resolution_per_m : float
        ``1/T`` for a record (segment) of length T, 1/m.
    n_segments : int
        Number of averaged segments.
    """

    wavenumber_per_m: FloatArray
    density_m3: FloatArray
    dk_per_m: float
    resolution_per_m: float
    n_segments: int = 1

    @cached_property
    def _cumulative(self) -> tuple[FloatArray, FloatArray]:
        edges = (np.arange(-1, self.density_m3.size, dtype=np.float64) + 0.5) * self.dk_per_m
        cum = np.concatenate(([0.0], np.cumsum(self.density_m3) * self.dk_per_m))
        return edges, cum

    def cumulative(self) -> tuple[FloatArray, FloatArray]:
        """Edges ``(i + ½)·dk`` (with −dk/2 prepended) and the power below each, m²."""
        return self._cumulative

    def power_between(self, k_lo: ArrayLike, k_hi: ArrayLike) -> FloatArray:
        """Power (m²) between wavenumbers, edge lines split by their share."""
        edges, cum = self.cumulative()
        lo = np.asarray(k_lo, dtype=np.float64)
        hi = np.asarray(k_hi, dtype=np.float64)
        return np.asarray(np.interp(hi, edges, cum) - np.interp(lo, edges, cum), dtype=np.float64)

    @property
    def total_power_m2(self) -> float:
        """Integral of the PSD, m² (the mean square of the record)."""
        return float(np.sum(self.density_m3) * self.dk_per_m)


@lru_cache(maxsize=16)
def _hann(n: int) -> FloatArray:
    w = np.asarray(windows.hann(n, sym=False), dtype=np.float64)
    w.flags.writeable = False  # cached: shared by every caller
    return w


def periodogram(
    height_m: ArrayLike,
    dx_m: float,
    valid: ArrayLike | None = None,
    *,
    nfft: int | None = None,
    fft_dtype: type[np.floating] = np.float64,
) -> Psd:
    """Hann-windowed, linearly detrended periodogram.

    Parameters
    ----------
    height_m : array_like, shape (n,)
        Record, m.
    dx_m : float
        Sample spacing, m.
    valid : array_like of bool, optional
        Usable samples; the others are zero-filled (after detrending the valid
        ones) and the normalisation uses only the valid window weight, so the PSD
        integrates to the weighted mean square of the valid data. Defaults to
        "finite".
    nfft : int, optional
        FFT length ≥ n (zero-padding); defaults to n.
    fft_dtype : {numpy.float64, numpy.float32}, optional
        Precision of the FFT alone (the detrending, window and the PSD are float64);
        float32 puts a rounding floor ~1e-14 below the largest line's density.

    Returns
    -------
    Psd
    """
    h = np.asarray(height_m, dtype=np.float64)
    n = h.size
    v = np.isfinite(h) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(h))
    if v.sum() < 3:
        raise AnalysisInputError("a periodogram needs at least 3 valid samples")
    nfft = n if nfft is None else int(nfft)
    if nfft < n:
        raise AnalysisInputError(f"nfft={nfft} is shorter than the record ({n})")
    t = np.arange(n, dtype=np.float64)
    tv = t[v]
    hv = h[v]
    tm = tv.mean()
    denom = float(np.sum((tv - tm) ** 2))
    slope = float(np.sum((tv - tm) * (hv - hv.mean())) / denom) if denom > 0 else 0.0
    y = np.where(v, h - (hv.mean() + slope * (t - tm)), 0.0)
    w = _hann(n) * v
    s2 = float(np.sum(w * w))
    X = scipy.fft.rfft(np.asarray(y * w, dtype=fft_dtype), nfft, workers=1)
    dens = (np.abs(X).astype(np.float64, copy=False) ** 2) * (2.0 * dx_m / s2)
    dens[0] *= 0.5
    if nfft % 2 == 0:
        dens[-1] *= 0.5
    k = np.asarray(np.fft.rfftfreq(nfft, dx_m), dtype=np.float64)
    return Psd(k, np.asarray(dens, dtype=np.float64), 1.0 / (nfft * dx_m), 1.0 / (n * dx_m), 1)


def welch(
    height_m: ArrayLike,
    dx_m: float,
    segment_m: float,
    valid: ArrayLike | None = None,
) -> Psd:
    """Welch average of Hann periodograms over 50 %-overlapping, fully valid segments.

    Segments that contain an invalid sample are skipped (never interpolated).
    If the record is shorter than ``segment_m`` it is one segment.

    Raises
    ------
    AnalysisInputError
        If no segment is fully valid.
    """
    h = np.asarray(height_m, dtype=np.float64)
    v = np.isfinite(h) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(h))
    m = min(round(segment_m / dx_m), h.size)
    if m < 3:
        raise AnalysisInputError(f"segment of {segment_m} m is too short at dx_m={dx_m}")
    hop = max(m // 2, 1)
    bad = np.concatenate(([0], np.cumsum(~v)))
    starts = np.arange(0, h.size - m + 1, hop)
    starts = starts[bad[starts + m] - bad[starts] == 0]
    if starts.size == 0:
        raise AnalysisInputError(f"no fully valid segment of {m * dx_m:g} m in the record")
    acc: FloatArray | None = None
    first: Psd | None = None
    for s in starts:
        p = periodogram(h[s : s + m], dx_m)
        acc = p.density_m3 if acc is None else acc + p.density_m3
        first = first or p
    assert acc is not None
    assert first is not None
    return Psd(
        first.wavenumber_per_m,
        acc / starts.size,
        first.dk_per_m,
        first.resolution_per_m,
        int(starts.size),
    )


@dataclass(frozen=True, eq=False)
class ThirdOctaveBands:
    """Base-ten 1/3-octave bands.

    Attributes
    ----------
    index : ndarray of int
        ``m`` with centre ``10^(m/10)`` 1/m.
    centre_per_m, lo_per_m, hi_per_m : ndarray
        Centre and edge wavenumbers, 1/m.
    """

    index: NDArray[np.int64]
    centre_per_m: FloatArray
    lo_per_m: FloatArray
    hi_per_m: FloatArray

    @property
    def centre_wavelength_m(self) -> FloatArray:
        """Centre wavelengths, m (longest first)."""
        return 1.0 / self.centre_per_m


def third_octave_bands(shortest_m: float, longest_m: float) -> ThirdOctaveBands:
    """The 1/3-octave bands whose centre wavelength lies in ``[shortest_m, longest_m]``.

    Ordered from the longest wavelength to the shortest.

    Examples
    --------
    >>> b = third_octave_bands(0.01, 1.0)
    >>> lam = b.centre_wavelength_m
    >>> len(lam), round(float(lam[0]), 3), round(float(lam[1]), 3), round(float(lam[-1]), 4)
    (21, 1.0, 0.794, 0.01)
    """
    if not 0 < shortest_m < longest_m:
        raise AnalysisInputError(f"need 0 < shortest_m < longest_m, got {shortest_m}, {longest_m}")
    m0 = math.ceil(10.0 * math.log10(1.0 / longest_m) - 1e-9)
    m1 = math.floor(10.0 * math.log10(1.0 / shortest_m) + 1e-9)
    idx = np.arange(m0, m1 + 1, dtype=np.int64)
    m = idx.astype(np.float64)
    return ThirdOctaveBands(
        idx, 10.0 ** (m / 10.0), 10.0 ** ((m - 0.5) / 10.0), 10.0 ** ((m + 0.5) / 10.0)
    )


def level_db(power_m2: ArrayLike) -> FloatArray:
    """``10·lg(power/r0²)``, dB re 1 µm; −inf for zero power."""
    p = np.asarray(power_m2, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.asarray(10.0 * np.log10(p / R0_M**2), dtype=np.float64)


class RoughnessSpectrum(NamedTuple):
    """1/3-octave roughness spectrum: ``(wavelength_m, level_db)``."""

    wavelength_m: FloatArray
    level_db: FloatArray


def band_levels(spectrum: Psd | SectionSpectra, bands: ThirdOctaveBands) -> FloatArray:
    """Levels (dB re 1 µm) of ``bands`` from a PSD, shape (n_levels,), or from every row
    of a batch of section spectra, shape (rows, n_levels)."""
    return level_db(np.maximum(spectrum.power_between(bands.lo_per_m, bands.hi_per_m), 0.0))


def third_octave_levels(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    segment_m: float = 10.0,
    shortest_m: float = 0.01,
    longest_m: float = 1.0,
) -> RoughnessSpectrum:
    """1/3-octave roughness level spectrum of a record (EN 15610 Method A style).

    Linear detrend, Hann window, 50 % overlapping segments of ``segment_m``
    (the whole record if shorter), averaged squared DFT, band powers with the
    band-edge lines split by share, ``L = 10·lg(r_rms²/r0²)`` with r0 = 1 µm.
    Segments containing invalid samples are skipped.

    Parameters
    ----------
    height_m : array_like
        Rail height (or roughness), m.
    dx_m : float
        Sample spacing, m.
    valid : array_like of bool, optional
        Usable samples; default "finite".
    segment_m : float
        Segment length, m (10 m; EN 15610 asks ≥ 1 m). A band needs a few lines
        of ``1/segment_m``: with 10 m segments the 1 m and 800 mm bands keep only
        about 10–14 dB of selectivity against a tone in the next band.
    shortest_m, longest_m : float
        Range of band centre wavelengths, m.

    Returns
    -------
    RoughnessSpectrum
        ``(wavelength_m, level_db)``, longest wavelength first.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(20000) * 1e-3
    >>> lam, L = third_octave_levels(10e-6 * np.sin(2 * np.pi * x / 0.1), 1e-3)
    >>> i = int(np.argmin(abs(lam - 0.1)))
    >>> round(float(L[i]), 1)  # 20·lg(10/√2)
    17.0
    """
    psd = welch(height_m, dx_m, segment_m, valid)
    bands = third_octave_bands(shortest_m, longest_m)
    return RoughnessSpectrum(bands.centre_wavelength_m, band_levels(psd, bands))


def interpolate_peak(psd: Psd, i: int) -> float:
    """Wavenumber (1/m) of the peak at line ``i``, by a parabola through the log PSD."""
    d = psd.density_m3
    return interpolate_line(d, i, d.size, psd.dk_per_m, float(psd.wavenumber_per_m[i]))


@overload
def dominant_wavenumber(spectrum: Psd, k_lo: float, k_hi: float) -> float: ...
@overload
def dominant_wavenumber(spectrum: SectionSpectra, k_lo: float, k_hi: float) -> FloatArray: ...
def dominant_wavenumber(spectrum: Psd | SectionSpectra, k_lo: float, k_hi: float
                        ) -> float | FloatArray:
    """Wavenumber (1/m) of the maximum of ``k·PSD`` in ``[k_lo, k_hi]`` (NaN if no line
    lies there): of a PSD, shape (), or of every row of a batch of section spectra,
    shape (rows,).

    ``k·PSD`` is the power per relative bandwidth (what a 1/3-octave spectrum
    shows), so a falling roughness background does not always win at the long end.
    """
    if isinstance(spectrum, Psd):
        return float(_dominant_rows(spectrum.wavenumber_per_m, spectrum.density_m3[None, :],
                                    spectrum.density_m3.size, spectrum.dk_per_m, k_lo,
                                    k_hi)[0])
    g = spectrum.grid
    if g.lines < g.n_lines:
        k = g.wavenumber_per_m
        sel = np.flatnonzero((k >= k_lo) & (k <= k_hi))
        if sel.size and int(sel[-1]) >= g.lines - 2:
            raise AnalysisInputError("dominant wavenumber range beyond the kept spectrum lines")
    return _dominant_rows(g.wavenumber_per_m, spectrum.density_m3, g.n_lines, g.dk_per_m,
                          k_lo, k_hi)


def _dominant_rows(k: FloatArray, d: FloatArray, n_lines: int, dk: float, k_lo: float,
                   k_hi: float) -> FloatArray:
    """:func:`dominant_wavenumber` of the rows ``d`` (of ``n_lines`` lines, maybe fewer
    kept) on lines ``k``."""
    sel = np.flatnonzero((k >= k_lo) & (k <= k_hi))
    out = np.full(d.shape[0], math.nan)
    if sel.size == 0:
        return out
    s0, s1 = int(sel[0]), int(sel[-1]) + 1  # k is increasing: sel is a range
    best = s0 + np.argmax(k[s0:s1] * d[:, s0:s1], axis=1)
    for r, i in enumerate(best.tolist()):
        out[r] = interpolate_line(d[r], i, n_lines, dk, float(k[i]))
    return out


def dominant_wavelength(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    shortest_m: float = 0.01,
    longest_m: float = 1.0,
    zero_padding: int = 4,
) -> float:
    """Dominant wavelength (m) of a record: Hann, zero-padded, peak interpolated.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(10000) * 1e-3
    >>> round(dominant_wavelength(np.sin(2 * np.pi * x / 0.0537), 1e-3), 5)
    0.0537
    """
    h = np.asarray(height_m, dtype=np.float64)
    psd = periodogram(h, dx_m, valid, nfft=fft_length(h.size, zero_padding))
    return 1.0 / float(dominant_wavenumber(psd, 1.0 / longest_m, 1.0 / shortest_m))


def fft_length(n: int, zero_padding: int) -> int:
    """The fast FFT length (2, 3, 5 and 7 smooth) nearest above ``zero_padding × n``.

    For a 10 m section at 1 mm: 40 000 points (line spacing 0.025 1/m, a quarter of
    the 0.1 1/m resolution).
    """
    return int(scipy.fft.next_fast_len(int(zero_padding) * max(int(n), 1), real=True))


@dataclass(frozen=True, eq=False)
class SectionSpectrum:
    """Spectral summary of one analysis section (for display and classification).

    Attributes
    ----------
    rail : str
    index : int
        Section number; section ``i`` starts ``i·section_m/2`` after the run start.
    path_start_m, path_end_m : float
        Path distance of the section, m.
    chainage_m : float
        Chainage of the section centre, m.
    valid : bool
        Whether the section was analysed (enough valid samples).
    valid_fraction : float
    speed_ms : float or None
        Mean speed over the section, m/s.
    dominant_wavelength_m : float
        Maximum of ``k·PSD`` within the bands, m (NaN if not valid).
    band_power_m2 : ndarray, shape (n_bands,)
        Power in each band (mean square), m².
    band_peak_wavelength_m : ndarray, shape (n_bands,)
        Wavelength of each band's strongest narrow peak (NaN if none), m.
    band_peak_concentration : ndarray, shape (n_bands,)
        Share of the band's power within that peak's window.
    level_wavelength_m : ndarray
        Centre wavelengths of the 1/3-octave levels, m.
    level_db : ndarray
        1/3-octave roughness levels, dB re 1 µm (NaN if not valid, and in the bands
        reaching below ``shortest_measured_m``: not measured, not low).
    shortest_measured_m : float
        Shortest wavelength measured in this section (its speed, the sample rate and,
        for the rail roughness, the contact patch), m; 0 where not stated.
    support_excess_db : ndarray or None
        Per level band, what the rail's discrete supports' modulation added and was taken
        out of ``level_db``, dB (:mod:`corrmeas.dynamics.discrete`); None: nothing taken out.
    """

    rail: str
    index: int
    path_start_m: float
    path_end_m: float
    chainage_m: float
    valid: bool
    valid_fraction: float
    speed_ms: float | None
    dominant_wavelength_m: float
    band_power_m2: FloatArray
    band_peak_wavelength_m: FloatArray
    band_peak_concentration: FloatArray
    level_wavelength_m: FloatArray
    level_db: FloatArray
    shortest_measured_m: float = 0.0
    support_excess_db: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class Spectrogram:
    """Wavelength × chainage map of 1/3-octave levels, one row per section.

    Attributes
    ----------
    path_m, chainage_m : ndarray, shape (n_sections,)
        Section centres, m.
    wavelength_m : ndarray, shape (n_levels,)
        Band centre wavelengths, m.
    level_db : ndarray, shape (n_sections, n_levels)
        Levels, dB re 1 µm; NaN rows for sections that were not analysed.
    """

    path_m: FloatArray
    chainage_m: FloatArray
    wavelength_m: FloatArray
    level_db: FloatArray

    @classmethod
    def from_sections(cls, sections: Sequence[SectionSpectrum]) -> Spectrogram:
        """Stack the levels of consecutive sections."""
        if not sections:
            return cls(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 0)))
        return cls(
            np.array([0.5 * (s.path_start_m + s.path_end_m) for s in sections]),
            np.array([s.chainage_m for s in sections]),
            sections[0].level_wavelength_m,
            np.vstack([s.level_db for s in sections]),
        )


# --------------------------------------------------------------------------- batches
#
# The streaming analyser computes the spectra of all the sections of a block at once.
# The functions below are the batch form of :func:`periodogram`, :meth:`Psd.power_between`,
# :func:`band_levels` and :func:`dominant_wavenumber` for sections without unusable
# samples; they repeat the same floating-point operations in the same order (the same
# pocketfft transform, a few rows per call; ``np.interp`` replayed on rows), so each row
# is bit for bit what the single-section functions give. The spectrum is kept only up
# to the highest wavenumber the analysis ever reads (``lines``), which changes neither
# the lines that are kept nor the cumulative power below them.


def _interval(x: FloatArray, xp: FloatArray, step: float | None) -> NDArray[np.intp]:
    """``searchsorted(xp, x, "right") − 1``; for ``xp[e] = (e − ½)·step`` by arithmetic."""
    if step is None or not np.isfinite(x).all():
        return np.asarray(np.searchsorted(xp, x, side="right") - 1, dtype=np.intp)
    last = xp.size - 1
    g = np.clip(np.floor(x / step + 0.5), 0, last).astype(np.intp)
    g -= xp[g] > x  # the guess is off by at most one line either way
    up = np.minimum(g + 1, last)
    g += (up > g) & (xp[up] <= x)
    return g


def interp_rows(
    x: FloatArray, xp: FloatArray, fp: FloatArray, step: float | None = None
) -> FloatArray:
    """``np.interp(x[..., j], xp, fp[r])`` for every row ``r`` of ``fp``, bit for bit.

    Parameters
    ----------
    x : ndarray, shape (q,)
        Query points, the same for every row.
    xp : ndarray, shape (L,)
        Increasing abscissae (shared by the rows).
    fp : ndarray, shape (r, L)
        Ordinates, one row per function.
    step : float, optional
        If ``xp[e] == (e − ½)·step`` (the edges of a line grid), the intervals
        are found by arithmetic instead of a binary search.

    Returns
    -------
    ndarray, shape (r, q)
    """
    L = xp.size
    j = _interval(x, xp, step)
    jc = np.clip(j, 0, L - 2)
    e0 = xp[jc]
    c0 = fp[:, jc]
    c1 = fp[:, jc + 1]
    out = (c1 - c0) / (xp[jc + 1] - e0) * (x - e0) + c0
    out = np.where(x == e0, c0, out)
    out = np.where(j < 0, fp[:, :1], out)
    out = np.where(j >= L - 1, fp[:, -1:], out)
    return np.asarray(out, dtype=np.float64)


def interp_pairs(
    x: FloatArray,
    rows: NDArray[np.intp],
    xp: FloatArray,
    fp: FloatArray,
    step: float | None = None,
) -> FloatArray:
    """``np.interp(x[i], xp, fp[rows[i]])`` for each ``i``, bit for bit (as :func:`interp_rows`)."""
    L = xp.size
    j = _interval(x, xp, step)
    jc = np.clip(j, 0, L - 2)
    e0 = xp[jc]
    flat = fp.reshape(-1)
    at = rows * fp.shape[1] + jc
    c0 = flat.take(at)
    c1 = flat.take(at + 1)
    out = (c1 - c0) / (xp[jc + 1] - e0) * (x - e0) + c0
    out = np.where(x == e0, c0, out)
    if (j < 0).any() or (j >= L - 1).any():
        out = np.where(j < 0, fp[rows, 0], out)
        out = np.where(j >= L - 1, fp[rows, -1], out)
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class SectionGrid:
    """Constants of the section spectra for one section length, grid step and FFT length.

    Attributes
    ----------
    n, nfft : int
        Section length and FFT length, samples.
    n_lines : int
        Lines of the full one-sided spectrum (``nfft // 2 + 1``).
    lines : int
        Lines kept (all those below ``k_max``, plus a few).
    dx_m, dk_per_m, resolution_per_m : float
    window : ndarray
        Periodic Hann window of the section.
    s2 : float
        ``Σw²``.
    wavenumber_per_m : ndarray, shape (lines,)
    edges : ndarray, shape (lines + 1,)
        ``(i + ½)·dk`` with ``−dk/2`` prepended (as :meth:`Psd.cumulative`).
    """

    n: int
    nfft: int
    n_lines: int
    lines: int
    dx_m: float
    dk_per_m: float
    resolution_per_m: float
    window: FloatArray
    s2: float
    t_centred: FloatArray
    t_denominator: float
    wavenumber_per_m: FloatArray
    edges: FloatArray
    fft_dtype: type[np.floating] = np.float64

    @classmethod
    def make(cls, n: int, dx_m: float, nfft: int, k_max_per_m: float,
             fft_dtype: type[np.floating] = np.float64) -> SectionGrid:
        """Constants for sections of ``n`` samples; lines up to ``k_max_per_m`` are kept."""
        if nfft < n or n < 3:
            raise AnalysisInputError(f"nfft={nfft} must be >= the section length {n} >= 3")
        n_lines = nfft // 2 + 1
        dk = 1.0 / (nfft * dx_m)
        lines = min(n_lines, math.ceil(k_max_per_m / dk) + 8)
        w = _hann(n)
        t = np.arange(n, dtype=np.float64)
        tm = t.mean()
        k = np.asarray(np.fft.rfftfreq(nfft, dx_m), dtype=np.float64)[:lines]
        edges = (np.arange(-1, lines, dtype=np.float64) + 0.5) * dk
        return cls(
            n,
            nfft,
            n_lines,
            lines,
            dx_m,
            dk,
            1.0 / (n * dx_m),
            w,
            float(np.sum(w * w)),
            t - tm,
            float(np.sum((t - tm) ** 2)),
            k,
            edges,
            fft_dtype,
        )


@dataclass(frozen=True, eq=False)
class SectionSpectra:
    """PSDs of several sections (rows) on one :class:`SectionGrid`, truncated to its lines.

    Row ``r`` equals ``periodogram(h_r, dx, nfft=nfft)`` on its first ``lines`` lines.
    """

    grid: SectionGrid
    density_m3: FloatArray
    cumulative: FloatArray

    @classmethod
    def of_psd(cls, psd: Psd, grid: SectionGrid) -> SectionSpectra:
        """A batch of one: the periodogram ``psd`` of one section on ``grid`` (a section
        with unusable samples is analysed by the same functions as a batch)."""
        if psd.density_m3.size != grid.n_lines or psd.dk_per_m != grid.dk_per_m:
            raise AnalysisInputError("the periodogram is not on the section grid")
        d = psd.density_m3[None, : grid.lines]
        cum = np.empty((1, grid.lines + 1))
        cum[:, 0] = 0.0
        c = cum[:, 1:]
        np.cumsum(d, axis=1, out=c)
        c *= grid.dk_per_m
        return cls(grid, d, cum)

    @property
    def resolution_per_m(self) -> float:
        """``1/T`` for a section of length T, 1/m."""
        return self.grid.resolution_per_m

    @property
    def n_rows(self) -> int:
        """Number of sections."""
        return int(self.density_m3.shape[0])

    def power_between(self, k_lo: FloatArray, k_hi: FloatArray) -> FloatArray:
        """Power (m²) between wavenumbers (same for every row), shape (rows, q)."""
        e, c, dk = self.grid.edges, self.cumulative, self.grid.dk_per_m
        return interp_rows(np.asarray(k_hi, dtype=np.float64), e, c, dk) - interp_rows(
            np.asarray(k_lo, dtype=np.float64), e, c, dk
        )

    def power_between_pairs(
        self, rows: NDArray[np.intp], k_lo: FloatArray, k_hi: FloatArray
    ) -> FloatArray:
        """Power (m²) of row ``rows[i]`` between ``k_lo[i]`` and ``k_hi[i]``."""
        e, c, dk = self.grid.edges, self.cumulative, self.grid.dk_per_m
        return interp_pairs(k_hi, rows, e, c, dk) - interp_pairs(k_lo, rows, e, c, dk)


_TINY = float(np.finfo(float).tiny)
_FFT_ROWS = 4  # rows per FFT call: keeps the buffers in cache (measured best)


def section_spectra(height_m: FloatArray, grid: SectionGrid) -> SectionSpectra:
    """Batch :func:`periodogram` of fully usable sections (rows of ``height_m``)."""
    h = np.asarray(height_m, dtype=np.float64)
    if h.ndim != 2 or h.shape[1] != grid.n:
        raise AnalysisInputError(f"sections must be rows of {grid.n} samples, got {h.shape}")
    tc = grid.t_centred
    rows = h.shape[0]
    scale = 2.0 * grid.dx_m / grid.s2
    dens = np.empty((rows, grid.lines))
    cum = np.empty((rows, grid.lines + 1))
    cum[:, 0] = 0.0
    mean = h.mean(axis=1)
    step = min(_FFT_ROWS, max(rows, 1))
    ybuf = np.empty((step, grid.n))
    single = np.dtype(grid.fft_dtype) == np.float32
    fbuf = np.empty((step, grid.n), dtype=np.float32) if single else ybuf
    for r in range(0, rows, step):  # a few rows at a time, so that the buffers stay in cache
        m = min(step, rows - r)
        hc = h[r : r + m]
        mc = mean[r : r + m, None]
        # the operations of periodogram() in the same order (in place where it can be)
        y = ybuf[:m]
        np.subtract(hc, mc, out=y)
        y *= tc
        slope = np.sum(y, axis=1) / grid.t_denominator
        np.multiply(slope[:, None], tc, out=y)
        y += mc
        np.subtract(hc, y, out=y)
        y *= grid.window
        if single:  # the FFT alone in single precision (as periodogram's fft_dtype)
            f = fbuf[:m]
            f[...] = y
            X = scipy.fft.rfft(f, grid.nfft, axis=-1, workers=1)[:, : grid.lines]
            d = dens[r : r + m]
            d[...] = np.abs(X)
        else:
            X = scipy.fft.rfft(y, grid.nfft, axis=-1, workers=1)[:, : grid.lines]
            d = np.abs(X, out=dens[r : r + m])
        d *= d
        d *= scale
        d[:, 0] *= 0.5
        if grid.lines == grid.n_lines and grid.nfft % 2 == 0:
            d[:, -1] *= 0.5
        c = cum[r : r + m, 1:]
        np.cumsum(d, axis=1, out=c)
        c *= grid.dk_per_m
    return SectionSpectra(grid, dens, cum)


def interpolate_line(d: FloatArray, i: int, n_lines: int, dk: float, k_i: float) -> float:
    """:func:`interpolate_peak` on a (possibly truncated) density row of ``n_lines`` lines."""
    if i <= 0 or i >= n_lines - 1:
        return k_i
    a, b, c = (math.log(max(float(d[j]), _TINY)) for j in (i - 1, i, i + 1))
    den = a - 2.0 * b + c
    delta = 0.5 * (a - c) / den if den < 0 else 0.0
    return float((i + max(-0.5, min(0.5, delta))) * dk)
