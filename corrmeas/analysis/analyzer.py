"""Streaming analysis: feed a run chunk by chunk, get band samples, sections, findings.

Every computation is done on fixed blocks of the run (``block_m``, counted from
the run's first sample) with a fixed context either side, never on the chunks as
given. A block is processed as soon as its block and context have arrived, and
the samples no block needs any more are dropped, so memory is bounded by the
block and context length (about 0.14 M samples at the defaults) plus small
per-section summaries. The result does not depend on how the run was cut into
chunks: chunked and one-shot analysis are bit-for-bit identical.

Within a block the work is batched: the band filters of all bands share each FFT
(:class:`~corrmeas.analysis.bands.FilterBank`), the moving values are taken only at
the output points, the spectra of all fully usable sections are computed together
(:func:`~corrmeas.analysis.spectrum.section_spectra`, bit for bit the single-section
:func:`~corrmeas.analysis.spectrum.periodogram`) and the dip closing is computed only
where a dip is possible. Sections holding unusable samples (only with
``section_min_valid_fraction`` < 1) go through the single-section functions.

Examples
--------
>>> import numpy as np
>>> from corrmeas.analysis import Analyzer, Profile
>>> x = np.arange(60_000) * 1e-3
>>> p = Profile.from_height(10e-6 * np.sin(2 * np.pi * x / 0.05))
>>> an = Analyzer()
>>> parts = [an.push(p.slice(i, i + 7_000)) for i in range(0, p.n_samples, 7_000)]
>>> res = an.finish()
>>> [f.kind for f in res.findings]
['corrugation']
"""

from __future__ import annotations

