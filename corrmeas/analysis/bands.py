"""Wavelength bands: zero-phase FIR band-pass filters and moving peak-to-peak / RMS.

Filters
-------
Each band is the difference of two linear-phase low-pass FIR filters
(``scipy.signal.firwin``, Kaiser window) whose −6 dB points sit on the band's
edges, applied as a centred convolution (``scipy.signal.oaconvolve``), which is
zero-phase. Three reasons for FIR rather than ``sosfiltfilt``:

* the edge transient is exactly the kernel half-length, so the samples a gap or an
  end can disturb are known and marked invalid, no more and no fewer;
* the output at a sample depends only on inputs within that half-length, so the
  chunked (streaming) result is the one-shot result — forward-backward IIR
  filtering needs the whole record;
* bands that share an edge use the same low-pass kernel there, so the band signals
  sum exactly to the 10 mm – 1 m band-pass of the profile (no energy lost or
  counted twice at the shared edges).

The transition band of an edge at wavenumber ``k`` is ``transition_rel·k`` wide,
centred on ``k``; a component within a band and further than about a quarter of
this width (in relative terms) from both edges passes within the ripple
(``attenuation_db`` also sets the ripple: 40 dB gives ±1 %).

Gaps
----
Invalid samples are zero-filled before filtering and every output sample whose
kernel support (or moving window) contains an invalid sample, or reaches past the
data, is marked invalid. That is equivalent to filtering each valid run on its own
and discarding its edge transients, in a single vectorised pass.

Blocks
------
The streaming analyser uses the block forms at the end of this module
(:class:`FilterBank`, :func:`block_band_stats`, :func:`narrow_envelope`): the same
filters, windows and validity, computed for all bands at once by overlap-save FFT
convolution and with the moving values taken only at the output points. They equal
:func:`windowed_stats` / :func:`envelope_stats` to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, signal

from corrmeas.analysis.model import Band
from corrmeas.analysis.profile import Profile
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.errors import ConfigError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


def lowpass_kernel(
    cutoff_per_m: float, dx_m: float, transition_rel: float, attenuation_db: float
) -> FloatArray:
    """Linear-phase low-pass FIR kernel (odd length, unit DC gain).

    Parameters
    ----------
    cutoff_per_m : float
        −6 dB wavenumber, 1/m.
    dx_m : float
        Sample spacing, m.
    transition_rel : float
        Full transition width as a fraction of ``cutoff_per_m``.
    attenuation_db : float
        Stop-band attenuation (and pass-band ripple ``10**(-A/20)``), dB.

    Returns
    -------
    ndarray
        The kernel; its length is about ``(A − 8)/(2.285·2π·Δk)/dx`` (Kaiser).
    """
    nyq = 0.5 / dx_m
    width = transition_rel * cutoff_per_m
    if cutoff_per_m + 0.5 * width >= nyq:
        raise ConfigError(
            f"cutoff {cutoff_per_m:g} 1/m is too close to the Nyquist wavenumber {nyq:g} 1/m "
            f"(dx_m={dx_m:g}); use a finer grid"
        )
    numtaps, beta = signal.kaiserord(attenuation_db, width / nyq)
    numtaps = max(int(numtaps) | 1, 3)
    return _firwin_lowpass(numtaps, cutoff_per_m / nyq, float(beta))


@lru_cache(maxsize=64)
def _kaiser(numtaps: int, beta: float) -> FloatArray:
    w = np.asarray(signal.windows.kaiser(numtaps, beta, sym=True), dtype=np.float64)
    w.flags.writeable = False
    return w


def _firwin_lowpass(numtaps: int, cutoff: float, beta: float) -> FloatArray:
    """``scipy.signal.firwin(numtaps, cutoff, window=("kaiser", beta))``, bit for bit.

    The same operations as ``firwin`` for a low-pass (``fs`` = 2, scaled to unit DC
    gain), with the Kaiser window cached: the narrow-band kernels are designed once
    per spectral peak, and the window (a Bessel function per tap) is most of the cost.
    """
    alpha = 0.5 * (numtaps - 1)
    m = np.arange(0, numtaps, dtype=np.float64) - alpha
    left, right = np.float64(0.0), np.float64(cutoff)
    h = 0 + right * np.sinc(right * m)
    h -= left * np.sinc(left * m)
    h *= _kaiser(numtaps, beta)
    c = np.cos(np.pi * m * 0.0)
    h /= np.sum(h * c)
    return np.asarray(h, dtype=np.float64)


def bandpass_kernel(
    k_lo_per_m: float,
    k_hi_per_m: float,
    dx_m: float,
    transition_rel: float,
    attenuation_db: float,
) -> FloatArray:
    """Zero-phase band-pass kernel ``LP(k_hi) − LP(k_lo)`` (odd length).

    The −6 dB points are at ``k_lo_per_m`` and ``k_hi_per_m``.
    """
    if not 0.0 < k_lo_per_m < k_hi_per_m:
        raise ConfigError(
            f"band edges must satisfy 0 < k_lo < k_hi, got {k_lo_per_m}, {k_hi_per_m}"
        )
    hi = lowpass_kernel(k_hi_per_m, dx_m, transition_rel, attenuation_db)
    lo = lowpass_kernel(k_lo_per_m, dx_m, transition_rel, attenuation_db)
    n = max(hi.size, lo.size)
    out = np.zeros(n)
    out[(n - hi.size) // 2 : (n + hi.size) // 2] += hi
    out[(n - lo.size) // 2 : (n + lo.size) // 2] -= lo
    return out


def analytic_kernel(
    wavelength_m: float,
    dx_m: float,
    halfwidth_rel: float,
    transition_rel: float,
    attenuation_db: float,
) -> NDArray[np.complex128]:
    """Complex (analytic) band-pass kernel centred on ``k = 1/wavelength_m``.

    ``2·h_lp(n)·exp(i·2πk·n·dx)``, with ``h_lp`` a low-pass of cutoff
    ``halfwidth_rel·k`` and full transition ``transition_rel·k``: the real part of
    the output is the band-passed signal (−6 dB at ``k·(1 ± halfwidth_rel)``), its
    modulus the instantaneous amplitude of the component. Used to measure a
    corrugation at its own wavelength, so that a component near a standard band
    edge is not attenuated by that band's filter, and to find where it starts and
    ends without the smearing of a moving window.
    """
    k = 1.0 / wavelength_m
    if k * (1.0 + halfwidth_rel + 0.5 * transition_rel) >= 0.5 / dx_m or halfwidth_rel >= 1.0:
        raise ConfigError(
            f"narrow band around {wavelength_m} m does not fit below Nyquist at dx_m={dx_m}"
        )
    lp = lowpass_kernel(halfwidth_rel * k, dx_m, transition_rel / halfwidth_rel, attenuation_db)
    half = lp.size // 2
    n = np.arange(-half, half + 1, dtype=np.float64)
    return np.asarray(2.0 * lp * np.exp(2j * np.pi * k * n * dx_m), dtype=np.complex128)


def amplitude_response(kernel: FloatArray, dx_m: float, wavenumber_per_m: FloatArray) -> FloatArray:
    """Real (zero-phase) amplitude response of a symmetric kernel at given wavenumbers."""
    half = kernel.size // 2
    n = np.arange(-half, half + 1, dtype=np.float64)
    k = np.atleast_1d(np.asarray(wavenumber_per_m, dtype=np.float64))
    return np.asarray(np.cos(2.0 * np.pi * np.outer(k, n) * dx_m) @ kernel, dtype=np.float64)


def support_ok(valid: BoolArray, centres: IntArray, before: int, after: int) -> BoolArray:
    """True where ``valid[c − before : c + after + 1]`` is all True (and inside the array)."""
    lo = centres - before
    hi = centres + after + 1
    inside = (lo >= 0) & (hi <= valid.size)
    if valid.all():
        return np.asarray(inside, dtype=bool)
    bad = np.concatenate(([0], np.cumsum(~valid, dtype=np.int64)))
    lo_c = np.clip(lo, 0, valid.size)
    hi_c = np.clip(hi, 0, valid.size)
    return inside & (bad[hi_c] - bad[lo_c] == 0)


def windowed_stats(
    x: FloatArray,
    valid: BoolArray,
    kernel: FloatArray,
    half_window: int,
    centres: IntArray,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Filter ``x`` and take the moving peak-to-peak and RMS at ``centres``.

    Parameters
    ----------
    x : ndarray
        Segment of the profile, m; invalid samples may hold anything.
    valid : ndarray of bool
        Validity of ``x``.
    kernel : ndarray
        Symmetric FIR kernel (odd length ``2K + 1``).
    half_window : int
        Moving window half-length ``W`` in samples (window ``2W + 1``).
    centres : ndarray of int
        Indices into ``x`` where the statistics are wanted.

    Returns
    -------
    ptp, rms : ndarray
        Peak-to-peak (max − min) and RMS of the filtered signal in the window, m.
    ok : ndarray of bool
        False where the kernel and window support ``[c − K − W, c + K + W]`` holds an
        invalid sample or reaches outside ``x``.
    """
    centres = np.asarray(centres, dtype=np.intp)
    n_out = centres.size
    if n_out == 0:
        empty = np.zeros(0)
        return empty, empty.copy(), np.zeros(0, dtype=bool)
    K = kernel.size // 2
    W = int(half_window)
    ok = support_ok(valid, centres, K + W, K + W)
    lo = max(int(centres.min()) - W - K, 0)
    hi = min(int(centres.max()) + W + K + 1, x.size)
    ptp = np.full(n_out, np.nan)
    rms = np.full(n_out, np.nan)
    if hi - lo < kernel.size + 2 * W or not ok.any():
        return ptp, rms, ok
    xs = np.where(valid[lo:hi], x[lo:hi], 0.0)
    y = signal.oaconvolve(xs, kernel, mode="valid")  # y[t] is centred on xs[t + K]
    c = centres - lo - K
    inside = ok & (c - W >= 0) & (c + W < y.size)
    ci = c[inside]
    size = 2 * W + 1
    ptp[inside] = (
        ndimage.maximum_filter1d(y, size, mode="nearest")[ci]
        - ndimage.minimum_filter1d(y, size, mode="nearest")[ci]
    )
    ms = ndimage.uniform_filter1d(y * y, size, mode="nearest")[ci]
    rms[inside] = np.sqrt(np.maximum(ms, 0.0))
    return ptp, rms, ok & inside


