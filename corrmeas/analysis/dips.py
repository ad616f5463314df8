"""Isolated dips: welds, joints and squats (detection, straight-edge measurement, kind).

A morphological closing with a 2 m flat element bridges every dip shorter than 2 m;
where the closing lies above the profile by more than ``dips.min_depth_m`` and by more
than ``dips.relative_factor`` × the local equivalent p-p (2√2 × median moving RMS over
10 m) there is a dip. It is measured straight-edge style (the bitangent across it: the
shoulders, the depth below it, the length between the shoulders) and is a squat if
shorter than ``dips.squat_max_length_m``, else a weld, or a joint if the rail ends meeting
at its bottom differ in height. Inside corrugation the corrugation is nulled first
(its period's moving mean, or the sine fitted beside the dip), and a dip below the
threshold that stands out of the corrugation's troughs, or hides in them (found with the
corrugation notched out), is examined with it nulled.
The rules and their measured accuracy: ``docs/analysis.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from corrmeas.analysis.bands import support_ok, window_sum
from corrmeas.analysis.model import M_TO_UM, SQRT8, DipCandidate, Finding, Kind, severity_of
from corrmeas.analysis.profile import Grid
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.spectrum import interpolate_line

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


def dip_margin(settings: AnalysisSettings, dx_m: float) -> int:
    """Samples of context :func:`detect_dips` needs either side of its core."""
    n_close = round(settings.dips.closing_m / dx_m)
    ref = round((0.5 * settings.dips.reference_span_m + settings.dips.reference_window_m) / dx_m)
    return int(max(2 * n_close + 2, ref + 2))


def _odd(n: float) -> int:
    return round(n) // 2 * 2 + 1


def _support_everywhere(valid: BoolArray, reach: int) -> BoolArray:
    """``support_ok(valid, arange(n), reach, reach)``: no unusable sample within ±reach."""
    n = valid.size
    out = np.zeros(n, dtype=bool)
    if n < 2 * reach + 1:
        return out
    if valid.all():
        out[reach : n - reach] = True
        return out
    bad = np.concatenate(([0], np.cumsum(~valid, dtype=np.int64)))
    out[reach : n - reach] = bad[2 * reach + 1 :] - bad[: n - 2 * reach] == 0
    return out


def _run_maxima(D: FloatArray, where: IntArray, n: int) -> tuple[FloatArray, IntArray] | None:
    """Maximum of ``D`` over each run of consecutive indices in ``where`` and its position.

    What ``ndimage.maximum``/``maximum_position`` give for the labels of the mask that
    is True at ``where`` (sorted; 1-D: a label is a run), without sorting the whole
    array; if a run's maximum is not unique, ``ndimage`` itself decides. None if
    ``where`` is empty.
    """
    if where.size == 0:
        return None
    new_run = np.concatenate(([True], np.diff(where) != 1))
    first = np.flatnonzero(new_run)
    vals = D[where]
    dmax = np.maximum.reduceat(vals, first)
    run = np.cumsum(new_run) - 1
    at_max = vals == dmax[run]
    if np.bincount(run[at_max], minlength=first.size).max() != 1:
        mask = np.zeros(n, dtype=bool)
        mask[where] = True
        labels, n_lab = ndimage.label(mask)
        lab_idx = np.arange(1, n_lab + 1)
        dmax = np.asarray(ndimage.maximum(D, labels, lab_idx), dtype=np.float64)
        pos = [p[0] for p in ndimage.maximum_position(D, labels, lab_idx)]
        return dmax, np.array(pos, dtype=np.intp)
    return np.asarray(dmax, dtype=np.float64), np.asarray(where[at_max], dtype=np.intp)


def _sliding_extreme(x: FloatArray, size: int, op: np.ufunc) -> FloatArray:
    """``op`` (maximum or minimum) over ``x[i : i + size]`` for each full window.

    By doubling (windows of 1, 2, 4, … samples, then two overlapping ones) in two
    reused buffers: exact, and faster than ``ndimage`` for the 2 m element.
    """
    length = x.size
    a = np.array(x, dtype=np.float64)
    b = np.empty(length)
    cur, nxt = a, b
    m = length
    span = 1
    while 2 * span <= size:
        op(cur[: m - span], cur[span:m], out=nxt[: m - span])
        m -= span
        span *= 2
        cur, nxt = nxt, cur
    rest = size - span
    if rest:
        op(cur[: m - rest], cur[rest:m], out=nxt[: m - rest])
        m -= rest
        cur = nxt
    return cur[:m]


def _pad_nearest(x: FloatArray, r: int) -> FloatArray:
    out = np.empty(x.size + 2 * r)
    out[:r] = x[0]
    out[r : r + x.size] = x
    out[r + x.size :] = x[-1]
    return out


def _depth_under_closing(h: FloatArray, size: int, threshold: float) -> FloatArray:
    """``grey_closing(h) − h`` (flat element of ``size`` samples, edges "nearest") where it
    matters.

    Exact wherever it can reach ``threshold``; elsewhere an upper bound below the
    threshold. So every comparison of the result with a level ≥ ``threshold`` (the dip
    detector makes no other) comes out as with the exact depth, while the closing is
    computed only around what may be a dip:

    * a bound per tile of samples: the closing never exceeds the dilation, and the
      dilation over a tile never exceeds the maximum of the tiles its windows touch;
    * where that bound reaches the threshold, the exact dilation and erosion of those
      stretches (by doubling, exact) — or of everything when that is most of it.
    """
    n = h.size
    if size % 2 != 1 or n == 0 or not np.isfinite(h).all():
        return np.asarray(ndimage.grey_closing(h, size=size, mode="nearest") - h)
    r = size // 2
    T = _DIP_TILE
    starts = np.arange(0, n, T)
    t_max = np.maximum.reduceat(h, starts)
    t_min = np.minimum.reduceat(h, starts)
    k = -(-r // T) + 1  # tiles either side that a window of a tile's samples can touch
    padded = np.concatenate((np.full(k, t_max[0]), t_max, np.full(k, t_max[-1])))
    upper = _sliding_extreme(padded, 2 * k + 1, np.maximum)  # ≥ the dilation in the tile
    maybe = upper - t_min >= threshold
    D = np.repeat(upper, T)[:n] - h  # ≥ the depth; < threshold outside `maybe` tiles
    if not maybe.any():
        return D
    # stretches of `maybe` tiles; those closer than two elements share one computation
    edges = np.diff(np.concatenate(([0], maybe.view(np.int8), [0])))
    run_a = np.flatnonzero(edges == 1) * T
    run_b = np.minimum(np.flatnonzero(edges == -1) * T, n)
    first = np.concatenate(([True], run_a[1:] - run_b[:-1] > 2 * size))
    last = np.concatenate((first[1:], [True]))
    stretches = list(zip(run_a[first].tolist(), run_b[last].tolist(), strict=True))
    hp = _pad_nearest(h, r)  # dilation of sample j: max(hp[j : j + size])
    if sum(b - a for a, b in stretches) > n // 2:
        dil = _sliding_extreme(hp, size, np.maximum)
        closing = _sliding_extreme(_pad_nearest(dil, r), size, np.minimum)
        return np.asarray(closing - h)
    dil_0 = float(np.max(hp[:size]))  # the dilation at the ends: the erosion's padding
    dil_n = float(np.max(hp[n - 1 : n - 1 + size]))
    for a, b in stretches:
        j0, j1 = max(a - r, 0), min(b + r, n)  # the dilation needed for closing[a:b]
        dil = _sliding_extreme(hp[j0 : j1 + size - 1], size, np.maximum)
        ext = np.concatenate((np.full(j0 - (a - r), dil_0), dil, np.full(b + r - j1, dil_n)))
        D[a:b] = _sliding_extreme(ext, size, np.minimum) - h[a:b]
    return D


_DIP_TILE = 512
"""Tile length (samples) of the dip detector's bound on the depth."""


