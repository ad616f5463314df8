"""A track model from a hammer test: the double beam fitted to the rail's point inertance.

Esveld (1997) section 3.6 fits a single degree of freedom to the inertance of a piece of
embedded rail (:func:`corrmeas.dynamics.hammer.fit_sdof`). On real track the rail is a
beam on pads, sleepers and ballast, and the inertance of a hit on the rail head shows
that structure: the whole track bouncing on the ballast (50–150 Hz on ballasted track),
the rail on its pads (300–1000 Hz), and above both the free rail. The measurement needs
exactly the model that describes it — the double beam of eqs. 2.35–2.39 — so that is
what is fitted here.

Model
-----
The measured H1 inertance ``A/F`` (acceleration per force at the hit) is
``s²·H_r(s)`` with the double beam's point receptance (eq. 2.35)::

    H_r = 1 / (8·EI·β³),   β⁴ = (k_t(s) + m1·s²) / (4·EI)
    k_t = A·B / (A + B),   A = k1 + c1·s,   B = m2·s² + k2 + c2·s      (eqs. 2.37–2.39)

evaluated at ``s = i·ω + 1/τ``: the exponential window of :func:`inertance_h1`
multiplies force and response alike, so the windowed records are related by the
inertance in the shifted plane, and the window's added damping drops out exactly.

Fit
---
The rail's EI and mass per metre m1, the sleeper mass per metre m2 and the sleeper
spacing come from a base track (a preset or a track TOML); the pad and foundation
stiffness and damping (k1, c1, k2, c2) are fitted — any subset, or m2 too. The misfit is
the complex logarithm of the inertance ratio, ``ln(H_model/H1)`` (log magnitude and
phase, real and imaginary parts), weighted by ``√γ²``, over the frequencies of the
coherent band (γ² ≥ ``coherence_min``) inside ``band``, minimised over the logarithms of
the parameters by :func:`scipy.optimize.least_squares` from the base values and from
factors of 0.5 and 2 of the stiffnesses (the least cost wins). The logarithm weighs a
decade of inertance the same everywhere, so the low-frequency bounce, where the
inertance is small, counts as much as the pad resonance.

Uncertainty: the covariance of the log parameters is ``s²·(JᵀJ)⁻¹`` at the solution,
``s²`` the residual variance; its square roots are relative standard uncertainties. A
parameter whose uncertainty exceeds ``IDENTIFIABLE_REL`` is not identified by the data:
it is reported as such, fixed at the base value and the others are fitted again.

A fit that does not describe the data raises :class:`~corrmeas.errors.FitError` (exit
code 3) with one line instead of returning parameters: fewer than ``MIN_POINTS``
coherent points, no resonance in the coherent band, a residual above ``MAX_RESIDUAL``.

Discretely supported rail: between sleepers the rail has its pinned–pinned resonance
(about 1 kHz for 0.6 m), which no continuous beam has. The default band therefore ends at
0.6 × the Euler pinned–pinned frequency of the base's spacing (750 Hz for UIC 54 on
0.6 m), where the continuous double beam describes a hit at mid-span or above a sleeper.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from corrmeas.dynamics.beam import DoubleBeam, point_receptance
from corrmeas.dynamics.hammer import MAX_RESIDUAL, InertanceEstimate, has_resonance
from corrmeas.dynamics.presets import TrackModel
from corrmeas.errors import ConfigError, FitError

FITTABLE = ("k1", "c1", "k2", "c2", "m2")
"""Double-beam parameters the fit may adjust (EI and m1 are the rail's, from the base)."""
DEFAULT_FIT = ("k1", "c1", "k2", "c2")
MIN_POINTS = 12
"""Least number of coherent points in the band."""
IDENTIFIABLE_REL = 0.10
"""Greatest relative standard uncertainty of a parameter the data identify."""
COHERENCE_MIN = 0.9
DEFAULT_BAND_HZ = (20.0, 2000.0)
PINNED_PINNED_FRACTION = 0.6

_PARTNER = {"k1": "c1", "k2": "c2"}
PARAMETER_NAMES = {"k1": "pad stiffness", "c1": "pad damping", "k2": "foundation stiffness",
                   "c2": "foundation damping", "m2": "sleeper mass"}
_UNITS = {"k1": "N/m²", "c1": "N·s/m²", "k2": "N/m²", "c2": "N·s/m²", "m2": "kg/m"}


def pinned_pinned_hz(beam: DoubleBeam, spacing_m: float) -> float:
    """Euler pinned–pinned frequency of a rail span ``spacing_m``, Hz: (π/d)²·√(EI/m1)/2π."""
    return (math.pi / spacing_m) ** 2 * math.sqrt(beam.EI / beam.m1) / (2.0 * math.pi)


def double_beam_inertance(beam: DoubleBeam, freq_hz: NDArray[np.float64],
                          shift: float | NDArray[np.float64] = 0.0) -> NDArray[np.complex128]:
    """Point inertance ``s²·H_r(s)`` of the double beam at ``s = i·2πf + shift``, 1/kg.

    With ``shift = 0`` this is ``−ω²·``:meth:`DoubleBeam.receptance`.
    """
    s = 2j * np.pi * np.asarray(freq_hz, dtype=np.float64) + shift
    a = beam.k1 + beam.c1 * s
    b = beam.m2 * s**2 + beam.k2 + beam.c2 * s
    k_dyn = a * b / (a + b) + beam.m1 * s**2
    return np.asarray(s**2 * point_receptance(beam.EI, k_dyn), dtype=np.complex128)


@dataclass(frozen=True)
class DoubleBeamFit:
    """A double beam fitted to a hammer test's inertance.

    Attributes
    ----------
    beam : DoubleBeam
        The fitted beam (base values where a parameter was not fitted or not identified).
    base : TrackModel
        The base track (rail, sleeper mass and spacing).
    fitted : tuple of str
        The parameters the data identify, fitted.
    not_identified : dict of str to float
        Parameters asked for but not identified, with the relative uncertainty the fit
        gave them (kept at the base value).
    uncertainty_rel : dict of str to float
        Relative standard uncertainty of each fitted parameter.
    residual : float
        Coherence-weighted relative RMS misfit, ``sqrt(Σγ²|H_model − H1|²/Σγ²|H1|²)``.
    band_hz : (float, float)
        Lowest and highest frequency fitted, Hz.
    n_points : int
        Frequencies fitted.
    """

    beam: DoubleBeam
    base: TrackModel
    fitted: tuple[str, ...]
    not_identified: dict[str, float]
    uncertainty_rel: dict[str, float]
    residual: float
    band_hz: tuple[float, float]
    n_points: int

    def value(self, name: str) -> float:
        """A parameter of the fitted beam by name (``k1``, ``c1``, …)."""
        return float(getattr(self.beam, name))


def _selection(est: InertanceEstimate, band: tuple[float, float], coherence_min: float
               ) -> NDArray[np.bool_]:
    f, h, coh = est.freq_hz, est.h1, est.coherence
    lo, hi = band
    ok = np.isfinite(h) & np.isfinite(coh) & (f >= lo) & (f <= hi) & (f > 0.0) & (np.abs(h) > 0)
    return np.asarray(ok & (coh >= coherence_min), dtype=bool)


def _check_resonance(h: NDArray[np.complex128], band: str) -> None:
    if not has_resonance(h):
        raise FitError(f"no resonance in the coherent band {band}: the response never lags "
                       "the force by 90°, so the data identify no track dynamics")


def default_band(base: TrackModel) -> tuple[float, float]:
    """The default fit band: 20 Hz up to 2 kHz, for discrete support at most
    0.6 × the pinned–pinned frequency of the base's sleeper spacing."""
    lo, hi = DEFAULT_BAND_HZ
    if base.sleeper_spacing_m is not None:
        hi = min(hi, PINNED_PINNED_FRACTION * pinned_pinned_hz(base.double, base.sleeper_spacing_m))
    return lo, hi


def fit_double_beam(
    est: InertanceEstimate | Sequence[InertanceEstimate],
    base: TrackModel,
    *,
    fit: Sequence[str] = DEFAULT_FIT,
    band: tuple[float, float] | None = None,
    coherence_min: float = COHERENCE_MIN,
) -> DoubleBeamFit:
    """Fit the double beam's pad and foundation parameters to a measured inertance.

    Parameters
    ----------
    est : InertanceEstimate or sequence of them
        From :func:`~corrmeas.dynamics.hammer.inertance_h1` (its exponential window is
        taken into account). Several tests of one track (on a discretely supported rail:
        hits at mid-span and above a sleeper) are fitted together: the continuous beam
        between them.
    base : TrackModel
        Rail EI and m1, sleeper mass m2 (unless fitted) and spacing, and the start values.
    fit : sequence of str
        Parameters to fit, of :data:`FITTABLE`.
    band : (float, float), optional
        Frequencies to fit, Hz; default :func:`default_band`.
    coherence_min : float
        Least coherence of a frequency that is fitted (0.9).

    Raises
    ------
    FitError
        Too few coherent points, no resonance in the coherent band, or a residual above
        :data:`MAX_RESIDUAL` (the message says which).
    ConfigError
        An unknown parameter name or a bad band.
    """
    names = tuple(dict.fromkeys(fit))
    bad = [n for n in names if n not in FITTABLE]
    if bad or not names:
        raise ConfigError(f"cannot fit {', '.join(bad) or 'nothing'}: choose from "
                          f"{', '.join(FITTABLE)}")
    lo, hi = band if band is not None else default_band(base)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise ConfigError(f"fit band must be 0 < low < high Hz, got ({lo}, {hi})")
    where = f"{lo:.0f}–{hi:.0f} Hz"
    parts: list[_Part] = []
    for e in [est] if isinstance(est, InertanceEstimate) else list(est):
        sel = _selection(e, (lo, hi), coherence_min)
        if int(sel.sum()) < MIN_POINTS:
            raise FitError(f"only {int(sel.sum())} frequencies in {where} have coherence >= "
                           f"{coherence_min}; need >= {MIN_POINTS}")
        _check_resonance(e.h1[sel], f"{e.freq_hz[sel][0]:.0f}–{e.freq_hz[sel][-1]:.0f} Hz")
        parts.append((e.freq_hz[sel], e.h1[sel], e.coherence[sel],
                      np.full(int(sel.sum()), e.shift)))
    if not parts:
        raise ConfigError("fit_double_beam needs at least one inertance estimate")
    f, h, coh, shift_a = (np.concatenate(x) for x in zip(*parts, strict=True))
    w = np.sqrt(coh)
    log_h = np.log(h)

    def residuals(beam: DoubleBeam) -> NDArray[np.float64]:
        d = np.log(double_beam_inertance(beam, f, shift_a)) - log_h
        d.imag = (d.imag + np.pi) % (2.0 * np.pi) - np.pi  # phase difference within ±π
        return np.concatenate((w * d.real, w * d.imag))

    beam, names, rel, not_identified = fit_identified(
        base.double, names, residuals, nothing=f"the data in {where} identify no parameter")
    residual = _residual(beam, parts)
    if residual > MAX_RESIDUAL:
        hint = ("; on sleepers, give a test at mid-span and one above a sleeper"
                if base.sleeper_spacing_m is not None and len(parts) == 1 else "")
        raise FitError(f"fit residual {residual:.0%} exceeds {MAX_RESIDUAL:.0%}: the double "
                       f"beam does not describe the inertance in {where}{hint}")
    return DoubleBeamFit(beam, base, names, not_identified, rel, residual,
                         (float(f.min()), float(f.max())), int(f.size))


_Part = tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.float64],
              NDArray[np.float64]]