import math
import warnings
from array import array
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from corrmeas.analysis.bands import (
    ENVELOPE_DECIMATIONS,
    BandTrace,
    FilterBank,
    NarrowKernel,
    analytic_kernel,
    band_kernels,
    block_band_stats,
    envelope_decimation,
    narrow_envelope,
    narrow_kernel,
    quantise_wavelength,
)
from corrmeas.analysis.dips import (
    detect_dips,
    dip_findings,
    dip_margin,
    merge_dips,
    periodic_dips,
)
from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.analysis.findings import (
    CorrugationCandidate,
    SpectralPeak,
    WheelContext,
    WheelEvidence,
    attribute_wheel_harmonics,
    classify_corrugation,
    spectral_peaks,
    wheel_findings,
)
from corrmeas.analysis.model import DipCandidate, Envelope, Finding
from corrmeas.analysis.profile import Grid, Profile
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.spectrum import (
    SectionGrid,
    SectionSpectra,
    SectionSpectrum,
    band_levels,
    dominant_wavenumber,
    fft_length,
    periodogram,
    section_spectra,
    third_octave_bands,
)
from corrmeas.analysis.stores import EnvelopeStore, RowStore, StoredEnvelope
from corrmeas.analysis.wheel import (
    LINE_HALFWIDTH_RES,
    WheelLines,
    check_circumference,
    harmonic_power,
    max_order,
    wheel_lines,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class AnalyzerOutput:
    """What one :meth:`Analyzer.push` completed.

    Attributes
    ----------
    bands : BandTrace
        New band peak-to-peak/RMS output points.
    sections : tuple of SectionSpectrum
        Newly completed sections.
    """

    bands: BandTrace
    sections: tuple[SectionSpectrum, ...]


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """The end of a run.

    Attributes
    ----------
    bands : BandTrace
        Band output points not yet returned by :meth:`Analyzer.push` (from
        :func:`analyse`: all of them).
    sections : tuple of SectionSpectrum
        Likewise for sections.
    findings : tuple of Finding
        All findings of the run, sorted by chainage.
    wheel : WheelLines or None
        The wheel-line verdict (None without a wheel circumference).
    """

    bands: BandTrace
    sections: tuple[SectionSpectrum, ...]
    findings: tuple[Finding, ...]
    wheel: WheelLines | None


def _samples(length_m: float, dx_m: float, name: str) -> int:
    n = length_m / dx_m
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise AnalysisInputError(
            f"{name}={length_m} m is not a whole number of dx_m={dx_m} m steps"
        )
    return round(n)


def _highest_wavenumber(
    s: AnalysisSettings, section_m: float, padded_m: float, circumference_m: float | None
) -> float:
    """Highest wavenumber (1/m) any per-section computation reads from a section spectrum.

    Band peaks (their windows, extended bands and half-power width searches), the
    dominant wavelength, the 1/3-octave levels and the wheel harmonics; the section
    spectra are kept up to a little beyond it.
    """
    res = 1.0 / section_m
    dk = 1.0 / padded_m
    k_band = max(b.k_hi for b in s.bands) + dk
    ks = [
        k_band * (1.0 + s.concentration_halfwidth_rel) + 2.0 * res,
        k_band + 2.0 * max(s.peak_max_width_rel * k_band, 2.5 * res),
        float(third_octave_bands(s.third_octave_shortest_m, s.third_octave_longest_m).hi_per_m[-1]),
    ]
    if circumference_m is not None:
        n_max = max_order(circumference_m, s)
        ks.append((n_max + 0.5) / circumference_m + (LINE_HALFWIDTH_RES + 0.5) * res)
    return 1.05 * max(ks) + 16.0 * dk


@dataclass(frozen=True, eq=False)
class _Plan:
    """Sample lengths and kernels for one grid step."""

    dx: float
    step: int
    sec: int
    hop: int
    quarter: int
    block: int
    kernels: tuple[FloatArray, ...]
    half_windows: tuple[int, ...]
    band_margin: int
    env_before: int
    env_after: int
    env_kernel_half: int
    dip_margin: int
    before: int
    after: int
    nfft: int
    spectra: SectionGrid
    bank: FilterBank
    band_k_lo: FloatArray
    band_k_hi: FloatArray
    k_dom_lo: float
    k_dom_hi: float

    @classmethod
    def make(cls, s: AnalysisSettings, dx: float, circumference_m: float | None = None) -> _Plan:
        step = _samples(s.output_step_m, dx, "output_step_m")
        sec = _samples(s.section_m, dx, "section_m")
        quarter = _samples(s.section_m / 4, dx, "section_m/4")
        block = _samples(s.block_m, dx, "block_m")
        kernels = band_kernels(s, dx)
        half_windows = tuple(round(0.5 * b.window_m / dx) for b in s.bands)
        band_margin = max(k.size // 2 + w for k, w in zip(kernels, half_windows, strict=True))
        # an interpolated peak may sit a fraction of a line beyond the longest band edge
        longest = 1.1 * max(b.longest_m for b in s.bands)
        k_env = (
            analytic_kernel(
                longest,
                dx,
                s.narrow_halfwidth_rel,
                s.narrow_transition_rel,
                s.narrow_attenuation_db,
            ).size
            // 2
        )
        # (+ the most the first envelope centre moves to land on a decimated grid)
        env_ctx = k_env + max(max(half_windows), round(longest / dx)) + 1 + max(
            ENVELOPE_DECIMATIONS)
        # a candidate's envelope reaches half a section before its section, and is
        # computed once the next two sections are known (``_resolve``): up to one
        # section after its block, so the block keeps one section more before it
        env_before = 6 * quarter + env_ctx
        env_after = 6 * quarter + env_ctx
        dm = dip_margin(s, dx)
        nfft = fft_length(sec, s.zero_padding)
        fdt = np.float32 if s.fft_float32 else np.float64
        return cls(
            dx,
            step,
            sec,
            sec // 2,
            quarter,
            block,
            kernels,
            half_windows,
            band_margin,
            env_before,
            env_after,
            k_env,
            dm,
            before=max(band_margin, env_before, dm) + 1,
            after=max(band_margin, env_after, sec, dm) + 1,
            nfft=nfft,
            spectra=SectionGrid.make(
                sec, dx, nfft, _highest_wavenumber(s, sec * dx, nfft * dx, circumference_m),
                fdt,
            ),
            bank=FilterBank(
                kernels, block + 2 * band_margin, block - step + 2 * max(half_windows) + 1,
                fdt,
            ),
            band_k_lo=np.array([b.k_lo for b in s.bands]),
            band_k_hi=np.array([b.k_hi for b in s.bands]),
            k_dom_lo=min(b.k_lo for b in s.bands),
            k_dom_hi=max(b.k_hi for b in s.bands),
        )


@dataclass(frozen=True, eq=False)
class _Analysed:
    """What :meth:`Analyzer._analyse` computed of a batch of section spectra (rows)."""

    band_power: FloatArray
    k_dom: FloatArray
    levels: FloatArray
    wheel_power: FloatArray | None
    wheel_background: FloatArray | None
    present: list[tuple[FloatArray, FloatArray]] | None
    peaks: list[list[SpectralPeak]]
    best_lam: FloatArray
    best_conc: FloatArray


class Analyzer:
    """Wavelength analysis and classification of one rail, fed in consecutive chunks.

    Parameters
    ----------
    settings : AnalysisSettings, optional
        Thresholds and lengths (defaults documented there).
    wheel_circumference_m : float, optional
        Circumference C of the measuring wheel, m. With it, components at C/n
        present along most of the run are reported as "wheel", not corrugation,
        and dips repeating every C as a wheel flat.

    Notes
    -----
    Chunks must follow one another without a hole (``x0_m`` of each chunk is the
    end of the previous one) and share rail, grid step and chainage mapping; a gap
    in the data is a run of ``valid=False``, not a jump in ``x0_m``.
    """

    def __init__(
        self,
        settings: AnalysisSettings | None = None,
        *,
        wheel_circumference_m: float | None = None,
    ) -> None:
        self.settings = settings or AnalysisSettings()
        self.circumference_m = (
            None
            if wheel_circumference_m is None
            else check_circumference(wheel_circumference_m, self.settings)
        )
        self._grid: Grid | None = None
        self._plan: _Plan | None = None
        self._n = 0
        self._buf0 = 0
        self._buf_h = np.zeros(0)
        self._buf_v = np.zeros(0, dtype=bool)
        self._buf_s = np.zeros(0)
        self._pending: list[tuple[FloatArray, BoolArray, FloatArray]] = []
        self._borrowed = 0  # pending entries from this push whose heights are the caller's
        self._next_block = 0
        self._candidates: list[CorrugationCandidate] = []
        # candidates whose neighbours (two sections either side) are not all known yet
        # (_Waiting); and the peak wavelengths per section
        self._waiting: list[_Waiting] = []
        self._wavelengths: dict[int, list[float]] = {}
        self._envelopes_computed = 0
        self._envelopes = EnvelopeStore()  # on disk: memory does not grow with the run
        self._dips: list[DipCandidate] = []
        # per valid section, on disk (RowStore): the run's length does not grow memory
        n_wheel = (0 if self.circumference_m is None
                   else max_order(self.circumference_m, self.settings))
        self._wheel_power = RowStore(n_wheel)
        self._wheel_back = RowStore(n_wheel)
        # compact (8 bytes per section, not a Python object): they grow with the run
        self._wheel_starts = array("q")
        self._wheel_speed = array("d")  # NaN: no speed
        self._has_speed = False
        self._finished = False
        self._levels = third_octave_bands(
            self.settings.third_octave_shortest_m, self.settings.third_octave_longest_m
        )

    # ------------------------------------------------------------------ public

    @property
    def n_samples(self) -> int:
        """Samples received so far."""
        return self._n

    @property
    def buffered_samples(self) -> int:
        """Samples held in memory now (bounded by the block and its context)."""
        return int(self._buf_h.size + sum(p[0].size for p in self._pending))

    def push(self, chunk: Profile) -> AnalyzerOutput:
        """Add the next chunk of the run; return the output it completed."""
        if self._finished:
            raise AnalysisInputError("push() after finish()")
        self._accept(chunk)
        plan = self._require_plan()
        traces: list[BandTrace] = []
        sections: list[SectionSpectrum] = []
        while (self._next_block + 1) * plan.block + plan.after <= self._n:
            t, s = self._process_block(self._next_block)
            traces.append(t)
            sections.extend(s)
            self._next_block += 1
            self._resolve()
            self._trim()
        self._compact()
        return AnalyzerOutput(self._concat(traces), tuple(sections))

    def finish(self) -> AnalysisResult:
        """Process the rest of the run and classify; the analyzer cannot be used after."""
        if self._finished:
            raise AnalysisInputError("finish() called twice")
        self._finished = True
        if self._grid is None or self._plan is None:
            return AnalysisResult(BandTrace.empty("", self.settings.bands), (), (), None)
        plan, grid, s = self._plan, self._grid, self.settings
        traces: list[BandTrace] = []
        sections: list[SectionSpectrum] = []
        while self._next_block * plan.block < self._n:
            t, secs = self._process_block(self._next_block)
            traces.append(t)
            sections.extend(secs)
            self._next_block += 1
            self._resolve()
            self._trim()
        ctx: WheelContext | None = None
        lines: WheelLines | None = None
        if self.circumference_m is not None:
            n_max = max_order(self.circumference_m, s)
            P, B = self._wheel_power, self._wheel_back  # read from their files as needed
            assert P.shape[1] == n_max
            lines = wheel_lines(P, B, self.circumference_m, s)
            ctx = WheelContext(lines, P, B)
        self._resolve(final=True)
        findings: list[Finding] = classify_corrugation(self._candidates, grid, plan.sec, ctx, s)
        dips = merge_dips(self._dips)
        flags = periodic_dips(dips, grid.dx_m, self.circumference_m, s)
        flat = [d for d, f in zip(dips, flags.tolist(), strict=True) if f]
        findings += dip_findings(
            [d for d, f in zip(dips, flags.tolist(), strict=True) if not f], grid, s
        )
        if self.circumference_m is not None:
            evidence = WheelEvidence(
                np.array(self._wheel_starts, dtype=np.intp),
                [None if math.isnan(v) else v for v in self._wheel_speed])
            findings += wheel_findings(ctx, evidence, flat, grid, plan.sec, s)
        findings = attribute_wheel_harmonics(findings, self.circumference_m, s)
        findings.sort(key=lambda f: (f.start_m, f.end_m, f.kind))
        return AnalysisResult(self._concat(traces), tuple(sections), tuple(findings), lines)

    # ------------------------------------------------------------------ input

    def _require_plan(self) -> _Plan:
        assert self._plan is not None
        return self._plan

    def _accept(self, chunk: Profile) -> None:
        if not isinstance(chunk, Profile):
            raise AnalysisInputError(f"push() takes a Profile, got {type(chunk).__name__}")
        if self._grid is None:
            self._grid = Grid.of(chunk)
            self._plan = _Plan.make(self.settings, chunk.dx_m, self.circumference_m)
            self._has_speed = chunk.speed_ms is not None
        else:
            g = self._grid
            if chunk.rail != g.rail:
                raise AnalysisInputError(f"chunk is for rail {chunk.rail!r}, the run is {g.rail!r}")
            if abs(chunk.dx_m - g.dx_m) > 1e-9 * g.dx_m:
                raise AnalysisInputError(f"chunk dx_m={chunk.dx_m} differs from the run's {g.dx_m}")
            if (chunk.chainage_start_m, chunk.chainage_sign) != (
                g.chainage_start_m,
                g.chainage_sign,
            ):
                raise AnalysisInputError("chunk has a different chainage mapping from the run")
            expected = g.x(self._n)
            if abs(chunk.x0_m - expected) > 1e-3 * g.dx_m:
                raise AnalysisInputError(
                    f"chunk starts at x0_m={chunk.x0_m} m, expected {expected} m: chunks must be "
                    "consecutive (mark gaps with valid=False)"
                )
        if chunk.n_samples == 0:
            return
        speed = chunk.speed_ms if chunk.speed_ms is not None else np.full(chunk.n_samples, np.nan)
        self._has_speed = self._has_speed or chunk.speed_ms is not None
        usable = chunk.usable
        # all usable: the heights are copied only when the buffer is assembled (or at
        # the end of push(), if they are still pending then); else zero-filled now
        if usable.all():
            self._pending.append((chunk.height_m, usable, speed))
            self._borrowed += 1
        else:
            self._pending.append((np.where(usable, chunk.height_m, 0.0), usable, speed))
        self._n += chunk.n_samples

    def _consolidate(self) -> None:
        if self._pending:
            self._buf_h = np.concatenate([self._buf_h] + [p[0] for p in self._pending])
            self._buf_v = np.concatenate([self._buf_v] + [p[1] for p in self._pending])
            self._buf_s = np.concatenate([self._buf_s] + [p[2] for p in self._pending])
            self._pending = []
            self._borrowed = 0

    def _get(self, lo: int, hi: int) -> tuple[FloatArray, BoolArray, FloatArray]:
        """Run samples ``[lo, hi)``; outside the data: height 0, invalid, speed NaN."""
        self._consolidate()
        assert max(lo, 0) >= self._buf0 or hi <= 0, "data needed was already dropped"
        # before finish() every block must find all its data: else chunking would matter
        assert self._finished or hi <= self._n, "block processed before its context arrived"
        a = max(lo, self._buf0)
        b = min(hi, self._buf0 + self._buf_h.size)
        if a == lo and b == hi:  # all inside the buffer: read-only views
            i, k = a - self._buf0, b - self._buf0
            hv, vv, sv = self._buf_h[i:k], self._buf_v[i:k], self._buf_s[i:k]
            for x in (hv, vv, sv):
                x.flags.writeable = False
            return hv, vv, sv
        n = hi - lo
        h = np.zeros(n)
        v = np.zeros(n, dtype=bool)
        s = np.full(n, np.nan)
        if b > a:
            h[a - lo : b - lo] = self._buf_h[a - self._buf0 : b - self._buf0]
            v[a - lo : b - lo] = self._buf_v[a - self._buf0 : b - self._buf0]
            s[a - lo : b - lo] = self._buf_s[a - self._buf0 : b - self._buf0]
        return h, v, s

    def _trim(self) -> None:
        """Drop the samples no later block needs (a view; :meth:`_compact` frees them)."""
        plan = self._require_plan()
        keep_from = self._next_block * plan.block - plan.before
        self._consolidate()
        drop = keep_from - self._buf0
        if drop > 0:
            self._buf_h = self._buf_h[drop:]
            self._buf_v = self._buf_v[drop:]
            self._buf_s = self._buf_s[drop:]
            self._buf0 = keep_from

    def _compact(self) -> None:
        """Copy the kept samples out of the (larger) arrays they are views of, and own the
        heights of chunks still pending (which may be the caller's arrays)."""
        if self._borrowed:  # only the entries of this push can be borrowed
            k = len(self._pending) - self._borrowed
            self._pending[k:] = [(np.array(h), v, sp) for h, v, sp in self._pending[k:]]
            self._borrowed = 0
        if self._buf_h.base is not None:
            self._buf_h = self._buf_h.copy()
            self._buf_v = self._buf_v.copy()
            self._buf_s = self._buf_s.copy()

    def _concat(self, traces: list[BandTrace]) -> BandTrace:
        rail = self._grid.rail if self._grid is not None else ""
        return BandTrace.concatenate(traces, rail, self.settings.bands)

    # ------------------------------------------------------------------ blocks

    def _process_block(self, j: int) -> tuple[BandTrace, list[SectionSpectrum]]:
        plan = self._require_plan()
        b0 = j * plan.block
        b1 = b0 + plan.block
        lo = b0 - plan.before
        h, v, spd = self._get(lo, b1 + plan.after)
        blk = _Block(lo, h, v, spd, self._get)
        trace = self._band_block(blk, b0, b1)
        sections = self._sections(blk, b0, b1)
        self._dip_block(blk, b0, b1)
        return trace, sections

    def _band_block(self, blk: _Block, b0: int, b1: int) -> BandTrace:
        plan = self._require_plan()
        grid = self._grid
        assert grid is not None
        g = np.arange(b0, min(b1, self._n), plan.step, dtype=np.intp)
        nb = len(self.settings.bands)
        if g.size == 0:
            return BandTrace.empty(grid.rail, self.settings.bands)
        lo = b0 - plan.band_margin
        h, _, _ = blk.get(lo, b1 + plan.band_margin)
        ptp, rms, ok = block_band_stats(
            plan.bank, h, blk.bad_between(lo, b1 + plan.band_margin), plan.half_windows,
            plan.band_margin, plan.step, g.size,
        )
        assert ptp.shape[0] == nb
        return BandTrace(
            grid.rail, self.settings.bands, grid.x_array(g), grid.chainage_array(g), ptp, rms, ok
        )

    def _sections(self, blk: _Block, b0: int, b1: int) -> list[SectionSpectrum]:
        """The sections starting in the block: the fully usable ones as one batch."""
        plan = self._require_plan()
        grid = self._grid
        assert grid is not None
        s = self.settings
        starts = [st for st in range(b0, b1, plan.hop) if st + plan.sec <= self._n]
        if not starts:
            return []
        n = plan.sec
        st_arr = np.asarray(starts, dtype=np.intp)
        counts = blk.valid_count(st_arr, n)
        full = counts == n
        analysed = [
            int(c) / n >= s.section_min_valid_fraction and int(c) >= 3 for c in counts.tolist()
        ]
        rows = np.flatnonzero(full)
        H = blk.rows(st_arr[rows], n)
        speeds: list[float | None] = [None] * len(starts)
        if self._has_speed and rows.size:
            S = blk.rows(st_arr[rows], n, speed=True)
            if blk.speed_finite:  # then nanmean is mean, bit for bit
                fin: list[bool] = [True] * rows.size
                mean = S.mean(axis=1)
            else:
                fin = [bool(f) for f in np.asarray(np.isfinite(S).any(axis=1)).tolist()]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # rows without a speed
                    mean = np.nanmean(S, axis=1)
            for r, f, m in zip(rows.tolist(), fin, mean.tolist(), strict=True):
                speeds[r] = float(m) if f else None
        for r in np.flatnonzero(~full).tolist():
            _, v, spd = blk.get(starts[r], starts[r] + n)
            if self._has_speed and np.isfinite(spd[v]).any():
                speeds[r] = float(np.nanmean(spd[v]))

        spectra = self._analyse(section_spectra(H, plan.spectra))
        row_of = {int(r): i for i, r in enumerate(rows.tolist())}
        nb = len(s.bands)
        out: list[SectionSpectrum] = []
        for r, start in enumerate(starts):
            index = start // plan.hop
            frac = int(counts[r]) / n
            speed = speeds[r]
            if not analysed[r]:
                out.append(
                    self._summary(
                        index, start, frac, speed, False, math.nan, np.full(nb, np.nan),
                        np.full(nb, np.nan), np.zeros(nb),
                        np.full(self._levels.index.size, np.nan),
                    )
                )
            elif r in row_of:
                out.append(self._section(spectra, row_of[r], start, index, frac, speed))
            else:  # a usable section with unusable samples: a batch of its own
                h, v, _ = blk.get(start, start + plan.sec)
                psd = periodogram(h, plan.dx, v, nfft=plan.nfft,
                                  fft_dtype=plan.spectra.fft_dtype)
                one = self._analyse(SectionSpectra.of_psd(psd, plan.spectra))
                out.append(self._section(one, 0, start, index, frac, speed))
        return out

    def _analyse(self, spectra: SectionSpectra) -> _Analysed:
        """Band powers, dominant wavenumber, levels, wheel lines and corrugation peak
        candidates of a batch of section spectra."""
        plan = self._require_plan()
        s = self.settings
        present: list[tuple[FloatArray, FloatArray]] | None = None
        wheel_pw = wheel_bg = None
        if self.circumference_m is not None:
            n_max = max_order(self.circumference_m, s)
            wheel_pw, wheel_bg = harmonic_power(spectra, self.circumference_m, n_max)
            orders = np.arange(1, n_max + 1)
            present = []
            for pw, bg in zip(wheel_pw, wheel_bg, strict=True):
                pres = pw > s.wheel_snr_min * bg
                present.append((orders[pres] / self.circumference_m, pw[pres]))
        peaks, best_lam, best_conc = spectral_peaks(spectra, s.bands, s, present)
        return _Analysed(
            spectra.power_between(plan.band_k_lo, plan.band_k_hi),
            dominant_wavenumber(spectra, plan.k_dom_lo, plan.k_dom_hi),
            band_levels(spectra, self._levels),
            wheel_pw, wheel_bg, present, peaks, best_lam, best_conc,
        )

    def _section(self, a: _Analysed, i: int, start: int, index: int, frac: float,
                 speed: float | None) -> SectionSpectrum:
        """Row ``i`` of an analysed batch: its wheel row and candidates kept, its summary."""
        wheel_row = -1
        if a.wheel_power is not None and a.wheel_background is not None:
            wheel_row = self._add_wheel_row(a.wheel_power[i], a.wheel_background[i], start,
                                            speed)
        self._add_candidates(index, start, a.peaks[i], speed, wheel_row,
                             () if a.present is None else tuple(a.present[i][0].tolist()))
        kd = float(a.k_dom[i])
        return self._summary(
            index, start, frac, speed, True, 1.0 / kd if kd > 0 else math.nan,
            a.band_power[i], a.best_lam[i], a.best_conc[i], a.levels[i],
        )

    def _summary(
        self,
        index: int,
        start: int,
        frac: float,
        speed: float | None,
        valid: bool,
        dominant: float,
        power: FloatArray,
        lam: FloatArray,
        conc: FloatArray,
        levels: FloatArray,
    ) -> SectionSpectrum:
        plan = self._require_plan()
        grid = self._grid
        assert grid is not None
        return SectionSpectrum(
            rail=grid.rail,
            index=index,
            path_start_m=grid.x(start),
            path_end_m=grid.x(start + plan.sec),
            chainage_m=grid.chainage(start + plan.sec / 2),
            valid=valid,
            valid_fraction=frac,
            speed_ms=speed,
            dominant_wavelength_m=dominant,
            band_power_m2=power,
            band_peak_wavelength_m=lam,
            band_peak_concentration=conc,
            level_wavelength_m=self._levels.centre_wavelength_m,
            level_db=levels,
        )

    def _add_wheel_row(self, power: FloatArray, background: FloatArray, start: int,
                       speed: float | None) -> int:
        """Keep one valid section's wheel line powers; its row in the wheel matrices."""
        row = len(self._wheel_power)
        self._wheel_power.append(power)
        self._wheel_back.append(background)
        self._wheel_starts.append(start)
        self._wheel_speed.append(math.nan if speed is None else speed)
        return row

    def _add_candidates(
        self,
        index: int,
        start: int,
        peaks: list[SpectralPeak],
        speed: float | None,
        wheel_row: int,
        wheel_k: tuple[float, ...],
    ) -> None:
        for pk in peaks:
            self._waiting.append((index, start, pk, speed, wheel_row, wheel_k))
            self._wavelengths.setdefault(index, []).append(1.0 / pk.wavenumber_per_m)

    @property
    def envelopes_computed(self) -> int:
        """Narrow-band envelopes computed so far (only for candidates that can chain)."""
        return self._envelopes_computed

    def _chainable(self, index: int, wavelength_m: float) -> bool:
        """Whether a candidate can belong to a patch of ``min_sections`` > 1 sections.

        :func:`~corrmeas.analysis.findings.classify_corrugation` joins a candidate to a
        chain whose last member lies at most two sections before it and whose median
        wavelength is within ``wavelength_tolerance_rel`` (tol) of its own. Adding a
        member moves the median towards it, never past it, so consecutive members
        differ by less than 2·tol/(1 − tol) in wavelength. A candidate with no other
        peak within two sections and 4·tol of its wavelength can only stand alone,
        and its envelope (the costly part of a candidate) is never read.
        """
        if self.settings.min_sections <= 1:
            return True
        r = 1.0 + 4.0 * self.settings.wavelength_tolerance_rel
        for j in (index - 2, index - 1, index + 1, index + 2):
            for lam in self._wavelengths.get(j, ()):
                if wavelength_m <= r * lam and lam <= r * wavelength_m:
                    return True
        return False

    def _resolve(self, final: bool = False) -> None:
        """Give the waiting candidates whose neighbours are known their envelopes.

        Run after each block (before its samples are dropped): the sections starting
        before the next block are complete, so a candidate two sections before it is
        decided. The result does not depend on the chunking: blocks are fixed.
        """
        plan = self._require_plan()
        known = -(-(self._next_block * plan.block) // plan.hop)  # sections started so far
        keep: list[_Waiting] = []
        for item in self._waiting:
            index, start, pk, speed, wheel_row, wheel_k = item
            if not final and index + 2 >= known:
                keep.append(item)
                continue
            lam = 1.0 / pk.wavenumber_per_m
            env: Envelope | StoredEnvelope | None = None
            if self._chainable(index, lam):
                env = self._envelopes.put(self._envelope(start, lam, pk.band, wheel_k))
                self._envelopes_computed += 1
            self._candidates.append(CorrugationCandidate(index, start, pk, env, speed, wheel_row))
        self._waiting = keep
        first = min((w[0] for w in keep), default=known) - 2
        for j in [j for j in self._wavelengths if j < first]:
            del self._wavelengths[j]

    def _envelope(self, start: int, wavelength_m: float, band: int,
                  wheel_k: tuple[float, ...]) -> Envelope:
        """The candidate's narrow-band envelope, from half a section before it to half
        a section after it, at the output step.

        The kernel is designed for the wavelength rounded to a 0.5 % grid
        (:func:`~corrmeas.analysis.bands.quantise_wavelength`; shared by the sections
        of a corrugation), and the narrow-band signal is formed on a grid decimated as
        far as 40 samples per wavelength allow
        (:func:`~corrmeas.analysis.bands.envelope_decimation`). A wheel line present
        in the section (``wheel_k``) inside the default band is kept out of it by a
        narrower band (:meth:`_narrow_kernel`): else the two components beat, and the
        patch fails the persistence test.
        """
        plan = self._require_plan()
        s = self.settings
        nk = self._narrow_kernel(wavelength_m, wheel_k)
        w = plan.half_windows[band]
        smooth = max(round(wavelength_m / plan.dx), 1)  # amplitude averaged over 2 λ
        d = envelope_decimation(wavelength_m, plan.dx, plan.step, w) if s.envelope_decimate else 1
        first = start - 2 * plan.quarter
        centres = np.arange(first, start + 6 * plan.quarter, plan.step, dtype=np.intp)
        margin = nk.size // 2 + max(w, smooth) + 1
        margin += -margin % d  # the first centre on the decimated grid
        lo = first - margin
        hi = int(centres[-1]) + margin + 1
        h, v, _ = self._get(lo, hi)
        ptp, rms, amp, ok_w, ok_a = narrow_envelope(
            h, _bad_counts(v), nk, w, smooth, margin, plan.step, centres.size, d,
            plan.spectra.fft_dtype,
        )
        return Envelope(first, plan.step, rms, ptp, amp, ok_w, ok_a)

    def _narrow_kernel(self, wavelength_m: float, wheel_k: tuple[float, ...]) -> NarrowKernel:
        """A candidate's narrow-band kernel, for its wavelength rounded to the 0.5 % grid.

        The default band (±30 %, transitions 0.2·k: the stop band from ±40 %) unless a
        wheel line lies between 10 % and 40 % of ``k`` away. Then the transitions halve
        (0.1·k) and the half-width shrinks to keep the stop band (30 dB) 2 % short of
        the nearest line: flat to within ``half-width − 5 %`` either side, at least ±5 %
        (the patch tolerance). Not narrower than ±10 %, and only if the longer kernel
        fits the analysis context; otherwise the default.
        """
        s = self.settings
        plan = self._require_plan()
        lam = quantise_wavelength(wavelength_m)
        hw, tr = s.narrow_halfwidth_rel, s.narrow_transition_rel
        k = 1.0 / wavelength_m
        near = [g for g in (abs(kw / k - 1.0) for kw in wheel_k) if 0.1 < g < hw + 0.5 * tr]
        if near:
            tr2 = 0.5 * tr
            hw2 = min(near) - 0.5 * tr2 - 0.02
            if hw2 >= 0.1:
                nk = narrow_kernel(lam, plan.dx, hw2, tr2, s.narrow_attenuation_db)
                if nk.size // 2 <= plan.env_kernel_half:
                    return nk
        return narrow_kernel(lam, plan.dx, hw, tr, s.narrow_attenuation_db)

    def _dip_block(self, blk: _Block, b0: int, b1: int) -> None:
        plan = self._require_plan()
        m = plan.dip_margin
        lo = b0 - m
        h, v, spd = blk.get(lo, b1 + m)
        self._dips.extend(
            detect_dips(
                h,
                v,
                plan.dx,
                (m, m + (b1 - b0)),
                lo,
                self.settings,
                spd if self._has_speed else None,
            )
        )


def _bad_counts(v: BoolArray) -> NDArray[np.int64] | None:
    """Cumulative count of unusable samples, 0 prepended; None if all are usable."""
    return None if v.all() else np.concatenate(([0], np.cumsum(~v, dtype=np.int64)))


_Getter = Callable[[int, int], tuple[FloatArray, BoolArray, FloatArray]]
#: A candidate waiting for its neighbours: (section, start, peak, speed, wheel row,
#: the wheel lines present in its section, 1/m)
_Waiting = tuple[int, int, SpectralPeak, float | None, int, tuple[float, ...]]


class _Block:
    """The run samples one block needs (the block and its context), as returned by ``_get``.

    ``get`` hands out views of them; a range outside (not needed with the default
    settings) is read through ``fallback``, the analyzer's own ``_get``.
    """

    def __init__(
        self, lo: int, h: FloatArray, v: BoolArray, s: FloatArray, fallback: _Getter
    ) -> None:
        self.lo = lo
        self.h = h
        self.v = v
        self.s = s
        self._fallback = fallback
        self._bad: NDArray[np.int64] | None = None
        self._speed_finite: bool | None = None

    def get(self, lo: int, hi: int) -> tuple[FloatArray, BoolArray, FloatArray]:
        """Run samples ``[lo, hi)``; outside the data: height 0, invalid, speed NaN."""
        a, b = lo - self.lo, hi - self.lo
        if a < 0 or b > self.h.size:
            return self._fallback(lo, hi)
        return self.h[a:b], self.v[a:b], self.s[a:b]

    def rows(self, starts: NDArray[np.intp], n: int, *, speed: bool = False) -> FloatArray:
        """Samples ``[start, start + n)`` for each start, as rows (a view if evenly spaced)."""
        x = self.s if speed else self.h
        offs = starts - self.lo
        if offs.size > 1 and np.all(np.diff(offs) == offs[1] - offs[0]) and offs[1] > offs[0]:
            view = sliding_window_view(x, n)
            return np.asarray(view[offs[0] : offs[-1] + 1 : offs[1] - offs[0]])
        return np.asarray(x[offs[:, None] + np.arange(n)])

    @property
    def speed_finite(self) -> bool:
        """Whether every speed of the block is finite."""
        if self._speed_finite is None:
            self._speed_finite = bool(np.isfinite(self.s).all())
        return self._speed_finite

    def bad_between(self, lo: int, hi: int) -> NDArray[np.int64] | None:
        """Cumulative count of unusable samples of ``[lo, hi)``, 0 prepended; None if none."""
        a, b = lo - self.lo, hi - self.lo
        if a < 0 or b > self.h.size:
            v = self.get(lo, hi)[1]
            return _bad_counts(v)
        c = self.bad[a : b + 1]
        if c[-1] == c[0]:
            return None
        return np.asarray(c - c[0], dtype=np.int64)

    @property
    def bad(self) -> NDArray[np.int64]:
        """Cumulative count of unusable samples, with 0 prepended."""
        if self._bad is None:
            if self.v.all():
                self._bad = np.zeros(self.v.size + 1, dtype=np.int64)
            else:
                self._bad = np.concatenate(([0], np.cumsum(~self.v, dtype=np.int64)))
        return self._bad

    def valid_count(self, starts: NDArray[np.intp], n: int) -> NDArray[np.int64]:
        """Usable samples in ``[start, start + n)`` for each run sample ``start``."""
        a = starts - self.lo
        return np.asarray(n - (self.bad[a + n] - self.bad[a]), dtype=np.int64)


def analyse(
    profile: Profile,
    settings: AnalysisSettings | None = None,
    *,
    wheel_circumference_m: float | None = None,
) -> AnalysisResult:
    """One-shot analysis of a profile held in memory.

    Identical to pushing the profile in any number of chunks into an
    :class:`Analyzer` and calling :meth:`~Analyzer.finish`; the result holds all
    band output points and sections.
    """
    an = Analyzer(settings, wheel_circumference_m=wheel_circumference_m)
    part = an.push(profile)
    end = an.finish()
    bands = BandTrace.concatenate([part.bands, end.bands], profile.rail, an.settings.bands)
    return AnalysisResult(bands, part.sections + end.sections, end.findings, end.wheel)
