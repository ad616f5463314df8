"""Rail roughness after EN 15610: spike removal, curvature processing, Method A spectrum.

Pure functions on one record (heights in m on a uniform grid of step ``dx_m``);
unusable samples (``valid`` False or a non-finite height) split the record into
runs that are processed separately and are never interpolated over.

=================================  =======  ==================================================
function                           clause   what
=================================  =======  ==================================================
:func:`remove_spikes`              7.2      spikes narrower than the wheel can see, repeated
:func:`curvature_processing`       7.3      what a 0.375 m wheel can touch (closing by a circle)
:func:`method_a`                   7.4.2    1/3-octave roughness levels from averaged DFTs
:func:`roughness_spectrum`         7        the three in sequence
=================================  =======  ==================================================

The clause numbers and the numerical criteria are those quoted in the project's
field notes (the standard's text was not available to us); what is an
interpretation is said in each docstring and in docs/standards.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from corrmeas.analysis.spectrum import (
    Psd,
    ThirdOctaveBands,
    band_levels,
    third_octave_bands,
    welch,
)
from corrmeas.errors import ConfigError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

R0_M = 1e-6
"""Reference roughness r0 = 1 µm (EN 15610, ISO 3095)."""

#: 7.2: a spike's second derivative is below −1·10⁷ µm/m² = −10 m/m².
SPIKE_CURVATURE_PER_M = -10.0
#: 7.2: a spike's edges are where the slope falls below 5·10³ µm/m = 5·10⁻³.
SPIKE_EDGE_SLOPE = 5e-3
#: 7.2: a spike of width w is removed if its height exceeds w²/a.
SPIKE_A_M = 3.0
#: 7.3: wheel radius of the curvature processing, m.
WHEEL_RADIUS_M = 0.375
#: 7.4.2: shortest segment of Method A, m.
MIN_SEGMENT_M = 1.0
#: A band narrower than this many DFT lines is "coarse": a tone in it reads more than
#: 0.5 dB low and its neighbours less than 15 dB down (measured: 2.9 lines −0.1 dB /
#: 18 dB, 2.3 lines −0.5 dB / 11 dB).
MIN_LINES_PER_BAND = 2.5

_NOMINAL_MANTISSA = (1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0)


def _usable(height_m: ArrayLike, valid: ArrayLike | None) -> tuple[FloatArray, BoolArray]:
    h = np.asarray(height_m, dtype=np.float64)
    if h.ndim != 1:
        raise ConfigError(f"height_m must be one-dimensional, got shape {h.shape}")
    ok = np.isfinite(h)
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != h.shape:
            raise ConfigError(f"valid has shape {v.shape}, height_m has {h.shape}")
        ok &= v
    return h, ok


def _check_dx(dx_m: float) -> float:
    dx = float(dx_m)
    if not math.isfinite(dx) or dx <= 0.0:
        raise ConfigError(f"dx_m must be finite and > 0, got {dx_m!r}")
    return dx


def valid_runs(ok: BoolArray) -> list[tuple[int, int]]:
    """``[start, stop)`` of every run of True in ``ok``."""
    d = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


# --------------------------------------------------------------------------- 7.2 spikes


@dataclass(frozen=True)
class Spike:
    """One removed spike.

    Attributes
    ----------
    peak : int
        Sample of the spike's top.
    left, right : int
        Edge samples (kept); the samples strictly between them were replaced by
        the straight line joining the edges.
    height_m : float
        Height of the top above that line, m.
    width_m : float
        ``(right − left)·dx``, m.
    iteration : int
        Pass (1, 2, ...) in which it was removed.
    """

    peak: int
    left: int
    right: int
    height_m: float
    width_m: float
    iteration: int


@dataclass(frozen=True, eq=False)
class SpikeRemoval:
    """Result of :func:`remove_spikes`.

    Attributes
    ----------
    height_m : ndarray
        The record with the spikes replaced (a new array; NaN stays NaN).
    spikes : tuple of Spike
        What was removed, in order of removal.
    iterations : int
        Passes made, the last of which found nothing to remove.
    """

    height_m: FloatArray
    spikes: tuple[Spike, ...]
    iterations: int


def _spike_pass(
    h: FloatArray,
    dx: float,
    curvature_limit: float,
    edge_slope: float,
    a_m: float,
) -> list[tuple[int, int, int, float]]:
    """Spikes of one valid run: ``(peak, left, right, height)`` for those to remove."""
    n = h.size
    if n < 3:
        return []
    d = np.diff(h) / dx  # d[k]: slope between samples k and k + 1
    i = np.arange(1, n - 1)
    curvature = (d[1:] - d[:-1]) / dx  # at samples 1 … n − 2
    cand = i[(d[:-1] > 0.0) & (d[1:] <= 0.0) & (curvature < curvature_limit)]
    if cand.size == 0:
        return []
    flat = np.abs(d) < edge_slope
    k = np.arange(d.size)
    last_flat = np.maximum.accumulate(np.where(flat, k, -1))  # last flat segment ≤ k
    nxt = np.where(flat, k, d.size)
    next_flat = np.minimum.accumulate(nxt[::-1])[::-1]  # first flat segment ≥ k
    lf = last_flat[cand - 1]
    nf = next_flat[cand]
    bounded = (lf >= 0) & (nf < d.size)
    cand, lf, nf = cand[bounded], lf[bounded], nf[bounded]
    left = lf + 1
    right = nf
    width = (right - left) * dx
    t = (cand - left) / np.maximum(right - left, 1)
    chord = h[left] + (h[right] - h[left]) * t
    height = h[cand] - chord
    remove = (right - left >= 2) & (height > width * width / a_m)
    out: dict[tuple[int, int], tuple[int, float]] = {}
    for p, lo, hi, ht in zip(
        cand[remove].tolist(),
        left[remove].tolist(),
        right[remove].tolist(),
        height[remove].tolist(),
        strict=True,
    ):
        # peaks between the same two edges are one spike (their intervals are
        # identical or disjoint by construction); report its highest top
        if (lo, hi) not in out or ht > out[(lo, hi)][1]:
            out[(lo, hi)] = (p, ht)
    return [(p, lo, hi, ht) for (lo, hi), (p, ht) in sorted(out.items())]


def remove_spikes(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    curvature_limit_per_m: float = SPIKE_CURVATURE_PER_M,
    edge_slope: float = SPIKE_EDGE_SLOPE,
    a_m: float = SPIKE_A_M,
    max_iterations: int = 1000,
) -> SpikeRemoval:
    """Remove spikes (EN 15610, 7.2), repeating until none remain.

    A spike is a local maximum of the record (the slope changes sign from
    positive to non-positive) whose second derivative is below
    ``curvature_limit_per_m`` (−1·10⁷ µm/m²). Its edges are the nearest samples
    either side where the slope ``|r′|`` falls below ``edge_slope``
    (5·10³ µm/m), searching outward from the top; its width ``w`` is the
    distance between the edges and its height ``h`` that of the top above the
    straight line joining them. It is removed — the samples between the edges
    replaced by that line — if ``h > w²/a`` with ``a`` = 3 m (``w²/a`` is the
    sag ``w²/(8R)`` of a 0.375 m wheel over the width). A pass removes every
    spike found; passes repeat until one removes nothing.

    Parameters
    ----------
    height_m : array_like, shape (n,)
        Record, m.
    dx_m : float
        Sample spacing, m (EN 15610: ≤ 1 mm).
    valid : array_like of bool, optional
        Usable samples (default: finite). Each run of usable samples is processed
        on its own; a spike whose edge lies beyond its run is left alone.
    curvature_limit_per_m : float
        Second-derivative threshold, 1/m (−10 = −1·10⁷ µm/m²).
    edge_slope : float
        Edge slope, m/m (5·10⁻³ = 5·10³ µm/m).
    a_m : float
        The length ``a`` of the removal criterion, m (3).
    max_iterations : int
        Safety cap on the passes.

    Returns
    -------
    SpikeRemoval

    Raises
    ------
    ConfigError
        On a bad parameter, or if spikes still appear after ``max_iterations`` passes.

    Notes
    -----
    Derivatives are finite differences: ``r′`` between samples ``k`` and ``k+1``
    is ``(r[k+1] − r[k])/dx``, ``r″`` at ``k`` the difference of the slopes
    either side over ``dx``.

    Examples
    --------
    >>> import numpy as np
    >>> h = np.zeros(41)
    >>> h[19:22] = [25e-6, 50e-6, 25e-6]  # 50 µm, 2 mm at the foot, at 0.5 mm
    >>> r = remove_spikes(h, 0.5e-3)
    >>> float(np.max(np.abs(r.height_m))), len(r.spikes)
    (0.0, 1)
    """
    dx = _check_dx(dx_m)
    h, ok = _usable(height_m, valid)
    if not curvature_limit_per_m < 0:
        raise ConfigError(f"curvature_limit_per_m must be < 0, got {curvature_limit_per_m!r}")
    if not edge_slope > 0:
        raise ConfigError(f"edge_slope must be > 0, got {edge_slope!r}")
    if not a_m > 0:
        raise ConfigError(f"a_m must be > 0, got {a_m!r}")
    out = h.copy()
    spikes: list[Spike] = []
    runs = valid_runs(ok)
    iteration = 0
    while True:
        iteration += 1
        if iteration > max_iterations:
            raise ConfigError(f"spike removal did not converge in max_iterations={max_iterations}")
        found = 0
        for s0, s1 in runs:
            seg = out[s0:s1]
            for p, lo, hi, ht in _spike_pass(seg, dx, curvature_limit_per_m, edge_slope, a_m):
                t = np.arange(1, hi - lo) / (hi - lo)
                seg[lo + 1 : hi] = seg[lo] + (seg[hi] - seg[lo]) * t
                spikes.append(Spike(p + s0, lo + s0, hi + s0, ht, (hi - lo) * dx, iteration))
                found += 1
        if found == 0:
            return SpikeRemoval(out, tuple(spikes), iteration)


# --------------------------------------------------------------------------- 7.3 curvature


def wheel_sag(u_m: ArrayLike, radius_m: float = WHEEL_RADIUS_M) -> FloatArray:
    """Height of a circle of radius R above its lowest point at horizontal offset u, m.

    ``R − √(R² − u²)`` (≈ u²/2R); +inf for ``|u| > R``.
    """
    u = np.asarray(u_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        s = radius_m - np.sqrt(radius_m * radius_m - u * u)
    return np.asarray(np.where(np.abs(u) <= radius_m, s, np.inf), dtype=np.float64)


def _support_samples(y: FloatArray, dx: float, radius_m: float) -> int:
    """Half-width (samples) beyond which the circle cannot touch or constrain ``y``.

    With ``y = ℓ + e`` (least-squares line of slope β plus a residual of range
    A), the record at offset u rises at most ``|β|·|u| + A`` above the point under
    the wheel, and the circle's sag exceeds ``u²/2R``; so beyond
    ``U = R|β| + √(R²β² + 2R·A′)`` (A′ = A + β²R/2, which also bounds the
    dilated record) no point can be the contact. Never more than R.
    """
    n = y.size
    t = np.arange(n, dtype=np.float64) * dx
    beta, icpt = np.polyfit(t, y, 1)
    e = y - (icpt + beta * t)
    R = radius_m
    a = float(e.max() - e.min()) + 0.5 * beta * beta * R
    u = R * abs(beta) + math.sqrt((R * beta) ** 2 + 2.0 * R * a)
    return int(min(math.ceil(u / dx) + 1, math.floor(R / dx)))


def _close(y: FloatArray, half: int, dx: float, radius_m: float) -> FloatArray:
    u = np.arange(-half, half + 1) * dx
    s = wheel_sag(u, radius_m)
    # outside the record there is nothing to touch (dilation: −inf) and no wheel
    # position to take (erosion: +inf)
    c = ndimage.grey_dilation(y, structure=-s, mode="constant", cval=-np.inf)
    return np.asarray(
        ndimage.grey_erosion(c, structure=-s, mode="constant", cval=np.inf), dtype=np.float64
    )


def curvature_processing(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    radius_m: float = WHEEL_RADIUS_M,
    block_m: float = 20.0,
) -> FloatArray:
    """The rail surface a wheel of radius R can touch (EN 15610, 7.3).

    A wheel cannot enter a dip narrower than its own curvature. Implemented as
    the grey-scale morphological **closing** of the record by the circle of
    radius ``radius_m`` (0.375 m), exactly (the circle, not its parabolic
    approximation), on the sample grid::

        c(x)   = max_u [ r(x + u) − s(u) ]        lowest point of the wheel at x
        r_c(x) = min_u [ c(x + u) + s(u) ]        surface swept by its rim

    with ``s(u) = R − √(R² − u²)``, ``|u| ≤ R``, u on the grid. ``c`` is the path of
    the wheel's lowest point as it rolls (the dilation), ``r_c ≥ r`` the surface
    its rim sweeps (the closing): equal to the record wherever the wheel touches
    it and a circular arc across every dip or notch it bridges. Crests are kept
    (the wheel rides over them). Only wheel positions over the record count: at
    the ends of a usable run nothing is assumed beyond it.

    The work is done in blocks of ``block_m`` with 2R of context either side
    (the circle reaches no further than R); in each, the circle's support is
    cut where it provably cannot touch (see ``_support_samples``), so the
    result equals the closing with the full circle.

    Parameters
    ----------
    height_m : array_like, shape (n,)
        Record (after spike removal), m.
    dx_m : float
        Sample spacing, m.
    valid : array_like of bool, optional
        Usable samples (default: finite); unusable samples come back NaN and each
        usable run is processed on its own.
    radius_m : float
        Wheel radius R, m (0.375).
    block_m : float
        Processing block, m (does not change the result).

    Returns
    -------
    ndarray
        The processed record, m.

    Examples
    --------
    >>> import numpy as np
    >>> h = np.zeros(201)
    >>> h[91:110] = -100e-6                      # 2 mm between the rims, 0.1 mm deep
    >>> r = curvature_processing(h, 0.1e-3)
    >>> round(float(-r.min()) * 1e6, 2)          # the wheel sags w²/8R into it
    1.33
    """
    dx = _check_dx(dx_m)
    if not radius_m > 0:
        raise ConfigError(f"radius_m must be > 0, got {radius_m!r}")
    if not block_m > 0:
        raise ConfigError(f"block_m must be > 0, got {block_m!r}")
    h, ok = _usable(height_m, valid)
    out = np.full(h.size, np.nan)
    reach = math.floor(radius_m / dx)
    ctx = 2 * reach + 2
    blk = max(round(block_m / dx), 1)
    for s0, s1 in valid_runs(ok):
        if s1 - s0 < 3 or reach < 1:
            out[s0:s1] = h[s0:s1]
            continue
        for b0 in range(s0, s1, blk):
            b1 = min(b0 + blk, s1)
            lo, hi = max(s0, b0 - ctx), min(s1, b1 + ctx)
            seg = h[lo:hi]
            half = max(_support_samples(seg, dx, radius_m), 1)
            out[b0:b1] = _close(seg, half, dx, radius_m)[b0 - lo : b1 - lo]
    return out


# --------------------------------------------------------------------------- 7.4.2 Method A


def nominal_wavelength_m(index: ArrayLike) -> FloatArray:
    """Nominal (preferred-number) wavelength of 1/3-octave band ``m``, m.

    Band ``m`` is centred at ``10^(m/10)`` 1/m, i.e. at ``10^(−m/10)`` m; its name
    is the R10 preferred number of that wavelength (…, 0.4, 0.315, 0.25, …).

    Examples
    --------
    >>> nominal_wavelength_m([0, 4, 5, 25]).tolist()
    [1.0, 0.4, 0.315, 0.00315]
    """
    m = np.asarray(index, dtype=np.int64)
    decade = -((m + 9) // 10)  # m = 1 … 10 → decade −1 (0.8 … 0.1 m)
    j = (-m) % 10
    mant = np.asarray(_NOMINAL_MANTISSA)[j]
    return np.asarray(np.round(mant * 10.0 ** decade.astype(np.float64), 12), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class RoughnessLevels:
    """1/3-octave roughness spectrum (EN 15610 Method A).

    Attributes
    ----------
    index : ndarray of int
        Band number ``m``: centre ``10^(m/10)`` 1/m.
    wavelength_m : ndarray
        Exact centre wavelengths ``10^(−m/10)``, m, longest first.
    nominal_wavelength_m : ndarray
        Preferred-number names of the bands, m.
    level_db : ndarray
        ``10·lg(r_rms²/r0²)``, dB re 1 µm (−inf for zero power).
    lines_in_band : ndarray
        DFT line spacings the band is wide, ``(k_hi − k_lo)·segment_m`` (0.23 × the
        segment over the wavelength). Below :data:`MIN_LINES_PER_BAND` (2.5) a
        tone's level is low by > 0.5 dB and leaks into the next band: see
        :attr:`coarse`; use longer segments there.
    segment_m : float
        Segment (DFT record) length, m.
    n_segments : int
        Number of averaged segments.
    analysed_m : float
        Length of the usable runs that held at least one segment, m.
    """

    index: IntArray
    wavelength_m: FloatArray
    nominal_wavelength_m: FloatArray
    level_db: FloatArray
    lines_in_band: FloatArray
    segment_m: float
    n_segments: int
    analysed_m: float

    @property
    def coarse(self) -> BoolArray:
        """Bands narrower than :data:`MIN_LINES_PER_BAND` DFT lines (wavelength above
        about 0.09 × the segment)."""
        return np.asarray(self.lines_in_band < MIN_LINES_PER_BAND, dtype=bool)


def method_a(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    segment_m: float = MIN_SEGMENT_M,
    shortest_m: float | None = None,
    longest_m: float | None = None,
) -> RoughnessLevels:
    """1/3-octave roughness levels by EN 15610 Method A (7.4.2).

    Builds on :func:`corrmeas.analysis.spectrum.welch` (which is Method A's
    averaging) and :func:`~corrmeas.analysis.spectrum.band_levels`:

    * every usable run is cut into segments of ``segment_m`` (≥ 1 m) starting
      at the run's start, 50 % overlap; a run shorter than a segment is not used;
    * per segment the mean and the least-squares line are removed, a (periodic)
      Hann window applied and the squared DFT taken, normalised by the window's
      energy so that the spectrum integrates to the mean square; the spectra of
      all segments are averaged;
    * the power of each base-ten 1/3-octave band (centre ``10^(m/10)`` 1/m, edges
      ``10^((m ± ½)/10)``) is the sum of its lines, each line standing for
      ``±Δk/2`` around it; a line straddling a band edge is split between the two
      bands by its share (Annex C);
    * ``L = 10·lg(r_rms²/r0²)``, r0 = 1 µm.

    Reported bands: nominal wavelength at most a quarter of the segment
    (``longest_m`` defaults to, and may not exceed, ``segment_m/4``; the 250 mm
    band, centred at 251.2 mm, counts as 250 mm) and upper edge below the Nyquist
    wavenumber (``shortest_m`` defaults to the shortest such centre).

    Parameters
    ----------
    height_m : array_like
        Record (after spike removal and curvature processing), m.
    dx_m : float
        Sample spacing, m.
    valid : array_like of bool, optional
        Usable samples (default: finite).
    segment_m : float
        Segment length, m (≥ 1; default 1).
    shortest_m, longest_m : float, optional
        Range of band centre wavelengths, m.

    Returns
    -------
    RoughnessLevels

    Raises
    ------
    ConfigError
        Segment shorter than 1 m or than 8 samples, a wavelength range outside
        what the record resolves, or no usable run as long as a segment.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(20_000) * 1e-3
    >>> r = method_a(10e-6 * np.sin(2 * np.pi * x / 0.05), 1e-3)
    >>> i = int(np.flatnonzero(r.nominal_wavelength_m == 0.05)[0])
    >>> round(float(r.level_db[i]), 2)  # 20·lg(10/√2)
    16.99
    """
    dx = _check_dx(dx_m)
    n_seg, seg_m = _segment_samples(segment_m, dx, dx_m)
    shortest_m, longest_m = _wavelength_range(shortest_m, longest_m, seg_m, dx, dx_m)
    h, ok = _usable(height_m, valid)
    psd, count, analysed = _averaged_psd(h, ok, dx, n_seg, seg_m)
    bands, nominal = _reported_bands(shortest_m, longest_m)
    return RoughnessLevels(
        index=bands.index.astype(np.int64),
        wavelength_m=np.asarray(bands.centre_wavelength_m, dtype=np.float64),
        nominal_wavelength_m=nominal,
        level_db=band_levels(psd, bands),
        lines_in_band=np.asarray((bands.hi_per_m - bands.lo_per_m) * seg_m, dtype=np.float64),
        segment_m=seg_m,
        n_segments=count,
        analysed_m=analysed * dx,
    )


def _segment_samples(segment_m: float, dx: float, dx_m: float) -> tuple[int, float]:
    """Check Method A's segment length; return it in samples and in m (on the grid)."""
    seg_m = float(segment_m)
    if not math.isfinite(seg_m) or seg_m < MIN_SEGMENT_M - 1e-12:
        raise ConfigError(f"segment_m must be >= {MIN_SEGMENT_M} m (EN 15610), got {segment_m!r}")
    n_seg = round(seg_m / dx)
    if n_seg < 8:
        raise ConfigError(f"segment_m={segment_m} holds fewer than 8 samples at dx_m={dx_m}")
    return n_seg, n_seg * dx