"""One test's fitted points: frequency, H1, coherence, window shift."""


def _residual(beam: DoubleBeam, parts: list[_Part]) -> float:
    """Coherence-weighted relative RMS misfit, ``sqrt(Σγ²|H_model − H1|²/Σγ²|H1|²)``.

    Several tests (the positions along a bay of a discretely supported rail) are averaged
    first, at the frequencies they share: the continuous beam describes the bay's mean, not
    each point of it (between mid-span and a sleeper the inertances differ by more than
    the fit tolerance near the pad resonance)."""
    if len(parts) > 1:
        common = parts[0][0]
        for p in parts[1:]:
            common = np.intersect1d(common, p[0])
        if common.size >= MIN_POINTS and all(np.all(p[3] == parts[0][3][0]) for p in parts):
            rows = [np.searchsorted(p[0], common) for p in parts]
            h = np.mean([p[1][r] for p, r in zip(parts, rows, strict=True)], axis=0)
            coh = np.min([p[2][r] for p, r in zip(parts, rows, strict=True)], axis=0)
            parts = [(common, h, coh, np.full(common.size, parts[0][3][0]))]
    num = den = 0.0
    for f, h, coh, shift in parts:
        model = double_beam_inertance(beam, f, shift)
        num += float(np.sum(coh * np.abs(model - h) ** 2))
        den += float(np.sum(coh * np.abs(h) ** 2))
    return math.sqrt(num / den)