def _nanmedian(x: FloatArray) -> float:
    """``np.nanmedian`` of a short 1-D array (NaN if all NaN), as numpy computes it."""
    v = np.sort(x[~np.isnan(x)])
    if v.size == 0:
        return math.nan
    h = v.size // 2
    lo = h if v.size % 2 else h - 1
    return float((v[lo] + v[h]) / 2.0)


def detect_dips(
    height_m: FloatArray,
    valid: BoolArray,
    dx_m: float,
    core: tuple[int, int],
    offset: int,
    settings: AnalysisSettings,
    speed_ms: FloatArray | None = None,
) -> list[DipCandidate]:
    """Find and measure the isolated dips whose deepest point lies in ``core``.

    Parameters
    ----------
    height_m, valid : ndarray
        A segment of the profile with at least :func:`dip_margin` samples of
        context either side of ``core``.
    dx_m : float
    core : (int, int)
        Segment index range ``[lo, hi)`` owned by this call.
    offset : int
        Run sample of segment index 0 (added to the returned indices).
    settings : AnalysisSettings
    speed_ms : ndarray, optional

    Returns
    -------
    list of DipCandidate
    """
    n = height_m.size
    if not valid.any():  # a gap: nothing to find (and nothing to compute)
        return []
    h0 = np.where(valid, height_m, 0.0)
    n_close = _odd(settings.dips.closing_m / dx_m)
    half_c = n_close // 2
    D = _depth_under_closing(h0, n_close, 0.5 * settings.dips.min_depth_m)
    # where the mask "closing support usable and depth ≥ half the least depth" is True
    where = np.flatnonzero(D >= 0.5 * settings.dips.min_depth_m)
    where = where[_support_everywhere(valid, 2 * half_c)[where]]
    found = _run_maxima(D, where, n)
    if found is None:
        return []
    all_dmax, all_pos = found
    keep = (all_dmax >= settings.dips.min_depth_m) & (all_pos >= core[0]) & (all_pos < core[1])
    near = round(_STANDOUT_NEAR_M / dx_m)  # the troughs around a maximum
    # in corrugation, dips hidden in a trough's closing (on a crest, as deep as the p-p)
    hidden = _hidden_in_corrugation(h0, valid, all_pos, all_dmax, core, n_close, near,
                                    settings)
    if not keep.any() and hidden.size == 0:
        return []
    pos = np.concatenate((all_pos[keep], hidden))
    dmax = np.concatenate((all_dmax[keep], D[hidden]))
    forced = np.concatenate((np.zeros(int(keep.sum()), dtype=bool), np.ones(hidden.size, bool)))
    ref = _local_reference(h0, valid, pos, dx_m, settings)
    thr = np.maximum(settings.dips.min_depth_m, settings.dips.relative_factor * SQRT8 * ref)
    seg = _Segment(height_m, valid, D, dx_m, round(0.5 * settings.dips.max_length_m / dx_m),
                   2 * half_c, settings)
    # below the threshold: in corrugation (whose troughs raise the reference) a dip that
    # stands out from the troughs around it is examined with the sine nulled
    examine = (_stands_out_of_troughs(all_dmax, all_pos, dmax, pos, near) | forced).tolist()
    out: list[DipCandidate] = []
    hidden_out: list[DipCandidate] = []
    for p, dm, r, t, ex, hid in zip(pos.tolist(), dmax.tolist(), ref.tolist(), thr.tolist(),
                                    examine, forced.tolist(), strict=True):
        if not math.isfinite(r):
            continue
        if dm < t and not ex:  # (t ≥ the least depth: a hidden dip's may lie below it)
            continue
        m = _measure(seg, p, dm, t)
        if m is None:
            continue
        a, b, q, depth, rise = m
        spd = None
        if speed_ms is not None and math.isfinite(float(speed_ms[q])):
            spd = float(speed_ms[q])
        (hidden_out if hid else out).append(
            DipCandidate(q + offset, depth, a + offset, b + offset, r, spd, rise))
    # a hidden dip only adds to what the closing's maxima found, never replaces it
    return out + [d for d in hidden_out if not any(
        d.shoulder_a <= o.shoulder_b and o.shoulder_a <= d.shoulder_b for o in out)]