def _wavelength_range(
    shortest_m: float | None, longest_m: float | None, seg_m: float, dx: float, dx_m: float
) -> tuple[float, float]:
    """Default and check the range of band centre wavelengths (segment/4 … Nyquist)."""
    max_long = seg_m / 4.0
    if longest_m is None:
        longest_m = max_long
    elif longest_m > max_long * (1 + 1e-9):
        raise ConfigError(
            f"longest_m={longest_m} m exceeds a quarter of the {seg_m:g} m segment; "
            "use a longer segment_m"
        )
    k_nyq = 0.5 / dx
    # smallest centre whose upper edge 10^((m+½)/10) stays below Nyquist
    m_max = math.floor(10.0 * math.log10(k_nyq) - 0.5 - 1e-9)
    min_short = 10.0 ** (-m_max / 10.0)
    if shortest_m is None:
        shortest_m = min_short
    elif shortest_m < min_short * (1 - 1e-9):
        raise ConfigError(
            f"shortest_m={shortest_m} m: bands that short reach past the Nyquist wavenumber "
            f"at dx_m={dx_m} (shortest possible {min_short:.4g} m)"
        )
    if not shortest_m < longest_m:
        raise ConfigError(f"need shortest_m < longest_m, got {shortest_m} and {longest_m}")
    return shortest_m, longest_m