Residuals = Callable[[DoubleBeam], NDArray[np.float64]]
"""A fit's residual vector for a candidate beam."""


def least_squares_beam(start: DoubleBeam, names: tuple[str, ...], residuals: Residuals, *,
                       span: float | None = None, max_nfev: int = 2000
                       ) -> tuple[DoubleBeam, dict[str, float]]:
    """Least squares over the logs of ``names`` (within ``span`` of the start, default a
    factor 100) from several starts (:func:`_starts`); the best beam and the relative
    standard uncertainties ``sqrt(diag(s²·(JᵀJ)⁻¹))`` of its parameters."""
    span = _SPAN if span is None else span

    def beam_of(theta: NDArray[np.float64]) -> DoubleBeam:
        return replace(start, **{n: float(math.exp(t)) for n, t in zip(names, theta, strict=True)})

    def fun(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return residuals(beam_of(theta))

    theta0 = np.log([getattr(start, n) for n in names])
    best: optimize.OptimizeResult | None = None
    for scale in _starts(names):
        try:
            r = optimize.least_squares(fun, theta0 + np.log(scale), method="trf",
                                       bounds=(theta0 - span, theta0 + span), max_nfev=max_nfev)
        except (ValueError, FloatingPointError):  # pragma: no cover - a start that diverged
            continue
        if np.all(np.isfinite(r.x)) and (best is None or r.cost < best.cost):
            best = r
    if best is None:  # pragma: no cover - every start failed
        raise FitError("the double-beam fit did not converge from any start")
    n_res, p = best.fun.size, len(names)
    s2 = 2.0 * float(best.cost) / max(n_res - p, 1)
    try:
        cov = s2 * np.linalg.inv(best.jac.T @ best.jac)
        rel = {n: float(math.sqrt(max(cov[i, i], 0.0))) for i, n in enumerate(names)}
    except np.linalg.LinAlgError:
        rel = dict.fromkeys(names, math.inf)
    return beam_of(best.x), rel


def fit_identified(base: DoubleBeam, names: tuple[str, ...], residuals: Residuals, *,
                   nothing: str, span: float | None = None, max_nfev: int = 2000
                   ) -> tuple[DoubleBeam, tuple[str, ...], dict[str, float], dict[str, float]]:
    """:func:`least_squares_beam`, then while a parameter's uncertainty exceeds
    :data:`IDENTIFIABLE_REL`: the worst one is not identified — kept at ``base``, with its
    layer's damping when it is a stiffness — and the rest is fitted again. Returns the
    beam, the identified names, their uncertainties and the not identified ones (with the
    uncertainty they had); raises FitError(``nothing`` + the uncertainties) if none is."""
    not_identified: dict[str, float] = {}
    beam, rel = least_squares_beam(base, names, residuals, span=span, max_nfev=max_nfev)
    weak = {n: r for n, r in rel.items() if not r <= IDENTIFIABLE_REL}
    while weak:
        worst = max(weak, key=lambda n: weak[n])
        drop = {worst} | ({_PARTNER[worst]} if worst in _PARTNER else set())
        for n in drop & set(names):
            not_identified[n] = rel[n]
        names = tuple(n for n in names if n not in drop)
        if not names:
            raise FitError(nothing + " (uncertainties " + ", ".join(
                f"{n} {r:.0%}" for n, r in not_identified.items()) + ")")
        beam, rel = least_squares_beam(replace(beam, **{n: getattr(base, n) for n in drop}),
                                       names, residuals, span=span, max_nfev=max_nfev)
        weak = {n: r for n, r in rel.items() if not r <= IDENTIFIABLE_REL}
    return beam, names, rel, not_identified


_SPAN = math.log(100.0)  # the fit stays within 1/100 … 100 × the base values


def _starts(names: tuple[str, ...]) -> list[NDArray[np.float64]]:
    """Start factors: the base, and the stiffnesses halved and doubled (each, both)."""
    out = [np.ones(len(names))]
    stiff = [i for i, n in enumerate(names) if n in ("k1", "k2")]
    for a in (0.5, 2.0):
        for b in (0.5, 2.0) if len(stiff) > 1 else (1.0,):
            s = np.ones(len(names))
            if stiff:
                s[stiff[0]] = a
            if len(stiff) > 1:
                s[stiff[1]] = b
            out.append(s)
    return out


def format_double_beam_fit(fit: DoubleBeamFit) -> str:
    """The summary ``corrmeas hammer --model double-beam`` prints."""
    lines = [f"double beam fitted to {fit.n_points} frequencies, "
             f"{fit.band_hz[0]:.0f}–{fit.band_hz[1]:.0f} Hz (base {fit.base.name})"]
    for n in FITTABLE:
        v = fit.value(n)
        if n in fit.fitted:
            ratio = v / float(getattr(fit.base.double, n))
            lines.append(f"  {PARAMETER_NAMES[n]:<21} {n} = {v:.4g} {_UNITS[n]}  "
                         f"± {fit.uncertainty_rel[n]:.1%}  ({ratio:.2f} × base)")
        elif n in fit.not_identified:
            lines.append(f"  {PARAMETER_NAMES[n]:<21} {n} = {v:.4g} {_UNITS[n]}  not identified "
                         f"(± {fit.not_identified[n]:.0%}): kept at the base value")
    lines.append(f"  residual {fit.residual:.2%} (coherence-weighted RMS)")
    return "\n".join(lines)


def track_toml(fit: DoubleBeamFit, *, name: str, provenance: str,
               how: str | None = None) -> str:
    """A complete track TOML in the presets' schema (``[track] model`` and
    ``[[track.section]] model`` accept it as it is) for the fitted beam.

    The single beam (used only where a configuration asks for it) is the base's with its
    stiffness and damping scaled as the foundation's were; ``provenance`` (source file,
    hash, date, band, residual) goes into ``source`` and the header comment; ``how`` says
    how the parameters were found (default: the hammer fit's band and residual).
    """
    b, base = fit.beam, fit.base
    sb = base.single
    ks, cs = b.k2 / base.double.k2, (b.c2 / base.double.c2 if base.double.c2 else 1.0)

    def q(text: str) -> str:
        return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'

    how = how or (f"fitted to a hammer test by corrmeas (double beam, {fit.n_points} "
                  f"frequencies {fit.band_hz[0]:.0f}–{fit.band_hz[1]:.0f} Hz, residual "
                  f"{fit.residual:.2%})")
    lines = [
        f"# Track model {how}.",
        f"# {provenance}",
        "# Fitted (relative standard uncertainty): " + (", ".join(
            f"{n} ± {fit.uncertainty_rel[n]:.1%}" for n in fit.fitted) or "none"),
    ]
    if fit.not_identified:
        lines.append("# Not identified, kept at the base value: " + ", ".join(
            f"{n} (± {r:.0%})" for n, r in fit.not_identified.items()))
    lines += [
        f"name = {q(name)}",
        f"description = {q(base.description + '; pad and foundation ' + how.split(' (')[0])}",
        f"source = {q(provenance)}",
    ]
    if base.sleeper_spacing_m is not None:
        lines.append(f"sleeper_spacing_m = {base.sleeper_spacing_m!r}")
    lines += [
        "",
        "[rail]",
        f"EI_Nm2 = {b.EI!r}",
        "",
        "[single_beam]                          # the base's, stiffness and damping scaled as "
        "the foundation's",
        f"mass_kg_per_m = {sb.m!r}",
        f"stiffness_N_per_m2 = {sb.k * ks!r}",
        f"damping_Ns_per_m2 = {sb.c * cs!r}",
        "",
        "[double_beam]",
        f"rail_mass_kg_per_m = {b.m1!r}",
        f"sleeper_mass_kg_per_m = {b.m2!r}",
        f"pad_stiffness_N_per_m2 = {b.k1!r}",
        f"pad_damping_Ns_per_m2 = {b.c1!r}",
        f"foundation_stiffness_N_per_m2 = {b.k2!r}",
        f"foundation_damping_Ns_per_m2 = {b.c2!r}",
    ]
    return "\n".join(lines) + "\n"