def envelope_stats(
    x: FloatArray,
    valid: BoolArray,
    kernel: NDArray[np.complex128],
    half_window: int,
    smooth_half: int,
    centres: IntArray,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    """Narrow-band moving p-p/RMS and smoothed amplitude at ``centres``.

    Like :func:`windowed_stats` with a complex kernel from :func:`analytic_kernel`:
    p-p and RMS of the real part over the moving window, and the modulus
    (instantaneous amplitude) averaged over ``2·smooth_half + 1`` samples.

    Returns
    -------
    ptp, rms, amplitude : ndarray
    ok_window, ok_amplitude : ndarray of bool
    """
    centres = np.asarray(centres, dtype=np.intp)
    K = kernel.size // 2
    W = int(half_window)
    S = int(smooth_half)
    M = max(W, S)
    ok_w = support_ok(valid, centres, K + W, K + W)
    ok_a = support_ok(valid, centres, K + S, K + S)
    n_out = centres.size
    ptp = np.full(n_out, np.nan)
    rms = np.full(n_out, np.nan)
    amp = np.full(n_out, np.nan)
    if n_out == 0:
        return ptp, rms, amp, ok_w, ok_a
    lo = max(int(centres.min()) - M - K, 0)
    hi = min(int(centres.max()) + M + K + 1, x.size)
    if hi - lo < kernel.size + 2 * M or not ok_a.any():
        return ptp, rms, amp, ok_w & False, ok_a & False
    xs = np.where(valid[lo:hi], x[lo:hi], 0.0)
    ya = signal.oaconvolve(xs, kernel, mode="valid")
    y = np.ascontiguousarray(ya.real)
    c = centres - lo - K
    in_w = ok_w & (c - W >= 0) & (c + W < y.size)
    in_a = ok_a & (c - S >= 0) & (c + S < y.size)
    cw = c[in_w]
    size = 2 * W + 1
    ptp[in_w] = (
        ndimage.maximum_filter1d(y, size, mode="nearest")[cw]
        - ndimage.minimum_filter1d(y, size, mode="nearest")[cw]
    )
    rms[in_w] = np.sqrt(np.maximum(ndimage.uniform_filter1d(y * y, size, mode="nearest")[cw], 0.0))
    amp[in_a] = ndimage.uniform_filter1d(np.abs(ya), 2 * S + 1, mode="nearest")[c[in_a]]
    return ptp, rms, amp, in_w, in_a


def filter_signal(
    x: FloatArray, valid: BoolArray, kernel: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Zero-phase filter a segment; invalid within a kernel half-length of gaps and ends."""
    K = kernel.size // 2
    xs = np.where(valid, x, 0.0)
    y = signal.oaconvolve(xs, kernel, mode="same")
    ok = support_ok(valid, np.arange(x.size, dtype=np.intp), K, K)
    return np.where(ok, y, np.nan), ok


@dataclass(frozen=True, eq=False)
class BandTrace:
    """Moving peak-to-peak and RMS per band on the coarse output grid.

    Attributes
    ----------
    rail : str
    bands : tuple of Band
    x_m : ndarray, shape (n,)
        Path distance of each output point (window centre), m.
    chainage_m : ndarray, shape (n,)
        Chainage of each output point, m.
    ptp_m, rms_m : ndarray, shape (n_bands, n)
        Moving peak-to-peak and RMS of the band-filtered signal, m. NaN where invalid.
    valid : ndarray of bool, shape (n_bands, n)
        False where the filter or window touches a gap or the ends of the data.
    """

    rail: str
    bands: tuple[Band, ...]
    x_m: FloatArray
    chainage_m: FloatArray
    ptp_m: FloatArray
    rms_m: FloatArray
    valid: BoolArray

    @property
    def n_points(self) -> int:
        """Number of output points."""
        return int(self.x_m.size)

    @classmethod
    def empty(cls, rail: str, bands: tuple[Band, ...]) -> BandTrace:
        """A trace with no points."""
        nb = len(bands)
        return cls(
            rail,
            bands,
            np.zeros(0),
            np.zeros(0),
            np.zeros((nb, 0)),
            np.zeros((nb, 0)),
            np.zeros((nb, 0), dtype=bool),
        )

    @classmethod
    def concatenate(
        cls, parts: Sequence[BandTrace], rail: str, bands: tuple[Band, ...]
    ) -> BandTrace:
        """Join consecutive traces."""
        parts = [p for p in parts if p.n_points]
        if not parts:
            return cls.empty(rail, bands)
        if len(parts) == 1:
            return parts[0]
        return cls(
            rail,
            bands,
            np.concatenate([p.x_m for p in parts]),
            np.concatenate([p.chainage_m for p in parts]),
            np.concatenate([p.ptp_m for p in parts], axis=1),
            np.concatenate([p.rms_m for p in parts], axis=1),
            np.concatenate([p.valid for p in parts], axis=1),
        )


def band_kernels(settings: AnalysisSettings, dx_m: float) -> tuple[FloatArray, ...]:
    """The band-pass kernels of ``settings.bands`` at grid step ``dx_m``."""
    return tuple(
        bandpass_kernel(
            b.k_lo, b.k_hi, dx_m, settings.filters.transition_rel, settings.filters.attenuation_db
        )
        for b in settings.bands
    )


def band_signals(profile: Profile, settings: AnalysisSettings) -> tuple[FloatArray, BoolArray]:
    """Full-rate band-filtered signals of a profile held in memory (for display and checks).

    Returns
    -------
    signals : ndarray, shape (n_bands, n)
        Band-filtered height, m; NaN where invalid.
    valid : ndarray of bool, shape (n_bands, n)
    """
    kernels = band_kernels(settings, profile.dx_m)
    usable = profile.usable
    out = [filter_signal(profile.height_m, usable, k) for k in kernels]
    return np.vstack([o[0] for o in out]), np.vstack([o[1] for o in out])


# --------------------------------------------------------------------------- blocks
#
# The streaming analyser filters fixed-length segments (a block plus its context)
# with all the band kernels at once (``FilterBank``: overlap-save, one forward FFT
# per piece for all kernels), and takes the moving max, min and mean square only at
# the output points, from per-step tiles (``window_extremes_and_power``). The results
# equal :func:`windowed_stats` to rounding (the running sum of ``uniform_filter1d``
# drifts by up to ~1e-11 relative over a block; the tile sums do not).


def fft_size(n: int) -> int:
    """A fast FFT length ≥ n: the smallest ``m·2^a`` with m in {1, 3, 5, 9, 15, 25, 27}.

    pocketfft is markedly faster on these than on some other 5-smooth lengths that
    ``scipy.fft.next_fast_len`` may return (measured: 110 592 about 1.5× faster than
    108 000).
    """
    n = max(int(n), 1)
    best = 1 << max(n - 1, 0).bit_length()
    for m in (3, 5, 9, 15, 25, 27):
        a = max(0, (-(-n // m) - 1).bit_length())
        best = min(best, m << a)
    return best


def _piece_fft_size(span: int, k_max: int) -> int:
    """FFT length for overlap-save over ``span`` samples with kernels of half-length ≤ k_max.

    The fewest transformed samples (pieces × length) among the fast lengths from 16 384
    to 65 536 (pocketfft costs about 5.5 ns/sample there against 10–11 ns/sample at
    ~10⁵ on the 2 MB-L2 machine this was tuned on); longer only if a kernel needs it.
    """
    lengths = sorted({m << a for m in (1, 3, 5, 9, 15, 25, 27) for a in range(20)})
    best: tuple[int, int] | None = None
    for n in lengths:
        if n < max(16_384, 4 * k_max + 1):
            continue
        if n > 65_536 and best is not None:
            break
        pieces = -(-max(span, 1) // (n - 2 * k_max))
        cost = (pieces * n, n)
        if best is None or cost < (best[0], best[1]):
            best = cost
    assert best is not None
    return best[1]


class FilterBank:
    """Centred FIR filtering of a fixed-length segment by several real kernels at once.

    Overlap-save: the segment is cut into pieces of ``n_fft − 2·K_max`` samples; each
    piece (with ``K_max`` samples either side) is transformed once, multiplied by the
    spectrum of every kernel and transformed back (all kernels in one call). A few
    FFTs of 2–4·10⁴ points that stay in cache cost less per sample than one of 10⁵.

    Parameters
    ----------
    kernels : sequence of ndarray
        Odd-length real kernels, centred.
    length : int
        Segment length, samples.
    span : int, optional
        Length of the output range usually asked for (sets the FFT length).
    dtype : {numpy.float64, numpy.float32}, optional
        Precision of the FFTs and of the filtered segments (float32: about half the
        time; rounding ~1e-7 of the segment's largest component).
    """

    def __init__(
        self, kernels: Sequence[NDArray[np.generic]], length: int, span: int | None = None,
        dtype: type[np.floating] = np.float64,
    ) -> None:
        from scipy import fft

        self.length = int(length)
        self.half = tuple(int(k.size) // 2 for k in kernels)
        self.k_max = max(self.half, default=0)
        self.n_fft = _piece_fft_size(self.length if span is None else int(span), self.k_max)
        self.piece = self.n_fft - 2 * self.k_max
        spectra = []
        for k, K in zip(kernels, self.half, strict=True):
            if k.size % 2 != 1 or k.size > self.n_fft:
                raise ConfigError(f"kernel of {k.size} taps does not fit a {length}-sample segment")
            if np.iscomplexobj(k):
                raise ConfigError("FilterBank takes real kernels")
            h = np.zeros(self.n_fft)
            h[: K + 1] = k[K:]
            if K:
                h[-K:] = k[:K]
            spectra.append(fft.rfft(h, workers=1))
        self.dtype = np.dtype(dtype)
        cdt = np.result_type(self.dtype, np.complex64)
        self._spectra = tuple(np.asarray(sp, dtype=cdt) for sp in spectra)
        self._stacked = np.array(spectra, dtype=cdt).reshape(len(spectra), self.n_fft // 2 + 1)
        self._fft = fft

    def filter(self, x: FloatArray, lo: int = 0, hi: int | None = None) -> list[FloatArray]:
        """Filtered segment per kernel, aligned with ``x`` (sample ``t`` centred on ``x[t]``).

        Computed on ``[lo, hi)`` (default: all); a sample there is the true linear
        convolution if its kernel support ``[t − K, t + K]`` lies inside the segment
        (elsewhere the segment is taken as zero outside). Outside ``[lo, hi)`` the
        arrays hold zeros.
        """
        if x.size != self.length:
            raise ValueError(f"segment of {x.size} samples, the bank is for {self.length}")
        hi = self.length if hi is None else int(hi)
        lo = max(int(lo), 0)
        hi = min(hi, self.length)
        f = self._fft
        Km, P, N = self.k_max, self.piece, self.n_fft
        out = np.empty((len(self._spectra), self.length), dtype=self.dtype)
        out[:, :lo] = 0.0
        out[:, hi:] = 0.0
        piece = np.zeros(N, dtype=self.dtype)
        Y = np.empty_like(self._stacked)
        for s0 in range(lo, hi, P):
            s1 = min(s0 + P, hi)
            a, b = s0 - Km, s1 + Km  # input needed, may reach outside the segment
            i0, i1 = max(a, 0), min(b, self.length)
            if i0 > a or i1 < b or s1 - s0 < P:
                piece[:] = 0.0
            piece[i0 - a : i1 - a] = x[i0:i1]
            np.multiply(f.rfft(piece, workers=1), self._stacked, out=Y)
            z = f.irfft(Y, N, axis=-1, workers=1, overwrite_x=True)
            out[:, s0:s1] = z[:, Km : Km + (s1 - s0)]
        return list(out)


def _tiles(y: FloatArray, first: int, step: int, count: int, length: int) -> tuple[
    FloatArray, int, int
]:
    """``y`` from ``first`` as rows of ``step`` samples, enough for ``count`` windows."""
    m, r = divmod(length, step)
    n_tiles = count + m
    need = first + n_tiles * step
    if first < 0:
        raise ValueError("windows start before the signal")
    seg = y[first:need]
    if seg.size < n_tiles * step:  # the last partial tile: pad (only windows outside y use it)
        seg = np.concatenate((seg, np.zeros(n_tiles * step - seg.size)))
    return seg.reshape(n_tiles, step), m, r


def _sliding(t: FloatArray, m: int, count: int, op: str) -> FloatArray:
    """``op`` ("max", "min" or "sum") over ``t[i : i + m]`` for ``i < count``.

    By doubling: windows of 1, 2, 4, … elements; max/min then take two overlapping
    windows (exact), sums add the power-of-two windows of the binary expansion of m.
    """
    if op == "sum":
        out = np.zeros(count)
        level = np.asarray(t, dtype=np.float64)
        offset = 0
        span = 1
        while True:
            if m & span:
                out += level[offset : offset + count]
                offset += span
            if 2 * span > m:
                return out
            level = level[:-span] + level[span:]
            span *= 2
    f = np.maximum if op == "max" else np.minimum
    cur = np.asarray(t[: count + m - 1], dtype=np.float64)
    span = 1
    while 2 * span <= m:
        cur = f(cur[:-span], cur[span:])
        span *= 2
    rest = m - span
    if rest:
        cur = f(cur[: cur.size - rest], cur[rest:])
    return np.asarray(cur[:count], dtype=np.float64)


def window_sum(y: FloatArray, first: int, step: int, count: int, length: int) -> FloatArray:
    """Sum of ``y[first + i·step : first + i·step + length]`` for ``i < count``."""
    tiles, m, r = _tiles(y, first, step, count, length)
    out = np.zeros(count)
    if m:
        out = _sliding(tiles.sum(axis=1), m, count, "sum")
    if r:
        out = out + tiles[m : m + count, :r].sum(axis=1)
    return out


def window_extremes_and_power(
    y: FloatArray, first: int, step: int, count: int, length: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Max, min and sum of squares of ``y[first + i·step : … + length]`` for ``i < count``."""
    tiles, m, r = _tiles(y, first, step, count, length)
    mx = mn = sq = None
    if m:
        flat = tiles.reshape(-1)
        at = np.arange(0, flat.size, step)
        mx = _sliding(np.maximum.reduceat(flat, at), m, count, "max")
        mn = _sliding(np.minimum.reduceat(flat, at), m, count, "min")
        sq = _sliding(np.einsum("ij,ij->i", tiles, tiles), m, count, "sum")
    if r:
        part = tiles[m : m + count, :r]
        pmx = part.max(axis=1)
        pmn = part.min(axis=1)
        psq = np.einsum("ij,ij->i", part, part)
        mx = pmx if mx is None else np.maximum(mx, pmx)
        mn = pmn if mn is None else np.minimum(mn, pmn)
        sq = psq if sq is None else sq + psq
    assert mx is not None
    assert mn is not None
    assert sq is not None
    return mx, mn, sq


def block_band_stats(
    bank: FilterBank,
    x: FloatArray,
    bad: NDArray[np.int64] | None,
    half_windows: Sequence[int],
    first: int,
    step: int,
    count: int,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Moving p-p and RMS of every band at ``first + i·step`` (``i < count``) of a segment.

    Equal (to rounding) to :func:`windowed_stats` per band, for centres whose
    kernel and window support lies inside the segment.

    Parameters
    ----------
    bank : FilterBank
        The band kernels, for segments of ``x.size``.
    x : ndarray
        Zero-filled segment.
    bad : ndarray of int or None
        Cumulative count of unusable samples of the segment, 0 prepended (None:
        all usable).
    half_windows : sequence of int
        Moving window half-length per band.
    first, step, count : int
        Output points (segment indices).

    Returns
    -------
    ptp, rms : ndarray, shape (n_bands, count)
        NaN where not ok.
    ok : ndarray of bool, shape (n_bands, count)
    """
    nb = len(half_windows)
    centres = first + step * np.arange(count, dtype=np.intp)
    ptp = np.full((nb, count), np.nan)
    rms = np.full((nb, count), np.nan)
    ok = np.zeros((nb, count), dtype=bool)
    w_max = max(half_windows, default=0)
    support = [_support(bad, centres, K + W, x.size)
               for K, W in zip(bank.half, half_windows, strict=True)]
    if not any(o.any() for o in support):  # (a gap) no output point is usable: no filtering
        return ptp, rms, ok
    ys = bank.filter(x, first - w_max, first + step * (count - 1) + w_max + 1)
    for i, (y, o, W) in enumerate(zip(ys, support, half_windows, strict=True)):
        if not o.any():
            continue
        size = 2 * W + 1
        mx, mn, sq = window_extremes_and_power(y, first - W, step, count, size)
        ms = sq / size
        ptp[i] = np.where(o, mx - mn, np.nan)
        rms[i] = np.where(o, np.sqrt(np.maximum(ms, 0.0)), np.nan)
        ok[i] = o
    return ptp, rms, ok


def _support(
    bad: NDArray[np.int64] | None, centres: IntArray, reach: int, n: int
) -> BoolArray:
    """``support_ok`` from the cumulative count of unusable samples ``bad`` (0 prepended;
    None: all usable)."""
    lo = centres - reach
    hi = centres + reach + 1
    inside = (lo >= 0) & (hi <= n)
    if bad is None:
        return np.asarray(inside, dtype=bool)
    return np.asarray(
        inside & (bad[np.clip(hi, 0, n)] - bad[np.clip(lo, 0, n)] == 0), dtype=bool
    )


#: Decimation factors the narrow-band envelope may use: divisors of the 100-sample output
#: step (and of the 500/1500-sample band half-windows), so output points and windows fall
#: on the decimated grid exactly.
ENVELOPE_DECIMATIONS: tuple[int, ...] = (1, 2, 4, 5, 10, 20, 25, 50, 100)

#: Least number of decimated samples per wavelength: the sampled peak of a sine lies
#: within 1 − cos(π/40) = 0.3 % of its true peak.
ENVELOPE_SAMPLES_PER_WAVELENGTH = 40


def envelope_decimation(wavelength_m: float, dx_m: float, step: int, *windows: int) -> int:
    """The largest factor D of :data:`ENVELOPE_DECIMATIONS` that divides ``step`` and every
    window half-length, with at least 40 samples per wavelength at ``D·dx_m`` (which also
    keeps the narrow band, up to 1.5 k, far below the decimated Nyquist wavenumber,
    20 k)."""
    best = 1
    for d in ENVELOPE_DECIMATIONS:
        if step % d or any(w % d for w in windows):
            continue
        if wavelength_m / (d * dx_m) >= ENVELOPE_SAMPLES_PER_WAVELENGTH:
            best = max(best, d)
    return best


class NarrowKernel:
    """An :func:`analytic_kernel` with its even and odd half-spectra per FFT length
    (cached: the envelopes of one corrugation's sections share them)."""

    def __init__(self, kernel: NDArray[np.complex128]) -> None:
        self.kernel = kernel
        self._spectra: dict[tuple[int, str], tuple[FloatArray, FloatArray]] = {}

    @property
    def size(self) -> int:
        return int(self.kernel.size)

    def spectra(
        self, n_fft: int, dtype: type[np.floating] = np.float64
    ) -> tuple[FloatArray, FloatArray]:
        """``(Re, Im)`` response for the real and imaginary output parts (see
        :func:`narrow_envelope`), ``n_fft // 2 + 1`` lines each, in ``dtype``."""
        key = (n_fft, np.dtype(dtype).str)
        got = self._spectra.get(key)
        if got is None:
            from scipy import fft

            K = self.kernel.size // 2
            half = n_fft // 2 + 1
            hk = np.zeros(half, dtype=np.complex128)
            hk[: min(K + 1, half)] = self.kernel[K : K + half]
            H = fft.hfft(hk, n_fft, workers=1)
            Hm = np.empty(half)
            Hm[0] = H[0]
            Hm[1:] = H[: n_fft - half : -1]  # H at −f
            got = (np.asarray(0.5 * (H[:half] + Hm), dtype=dtype),
                   np.asarray(0.5 * (H[:half] - Hm), dtype=dtype))
            if len(self._spectra) >= 4:
                self._spectra.clear()
            self._spectra[key] = got
        return got


@lru_cache(maxsize=64)  # each holds its spectra (~0.1 MB per FFT length): ≤ ~8 MB
def narrow_kernel(
    wavelength_m: float,
    dx_m: float,
    halfwidth_rel: float,
    transition_rel: float,
    attenuation_db: float,
) -> NarrowKernel:
    """:func:`analytic_kernel` as a :class:`NarrowKernel`, cached by its arguments."""
    k = analytic_kernel(wavelength_m, dx_m, halfwidth_rel, transition_rel, attenuation_db)
    k.flags.writeable = False
    return NarrowKernel(k)


#: Relative step of the wavelengths the analyzer designs narrow-band kernels for: a
#: peak's wavelength is rounded to this geometric grid (at most 0.25 % off, on a band
#: flat to ±3 % within ±20 %), so the sections of one corrugation share the kernel.
NARROW_WAVELENGTH_STEP_REL = 0.005


def quantise_wavelength(wavelength_m: float) -> float:
    """``wavelength_m`` rounded to the geometric grid of :data:`NARROW_WAVELENGTH_STEP_REL`."""
    r = math.log1p(NARROW_WAVELENGTH_STEP_REL)
    return float(math.exp(round(math.log(wavelength_m) / r) * r))


def _narrow_band(x: FloatArray, nk: NarrowKernel, N: int, D: int, dtype: type[np.floating]
                 ) -> tuple[FloatArray, FloatArray]:
    """The narrow-band signal of segment ``x`` (every D-th sample) and its analytic
    amplitude, by one FFT convolution of length ``N``."""
    from scipy import fft

    n = x.size
    # the centred kernel is Hermitian (2·lp(n)·e^{iωn}, lp even): its spectrum H is real,
    # and the real and imaginary parts of the output are two real convolutions, with the
    # even and the odd part of H
    He, Ho = nk.spectra(N, dtype)
    Nd = N // D
    lines = Nd // 2 + 1
    R = fft.rfft(np.asarray(x, dtype=dtype), N, workers=1)[:lines]
    if D > 1:
        R *= 1.0 / D  # y[j·D] is the inverse FFT of length N/D of the lines below N/(2D)
    y = fft.irfft(R * He[:lines], Nd, workers=1, overwrite_x=True)[: -(-n // D)]
    yi = fft.irfft(R * (-1j * Ho[:lines]), Nd, workers=1, overwrite_x=True)[: -(-n // D)]
    ya = np.hypot(y, yi)
    return np.asarray(y, dtype=np.float64), ya


def narrow_envelope(
    x: FloatArray,
    bad: NDArray[np.int64] | None,
    kernel: NDArray[np.complex128] | NarrowKernel,
    half_window: int,
    smooth_half: int,
    first: int,
    step: int,
    count: int,
    decimate: int = 1,
    dtype: type[np.floating] = np.float64,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray]:
    """:func:`envelope_stats` at the centres ``first + i·step`` (``i < count``) of a segment.

    The narrow-band signal comes from one FFT convolution of the whole segment and
    the windowed values from per-step tiles; equal to :func:`envelope_stats` to
    rounding.

    With ``decimate`` = D > 1 the narrow-band signal is formed only at every D-th
    sample (the inverse FFTs are D times shorter: the band lies far below the
    decimated Nyquist wavenumber, and the kernel's stop band beyond it is dropped
    instead of leaking in at −30 dB); ``first``, ``step`` and ``half_window`` must be
    multiples of D, and the amplitude average spans ``2·round(smooth_half/D) + 1``
    decimated samples. Choose D with :func:`envelope_decimation`: at ≥ 40 samples
    per wavelength the sampled p-p is within 0.3 % of the continuous one.

    Parameters
    ----------
    x : ndarray
        Zero-filled segment.
    bad : ndarray of int or None
        Cumulative count of unusable samples of the segment, 0 prepended (None:
        all usable).
    kernel : ndarray of complex or NarrowKernel
        From :func:`analytic_kernel` (or :func:`narrow_kernel`).
    half_window, smooth_half : int
        Half-lengths of the p-p/RMS window and of the amplitude average.
    first, step, count : int
        Output points (segment indices).
    decimate : int
        D (1: every sample).
    dtype : {numpy.float64, numpy.float32}
        Precision of the FFTs (float32: rounding ~1e-7 of the segment's largest
        component).

    Returns
    -------
    ptp, rms, amplitude : ndarray
    ok_window, ok_amplitude : ndarray of bool
    """
    nk = kernel if isinstance(kernel, NarrowKernel) else NarrowKernel(kernel)
    D = int(decimate)
    n = x.size
    K = nk.size // 2
    W = int(half_window)
    S = int(smooth_half)
    M = max(W, S)
    if D < 1 or first % D or step % D or W % D:
        raise ValueError(f"decimate={D} must divide first={first}, step={step} and "
                         f"half_window={W}")
    centres = first + step * np.arange(count, dtype=np.intp)
    ok_w = _support(bad, centres, K + W, n)
    ok_a = _support(bad, centres, K + S, n)
    ptp = np.full(count, np.nan)
    rms = np.full(count, np.nan)
    amp = np.full(count, np.nan)
    if count == 0:
        return ptp, rms, amp, ok_w, ok_a
    lo = max(int(centres[0]) - M - K, 0)
    hi = min(int(centres[-1]) + M + K + 1, n)
    if hi - lo < nk.size + 2 * M or not ok_a.any():
        return ptp, rms, amp, ok_w & False, ok_a & False
    N = fft_size(n) if D == 1 else D * fft_size(-(-n // D))
    if nk.size > N:
        raise ConfigError(f"kernel of {nk.size} taps does not fit a {n}-sample segment")
    y, ya = _narrow_band(x, nk, N, D, dtype)
    Wd, Sd = W // D, max(round(S / D), 0)
    if ok_w.any():
        size = 2 * Wd + 1
        mx, mn, sq = window_extremes_and_power(y, (first - W) // D, step // D, count, size)
        ms = sq / size
        ptp[ok_w] = (mx - mn)[ok_w]
        rms[ok_w] = np.sqrt(np.maximum(ms, 0.0))[ok_w]
    a0 = first // D - Sd
    a = window_sum(ya, a0, step // D, count, 2 * Sd + 1) / (2 * Sd + 1)
    amp[ok_a] = a[ok_a]
    return ptp, rms, amp, ok_w, ok_a


def band_traces(
    profile: Profile,
    settings: AnalysisSettings | None = None,
    *,
    block_m: float = 100.0,
) -> BandTrace:
    """Moving p-p and RMS of each band every ``settings.filters.output_step_m`` (0.1 m).

    The same filters and windows as :class:`corrmeas.analysis.Analyzer` (it wraps
    :func:`~corrmeas.analysis.bands.windowed_stats`), without the spectra and
    findings. Output points sit on grid indices that are multiples of the step
    (counted from path distance 0); a point is invalid (NaN) where its filter or
    window touches a gap or the ends of the data. Processed in blocks of
    ``block_m`` with the kernel and window as context (memory stays bounded; the
    result does not depend on it).
    """
    s = settings or AnalysisSettings()
    dx = profile.dx_m
    step = round(s.filters.output_step_m / dx)
    if step < 1 or abs(step * dx - s.filters.output_step_m) > 1e-6 * s.filters.output_step_m:
        raise ConfigError(f"filters.output_step_m={s.filters.output_step_m} is not a multiple "
                          f"of dx_m={dx}")
    kernels = band_kernels(s, dx)
    halves = tuple(round(0.5 * b.window_m / dx) for b in s.bands)
    margin = max(k.size // 2 + w for k, w in zip(kernels, halves, strict=True)) + 1
    n = profile.n_samples
    i0 = round(profile.x0_m / dx)
    first = (-i0) % step
    centres_all = np.arange(first, n, step, dtype=np.intp)
    nb = len(s.bands)
    ptp = np.full((nb, centres_all.size), np.nan)
    rms = np.full((nb, centres_all.size), np.nan)
    ok = np.zeros((nb, centres_all.size), dtype=bool)
    h = profile.height_m
    v = profile.usable
    per_block = max(1, round(block_m / (step * dx)))
    for j0 in range(0, centres_all.size, per_block):
        g = centres_all[j0 : j0 + per_block]
        lo = max(int(g[0]) - margin, 0)
        hi = min(int(g[-1]) + margin + 1, n)
        for b, (kern, w) in enumerate(zip(kernels, halves, strict=True)):
            p, r, o = windowed_stats(h[lo:hi], v[lo:hi], kern, w, g - lo)
            sl = slice(j0, j0 + g.size)
            ptp[b, sl] = np.where(o, p, np.nan)
            rms[b, sl] = np.where(o, r, np.nan)
            ok[b, sl] = o
    x = profile.x0_m + dx * centres_all.astype(np.float64)
    return BandTrace(profile.rail, s.bands, x, profile.chainage_at(x), ptp, rms, ok)