def _averaged_psd(
    h: FloatArray, ok: BoolArray, dx: float, n_seg: int, seg_m: float
) -> tuple[Psd, int, int]:
    """Welch PSD averaged over the segments of every usable run, the segment count and
    the number of samples in the runs used.

    Raises ConfigError if no usable run is as long as one segment.
    """
    acc: FloatArray | None = None
    count = 0
    analysed = 0
    for s0, s1 in valid_runs(ok):
        if s1 - s0 < n_seg:
            continue
        p = welch(h[s0:s1], dx, seg_m)
        acc = p.density_m3 * p.n_segments if acc is None else acc + p.density_m3 * p.n_segments
        count += p.n_segments
        analysed += s1 - s0
        psd0 = p
    if acc is None:
        raise ConfigError(
            f"no usable stretch of the record is as long as one {seg_m:g} m segment"
        )
    psd = Psd(psd0.wavenumber_per_m, acc / count, psd0.dk_per_m, psd0.resolution_per_m, count)
    return psd, count, analysed


def _reported_bands(shortest_m: float, longest_m: float) -> tuple[ThirdOctaveBands, FloatArray]:
    """The 1/3-octave bands whose names lie in the range, and those names (m)."""
    # the range applies to the bands' names (the 250 mm band is centred at 251.2 mm)
    wide = third_octave_bands(shortest_m / 1.01, longest_m * 1.01)
    nom = nominal_wavelength_m(wide.index)
    keep = (nom <= longest_m * (1 + 1e-9)) & (wide.centre_wavelength_m >= shortest_m * (1 - 1e-9))
    if not keep.any():
        raise ConfigError(f"no 1/3-octave band between {shortest_m} and {longest_m} m")
    bands = ThirdOctaveBands(wide.index[keep], wide.centre_per_m[keep], wide.lo_per_m[keep],
                             wide.hi_per_m[keep])
    return bands, nom[keep]


def roughness_spectrum(
    height_m: ArrayLike,
    dx_m: float,
    *,
    valid: ArrayLike | None = None,
    segment_m: float = MIN_SEGMENT_M,
    radius_m: float = WHEEL_RADIUS_M,
    shortest_m: float | None = None,
    longest_m: float | None = None,
) -> tuple[RoughnessLevels, SpikeRemoval]:
    """EN 15610 processing in sequence: spikes (7.2), curvature (7.3), Method A (7.4.2).

    Returns
    -------
    levels : RoughnessLevels
    spikes : SpikeRemoval
        What the spike removal did (its ``height_m`` is before curvature processing).
    """
    h, ok = _usable(height_m, valid)
    sp = remove_spikes(h, dx_m, valid=ok)
    processed = curvature_processing(sp.height_m, dx_m, valid=ok, radius_m=radius_m)
    levels = method_a(
        processed,
        dx_m,
        valid=ok,
        segment_m=segment_m,
        shortest_m=shortest_m,
        longest_m=longest_m,
    )
    return levels, sp