def _local_reference(h0: FloatArray, valid: BoolArray, pos: IntArray, dx_m: float,
                     settings: AnalysisSettings) -> FloatArray:
    """Per dip at ``pos``, the local reference: the median over ``dips.reference_span_m`` of
    the moving RMS over ``dips.reference_window_m`` (output grid every 0.1 m), computed only
    on the grid points the dips' spans need (NaN where none is usable)."""
    n = h0.size
    n_win = _odd(settings.dips.reference_window_m / dx_m)
    r_step = max(1, round(0.1 / dx_m))
    n_g = -(-n // r_step)  # grid points g = 0, r_step, 2·r_step, … < n
    hw = n_win // 2
    half_span = max(1, round(0.5 * settings.dips.reference_span_m / dx_m / r_step))
    centre = np.clip(np.round(pos / r_step).astype(np.intp), 0, n_g - 1)
    need = np.zeros(n_g, dtype=bool)
    for c in centre.tolist():
        need[max(c - half_span, 0) : c + half_span + 1] = True
    rms_g = np.full(n_g, np.nan)
    # points whose window lies inside the segment (the others are never usable)
    k_in = np.arange(-(-hw // r_step), (n - 1 - hw) // r_step + 1)
    need[: max(int(k_in[0]) if k_in.size else n_g, 0)] = False
    need[int(k_in[-1]) + 1 if k_in.size else 0 :] = False
    edges = np.diff(np.concatenate(([0], need.view(np.int8), [0])))
    for k0, k1 in zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(),
                      strict=True):
        g = np.arange(k0, k1, dtype=np.intp) * r_step
        first, count = k0 * r_step - hw, k1 - k0
        m1 = window_sum(h0, first, r_step, count, n_win) / n_win
        m2 = window_sum(h0 * h0, first, r_step, count, n_win) / n_win
        g_ok = support_ok(valid, g, hw, hw)
        rms_g[k0:k1] = np.where(g_ok, np.sqrt(np.maximum(m2 - m1 * m1, 0.0)), np.nan)
    return np.array(
        [_nanmedian(rms_g[max(c - half_span, 0) : c + half_span + 1]) for c in centre.tolist()]
    )


@dataclass(frozen=True, eq=False)
class _Segment:
    """What measuring a dip needs of the segment :func:`detect_dips` examines."""

    height_m: FloatArray
    valid: BoolArray
    depth_m: FloatArray  # below the closing
    dx_m: float
    max_half: int  # half the longest dip, samples
    span: int  # the closing's support, samples
    settings: AnalysisSettings


def _measure(seg: _Segment, p: int, dm: float, t: float
             ) -> tuple[int, int, int, float, float] | None:
    """Measure the dip whose closing depth ``dm`` peaks at ``p``, against the threshold
    ``t``: shoulders ``a``, ``b``, deepest point ``q``, depth and rail-end rise; None if it
    is not a dip (too long, or below the threshold once the corrugation is nulled)."""
    height_m, valid, dx_m, max_half, s = seg.height_m, seg.valid, seg.dx_m, seg.max_half, \
        seg.settings
    cand = _straight_edge(height_m, valid, seg.depth_m, p, dm, max_half, seg.span, dx_m)
    if cand is None:
        return None
    a, b, q, depth = cand
    if (b - a) * dx_m > s.dips.max_length_m:
        return None
    below = dm < t or depth < t
    # the rise between rail ends: at 20 mm; in corrugation on the rail with the sine
    # fitted beside the dip taken away, else at the corrugation's period (where the
    # corrugation reads zero, but a dip a few periods long does not)
    period = _corrugation_period(height_m, valid, a, b, dx_m)
    rise_on: FloatArray = height_m
    lo = max(p - max_half - period, 0)
    hi = min(p + max_half + period + 1, height_m.size)
    if period and not below and (b - a) * dx_m >= s.dips.squat_max_length_m \
            and b - a >= _NULL_PERIODS * period and valid[lo:hi].all():
        # a weld-length dip many periods long: its depth with the corrugation nulled
        # by its period's moving mean (which takes < 5 % of the dip)
        hs = height_m.copy()
        hs[lo:hi] = _moving_mean(height_m[lo:hi], period)
        nulled = _straight_edge(hs, valid, seg.depth_m, p, dm, max_half, seg.span, dx_m)
        if nulled is not None:
            a, b, q, depth = nulled
        fit = _sine_nulled(height_m, valid, a, b, period, dx_m)
        if fit is not None:
            rise_on, period = fit[0], 0
    elif period:
        # a shorter one (a squat, a short weld; the moving mean would take it too), or
        # one below the threshold: the sine fitted to the rail beside it is taken away
        fit = _sine_nulled(height_m, valid, a, b, period, dx_m)
        if fit is None:
            if below:
                return None
        else:
            least = s.dips.min_depth_m  # below it: a trough of the corrugation
            if below:  # the threshold's rule, on what the fit leaves beside the dip
                least = max(least, s.dips.relative_factor * SQRT8 * fit[1])
            nulled = _straight_edge_nulled(fit[0], valid, seg.depth_m, p, dm, max_half,
                                           seg.span, dx_m)
            if nulled is None or nulled[3] < least:
                return None
            a, b, q, depth = nulled
            rise_on, period = fit[0], 0
    elif below:
        return None
    return a, b, q, depth, _rail_end_rise(rise_on, valid, a, b, q, dx_m, period or None)


#: Scales (m) at which :func:`_corrugation_period` looks for a periodic component beside a
#: dip: 20–120 mm in 4 % steps (a null within 2 % of the period leaves < 1 % of it).
_NULL_SCALES_M = tuple(0.02 * 1.04**i for i in range(46))
_NULL_BESIDE_M = 0.5  # rail either side of the dip's shoulders that is examined
_NULL_LEVEL_M = 25e-6  # least rise there (at the worst scale) worth nulling
_NULL_DEPTH = 0.3  # the null must take the rise below this share of the largest
_NULL_PERIODS = 6  # least dip length, in periods, whose depth is measured nulled


def _beside(v: BoolArray, a: int, b: int, dx_m: float) -> int:
    """Samples of rail examined either side of the dip ``[a, b]`` (``_NULL_BESIDE_M``), or
    0 if they reach beyond the segment or hold an unusable sample."""
    m = round(_NULL_BESIDE_M / dx_m)
    if a - m < 0 or b + m + 1 > v.size or not (v[a - m : a].all() and v[b + 1 : b + m + 1].all()):
        return 0
    return m


def _rise_profile(h: FloatArray, s: int) -> FloatArray:
    """The change over ``s`` samples from each sample, less the mean change of the ``s``
    samples before and after (zero for a line and a parabola; a step of height H reads H;
    a sine of period P reads 4·A·sin³(π·s/P): zero at s = P)."""
    r = h[s:] - h[:-s]
    return np.asarray(r[s:-s] - 0.5 * (r[: -2 * s] + r[2 * s :]))


def _step_profile(h: FloatArray, s: int) -> FloatArray:
    """The change over ``s`` samples from each sample, less what the changes over ``s``
    at ±s and ±2s predict there (the quadratic through those four): zero for a
    polynomial up to the fourth degree, a sharp step of height H still reads H.

    Where :func:`_rise_profile` cancels only a parabola, a smooth dip a few times ``s``
    long reads a rise: a raised cosine of length ℓ and depth d reads 2·d·sin³(π·s/ℓ),
    0.3 × d at ℓ = 0.1 m and s = 20 mm, which the joint rule took for a step.
    """
    r = h[s:] - h[:-s]
    m = r.size - 4 * s
    if m <= 0:
        return np.zeros(0)
    near = r[s : s + m] + r[3 * s : 3 * s + m]
    far = r[:m] + r[4 * s : 4 * s + m]
    return np.asarray(r[2 * s : 2 * s + m] - (4.0 * near - far) / 6.0)


def _corrugation_period(h: FloatArray, v: BoolArray, a: int, b: int, dx_m: float) -> int:
    """The period (samples) of a corrugation on the rail beside the dip ``[a, b]``, 0 if
    there is none to null.

    On ``_NULL_BESIDE_M`` either side of the shoulders, the rise (:func:`_rise_profile`)
    is taken at each scale s of ``_NULL_SCALES_M``.
    A periodic component of period P reads 4·A·sin³(π·s/P): up to its p-p × 2 between
    the multiples of P, zero at them. So there is one to null if the rise reaches
    ``_NULL_LEVEL_M`` at some scale and falls below ``_NULL_DEPTH`` of that at an inner
    local minimum; then the shortest scale within 1.5× of the deepest null is P (or a
    multiple of it, which nulls it as well). Broadband roughness rises steadily with s
    and has no such null.
    """
    m = _beside(v, a, b, dx_m)
    if not m:
        return 0
    beside = (h[a - m : a], h[b + 1 : b + m + 1])
    scales = [s for s in sorted({max(round(x / dx_m), 1) for x in _NULL_SCALES_M})
              if 3 * s + 1 < m]
    if len(scales) < 3:
        return 0
    lv = np.array([max(float(np.max(np.abs(_rise_profile(x, s)))) for x in beside)
                   for s in scales])
    top = float(lv.max())
    if top < _NULL_LEVEL_M:
        return 0
    inner = [i for i in range(1, lv.size - 1) if lv[i] <= lv[i - 1] and lv[i] <= lv[i + 1]]
    if not inner:
        return 0
    best = float(min(lv[i] for i in inner))
    if best > _NULL_DEPTH * top:
        return 0  # no clear period: random roughness, not corrugation
    return next(s for s, x in zip(scales, lv.tolist(), strict=True) if x <= 1.5 * best)


#: A closing maximum below the detection threshold is examined (in corrugation, with the
#: sine nulled) if it is this many times the median of the others within _STANDOUT_NEAR_M.
_STANDOUT = 1.2
_STANDOUT_NEAR_M = 0.5
_TROUGHS_MIN = 6
_SINE_SEARCH_REL = 0.15  # the period is refined within ±15 % of the scale found
_SINE_FIT_MIN = 0.8  # least share of the rail's variance beside the dip the sine explains


def _stands_out_of_troughs(all_dmax: FloatArray, all_pos: IntArray, dmax: FloatArray,
                           pos: IntArray, near: int) -> BoolArray:
    """For each closing maximum ``(pos, dmax)``: whether the others within ``near``
    samples (at least ``_TROUGHS_MIN - 1``) fall at a steady spacing, as the troughs of a
    corrugation do (≥ 60 % of the pairs of consecutive gaps within a ratio of 1.5, where
    random gaps give ~20 %; the dip itself spoils two or three), and it is ``_STANDOUT`` ×
    their mean depth.

    ``all_pos`` (sorted) and ``all_dmax``: every maximum; vectorised (on rough rail
    thousands of maxima per kilometre lie below the threshold).
    """
    lo, hi, steady = _steady_troughs(all_pos, pos, near)
    csum = np.concatenate(([0.0], np.cumsum(all_dmax)))
    others = (csum[hi] - csum[lo] - dmax) / np.maximum(hi - lo - 1, 1)
    return np.asarray(steady & (dmax >= _STANDOUT * others))


def _hidden_in_corrugation(h: FloatArray, v: BoolArray, all_pos: IntArray,
                           all_dmax: FloatArray, core: tuple[int, int], n_close: int,
                           near: int, settings: AnalysisSettings) -> IntArray:
    """Where a dip may hide in corrugation: positions in ``core`` to examine with the
    sine nulled although no closing maximum stands out there.

    A dip on a crest as deep as the corrugation's p-p reaches down to the troughs; its
    depth under the closing runs into the next trough's and no maximum marks it. Along
    each stretch of closing maxima at a steady spacing P (:func:`_steady_troughs`), the
    corrugation (P and its 2nd and 3rd harmonics, ±8 %) is notched out of the profile,
    and the maxima of the depth
    under the closing of what is left that exceed its own threshold (the usual rule on
    its RMS) are returned. They are only candidates: the sine-nulled measurement decides.
    """
    none = np.zeros(0, dtype=np.intp)
    if all_pos.size < 3 * _TROUGHS_MIN:
        return none
    idx = np.flatnonzero(_steady_troughs(all_pos, all_pos, near)[2])
    if idx.size < 2 * _TROUGHS_MIN:
        return none
    gaps = np.diff(all_pos)
    out: list[int] = []
    # stretches of steady maxima, broken where the spacing jumps (a gap, the patch's end)
    brk = np.flatnonzero(np.diff(idx) > 2) + 1
    for run in np.split(idx, brk):
        if run.size < 2 * _TROUGHS_MIN:
            continue
        P = float(np.median(gaps[run[0] : run[-1]]))
        a = int(all_pos[run[0]]) - round(P)
        b = int(all_pos[run[-1]]) + round(P) + 1
        lo, hi = max(a, core[0] - n_close), min(b, core[1] + n_close)
        if hi - lo < 20 * P or not v[lo:hi].all():
            continue
        nfft = hi - lo
        # the straight line through the stretch's ends' means taken away (the FFT's
        # circular ends), then the corrugation's lines; few temporaries (the stretch can
        # be a whole block)
        m = max(nfft // 20, 1)
        y0, y1 = float(np.mean(h[lo : lo + m])), float(np.mean(h[hi - m : hi]))
        seg = np.linspace(y0, y1, nfft)
        np.subtract(h[lo:hi], seg, out=seg)
        X = np.fft.rfft(seg)
        del seg
        for order in (1, 2, 3):
            f = order / P * nfft  # line of the harmonic
            X[max(math.floor(0.92 * f) + 1, 1) : math.ceil(1.08 * f)] = 0.0
        # and the waves longer than the closing element: no dip it finds is that long, but
        # they raise the RMS (through the independent tier, λ > 2 m carried 82 % of what the
        # notch left in 150 µm p-p corrugation: a 60 µm squat's 59 µm stayed below 65 µm)
        X[: math.ceil(nfft / n_close)] = 0.0
        r = np.fft.irfft(X, nfft)
        del X
        size = min(n_close, _odd(0.5 * nfft))
        Dr = ndimage.grey_closing(r, size=size, mode="nearest")
        Dr -= r
        rms = float(np.sqrt(np.mean(r * r)))
        thr = max(settings.dips.min_depth_m, settings.dips.relative_factor * SQRT8 * rms)
        found = _run_maxima(Dr, np.flatnonzero(Dr >= thr), Dr.size)
        if found is None:  # nothing reaches it
            continue
        for q in (found[1] + lo).tolist():
            if core[0] <= q < core[1] and a + round(2 * P) <= q < b - round(2 * P):
                out.append(int(q))
    return np.asarray(sorted(set(out)), dtype=np.intp)


def _steady_troughs(all_pos: IntArray, pos: IntArray,
                    near: int) -> tuple[IntArray, IntArray, BoolArray]:
    """For each position of ``pos``: the range ``[lo, hi)`` of the maxima ``all_pos``
    (sorted) within ``near`` samples of it, and whether they (at least ``_TROUGHS_MIN``)
    fall at a steady spacing, as the troughs of a corrugation do: ≥ 60 % of the pairs of
    consecutive gaps within a ratio of 1.5 (random gaps give ~20 %)."""
    lo = np.searchsorted(all_pos, pos - near)
    hi = np.searchsorted(all_pos, pos + near, side="right")
    cnt = hi - lo
    gaps = np.diff(all_pos).astype(np.float64)
    if gaps.size < 2:
        return lo, hi, np.zeros(pos.size, dtype=bool)
    ratio = gaps[1:] / gaps[:-1]
    steady = np.concatenate(([0], np.cumsum((ratio >= 2.0 / 3.0) & (ratio <= 1.5))))
    pairs = np.maximum(cnt - 2, 0)  # pairs (i, i+1, i+2) inside [lo, hi): i = lo … hi − 3
    last = steady.size - 1  # (lo may be the last maximum: then no pair, frac 0)
    frac = (steady[np.minimum(lo + pairs, last)] - steady[np.minimum(lo, last)]) / np.maximum(
        pairs, 1)
    return lo, hi, np.asarray((cnt >= _TROUGHS_MIN) & (frac >= 0.6))


def _sine_nulled(h: FloatArray, v: BoolArray, a: int, b: int, period: int,
                 dx_m: float) -> tuple[FloatArray, float] | None:
    """``h`` less the corrugation fitted on the rail beside the dip ``[a, b]``, and the
    RMS of what the fit leaves there; None if there is no steady sine to take away.

    On ``_NULL_BESIDE_M`` either side of the shoulders (the dip itself left out), a sine
    of period P and its second harmonic, over a straight line, are fitted by least squares
    for P within ±``_SINE_SEARCH_REL`` of ``period``: from where the periodogram of the
    rail beside the dip peaks in that range (:func:`_periodogram_period`), in 0.5 % steps
    within ±2 % of it, then 0.05 % steps around the best. The periodic part of the best fit
    is subtracted from ``[a − m, b + m]``. The two sides are fitted together, so the phase
    is carried across the dip: 0.05 % in P is a hundredth of a period over 20 periods.
    None if the fit explains less than
    ``_SINE_FIT_MIN`` of the variance beside the dip (not a steady corrugation there).
    """
    m = _beside(v, a, b, dx_m)
    if not m:
        return None
    t = np.concatenate((np.arange(a - m, a), np.arange(b + 1, b + m + 1))).astype(np.float64)
    y = h[t.astype(np.intp)]
    tc = t - 0.5 * (a + b)
    base = np.column_stack((np.ones_like(tc), tc / m))
    detrended = y - base @ np.linalg.lstsq(base, y, rcond=None)[0]
    var = float(np.var(detrended))
    if var <= 0.0:
        return None

    def fit(P: float) -> tuple[float, NDArray[np.float64]]:
        w = 2.0 * np.pi * tc / P
        A = np.column_stack((base, np.cos(w), np.sin(w), np.cos(2 * w), np.sin(2 * w)))
        coef = np.asarray(np.linalg.lstsq(A, y, rcond=None)[0], dtype=np.float64)
        return float(np.mean((y - A @ coef) ** 2)), coef

    def best(grid: NDArray[np.float64]) -> float:
        return float(grid[int(np.argmin(_sine_residuals(tc, base.T, y, grid)))])

    # where to look: the strongest line of the rail beside the dip within the search
    # range (its periodogram, zero-padded; for one steady sine the least-squares period
    # is where the periodogram peaks), then the fit's own residual within ±2 % of it
    P = _periodogram_period((t - t[0]).astype(np.intp), detrended,
                            period * (1.0 - _SINE_SEARCH_REL), period * (1.0 + _SINE_SEARCH_REL))
    P = best(P * (1.0 + np.arange(-0.02, 0.02 + 1e-9, 0.005)))
    P = best(P * (1.0 + np.arange(-0.005, 0.005 + 1e-9, 0.0005)))
    res, coef = fit(P)
    if res > (1.0 - _SINE_FIT_MIN) * var:
        return None
    out = np.array(h, dtype=np.float64)
    x = np.arange(a - m, b + m + 1, dtype=np.float64) - 0.5 * (a + b)
    w = 2.0 * np.pi * x / P
    out[a - m : b + m + 1] -= (coef[2] * np.cos(w) + coef[3] * np.sin(w)
                               + coef[4] * np.cos(2 * w) + coef[5] * np.sin(2 * w))
    return out, math.sqrt(res)


def _periodogram_period(idx: IntArray, y: FloatArray, p_lo: float, p_hi: float) -> float:
    """The period P (samples) between ``p_lo`` and ``p_hi`` at which the periodogram of
    ``y`` (at samples ``idx`` ≥ 0, two stretches either side of a dip) peaks at P or at
    P/2 (the fit's second harmonic: a corrugation period found twice too long is nulled
    by it), interpolated between its lines; zero-padded to 16 × the span, so lines lie
    ≤ 1/16 of the resolution apart."""
    span = int(idx[-1]) + 1
    nfft = 1 << math.ceil(math.log2(16 * span))
    x = np.zeros(nfft)
    x[idx] = y
    pw = np.abs(np.fft.rfft(x)) ** 2
    best_k, best_p, harmonic = 0, -1.0, 1
    for order in (1, 2):
        k_lo = max(math.floor(order * nfft / p_hi), 1)
        k_hi = min(math.ceil(order * nfft / p_lo), pw.size - 2)
        if k_hi < k_lo:
            continue
        k = k_lo + int(np.argmax(pw[k_lo : k_hi + 1]))
        if float(pw[k]) > best_p:
            best_k, best_p, harmonic = k, float(pw[k]), order
    # the line interpolated as the section spectra's peaks are (log-parabola, ±½ line)
    return harmonic * nfft / interpolate_line(pw, best_k, pw.size, 1.0, float(best_k))


def _sine_residuals(tc: FloatArray, base: FloatArray, y: FloatArray,
                    periods: FloatArray) -> FloatArray:
    """Mean square residual of the least-squares fit of ``base`` (rows) plus a sine of
    each period and its second harmonic to ``y`` at ``tc``, for all periods at once.

    By the normal equations (the columns are well conditioned: a line over ±1 and unit
    sines); the search needs only which period fits best, the chosen one is fitted again
    by ``lstsq``. A third of the time of one ``lstsq`` per period.
    """
    nb = base.shape[0]
    A = np.empty((periods.size, nb + 4, tc.size))
    A[:, :nb] = base
    w = (2.0 * np.pi / periods)[:, None] * tc
    c = np.cos(w, out=A[:, nb])
    s = np.sin(w, out=A[:, nb + 1])
    np.multiply(c, c, out=A[:, nb + 2])
    A[:, nb + 2] *= 2.0
    A[:, nb + 2] -= 1.0  # cos 2w
    np.multiply(s, c, out=A[:, nb + 3])
    A[:, nb + 3] *= 2.0  # sin 2w
    G = A @ A.transpose(0, 2, 1)
    b = A @ y
    coef = np.linalg.solve(G, b[..., None])[..., 0]
    return np.asarray((float(y @ y) - np.sum(coef * b, axis=1)) / tc.size)


def _moving_mean(x: FloatArray, length: int) -> FloatArray:
    """Centred mean over ``length`` samples (ends: the nearest full window's); a sine
    of period ``length`` (and its harmonics) is removed exactly."""
    if length <= 1 or x.size < length:
        return x.copy()
    c = np.concatenate(([0.0], np.cumsum(x)))
    m = (c[length:] - c[:-length]) / length  # mean of x[i : i + length]
    lead = (length - 1) // 2
    out = np.empty(x.size)
    out[lead : lead + m.size] = m
    out[:lead] = m[0]
    out[lead + m.size :] = m[-1]
    return out


def _straight_edge(
    h: FloatArray,
    v: BoolArray,
    D: FloatArray,
    p: int,
    dmax: float,
    max_half: int,
    reach: int,
    dx_m: float,
) -> tuple[int, int, int, float] | None:
    """The straight edge across the dip at ``p``: shoulders ``a < b``, deepest point ``q``
    and the depth below the edge; None if the rail it needs holds an unusable sample.

    The shoulders are sought within 1.5 × the dip's width at half ``dmax`` of ``D``
    (the depth below the closing) either side of ``p``, at most ``max_half`` and
    ¾ × ``reach``.
    """
    lo, hi = max(p - max_half, 0), min(p + max_half + 1, h.size)
    return _bitangent(h, v, p, _width_at(D[lo:hi], p - lo, 0.5 * dmax), max_half, reach)


def _width_at(depth: FloatArray, k: int, level: float) -> int:
    """Width (samples) of the dip at ``k`` of ``depth`` at ``level``: from the last sample
    before ``k`` shallower than it to the first after (the window's ends if none)."""
    below = np.flatnonzero(depth[:k] < level)
    left = int(below[-1]) if below.size else 0
    below = np.flatnonzero(depth[k + 1 :] < level)
    right = k + 1 + int(below[0]) if below.size else depth.size - 1
    return right - left


def _bitangent(h: FloatArray, v: BoolArray, p: int, width: int, max_half: int,
               reach: int) -> tuple[int, int, int, float] | None:
    """:func:`_straight_edge` for a dip ``width`` samples wide at half its depth."""
    n = h.size
    w = int(min(max(round(1.5 * width), 3), max_half, reach * 3 // 4))
    L = np.arange(max(p - w, 0), p, dtype=np.intp)
    R = np.arange(p + 1, min(p + w + 1, n), dtype=np.intp)
    if L.size == 0 or R.size == 0 or not (v[L].all() and v[R].all()):
        return None
    a = int(L[np.argmax(h[L])])
    b = int(R[np.argmax(h[R])])
    for _ in range(50):
        b_new = int(R[np.argmax((h[R] - h[a]) / (R - a))])
        a_new = int(L[np.argmax((h[L] - h[b_new]) / (b_new - L))])
        if a_new == a and b_new == b:
            break
        a, b = a_new, b_new
    t = np.arange(a, b + 1)
    chord = h[a] + (h[b] - h[a]) * (t - a) / (b - a)
    dev = chord - h[a : b + 1]
    j = int(np.argmax(dev))
    q = a + j
    depth = float(dev[j])
    # (no step from the levels beyond the shoulders: see _rail_end_rise)
    return a, b, q, depth


def _straight_edge_nulled(h: FloatArray, v: BoolArray, D: FloatArray, p: int, dmax: float,
                          max_half: int, reach: int,
                          dx_m: float) -> tuple[int, int, int, float] | None:
    """:func:`_straight_edge` on a profile with the corrugation nulled around ``p``.

    ``D`` (the closing of the profile as it was) makes the dip as wide as the
    corrugation's troughs beside it, and the shoulders then rest on what the null left
    of the crests far out. So after a first straight edge the width at half depth is
    taken again below that edge on the nulled profile, and the edge laid once more
    within 1.5 × it.
    """
    first = _straight_edge(h, v, D, p, dmax, max_half, reach, dx_m)
    if first is None:
        return None
    a, b, q, depth = first
    lo, hi = max(q - max_half, 0), min(q + max_half + 1, h.size)
    t = np.arange(lo, hi)
    dev = h[a] + (h[b] - h[a]) * (t - a) / (b - a) - h[lo:hi]
    second = _bitangent(h, v, q, _width_at(dev, q - lo, 0.5 * depth), max_half, reach)
    return first if second is None else second


def _rail_end_rise(h: FloatArray, v: BoolArray, a: int, b: int, q: int, dx_m: float,
                   s: int | None = None) -> float:
    """:attr:`DipCandidate.rise_m`: near the deepest point, the largest change over
    ``s`` samples (default 20 mm) beyond what the changes over ``s`` beside it predict
    (:func:`_step_profile`).

    The rail ends of a joint meet at the bottom of its dip, rarely at one height; a
    weld's dip is smooth there (the prediction cancels polynomials to the fourth
    degree). Measured on the profile as it is: a 20 mm change
    lies far above the geometry filter's high-pass. In corrugation ``h`` has the sine
    taken away; where none could be fitted ``s`` is the corrugation's period
    (:func:`_corrugation_period`), at which a sine reads zero and a step still reads its
    height.
    """
    s20 = max(round(0.02 / dx_m), 1)
    s = s20 if s is None else s
    w = max(2 * s20, round(0.1 * (b - a)))
    if s == s20:
        lo, hi = max(q - w - 2 * s, a), min(q + w + 2 * s, b) + 1
    else:  # a longer scale reaches beyond short shoulders: the rail there is needed
        lo, hi = max(q - w - 2 * s, 0), min(q + w + 2 * s, h.size - 1) + 1
    if hi - lo <= 5 * s or not v[lo:hi].all():
        return math.nan
    return float(np.max(np.abs(_step_profile(h[lo:hi], s))))


def dip_kind(d: DipCandidate, dx_m: float, settings: AnalysisSettings) -> Kind:
    """Squat if short, joint if weld-length with a step between the rail ends at its
    bottom (:attr:`DipCandidate.rise_m`), else weld."""
    if d.length_m(dx_m) < settings.dips.squat_max_length_m:
        return "squat"
    if math.isfinite(d.rise_m) and d.rise_m >= max(
        settings.dips.joint_min_step_m, settings.dips.joint_step_rel * d.depth_m
    ):
        return "joint"
    return "weld"


def merge_dips(dips: Sequence[DipCandidate]) -> list[DipCandidate]:
    """Sort by position and keep the deepest of dips whose shoulders overlap."""
    out: list[DipCandidate] = []
    for d in sorted(dips, key=lambda d: (d.shoulder_a, d.index)):
        if out and d.shoulder_a < out[-1].shoulder_b:
            if d.depth_m > out[-1].depth_m:
                out[-1] = d
            continue
        out.append(d)
    return out


def periodic_dips(
    dips: Sequence[DipCandidate],
    dx_m: float,
    circumference_m: float | None,
    settings: AnalysisSettings,
) -> BoolArray:
    """Which dips repeat one or two circumferences apart (the impacts of a wheel flat).

    Returns all False unless at least ``wheel.min_dips`` dips are periodic.
    """
    n = len(dips)
    flags = np.zeros(n, dtype=bool)
    if circumference_m is None or n < 2:
        return flags
    x = np.array([d.index for d in dips], dtype=np.float64) * dx_m
    for m in (1, 2):
        tol = settings.wheel.period_tol_rel * m * circumference_m
        target = x + m * circumference_m
        j = np.searchsorted(x, target - tol)
        hit = (j < n) & (np.abs(x[np.minimum(j, n - 1)] - target) <= tol)
        flags |= hit
        flags[j[hit]] = True
    if flags.sum() < settings.wheel.min_dips:
        flags[:] = False
    return flags


def dip_findings(
    dips: Sequence[DipCandidate], grid: Grid, settings: AnalysisSettings
) -> list[Finding]:
    """Findings of kind squat, weld or joint."""
    out: list[Finding] = []
    for d in dips:
        kind = dip_kind(d, grid.dx_m, settings)
        ca, cb = grid.chainage(d.shoulder_a), grid.chainage(d.shoulder_b)
        out.append(
            Finding(
                rail=grid.rail,
                kind=kind,
                start_m=min(ca, cb),
                end_m=max(ca, cb),
                chainage_m=grid.chainage(d.index),
                dominant_wavelength_m=None,
                band=None,
                peak_to_peak_um=None,
                rms_um=None,
                depth_um=d.depth_m * M_TO_UM,
                length_m=d.length_m(grid.dx_m),
                severity=severity_of(d.depth_m, *settings.dips.severity_m),
                path_start_m=grid.x(d.shoulder_a),
                path_end_m=grid.x(d.shoulder_b),
                speed_ms=d.speed_ms,
            )
        )
    return out
