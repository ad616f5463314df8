"""A run checked against a reference instrument (``corrmeas validate``).

The reference is a profile measured over the same stretch by a corrugation trolley (or
any instrument validated per EN 13231-3 Annex A), read from CSV by its header's units
(:func:`corrmeas.reporting.inputs.read_profiles`). It is aligned to the run's chainage
with an offset and a scale (:mod:`corrmeas.runs.refalign`), resampled onto the run's
1 mm grid, and both are compared on the stretch they share (samples usable in both,
within ``--from-m``/``--to-m``):

* **band RMS** of each band-filtered profile over the whole stretch (the analysis'
  own zero-phase band filters, :func:`corrmeas.analysis.bands.band_signals`), and the
  **median moving peak-to-peak** (its moving windows, :func:`~corrmeas.analysis.bands.
  band_traces`), per band 10–30, 30–100, 100–300, 300–1000 mm;
* the **EN 15610 1/3-octave levels** of both (spike removal, curvature processing,
  Method A with ``segment_m`` segments: :func:`corrmeas.standards.en15610.roughness_spectrum`)
  and their difference band by band;
* the **coherence** of the two profiles per band: ``γ² = |P_xy|²/(P_xx·P_yy)`` from
  Welch cross and auto spectra (Hann, ``segment_m`` segments, 50 % overlap, linear
  detrend) accumulated over every usable run of the stretch, averaged over the DFT
  lines in the band. 1 where the run reproduces the reference's shape, 0 where the
  two share nothing; it tells a band RMS that agrees by chance from one that agrees
  because the geometry does.

The verdict is EN 13231-3 Annex A's: an instrument's band RMS must lie within 1, 1
and 2 µm of the reference's in 10–30, 30–100 and 100–300 mm (the published trolley
validation read 5.9 / 10.5 / 25.8 µm against a calibration beam's 5.8 / 10.5 /
25.4 µm). The annex sets no tolerance for 300–1000 mm: that band is reported and
judged only against a tolerance the user gives. ``pass`` when every judged band is
within its tolerance.

Refused with one line (:class:`~corrmeas.errors.ConfigError`, exit 2): a reference
spacing coarser than a quarter of the shortest band's shortest wavelength (2.5 mm for
10 mm), a common stretch shorter than ``min_common_wavelengths`` (10) times the
longest band's longest wavelength, no clear correlation peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from corrmeas.analysis.bands import band_signals, band_traces
from corrmeas.analysis.profile import Profile
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.dynamics.discrete import BayMeanTable, median_speed_ms
from corrmeas.errors import ConfigError
from corrmeas.runs.refalign import (
    AlignSettings,
    ReferenceAlignment,
    align_reference,
    increasing,
    resample,
)

FloatArray = NDArray[np.float64]

#: EN 13231-3 Annex A: allowed difference of band RMS from the reference, m.
ANNEX_A_TOLERANCE_M: dict[str, float] = {"10-30mm": 1e-6, "30-100mm": 1e-6, "100-300mm": 2e-6}


@dataclass(frozen=True)
class ValidateSettings:
    """What ``validate`` compares and how.

    Attributes
    ----------
    tolerance_m : dict of str to float
        Allowed band-RMS difference per band name, m (Annex A's, and any the user adds
        or overrides).
    segment_m : float
        Segment of the 1/3-octave levels and of the coherence, m (4: a quarter of it is
        the longest band's 1 m).
    min_common_wavelengths : float
        The common stretch must be this many times the longest band's longest
        wavelength (10).
    min_samples_per_wavelength : float
        The reference spacing must hold the shortest band's shortest wavelength this
        many times (4).
    analysis : AnalysisSettings
        The bands, their filters and windows.
    align : AlignSettings
    """

    tolerance_m: dict[str, float] = field(default_factory=lambda: dict(ANNEX_A_TOLERANCE_M))
    segment_m: float = 4.0
    min_common_wavelengths: float = 10.0
    min_samples_per_wavelength: float = 4.0
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    align: AlignSettings = field(default_factory=AlignSettings)

    def __post_init__(self) -> None:
        names = {b.name for b in self.analysis.bands}
        for k, v in self.tolerance_m.items():
            if k not in names:
                raise ConfigError(f"tolerance for band {k!r}: no such band "
                                  f"(bands: {', '.join(sorted(names))})")
            if not math.isfinite(v) or v <= 0:
                raise ConfigError(f"tolerance for band {k!r} must be > 0, got {v!r}")

    @property
    def min_common_m(self) -> float:
        """Shortest common stretch, m."""
        return self.min_common_wavelengths * max(b.longest_m for b in self.analysis.bands)

    @property
    def max_reference_dx_m(self) -> float:
        """Coarsest reference spacing, m."""
        return min(b.shortest_m for b in self.analysis.bands) / self.min_samples_per_wavelength


@dataclass(frozen=True)
class BandComparison:
    """One band of the comparison (m at the interface; reports print µm).

    ``allowed_m`` and ``ok`` are None where no tolerance applies.
    """

    band: str
    rms_run_m: float
    rms_ref_m: float
    ptp_run_m: float
    ptp_ref_m: float
    coherence: float
    allowed_m: float | None
    ok: bool | None

    @property
    def diff_m(self) -> float:
        """Run minus reference band RMS, m."""
        return self.rms_run_m - self.rms_ref_m


@dataclass(frozen=True)
class ThirdOctaveComparison:
    """One 1/3-octave band: levels in dB re 1 µm (EN 15610)."""

    wavelength_m: float
    level_run_db: float
    level_ref_db: float
    coarse: bool
    support_excess_db: float = 0.0  # the sleeper-passing modulation taken out of the run's

    @property
    def diff_db(self) -> float:
        """Run minus reference, dB."""
        return self.level_run_db - self.level_ref_db


@dataclass(frozen=True, eq=False)
class Validation:
    """What ``validate`` found.

    Attributes
    ----------
    alignment : ReferenceAlignment
    start_m, end_m : float
        Run chainage of the common stretch.
    common_length_m : float
        Length usable in both, m.
    bands : list of BandComparison
    third_octave : list of ThirdOctaveComparison
    run, reference : Profile
        Both on the run's grid with chainage as path distance, usable only where both
        are (for the figure).
    settings : ValidateSettings
    """

    alignment: ReferenceAlignment
    start_m: float
    end_m: float
    common_length_m: float
    bands: list[BandComparison]
    third_octave: list[ThirdOctaveComparison]
    run: Profile
    reference: Profile
    settings: ValidateSettings

    @property
    def verdict(self) -> str:
        """``"pass"`` if every band with a tolerance is within it, else ``"fail"``."""
        return "fail" if any(b.ok is False for b in self.bands) else "pass"


def check_spacing(reference: Profile, settings: ValidateSettings, where: str) -> None:
    """Refuse a reference sampled too coarsely for the shortest band."""
    if reference.dx_m > settings.max_reference_dx_m * (1 + 1e-9):
        b = min(settings.analysis.bands, key=lambda b: b.shortest_m)
        raise ConfigError(
            f"{where}: reference spacing {reference.dx_m * 1e3:g} mm is too coarse for the "
            f"{b.name} band: at most {settings.max_reference_dx_m * 1e3:g} mm "
            f"({settings.min_samples_per_wavelength:g} samples per "
            f"{b.shortest_m * 1e3:g} mm wavelength)")


def _common(run: Profile, ref_h: FloatArray, ref_ok: NDArray[np.bool_], from_m: float | None,
            to_m: float | None) -> tuple[Profile, Profile]:
    """Both profiles cropped to the samples usable in both (and within from..to)."""
    c = run.x_m()
    mask = run.usable & ref_ok
    if from_m is not None:
        mask &= c >= from_m
    if to_m is not None:
        mask &= c <= to_m
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        empty = run.slice(0, 0)
        return empty, empty
    a, b = int(idx[0]), int(idx[-1]) + 1
    m = mask[a:b]
    h_run = np.where(m, run.height_m[a:b], np.nan)
    speed = None if run.speed_ms is None else run.speed_ms[a:b]
    p_run = Profile(run.rail, run.dx_m, float(c[a]), 0.0, 1, h_run, m.copy(), speed)
    p_ref = Profile(run.rail, run.dx_m, float(c[a]), 0.0, 1, np.where(m, ref_h[a:b], np.nan),
                    m.copy())
    return p_run, p_ref


def validate(run: Profile, reference: Profile, settings: ValidateSettings | None = None, *,
             from_m: float | None = None, to_m: float | None = None,
             where: str = "reference", support: BayMeanTable | None = None) -> Validation:
    """Align ``reference`` (its positions as path distance, increasing) to ``run`` (as the
    replay hands it over) and compare the two on the stretch they share. ``support``: the
    sleeper-passing modulation excess the run's label states
    (:func:`corrmeas.dynamics.discrete.support_table`), taken out of the run's 1/3-octave
    levels at its median speed as every output of the run does.

    Raises
    ------
    ConfigError
        See the module docstring.
    """
    s = settings or ValidateSettings()
    check_spacing(reference, s, where)
    _check_length(float(reference.usable.sum() * reference.dx_m), s, where, "the reference holds")
    run_inc = increasing(run)
    if from_m is not None or to_m is not None:
        lo = -math.inf if from_m is None else from_m - s.align.max_lag_m
        hi = math.inf if to_m is None else to_m + s.align.max_lag_m
        c = run_inc.x_m()
        keep = np.flatnonzero((c >= lo) & (c <= hi))
        if keep.size == 0:
            raise ConfigError(f"--from-m/--to-m: the run has no geometry between "
                              f"{from_m} and {to_m} m")
        run_inc = run_inc.slice(int(keep[0]), int(keep[-1]) + 1)
    _check_overlap(reference, run_inc, s, where)
    mapping = align_reference(reference, run_inc, s.align)
    ref_h, ref_ok = resample(reference, run_inc.x_m(), mapping)
    p_run, p_ref = _common(run_inc, ref_h, ref_ok, from_m, to_m)
    length = float(p_run.usable.sum() * p_run.dx_m)
    _check_length(length, s, where, "the common stretch is")
    bands = compare_bands(p_run, p_ref, s)
    thirds = compare_third_octaves(p_run, p_ref, s, support)
    end = p_run.x0_m + (p_run.n_samples - 1) * p_run.dx_m
    return Validation(mapping, p_run.x0_m, end, length, bands, thirds, p_run, p_ref, s)


def _check_length(length_m: float, s: ValidateSettings, where: str, what: str) -> None:
    if length_m < s.min_common_m:
        raise ConfigError(
            f"{where}: {what} {length_m:.1f} m, too short for the "
            f"{max(s.analysis.bands, key=lambda b: b.longest_m).name} band "
            f"(at least {s.min_common_m:g} m)")


def _check_overlap(reference: Profile, run: Profile, s: ValidateSettings, where: str) -> None:
    """Refuse a reference whose positions lie nowhere near the run's chainage."""
    r0, r1 = reference.x0_m, reference.x0_m + reference.length_m
    c0, c1 = run.x0_m, run.x0_m + run.length_m
    lag = s.align.max_lag_m + s.align.max_scale_error * reference.length_m
    if r1 + lag < c0 or r0 - lag > c1:
        raise ConfigError(
            f"{where}: its positions {r0:.3f}–{r1:.3f} m lie more than {lag:g} m outside the "
            f"run's chainage {c0:.3f}–{c1:.3f} m; give --ref-start-m (the chainage the "
            "reference starts at) or a larger --max-lag-m")


def _band_rms(p: Profile, s: AnalysisSettings) -> FloatArray:
    y, ok = band_signals(p, s)
    return np.sqrt(np.array([np.mean(y[b][ok[b]] ** 2) if ok[b].any() else np.nan
                             for b in range(y.shape[0])]))


def _median_ptp(p: Profile, s: AnalysisSettings) -> FloatArray:
    tr = band_traces(p, s)
    return np.array([np.median(tr.ptp_m[b][tr.valid[b]]) if tr.valid[b].any() else np.nan
                     for b in range(len(tr.bands))])


def compare_bands(run: Profile, ref: Profile, s: ValidateSettings) -> list[BandComparison]:
    """Band RMS, median moving p-p and coherence of both, with the verdict per band."""
    a = s.analysis
    rms_run, rms_ref = _band_rms(run, a), _band_rms(ref, a)
    ptp_run, ptp_ref = _median_ptp(run, a), _median_ptp(ref, a)
    coh = band_coherence(run, ref, s)
    out = []
    for i, b in enumerate(a.bands):
        tol = s.tolerance_m.get(b.name)
        diff = float(rms_run[i] - rms_ref[i])
        ok = None if tol is None or not math.isfinite(diff) else bool(abs(diff) <= tol)
        out.append(BandComparison(b.name, float(rms_run[i]), float(rms_ref[i]),
                                  float(ptp_run[i]), float(ptp_ref[i]), float(coh[i]), tol, ok))
    return out


def band_coherence(run: Profile, ref: Profile, s: ValidateSettings) -> FloatArray:
    """Magnitude-squared coherence of the two profiles averaged over each band's lines
    (Welch, accumulated over the usable runs; NaN if no run holds a segment)."""
    from corrmeas.standards.en15610 import valid_runs

    dx = run.dx_m
    n = round(s.segment_m / dx)
    ok = run.usable & ref.usable
    pxy: NDArray[np.complex128] | None = None
    pxx = pyy = np.zeros(0)
    k = np.zeros(0)
    for a, b in valid_runs(ok):
        if b - a < n:
            continue
        x, y = run.height_m[a:b], ref.height_m[a:b]
        w = (b - a - n) // (n // 2) + 1  # segments: weight of this run
        kw = {"fs": 1.0 / dx, "nperseg": n, "detrend": "linear", "window": "hann"}
        k, cxy = signal.csd(x, y, **kw)
        _, cxx = signal.welch(x, **kw)
        _, cyy = signal.welch(y, **kw)
        if pxy is None:
            pxy, pxx, pyy = w * cxy, w * cxx, w * cyy
        else:
            pxy, pxx, pyy = pxy + w * cxy, pxx + w * cxx, pyy + w * cyy
    nb = len(s.analysis.bands)
    if pxy is None:
        return np.full(nb, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.abs(pxy) ** 2 / (pxx * pyy)
    out = np.full(nb, np.nan)
    for i, band in enumerate(s.analysis.bands):
        sel = (k >= band.k_lo) & (k <= band.k_hi) & np.isfinite(g)
        if sel.any():
            out[i] = float(np.mean(g[sel]))
    return out


def compare_third_octaves(run: Profile, ref: Profile, s: ValidateSettings,
                          support: BayMeanTable | None = None
                          ) -> list[ThirdOctaveComparison]:
    """EN 15610 levels of both over the bands' wavelength range (the run's with the
    ``support`` modulation excess taken out)."""
    from corrmeas.standards.en15610 import roughness_spectrum

    lo = min(b.shortest_m for b in s.analysis.bands)
    hi = min(max(b.longest_m for b in s.analysis.bands), s.segment_m / 4.0)
    kw = {"segment_m": s.segment_m, "shortest_m": lo, "longest_m": hi}
    lr, _ = roughness_spectrum(run.height_m, run.dx_m, valid=run.usable, **kw)
    lf, _ = roughness_spectrum(ref.height_m, ref.dx_m, valid=ref.usable, **kw)
    speed = median_speed_ms(run.speed_ms, run.usable)
    excess = (support.band_excess_db(lr.wavelength_m, speed) if support and speed
              else np.zeros(lr.level_db.size))
    return [ThirdOctaveComparison(float(w), float(a - e), float(b), bool(c), float(e))
            for w, a, b, c, e in zip(lr.nominal_wavelength_m, lr.level_db, lf.level_db,
                                     lr.coarse, excess, strict=True)]
