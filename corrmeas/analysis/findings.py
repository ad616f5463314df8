"""Classification into findings: corrugation patches, isolated dips, wheel defects.

Corrugation
    Per section, a narrow spectral peak holding at least ``corrugation.concentration_min`` of
    its band's power within ±10 % of its wavenumber and an equivalent
    peak-to-peak ``2√2·√P`` of at least ``corrugation.min_ptp_m``; wheel-related
    line power is removed first (see :mod:`corrmeas.analysis.wheel`). Consecutive
    sections whose peaks agree within ±5 % form a patch; its ends are where the
    amplitude of a narrow (analytic) band-pass around the peak falls below half
    the patch median; its peak-to-peak and RMS are the medians of that
    narrow-band signal's moving values inside the patch. A patch never spans a gap.

Isolated dips (weld, joint, squat) — :mod:`corrmeas.analysis.dips`
    A morphological closing with a 2 m flat element bridges every dip shorter
    than 2 m; where the closing lies above the profile by more than
    ``dips.min_depth_m`` and by more than ``dips.relative_factor`` × the local
    equivalent p-p (2√2 × median moving RMS over 10 m) there is a dip. It is then
    measured straight-edge style: the line resting on the profile across the dip
    (the bitangent, found by alternating tangent searches) touches the shoulders;
    the depth is the greatest deviation below it, the length the distance between
    the shoulders. Shorter than ``dips.squat_max_length_m`` → squat; else weld, or joint
    if the rail ends meeting at its bottom differ in height (a sharp step there).

Wheel
    Wheel-related spectral lines (out-of-roundness, the comb of a flat) and dips
    that repeat at one or two circumferences (the impacts of a flat) become one
    "wheel" finding and are not reported as corrugation or as squats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.model import (
    M_TO_UM,
    SQRT8,
    Band,
    DipCandidate,
    Envelope,
    Finding,
    Severity,
    band_of,
    severity_of,
)
from corrmeas.analysis.profile import Grid
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.spectrum import SectionSpectra
from corrmeas.analysis.stores import RowStore, StoredEnvelope
from corrmeas.analysis.wheel import WheelLines

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

_MAX_CANDIDATES_PER_BAND = 3
_EPS = float(np.finfo(np.float64).eps)


# --------------------------------------------------------------------------- spectra


@dataclass(frozen=True, slots=True)
class SpectralPeak:
    """A narrow peak of a section spectrum that may be corrugation.

    Attributes
    ----------
    band : int
        Index of the band holding the peak.
    wavenumber_per_m : float
        Interpolated peak wavenumber, 1/m.
    window_lo, window_hi : float
        Peak window (±10 % or ±2 resolution lines), 1/m.
    ref_lo, ref_hi : float
        Band extended to hold the window, 1/m (the concentration's denominator).
    window_power_m2, ref_power_m2 : float
        Powers in the window and in the extended band, m².
    """

    band: int
    wavenumber_per_m: float
    window_lo: float
    window_hi: float
    ref_lo: float
    ref_hi: float
    window_power_m2: float
    ref_power_m2: float

    @property
    def concentration(self) -> float:
        """Share of the band power in the window (before wheel lines are removed)."""
        return self.window_power_m2 / self.ref_power_m2 if self.ref_power_m2 > 0 else 0.0


def _half_power_width_line(
    d: FloatArray, i: int, max_lines: int, n_lines: int, dk: float
) -> float:
    """Width (1/m) between the lines either side of line ``i`` where the density falls
    below half of its value, searched ``max_lines`` each way, on a density row kept from a
    spectrum of ``n_lines`` lines."""
    half = 0.5 * d[i]
    lo = max(i - max_lines, 0)
    below = np.flatnonzero(d[lo:i] < half)
    left = lo + int(below[-1]) if below.size else lo
    hi = min(i + max_lines + 1, n_lines)
    if hi > d.size:
        raise RuntimeError("peak width search beyond the kept spectrum lines")
    below = np.flatnonzero(d[i + 1 : hi] < half)
    right = i + 1 + int(below[0]) if below.size else hi - 1
    return max(right - left - 1, 1) * dk


@dataclass(slots=True)
class _Lines:
    """The local maxima of a batch of section spectra, one entry per (band, row, line),
    ordered by band, row and line, with what the peak tests need of each (NaN where an
    entry did not need it)."""

    band: IntArray
    row: IntArray
    line: IntArray
    density: FloatArray
    kc: FloatArray = field(init=False)
    wlo: FloatArray = field(init=False)
    whi: FloatArray = field(init=False)
    pwin: FloatArray = field(init=False)
    rlo: FloatArray = field(init=False)
    rhi: FloatArray = field(init=False)
    pref: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        n = self.line.size
        self.kc, self.wlo, self.whi, self.pwin = (np.full(n, np.nan) for _ in range(4))
        self.rlo, self.rhi, self.pref = (np.full(n, np.nan) for _ in range(3))


def spectral_peaks(
    spectra: SectionSpectra,
    bands: Sequence[Band],
    settings: AnalysisSettings,
    present: Sequence[tuple[FloatArray, FloatArray]] | None = None,
) -> tuple[list[list[SpectralPeak]], FloatArray, FloatArray]:
    """Corrugation peak candidates of every row of a batch of section spectra (one
    section is a batch of one: :meth:`SectionSpectra.of_psd`).

    Per row and band, the local maxima of the density, strongest first, are tested in
    order: window power at least that of ``corrugation.min_ptp_m``; not inside the
    window of a peak accepted before (from a neighbouring band); the strongest line of
    its own window (side lobes and shoulders are not peaks); half-power width within
    ``corrugation.peak_max_width_rel``; concentrated enough once the wheel lines present outside its
    window are left out of the band power. The tests that do not depend on what was
    accepted before are done for all rows at once; rows do not influence each other.

    Parameters
    ----------
    spectra : SectionSpectra
    bands : sequence of Band
    settings : AnalysisSettings
    present : sequence of (present_k, present_power), optional
        Per row, the wheel-harmonic lines present in that section (wavenumber, power).
        Their power is left out of the band power when deciding whether a peak could be
        concentrated enough once wheel lines are removed, so that the kept set is a
        superset of what :func:`classify_corrugation` may accept.

    Returns
    -------
    peaks : list (per row) of list of SpectralPeak
        Peaks that may be corrugation, at most three per band.
    best_wavelength_m, best_concentration : ndarray, shape (rows, n_bands)
        For display: wavelength and concentration of each band's strongest local
        maximum (NaN/0 if none).
    """
    nr, nb = spectra.n_rows, len(bands)
    peaks: list[list[SpectralPeak]] = [[] for _ in range(nr)]
    best_lam = np.full((nr, nb), np.nan)
    best_conc = np.zeros((nr, nb))
    lines = _band_maxima(spectra, bands) if nr else None
    if lines is None:
        return peaks, best_lam, best_conc
    p_min = (settings.corrugation.min_ptp_m / SQRT8) ** 2
    tops, maybe = _window_powers(spectra, lines,
                                 settings.corrugation.concentration_halfwidth_rel, p_min)
    need = np.concatenate((tops, maybe))
    k_lo_b = np.array([b.k_lo for b in bands])
    k_hi_b = np.array([b.k_hi for b in bands])
    lines.rlo[need] = np.minimum(k_lo_b[lines.band[need]], lines.wlo[need])
    lines.rhi[need] = np.maximum(k_hi_b[lines.band[need]], lines.whi[need])
    lines.pref[need] = spectra.power_between_pairs(lines.row[need], lines.rlo[need],
                                                   lines.rhi[need])
    best_lam[lines.row[tops], lines.band[tops]] = 1.0 / lines.kc[tops]
    with np.errstate(divide="ignore", invalid="ignore"):
        best_conc[lines.row[tops], lines.band[tops]] = np.where(
            lines.pref[tops] > 0, lines.pwin[tops] / lines.pref[tops], 0.0
        )
    maybe = _strongest_in_window(spectra, lines, maybe)
    _accept(spectra, lines, maybe, settings, present, peaks)
    return peaks, best_lam, best_conc


def _band_maxima(spectra: SectionSpectra, bands: Sequence[Band]) -> _Lines | None:
    """The local maxima of the density inside each band's line range, every row (None if
    there are none)."""
    g = spectra.grid
    d2 = spectra.density_m3
    dk = g.dk_per_m
    # the line range of each band, and the local maxima of the union of the ranges
    ranges = []
    for bi, band in enumerate(bands):
        i_lo = max(math.ceil(band.k_lo / dk - 1e-9), 1)
        i_hi = min(math.floor(band.k_hi / dk + 1e-9), g.n_lines - 2)
        if i_hi >= i_lo:
            ranges.append((bi, i_lo, i_hi))
    if not ranges:
        return None
    u_lo = min(r[1] for r in ranges)
    u_hi = max(r[2] for r in ranges)
    if u_hi + 2 > g.lines:
        raise RuntimeError("band beyond the kept spectrum lines")
    mid = d2[:, u_lo : u_hi + 1]
    is_max = (mid > d2[:, u_lo - 1 : u_hi]) & (mid >= d2[:, u_lo + 1 : u_hi + 2])
    rows_u, cols_u = np.divmod(np.flatnonzero(is_max), is_max.shape[1])  # row-major order
    idx_u = cols_u + np.int64(u_lo)
    # one entry per (band, local maximum), ordered by band, row, line
    parts = []
    for bi, i_lo, i_hi in ranges:
        sel = np.flatnonzero((idx_u >= i_lo) & (idx_u <= i_hi))
        parts.append((np.full(sel.size, bi, dtype=np.intp), sel))
    band_e = np.concatenate([p[0] for p in parts])
    sel_e = np.concatenate([p[1] for p in parts])
    if sel_e.size == 0:
        return None
    rows = rows_u[sel_e]
    idx = idx_u[sel_e]
    return _Lines(band_e, rows, idx, d2.reshape(-1).take(rows * g.lines + idx))


def _window_powers(spectra: SectionSpectra, lines: _Lines, halfwidth_rel: float,
                   p_min: float) -> tuple[IntArray, IntArray]:
    """Interpolated peak, window and window power of the entries that need them: each
    (band, row)'s strongest line (``tops``, for display) and the lines whose window may
    hold ``p_min`` (``maybe``: those that do, by band, row, strongest first)."""
    g = spectra.grid
    dk, res = g.dk_per_m, g.resolution_per_m
    c_flat = spectra.cumulative.reshape(-1)
    rows, idx, dl = lines.row, lines.line, lines.density
    # per (band, row), the strongest line (first of equals, as a stable sort on −d)
    new_grp = np.r_[True, (rows[1:] != rows[:-1]) | (lines.band[1:] != lines.band[:-1])]
    group = np.cumsum(new_grp) - 1
    at_top = np.flatnonzero(dl == np.maximum.reduceat(dl, np.flatnonzero(new_grp))[group])
    tops = at_top[np.r_[True, group[at_top][1:] != group[at_top][:-1]]]
    # lines whose window cannot hold p_min, whatever the interpolated peak, are skipped:
    # the bound takes whole lines around the widest possible window and its margin
    # covers the rounding of the interpolated powers, so no line that passes is lost
    fi = idx.astype(np.float64)
    k_min, k_max = (fi - 0.5) * dk, (fi + 0.5) * dk
    w_min = k_min - np.maximum(halfwidth_rel * k_min, 2.0 * res)
    w_max = k_max + np.maximum(halfwidth_rel * k_max, 2.0 * res)
    e_lo = np.clip(np.floor(w_min / dk + 0.5).astype(np.intp) - 1, 0, g.lines)
    e_hi = np.clip(np.floor(w_max / dk + 0.5).astype(np.intp) + 2, 0, g.lines)
    c_base = rows * (g.lines + 1)
    bound = (
        c_flat.take(c_base + e_hi)
        - c_flat.take(c_base + e_lo)
        + 16.0 * _EPS * c_flat.take(c_base + g.lines)
    )
    cand = np.flatnonzero(~(bound < p_min))
    sub = np.union1d(tops, cand)
    i_s, r_s = idx[sub], rows[sub]
    tiny = np.finfo(float).tiny
    at_s = r_s * g.lines + i_s
    d_flat = spectra.density_m3.reshape(-1)
    a, b, c = (np.log(np.maximum(d_flat.take(at_s + o), tiny)) for o in (-1, 0, 1))
    den = a - 2.0 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < 0, 0.5 * (a - c) / den, 0.0)
    lines.kc[sub] = (i_s + np.clip(delta, -0.5, 0.5)) * dk
    hw = np.maximum(halfwidth_rel * lines.kc[sub], 2.0 * res)
    lines.wlo[sub] = lines.kc[sub] - hw
    lines.whi[sub] = lines.kc[sub] + hw
    lines.pwin[sub] = spectra.power_between_pairs(r_s, lines.wlo[sub], lines.whi[sub])
    # the lines that pass the power test: by band, row, strongest first
    maybe = cand[~(lines.pwin[cand] < p_min)]
    maybe = maybe[np.lexsort((-dl[maybe], rows[maybe], lines.band[maybe]))]
    return tops, maybe


def _strongest_in_window(spectra: SectionSpectra, lines: _Lines, maybe: IntArray
                         ) -> IntArray:
    """The entries of ``maybe`` that are the strongest line of their own window (side
    lobes and shoulders are not peaks). This test does not depend on what was accepted
    before, so it is done for all at once and the acceptance loop sees only those."""
    if not maybe.size:
        return maybe
    g = spectra.grid
    dk = g.dk_per_m
    w0 = np.maximum(np.ceil(lines.wlo[maybe] / dk), 0).astype(np.intp)
    w1 = np.minimum(np.floor(lines.whi[maybe] / dk) + 1, g.n_lines).astype(np.intp)
    if (w1 > g.lines).any():
        raise RuntimeError("peak window beyond the kept spectrum lines")
    flat = np.concatenate((spectra.density_m3.ravel(), [-np.inf]))
    base = lines.row[maybe] * g.lines
    bounds = np.empty(2 * maybe.size, dtype=np.intp)
    bounds[0::2] = base + w0
    bounds[1::2] = base + w1
    win_max = np.maximum.reduceat(flat, bounds)[0::2]
    return maybe[~(lines.density[maybe] < win_max)]


def _accept(spectra: SectionSpectra, lines: _Lines, maybe: IntArray,
            settings: AnalysisSettings, present: Sequence[tuple[FloatArray, FloatArray]] | None,
            peaks: list[list[SpectralPeak]]) -> None:
    """The tests that depend on what was accepted before, in order: at most three peaks
    per band and row, not inside an accepted peak's window, narrow enough, concentrated
    enough without the wheel lines; accepted peaks go to ``peaks[row]``."""
    g = spectra.grid
    dk, res = g.dk_per_m, g.resolution_per_m
    no_lines = np.zeros(0)
    accepted: dict[int, list[SpectralPeak]] = {}
    current = -1
    kc, wlo, whi, rlo, rhi = lines.kc, lines.wlo, lines.whi, lines.rlo, lines.rhi
    for j in maybe.tolist():
        bi = int(lines.band[j])
        if bi != current:  # a band is done: its peaks count for the next bands
            for r, acc in accepted.items():
                peaks[r].extend(acc)
            accepted = {}
            current = bi
        r = int(lines.row[j])
        acc = accepted.setdefault(r, [])
        if len(acc) >= _MAX_CANDIDATES_PER_BAND:
            continue
        if any(p.window_lo <= kc[j] <= p.window_hi for p in acc + peaks[r]):
            continue  # same peak seen from a neighbouring band
        allowed = max(settings.corrugation.peak_max_width_rel * kc[j], 2.5 * res)
        width = _half_power_width_line(spectra.density_m3[r], int(lines.line[j]),
                                       math.ceil(2.0 * allowed / dk), g.n_lines, dk)
        if width > allowed:
            continue
        pk, pp = present[r] if present is not None else (no_lines, no_lines)
        outside = (pk >= rlo[j]) & (pk <= rhi[j]) & ((pk < wlo[j]) | (pk > whi[j]))
        denom = lines.pref[j] - float(np.sum(pp[outside]))
        if denom <= 0 or lines.pwin[j] / denom < settings.corrugation.concentration_min:
            continue
        acc.append(SpectralPeak(bi, float(kc[j]), float(wlo[j]), float(whi[j]),
                                float(rlo[j]), float(rhi[j]), float(lines.pwin[j]),
                                float(lines.pref[j])))
    for r, acc in accepted.items():
        peaks[r].extend(acc)



@dataclass(frozen=True, eq=False, slots=True)
class CorrugationCandidate:
    """A spectral peak of one section together with its narrow-band envelope.

    Attributes
    ----------
    section : int
        Section number.
    start : int
        Run sample where the section starts.
    peak : SpectralPeak
    envelope : Envelope or StoredEnvelope or None
        From half a section before to half a section after the section; None for a
        candidate that cannot join a patch of more than one section (no peak of a
        similar wavelength within two sections:
        :meth:`~corrmeas.analysis.corrugation.CandidateTracker.chainable`).
    speed_ms : float or None
        Mean speed over the section.
    wheel_row : int
        Row of this section in the wheel line matrices, −1 if none.
    """

    section: int
    start: int
    peak: SpectralPeak
    envelope: Envelope | StoredEnvelope | None
    speed_ms: float | None
    wheel_row: int = -1

    @property
    def wavelength_m(self) -> float:
        """Peak wavelength, m."""
        return 1.0 / self.peak.wavenumber_per_m


@dataclass(frozen=True, eq=False)
class WheelContext:
    """Per-section wheel line powers and the run's verdict, for the corrugation test.

    Attributes
    ----------
    lines : WheelLines
    power_m2, background_m2 : ndarray, shape (n_rows, N)
    """

    lines: WheelLines
    power_m2: FloatArray | RowStore
    background_m2: FloatArray | RowStore


def corrected_peak(
    cand: CorrugationCandidate, wheel: WheelContext | None, settings: AnalysisSettings
) -> tuple[float, float]:
    """Window power and concentration of a candidate with wheel-related power removed.

    The wheel-related lines present in the section are subtracted; where the
    section's line power exceeds ``wheel.excess`` × the line's run median (a
    corrugation on top of a wheel line) only the median is subtracted.

    Returns
    -------
    window_power_m2, concentration : float
    """
    p = cand.peak
    pw, pr = p.window_power_m2, p.ref_power_m2
    if wheel is not None and cand.wheel_row >= 0 and wheel.lines.related.any():
        row = cand.wheel_row
        power = wheel.power_m2[row]
        med = wheel.lines.median_power_m2
        present = (power > settings.wheel.snr_min * wheel.background_m2[row]) & wheel.lines.related
        share = np.where(power <= settings.wheel.excess * med, power, med)
        kn = wheel.lines.wavenumber_per_m
        in_win = present & (kn >= p.window_lo) & (kn <= p.window_hi)
        in_ref = present & (kn >= p.ref_lo) & (kn <= p.ref_hi)
        pw = pw - float(np.sum(share[in_win]))
        pr = pr - float(np.sum(share[in_ref]))
    if pw <= 0 or pr <= 0:
        return 0.0, 0.0
    return pw, pw / pr


def classify_corrugation(
    candidates: Sequence[CorrugationCandidate],
    grid: Grid,
    section_samples: int,
    wheel: WheelContext | None,
    settings: AnalysisSettings,
) -> list[Finding]:
    """Form corrugation patches from the section candidates of a run.

    Parameters
    ----------
    candidates : sequence of CorrugationCandidate
        All candidates of the run, in section order.
    grid : Grid
        Run sample → path distance and chainage.
    section_samples : int
        Section length in samples.
    wheel : WheelContext or None
        Wheel lines to exclude.
    settings : AnalysisSettings

    Returns
    -------
    list of Finding
        Kind "corrugation".
    """
    p_min = (settings.corrugation.min_ptp_m / SQRT8) ** 2
    # best accepted candidate per (section, band)
    best: dict[tuple[int, int], tuple[float, CorrugationCandidate]] = {}
    for c in candidates:
        pw, conc = corrected_peak(c, wheel, settings)
        if pw < p_min or conc < settings.corrugation.concentration_min:
            continue
        key = (c.section, c.peak.band)
        if key not in best or pw > best[key][0]:
            best[key] = (pw, c)
    by_section: dict[int, list[CorrugationCandidate]] = {}
    for (sec, _band), (_pw, c) in sorted(best.items()):
        by_section.setdefault(sec, []).append(c)

    closed: list[list[CorrugationCandidate]] = []
    open_chains: list[list[CorrugationCandidate]] = []
    tol = settings.corrugation.wavelength_tolerance_rel
    for sec in sorted(by_section):
        # a chain may skip one section (e.g. one whose spectrum a squat spoiled)
        alive = [ch for ch in open_chains if ch[-1].section >= sec - 2]
        closed.extend(ch for ch in open_chains if ch[-1].section < sec - 2)
        started: list[list[CorrugationCandidate]] = []
        for c in by_section[sec]:
            best_dev, best_chain = math.inf, None
            for ch in alive:
                if ch[-1].section == sec:
                    continue  # already extended by another peak of this section
                dev = abs(c.wavelength_m / float(np.median([x.wavelength_m for x in ch])) - 1.0)
                if dev <= tol and dev < best_dev:
                    best_dev, best_chain = dev, ch
            if best_chain is not None:
                best_chain.append(c)
            else:
                started.append([c])
        open_chains = alive + started
    chains = closed + open_chains

    findings: list[Finding] = []
    for ch in chains:
        if len(ch) >= settings.corrugation.min_sections:
            findings.extend(_patch_findings(ch, grid, section_samples, settings))
    return findings


def _envelope_cv(amp: FloatArray) -> float:
    """Robust coefficient of variation of a patch's amplitude about its linear trend.

    A corrugation (a sine, possibly growing along the patch) has a steady
    amplitude; a narrow band of random roughness has a Rayleigh-like one. Fewer
    than 5 points: 0 (too short to tell; the other tests decide).
    """
    if amp.size < 5:
        return 0.0
    t = np.arange(amp.size, dtype=np.float64)
    resid = amp - np.polyval(np.polyfit(t, amp, 1), t)
    # robust (MAD) spread: a squat or weld inside the patch lifts the amplitude over
    # a few wavelengths only and must not make the patch look random
    spread = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    centre = float(np.median(amp))
    return spread / centre if centre > 0 else math.inf


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of True."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _assemble(chain: list[CorrugationCandidate], q: int, attr: str) -> NDArray[np.generic]:
    """Join an envelope quantity over a chain: lead-in, the section cores, lead-out.

    The core of a skipped section comes from the previous section's envelope,
    which reaches half a section beyond its own section.
    """
    first: NDArray[np.generic] = getattr(chain[0].envelope, attr)
    last: NDArray[np.generic] = getattr(chain[-1].envelope, attr)
    parts = [first[: 3 * q]]
    prev: CorrugationCandidate | None = None
    for c in chain:
        if prev is not None and c.section == prev.section + 2:
            parts.append(getattr(prev.envelope, attr)[5 * q : 7 * q])
        parts.append(getattr(c.envelope, attr)[3 * q : 5 * q])
        prev = c
    parts.append(last[5 * q :])
    return np.concatenate(parts)


def _patch_findings(
    chain: list[CorrugationCandidate], grid: Grid, section_samples: int, settings: AnalysisSettings
) -> list[Finding]:
    env0 = chain[0].envelope
    if env0 is None or any(c.envelope is None for c in chain):
        raise RuntimeError("a chained corrugation candidate has no envelope (analyzer bug)")
    step = env0.step
    first = env0.first
    q = section_samples // 4 // step  # grid points per quarter section
    rms = _assemble(chain, q, "rms_m").astype(np.float64)
    ptp = _assemble(chain, q, "ptp_m").astype(np.float64)
    amp = _assemble(chain, q, "amplitude_m").astype(np.float64)
    ok = _assemble(chain, q, "ok").astype(bool) & np.isfinite(rms)
    ok_a = _assemble(chain, q, "ok_amplitude").astype(bool) & np.isfinite(amp)
    n_sections = chain[-1].section - chain[0].section + 1
    core = np.zeros(amp.size, dtype=bool)
    core[3 * q : 3 * q + 2 * q * n_sections] = True
    if not (core & ok_a).any():
        return []
    thr = settings.corrugation.envelope_threshold_rel * float(np.median(amp[core & ok_a]))
    above = ok_a & (amp >= thr)
    lam = float(np.median([c.wavelength_m for c in chain]))
    bi = band_of(lam, settings.bands)
    band = settings.bands[bi] if bi is not None else None
    win = band.window_m if band is not None else settings.bands[-1].window_m
    speeds = [c.speed_ms for c in chain if c.speed_ms is not None]
    speed = float(np.mean(speeds)) if speeds else None
    xs = grid.x0_m + grid.dx_m * (first + step * np.arange(amp.size, dtype=np.float64))
    out: list[Finding] = []
    for s0, s1 in _runs(ok_a):  # valid stretches: a patch never spans a gap
        runs = [(a, b) for a, b in _runs(above[s0:s1]) if core[s0 + a : s0 + b].any()]
        if not runs:
            continue
        i0 = s0 + runs[0][0]
        i1 = s0 + runs[-1][1] - 1
        # sub-grid ends: linear interpolation of the threshold crossing
        f0 = float(i0)
        if i0 - 1 >= s0 and amp[i0] > amp[i0 - 1]:
            f0 = i0 - float((amp[i0] - thr) / (amp[i0] - amp[i0 - 1]))
        f1 = float(i1)
        if i1 + 1 < s1 and amp[i1] > amp[i1 + 1]:
            f1 = i1 + float((amp[i1] - thr) / (amp[i1] - amp[i1 + 1]))
        x_a = grid.x(first + f0 * step)
        x_b = grid.x(first + f1 * step)
        if x_b - x_a < settings.corrugation.min_patch_length_m:
            continue
        inner = ok & (xs >= x_a + 0.5 * win) & (xs <= x_b - 0.5 * win)
        if inner.sum() < 3:
            inner = ok & (xs >= x_a) & (xs <= x_b)
        if not inner.any():
            continue
        if _envelope_cv(amp[inner & ok_a]) > settings.corrugation.envelope_cv_max:
            continue  # not persistent: a random-roughness peak, not corrugation
        ptp_m = float(np.median(ptp[inner]))
        rms_m = float(np.median(rms[inner]))
        c_a, c_b = grid.chainage(first + f0 * step), grid.chainage(first + f1 * step)
        sev: Severity = "low"
        if bi is not None:
            sev = severity_of(ptp_m, *settings.corrugation.severity_ptp_m[bi])
        out.append(
            Finding(
                rail=grid.rail,
                kind="corrugation",
                start_m=min(c_a, c_b),
                end_m=max(c_a, c_b),
                chainage_m=0.5 * (c_a + c_b),
                dominant_wavelength_m=lam,
                band=band.name if band is not None else None,
                peak_to_peak_um=ptp_m * M_TO_UM,
                rms_um=rms_m * M_TO_UM,
                depth_um=None,
                length_m=x_b - x_a,
                severity=sev,
                path_start_m=x_a,
                path_end_m=x_b,
                speed_ms=speed,
                count=len(chain),
            )
        )
    return out


# --------------------------------------------------------------------------- dips


@dataclass(frozen=True, eq=False)
class WheelEvidence:
    """Where the wheel lines were present: run samples of the sections' starts.

    Attributes
    ----------
    section_starts : ndarray of int
        Start sample of each valid section (rows of the wheel matrices).
    section_speed : list of float or None
    """

    section_starts: IntArray
    section_speed: list[float | None] = field(default_factory=list)


def wheel_findings(
    wheel: WheelContext | None,
    evidence: WheelEvidence,
    flat_dips: Sequence[DipCandidate],
    grid: Grid,
    section_samples: int,
    settings: AnalysisSettings,
) -> list[Finding]:
    """At most one "wheel" finding per run, from wheel lines and periodic dips."""
    spectral = wheel is not None and bool(wheel.lines.related.any())
    p_total = 0.0
    orders: tuple[int, ...] = ()
    lam: float | None = None
    starts: list[int] = []
    speeds: list[float] = []
    if spectral and wheel is not None:
        lines = wheel.lines
        rel = lines.related
        p_total = float(np.sum(lines.median_power_m2[rel]))
        orders = lines.related_orders
        strongest = int(np.argmax(np.where(rel, lines.median_power_m2, -1.0)))
        lam = float(lines.wavelength_m[strongest])
        cols = np.flatnonzero(rel)  # only the related lines' columns (read from the run's files)
        present: BoolArray = np.asarray(
            (np.asarray(wheel.power_m2[:, cols])
             > settings.wheel.snr_min * np.asarray(wheel.background_m2[:, cols])).any(axis=1),
            dtype=bool)
        starts = [int(s) for s in evidence.section_starts[present]]
        speeds = [
            s
            for s, p in zip(evidence.section_speed, list(present), strict=False)
            if p and s is not None
        ]
        if SQRT8 * math.sqrt(p_total) < settings.corrugation.min_ptp_m and not flat_dips:
            return []
    elif not flat_dips:
        return []
    lo_i: list[int] = []
    hi_i: list[int] = []
    if starts:
        lo_i.append(min(starts))
        hi_i.append(max(starts) + section_samples)
    if flat_dips:
        lo_i.append(min(d.shoulder_a for d in flat_dips))
        hi_i.append(max(d.shoulder_b for d in flat_dips))
        speeds.extend(d.speed_ms for d in flat_dips if d.speed_ms is not None)
        if lam is None and wheel is not None:
            lam = wheel.lines.circumference_m
    a, b = min(lo_i), max(hi_i)
    ca, cb = grid.chainage(a), grid.chainage(b)
    depth = float(np.median([d.depth_m for d in flat_dips])) if flat_dips else None
    bi = band_of(lam, settings.bands) if lam is not None else None
    sev: Severity = "low"
    ptp = SQRT8 * math.sqrt(p_total) if spectral else None
    if ptp is not None and bi is not None:
        sev = severity_of(ptp, *settings.corrugation.severity_ptp_m[bi])
    if depth is not None:
        sev_d = severity_of(depth, *settings.dips.severity_m)
        order = ("low", "medium", "high")
        sev = sev if order.index(sev) >= order.index(sev_d) else sev_d
    return [
        Finding(
            rail=grid.rail,
            kind="wheel",
            start_m=min(ca, cb),
            end_m=max(ca, cb),
            chainage_m=0.5 * (ca + cb),
            dominant_wavelength_m=lam,
            band=settings.bands[bi].name if bi is not None else None,
            peak_to_peak_um=None if ptp is None else ptp * M_TO_UM,
            rms_um=math.sqrt(p_total) * M_TO_UM if spectral else None,
            depth_um=None if depth is None else depth * M_TO_UM,
            length_m=grid.x(b) - grid.x(a),
            severity=sev,
            path_start_m=grid.x(a),
            path_end_m=grid.x(b),
            speed_ms=float(np.mean(speeds)) if speeds else None,
            harmonics=orders,
            count=len(flat_dips),
        )
    ]


def attribute_wheel_harmonics(
    findings: Sequence[Finding], circumference_m: float | None, settings: AnalysisSettings
) -> list[Finding]:
    """Move corrugation patches at a low wheel harmonic ``C/n`` into the wheel finding.

    Only when the run has a wheel finding (the wheel is known to be out of round):
    a weaker harmonic of it can stand out of the roughness over a short stretch and
    pass every corrugation test there. See ``AnalysisSettings.wheel.patch_max_order``.
    """
    wheel = [i for i, f in enumerate(findings) if f.kind == "wheel"]
    if not wheel or circumference_m is None:
        return list(findings)
    out: list[Finding] = []
    extra: set[int] = set()
    for f in findings:
        lam = f.dominant_wavelength_m
        if f.kind == "corrugation" and lam is not None and lam > 0:
            n = round(circumference_m / lam)
            if (1 <= n <= settings.wheel.patch_max_order
                    and abs(lam * n / circumference_m - 1.0) < settings.wheel.period_tol_rel):
                extra.add(n)
                continue
        out.append(f)
    if extra:
        k = next(i for i, f in enumerate(out) if f.kind == "wheel")
        out[k] = replace(out[k], harmonics=tuple(sorted(set(out[k].harmonics) | extra)))
    return out


def is_sleeper_passing(f: Finding, sleeper_spacing_m: float | None,
                       tolerance: float = 0.03) -> bool:
    """Whether a corrugation finding is the sleeper passing of a discretely supported
    track (sleeper spacing ``sleeper_spacing_m``; None: continuously supported).

    A periodic component at the support spacing: the stiffness varies from sleeper to
    sleeper and the continuous-beam inverse sees it as geometry. It is reported apart,
    not as rail corrugation. Only the fundamental, within ``tolerance``: a genuine
    corrugation at exactly the spacing would be hidden too; its halves and thirds —
    0.3 m, 0.2 m on 0.6 m sleepers — are real corrugation wavelengths and stay.
    """
    if f.kind != "corrugation" or f.dominant_wavelength_m is None or sleeper_spacing_m is None:
        return False
    return abs(f.dominant_wavelength_m / sleeper_spacing_m - 1.0) < tolerance
