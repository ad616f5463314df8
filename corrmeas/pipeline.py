"""The measurement chain, one stage after another, with no I/O of its own.

``frames → FrameDecoder → (per channel) samples awaiting odometry → geometry filter
(the track model in force at each sample's chainage) → distance grid → analysis``

:class:`Pipeline` is fed frame batches (from any source) and returns, per push, what
became final: geometry on the distance grid per channel and what the analysis made of
it. Memory is bounded: samples wait only until the odometer has placed them (at most
``max_wait_s``), latches are trimmed, and the analysis keeps only its windows.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis import AnalysisSettings, Analyzer, BandTrace, Finding, Profile
from corrmeas.analysis.analyzer import AnalysisState, classify
from corrmeas.analysis.findings import is_sleeper_passing
from corrmeas.analysis.spectrum import SectionSpectrum
from corrmeas.analysis.wheel import WheelLines
from corrmeas.analysis.wheelprofile import WheelReport, wheel_finding, wheel_report
from corrmeas.chainage import chainage_at
from corrmeas.config import RunConfig
from corrmeas.decode.frames import FrameDecoder, GpsFixes, StatusReport
from corrmeas.decode.irregularities import Irregularity, IrregularityLog
from corrmeas.decode.reassembly import SampleRun
from corrmeas.dsp.contact import (
    ContactCorrection,
    ContactPatch,
    contact_half_length_m,
    shortest_measurable_m,
)
from corrmeas.dsp.distance import DistanceGrid, OdometerTracker, resample_to_distance
from corrmeas.dsp.fir import StreamingFIR
from corrmeas.dsp.geometry import (
    GeometryFilterDesign,
    design_geometry_fir,
    geometry_transfer,
    min_speed_ms,
    settle_time_s,
)
from corrmeas.dsp.resample import history, resample_bandlimited
from corrmeas.dsp.wheelsync import WheelEstimate, WheelSeparationSettings, WheelSeparator
from corrmeas.dynamics.discrete import DiscreteRail, bay_mean_table
from corrmeas.dynamics.hertz import hertz_constant
from corrmeas.dynamics.presets import TrackModel
from corrmeas.errors import ConfigError

#: status reports kept (:attr:`Pipeline.status`, the latest; the unit sends one a second)
STATUS_KEPT = 64


@dataclass(frozen=True)
class PipelineSettings:
    """Processing settings (see ``docs/processing.md``).

    Attributes
    ----------
    dx_m : float
        Distance grid step, m (1 mm).
    highpass_hz, highpass_order, filter_duration_s :
        The geometry filter's regularisation (:class:`GeometryFilterDesign`).
    longest_wavelength_m : float
        Longest wavelength analysed (1 m): sets the minimum speed analysed.
    settle_hz : float
        Frequency above which the filter must have settled after a gap.
    odometer_smoothing_s : float
        Savitzky–Golay window for the odometer, s.
    max_wait_s : float
        Longest time samples wait for the odometer before being given up as unplaced.
    resampling : {"sinc", "linear"}
        Time → distance resampling: band-limited windowed sinc (default,
        :mod:`corrmeas.dsp.resample`) or linear interpolation (loses sinc²(f/fs) of a
        wave at f: −0.5 dB at 10 mm at 120 km/h; kept for comparison).
    roughness : {"effective", "rail"}
        What the geometry on the grid is: the *effective* roughness (the rail averaged
        under the contact patch, what the wheel felt; what rolling-noise prediction
        wants) or the *rail* roughness (the patch's averaging undone where it attenuates
        by at most ``contact_limit_db``; :mod:`corrmeas.dsp.contact`).
    contact_limit_db : float
        Largest contact-filter attenuation corrected (10 dB); shorter waves are not
        resolvable at the patch.
    contact_half_length_m : float or None
        The patch half-length a, m; None: from Hertz theory for the vehicle.
    supports : {"discrete", "continuous"}
        The rail's support in the geometry filter where the track model gives a sleeper
        spacing: "discrete" (default) inverts the wheel's mean transfer over a sleeper bay
        (:mod:`corrmeas.dynamics.discrete`: right around the pinned–pinned frequency),
        "continuous" the double beam throughout (as before; the simulator's linear tier).
        Track without a spacing (embedded rail, slab) is continuous either way.
    support_excess_db : float
        1/3-octave bands whose sleeper-passing modulation excess is above this (dB) are
        marked as support-modulated (0.3 dB).
    filter_chunk : int
        The geometry filter is given its input in pieces that end at multiples of this
        many samples of the sample clock (131 072, 5.1 s at 25.6 kHz; 0: as the samples
        become final). Its FFTs' rounding then does not depend on how the input was
        batched: a replay's geometry is the same to the last bit for any batch size, and
        a stretch of the run processed apart (``replay --workers``) gives the same bits
        once the filter's history is full. Samples wait up to this long for the filter;
        live does not wait (:func:`corrmeas.session.live_settings`).
    filter_float32 : bool
        Run the geometry filter's FFTs in single precision (True): ~1.8× faster; the
        rounding it adds is below 1e-4 of the geometry in every analysis band
        (``docs/processing.md``, tested).
    wheels : WheelSeparationSettings
        The wheel's own profile taken out of each channel's geometry before any rail
        output (:mod:`corrmeas.dsp.wheelsync`).
    analysis : AnalysisSettings
        Bands, windows, sections and classification thresholds (``docs/analysis.md``).
    """

    dx_m: float = 1e-3
    highpass_hz: float = 1.5
    highpass_order: int = 3
    filter_duration_s: float = 2.0
    longest_wavelength_m: float = 1.0
    settle_hz: float = 10.0
    odometer_smoothing_s: float = 0.2
    max_wait_s: float = 5.0
    filter_chunk: int = 131072
    filter_float32: bool = True
    resampling: str = "sinc"
    roughness: str = "effective"
    contact_limit_db: float = 10.0
    contact_half_length_m: float | None = None
    supports: str = "discrete"
    support_excess_db: float = 0.3
    wheels: WheelSeparationSettings = field(default_factory=WheelSeparationSettings)
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)


@dataclass(frozen=True)
class GeometryPiece:
    """Reconstructed geometry of one channel on the distance grid (one valid stretch)."""

    channel: int
    rail: str
    grid: DistanceGrid
    chainage_start_m: float
    chainage_sign: int

    @property
    def chainage_m(self) -> NDArray[np.float64]:
        """Chainage of every grid point, m."""
        return self.chainage_at(slice(None))

    def chainage_at(self, index: NDArray[np.integer] | slice) -> NDArray[np.float64]:
        """Chainage of the grid points ``index`` (positions in :attr:`grid`), m; the same
        values as ``chainage_m[index]`` without forming the whole array."""
        pos = np.arange(self.grid.values.size)[index] if isinstance(index, slice) else index
        x = np.asarray((self.grid.first_index + np.asarray(pos)) * self.grid.dx_m, float)
        return chainage_at(x, self.chainage_start_m, self.chainage_sign)


@dataclass
class PipelineOutput:
    """What became final during one push (per channel where it says so)."""

    geometry: list[GeometryPiece] = field(default_factory=list)
    bands: list[tuple[int, BandTrace]] = field(default_factory=list)
    sections: list[tuple[int, SectionSpectrum]] = field(default_factory=list)
    findings: list[tuple[int, Finding]] = field(default_factory=list)
    sleeper_passing: list[tuple[int, Finding]] = field(default_factory=list)
    wheel: dict[int, WheelLines | None] = field(default_factory=dict)
    wheels: dict[int, WheelReport] = field(default_factory=dict)  # at the end: each wheel


class _ChannelAnalysis:
    """Feeds one channel's geometry pieces to its :class:`Analyzer` as consecutive chunks.

    Grid indices missing between pieces (gaps, standstill, slow stretches) are passed on
    as invalid samples, so the analysis sees the run's true geometry of distance and never
    bridges a gap. So are those before the first piece back to a multiple of the
    analysis block of the path (the place on the rail, for every axle): the two axles of
    a rail cut it into the same sections, and a stretch of the run analysed apart (with
    its context) into the same blocks.
    """

    max_fill = 1_000_000  # samples per filler chunk

    def __init__(self, rail: str, settings: AnalysisSettings, dx_m: float, circumference_m: float,
                 chainage_start_m: float, chainage_sign: int) -> None:
        self.analyzer = Analyzer(settings, wheel_circumference_m=circumference_m)
        self.rail = rail
        self.dx = dx_m
        self.c0, self.sign = chainage_start_m, chainage_sign
        self.next_index: int | None = None

    def _profile(self, first: int, h: NDArray[np.float64], v: NDArray[np.bool_] | None,
                 speed: NDArray[np.float64]) -> Profile:
        return Profile(rail=self.rail, dx_m=self.dx, x0_m=first * self.dx,
                       chainage_start_m=self.c0, chainage_sign=self.sign, height_m=h,
                       valid=np.isfinite(h) if v is None else v, speed_ms=speed)

    def push(self, grid: DistanceGrid) -> list[tuple[BandTrace, tuple[SectionSpectrum, ...]]]:
        out = []
        if self.next_index is None:
            # the run starts at a multiple of the section hop of the path (the place on
            # the rail): the sections of every channel of a rail fall on the same places
            # (the analysis' blocks too: a multiple of the block, so a run's stretch
            # analysed apart, with its context, cuts the same blocks and sections)
            block = round(self.analyzer.settings.block_m / self.dx)
            self.next_index = grid.first_index - grid.first_index % block
        j = self.next_index
        while j < grid.first_index:
            n = min(self.max_fill, grid.first_index - j)
            nan = np.full(n, np.nan)
            r = self.analyzer.push(self._profile(j, nan, np.zeros(n, bool), nan))
            out.append((r.bands, r.sections))
            j += n
        r = self.analyzer.push(self._profile(grid.first_index, grid.values, None, grid.speed_ms))
        out.append((r.bands, r.sections))
        self.next_index = grid.first_index + grid.values.size
        return out


class _Register:
    """Vectorised lookup of the track model name by chainage."""

    def __init__(self, cfg: RunConfig) -> None:
        self.default = cfg.track.default.name
        self.starts = np.array([s.start_m for s in cfg.track.sections])
        self.ends = np.array([s.end_m for s in cfg.track.sections])
        self.names = [s.model.name for s in cfg.track.sections]
        self.models = {cfg.track.default.name: cfg.track.default}
        for s in cfg.track.sections:
            self.models[s.model.name] = s.model

    def codes(self, chainage: NDArray[np.float64]) -> NDArray[np.int64]:
        """Index into :attr:`order` of the model in force at each chainage (NaN → default)."""
        out = np.zeros(chainage.size, np.int64)
        order = self.order
        for i, (a, b) in enumerate(zip(self.starts, self.ends, strict=True)):
            out[(chainage >= a) & (chainage < b)] = order.index(self.names[i])
        return out

    @property
    def order(self) -> list[str]:
        return list(self.models)

    def name_at(self, chainage_m: float) -> str:
        """The name of the track model in force at one chainage (NaN → default)."""
        return self.order[int(self.codes(np.array([chainage_m]))[0])]


class _ChannelChain:
    """One accelerometer channel from reassembled samples to geometry on the grid.

    Samples wait in *segments* of contiguous sample indices until the odometer has
    placed them. Short gaps (lost frames) are NaN inside a segment: the filters run on
    through them (with zeros) and the output is invalid there and for the settling time
    after. A gap longer than ``wait`` samples starts a new segment: the filters restart.
    """

    def __init__(self, ch: int, rail: str, fs: float, taps: list[NDArray[np.float64]],
                 settle: int, wait: int, offset_m: float = 0.0,
                 dtype: type[np.floating] = np.float64,
                 contact: ContactCorrection | None = None, chunk: int = 0) -> None:
        self.ch, self.rail, self.fs = ch, rail, fs
        self.chunk = chunk  # the filter's input pieces end at multiples of this (0: any)
        self.offset_m = offset_m  # this wheel is offset_m behind the odometer wheel
        self.firs = [StreamingFIR(t, dtype=dtype) for t in taps]
        self.settle = settle
        self.wait = wait
        self.segments: list[tuple[int, NDArray[np.float64]]] = []  # (first index, samples)
        self.started = False
        self.bad_until = -(10**18)  # output invalid before this sample index
        # the last samples (d, v, g) of the previous piece: the resampling kernel's history
        self.carry: tuple[NDArray[np.float64], NDArray[np.float64],
                          NDArray[np.float64]] | None = None
        # the finer odometer's placement (phase tracker − grid's) of the last samples
        self.phase_d: NDArray[np.float64] = np.zeros(0)
        self.phase_e: NDArray[np.float64] = np.zeros(0)
        self.grid_next: int | None = None
        self.samples_in = 0
        self.samples_unplaced = 0
        self._new_segment = False
        self.contact = contact  # effective → rail roughness on the grid (None: effective)
        #: sample indices [from, to) counted in samples_in/samples_unplaced (a segment of
        #: a run processed apart counts only its own); None: all
        self.count_range: tuple[int, int] | None = None

    def _counted(self, first: int, n: int, mask: NDArray[np.bool_] | None = None) -> int:
        """Samples ``first … first + n − 1`` (those of ``mask``) inside :attr:`count_range`."""
        if self.count_range is None:
            return n if mask is None else int(np.count_nonzero(mask))
        a = max(first, self.count_range[0]) - first
        b = min(first + n, self.count_range[1]) - first
        if b <= a:
            return 0
        return b - a if mask is None else int(np.count_nonzero(mask[a:b]))

    @property
    def first(self) -> int | None:
        """Sample index of the oldest sample still waiting."""
        return self.segments[0][0] if self.segments else None

    def add(self, run: SampleRun) -> None:
        self.samples_in += self._counted(run.first_index, run.samples.size)
        if self.segments:
            first, buf = self.segments[-1]
            end = first + buf.size
            gap = run.first_index - end
            if 0 <= gap <= self.wait:
                fill = np.full(gap, np.nan)
                self.segments[-1] = (first, np.concatenate([buf, fill, run.samples]))
                return
        self.segments.append((run.first_index, run.samples.copy()))

    def process(self, until: int, trackers: tuple[OdometerTracker, OdometerTracker | None],
                reg: _Register,
                cfg: RunConfig, settings: PipelineSettings, final: bool) -> list[DistanceGrid]:
        out: list[DistanceGrid] = []
        while self.segments:
            first, buf = self.segments[0]
            if not self.started or self._new_segment:
                self._restart(first)
            end = first + buf.size
            stop = end if final or len(self.segments) > 1 else min(end, until)
            if not final and len(self.segments) == 1 and end - max(until, first) > self.wait:
                stop = end - self.wait  # the odometer is not coming for these: give up
            if self.chunk and not final and len(self.segments) == 1:
                stop = max(first, stop - stop % self.chunk)  # the filter's pieces: aligned
            n = max(0, stop - first)
            if n:
                out += self._run(first, buf[:n], trackers, reg, cfg, settings)
            if n < buf.size:
                self.segments[0] = (first + n, buf[n:])
                break
            self.segments.pop(0)
            self._new_segment = True
        return out

    def _filter(self, fir: StreamingFIR, x: NDArray[np.float64], first: int
                ) -> NDArray[np.float64]:
        """``fir.push(x)`` in pieces cut at multiples of :attr:`chunk` of the sample clock
        (``x[0]`` is sample ``first``): the same FFTs, so the same rounding, whichever
        pieces the samples came in."""
        c = self.chunk
        if not c or (first // c == (first + x.size - 1) // c):
            return fir.push(x)
        cuts = np.arange((first // c + 1) * c, first + x.size, c) - first
        return np.concatenate([fir.push(part) for part in np.split(x, cuts)])

    def _restart(self, first: int) -> None:
        for f in self.firs:
            f.reset()
        self.started = True
        self._new_segment = False
        self.bad_until = first + self.settle
        self.carry = None

    def _run(self, first: int, x: NDArray[np.float64],
             trackers: tuple[OdometerTracker, OdometerTracker | None],
             reg: _Register, cfg: RunConfig, settings: PipelineSettings) -> list[DistanceGrid]:
        n = x.size
        k0 = 0 if self.carry is None else self.carry[0].size  # the previous piece's end leads
        tracker, phase = trackers
        d_at, v_at = tracker.positions_range(first, n)
        d, v, g = np.empty(n + k0), np.empty(n + k0), np.empty(n + k0)
        if self.carry is not None:
            d[:k0], v[:k0], g[:k0] = self.carry
        np.subtract(d_at, self.offset_m, out=d[k0:])  # where this wheel is: its own path
        v[k0:] = v_at
        unplaced = np.isnan(d[k0:])
        n_unplaced = int(np.count_nonzero(unplaced))
        self.samples_unplaced += (n_unplaced if self.count_range is None or not n_unplaced
                                  else self._counted(first, n, unplaced))
        lost = np.isnan(x)
        any_lost = bool(lost.any())
        x0 = np.where(lost, 0.0, x) if any_lost else x
        if any_lost and lost.all():  # nothing to filter (a gap, a stretch not analysed):
            for fir in self.firs:  # the history only, which is what the output would use
                fir.advance(x0)
            y = np.full(n, np.nan)
        elif len(self.firs) == 1:
            y = self._filter(self.firs[0], x0, first)
        else:  # each model's filter where it is in force; the others only keep their history
            chainage = cfg.run.at(d[k0:])
            codes = reg.codes(np.where(np.isnan(chainage), np.inf, chainage))
            y = np.empty(n)
            for k, fir in enumerate(self.firs):
                sel = codes == k
                if sel.any():
                    y[sel] = self._filter(fir, x0, first)[sel]
                else:
                    fir.advance(x0)
        g[k0:] = y
        gy = g[k0:]
        # invalid: lost samples and the filter's settling time after them
        if any_lost:
            idx = first + np.arange(n, dtype=np.int64)
            last_bad = np.maximum.accumulate(np.where(lost, idx, -(10**18)))
            last_bad = np.maximum(last_bad, self.bad_until - self.settle)
            invalid = idx - last_bad < self.settle
            self.bad_until = max(self.bad_until, int(idx[lost][-1]) + self.settle)
            gy[invalid | unplaced] = np.nan
        else:  # only the settling after an earlier loss or a restart
            gy[: max(0, min(n, self.bad_until - first))] = np.nan
            if n_unplaced:
                gy[unplaced] = np.nan
        v_min = min_speed_ms(_design(cfg, settings), settings.longest_wavelength_m)
        keep = history(self.fs, settings.dx_m, v_min)
        self.carry = (d[-keep:].copy(), v[-keep:].copy(), g[-keep:].copy())
        if settings.resampling == "linear":
            grids = resample_to_distance(d, v, g, dx_m=settings.dx_m, min_speed_ms=v_min,
                                         start_index=self.grid_next)
        else:
            grids = resample_bandlimited(d, v, g, fs_hz=self.fs, dx_m=settings.dx_m,
                                         min_speed_ms=v_min, start_index=self.grid_next,
                                         first_sample=first - k0)
        if grids:
            self.grid_next = grids[-1].first_index + grids[-1].values.size
        if self.contact is not None:
            grids = [c for c in map(self.contact.push, grids) if c is not None]
        if phase is not None:
            grids = self._phase(grids, d[k0:], phase.positions_range(first, n)[0] - d_at)
        return grids

    def _phase(self, grids: list[DistanceGrid], d: NDArray[np.float64],
               e: NDArray[np.float64]) -> list[DistanceGrid]:
        """Each grid point's place by the finer odometer (``phase_m``): its difference to
        the grid's is smooth (its jitter is the short window's, ~1 m long), so it is
        interpolated linearly in distance from the samples (with a carry of the last
        8192, which covers any piece the contact filter held back)."""
        dd = np.concatenate([self.phase_d, d])
        ee = np.concatenate([self.phase_e, e])
        ok = np.isfinite(dd) & np.isfinite(ee)
        dd, ee = dd[ok], ee[ok]
        self.phase_d, self.phase_e = dd[-8192:], ee[-8192:]
        if not dd.size:
            return grids
        order = np.argsort(dd, kind="stable")
        return [dataclasses.replace(gr, phase_m=np.interp(gr.x_m, dd[order], ee[order]))
                for gr in grids]


def contact_patch(cfg: RunConfig, s: PipelineSettings) -> ContactPatch:
    """The run's contact patch (Hertz theory for the vehicle unless the settings say);
    checks the settings' choices of roughness and resampling."""
    if s.roughness not in ("effective", "rail"):
        raise ConfigError(f"PipelineSettings.roughness must be 'effective' or 'rail', got "
                          f"{s.roughness!r}")
    if s.supports not in ("discrete", "continuous"):
        raise ConfigError(f"PipelineSettings.supports must be 'discrete' or 'continuous', "
                          f"got {s.supports!r}")
    if s.resampling not in ("sinc", "linear"):
        raise ConfigError(f"PipelineSettings.resampling must be 'sinc' or 'linear', got "
                          f"{s.resampling!r}")
    if not 0.0 < s.contact_limit_db <= 30.0:
        raise ConfigError(f"PipelineSettings.contact_limit_db must be in (0, 30] dB, got "
                          f"{s.contact_limit_db!r}")
    v = cfg.vehicle
    a = s.contact_half_length_m
    if a is None:
        a = contact_half_length_m(v.wheel_diameter_m,
                                  hertz_constant(v.wheel_diameter_m, v.wheel_state),
                                  v.static_wheel_load_n)
    return ContactPatch(a, s.contact_limit_db)


def supports(model: TrackModel, s: PipelineSettings) -> DiscreteRail | None:
    """The rail on discrete supports that the geometry filter inverts for ``model``, or
    None (continuous double beam: no sleeper spacing, or ``s.supports`` says so)."""
    if s.supports != "discrete" or model.sleeper_spacing_m is None:
        return None
    return DiscreteRail(model.double, model.sleeper_spacing_m)


def _design(cfg: RunConfig, s: PipelineSettings) -> GeometryFilterDesign:
    return GeometryFilterDesign(cfg.daq.sample_rate_hz, s.highpass_hz, s.highpass_order,
                                s.filter_duration_s)


class Pipeline:
    """The measurement chain for one run configuration."""

    def __init__(self, cfg: RunConfig, settings: PipelineSettings | None = None) -> None:
        self.cfg = cfg
        self.settings = settings or PipelineSettings()
        s = self.settings
        fs = cfg.daq.sample_rate_hz
        self.log = IrregularityLog()
        self.decoder = FrameDecoder(tuple(c.index for c in cfg.channels), fs_hz=fs, log=self.log)
        self.tracker = OdometerTracker(fs, cfg.vehicle.metres_per_pulse, s.odometer_smoothing_s)
        # the wheels' phase wants a finer odometer than the rail's placement (which must
        # follow speed changes): the same latches, smoothed longer
        self.phase_tracker = (
            OdometerTracker(fs, cfg.vehicle.metres_per_pulse, s.wheels.phase_smoothing_s)
            if s.wheels.enabled and s.wheels.phase_smoothing_s != s.odometer_smoothing_s
            else None)
        self.register = _Register(cfg)
        self.contact = contact_patch(cfg, s)
        design = _design(cfg, s)
        v = cfg.vehicle
        self.supports = {name: supports(m, s) for name, m in self.register.models.items()}
        self.support_tables = {
            name: None if r is None else bay_mean_table(r, v.unsprung_mass_kg, v.k_hertz, fs / 2)
            for name, r in self.supports.items()}
        self.taps = [
            design_geometry_fir(geometry_transfer(m.double, v.unsprung_mass_kg, v.k_hertz,
                                                  self.supports[name], fs / 2), design)
            for name, m in self.register.models.items()
        ]
        settle = round(settle_time_s(self.taps[0], fs, s.settle_hz) * fs)
        wait = round(s.max_wait_s * fs)
        self.chains = {
            c.index: _ChannelChain(c.index, c.rail, fs, self.taps, settle, wait,
                                   cfg.offset_m(c.index),
                                   np.float32 if s.filter_float32 else np.float64,
                                   ContactCorrection(self.contact, s.dx_m)
                                   if s.roughness == "rail" else None, s.filter_chunk)
            for c in cfg.channels
        }
        self.separators = {
            c.index: WheelSeparator(cfg.vehicle.circumference_m, s.dx_m, cfg.offset_m(c.index),
                                    s.wheels)
            for c in cfg.channels
        }
        self.analysis = {
            c.index: _ChannelAnalysis(c.rail, s.analysis, s.dx_m, cfg.vehicle.circumference_m,
                                      cfg.run.start_chainage_m, cfg.run.sign)
            for c in cfg.channels
        }
        # live: geometry is published before it is analysed (Session runs the analysis
        # in a worker thread); replay analyses inline
        self.defer_analysis = False
        # a stretch of a run processed apart: the analysis' states at the end, not
        # classified (None: classified here); the run's parent classifies the joined ones
        self.analysis_states: dict[int, AnalysisState] | None = None
        self.joined_states: dict[int, AnalysisState | None] | None = None
        self._gaps_logged = 0
        self._deferred: list[tuple[int, DistanceGrid]] = []
        self.gps: list[GpsFixes] = []
        self.gps_track: list[tuple[float, float, float]] = []  # (chainage, lat, lon)
        self.event_chainage: list[tuple[float, Irregularity]] = []
        self._event_cursor = 0
        # the latest status reports (one a second from the unit: a shift's would grow)
        self.status: deque[StatusReport] = deque(maxlen=STATUS_KEPT)
        self._status_checked = False

    def push(self, frames: np.ndarray) -> PipelineOutput:
        """Process one batch of raw frames."""
        dec = self.decoder.push(frames)
        self._check_status(dec.status)
        if dec.odometer is not None:
            self._odometer(dec.odometer)
        if dec.gps is not None:
            self.gps.append(dec.gps)
        for run in dec.runs:
            self.chains[run.channel].add(run)
        self._log_odometer_gaps()
        return self._advance(final=False)

    def _odometer(self, odo: Any) -> None:
        for t in (self.tracker, self.phase_tracker):
            if t is not None:
                t.push(odo.sample_index, odo.pulse_count, odo.reverse)

    def _log_odometer_gaps(self) -> None:
        """Each odometer gap as an irregularity as soon as the tracker has found it (so it
        is placed on the timeline like the others)."""
        for a, b in self.tracker.gaps[self._gaps_logged:]:
            secs = (b - a) / self.cfg.daq.sample_rate_hz
            self.log.add(Irregularity("odometer_gap", None, a, 1, f"no odometer for {secs:.2f} s"))
        self._gaps_logged = len(self.tracker.gaps)

    def finish(self) -> PipelineOutput:
        """End of input: flush the decoder and process everything that is left."""
        dec = self.decoder.flush()
        if dec.odometer is not None:
            self._odometer(dec.odometer)
        if dec.gps is not None:
            self.gps.append(dec.gps)
        for run in dec.runs:
            self.chains[run.channel].add(run)
        self._log_odometer_gaps()
        res = self._advance(final=True)
        for ch, sep in self.separators.items():
            for grid in sep.finish():
                self._emit(ch, grid, res)
        for ch, grid in self.take_deferred():  # the analysis worker has stopped by now
            self.analyse(ch, grid, res)
        for ch, an in self.analysis.items():
            bands, sections, state = an.analyzer.finish_state()
            if bands.n_points:
                res.bands.append((ch, bands))
            res.sections += [(ch, self.measured(sec)) for sec in sections]
            if self.analysis_states is not None:  # classified where the stretches meet
                if state is not None:
                    self.analysis_states[ch] = state
                continue
            joined = self.joined_states.get(ch) if self.joined_states is not None else state
            self.classify(ch, joined, res)
        self._wheel_results(res)
        return res

    def classify(self, ch: int, state: AnalysisState | None, res: PipelineOutput) -> None:
        """Channel ``ch``'s findings (sleeper passing apart) and wheel-line verdict, from
        the analysis' state at the end of the run, into ``res``."""
        if state is None:
            res.wheel[ch] = None
            return
        findings, wheel = classify(state, self.settings.analysis,
                                   self.analysis[ch].analyzer.circumference_m)
        for f in findings:
            target = res.sleeper_passing if self._is_sleeper_passing(f) else res.findings
            target.append((ch, f))
        res.wheel[ch] = wheel

    def _wheel_results(self, res: PipelineOutput) -> None:
        """Each separated wheel's report, and its ``wheel`` finding if it is out of round
        (the analysis no longer sees the wheel: it was taken out of the rail)."""
        for ch, est in self.wheel_estimates().items():
            rep = wheel_report(ch, self.chains[ch].rail, est)
            res.wheels[ch] = rep
            f = wheel_finding(rep, self.settings.analysis, self.cfg.run.start_chainage_m,
                              self.cfg.run.sign)
            if f is not None:
                res.findings.append((ch, f))

    def _advance(self, final: bool) -> PipelineOutput:
        res = PipelineOutput()
        until = self.tracker.final_until(end_of_input=final)
        if self.phase_tracker is not None and until is not None:
            later = self.phase_tracker.final_until(end_of_input=final)
            until = None if later is None else min(until, later)
        if until is None and not final:
            until = -(10**18)
        for chain in self.chains.values():
            for grid in chain.process(until if until is not None else -(10**18),
                                      (self.tracker, self.phase_tracker),
                                      self.register, self.cfg, self.settings, final):
                for rail in self.separators[chain.ch].push(grid):
                    self._emit(chain.ch, rail, res)
        self._place(until, final)
        starts = [c.first for c in self.chains.values() if c.first is not None]
        if starts:
            self.tracker.trim(min(starts))
            if self.phase_tracker is not None:
                self.phase_tracker.trim(min(starts))
        return res

    def _emit(self, ch: int, grid: DistanceGrid, res: PipelineOutput) -> None:
        """A piece of one channel's rail geometry (the wheel taken out): to the sinks and
        the analysis."""
        res.geometry.append(GeometryPiece(ch, self.chains[ch].rail, grid,
                                          self.cfg.run.start_chainage_m, self.cfg.run.sign))
        if self.defer_analysis:
            self._deferred.append((ch, grid))
        else:
            self.analyse(ch, grid, res)

    def wheel_estimates(self) -> dict[int, WheelEstimate]:
        """Each channel's wheel over the run (after :meth:`finish`), for the channels
        whose wheel was separated."""
        return {ch: sep.estimate() for ch, sep in self.separators.items() if sep.separated}

    def analyse(self, ch: int, grid: DistanceGrid, into: PipelineOutput) -> None:
        """Push one channel's geometry piece to its analysis; bands and sections to ``into``.

        With :attr:`defer_analysis` the caller runs this for the pieces of
        :meth:`take_deferred` (one channel's pieces in order; e.g. in a worker thread,
        which then is the only user of the analysis until :meth:`finish`).
        """
        for bands, sections in self.analysis[ch].push(grid):
            if bands.n_points:
                into.bands.append((ch, bands))
            into.sections += [(ch, self.measured(sec)) for sec in sections]

    def measured(self, sec: SectionSpectrum) -> SectionSpectrum:
        """The section with its 1/3-octave bands shorter than what was measured at its
        speed (:func:`~corrmeas.dsp.contact.shortest_measurable_m`) set to NaN — not
        measured, or not resolvable at the contact patch — and that wavelength noted."""
        if sec.speed_ms is None or not sec.valid:
            return sec
        patch = self.contact if self.settings.roughness == "rail" else None
        short = shortest_measurable_m(sec.speed_ms, self.cfg.daq.sample_rate_hz,
                                      self.settings.dx_m, patch)
        lower_edge = sec.level_wavelength_m / 10.0 ** 0.05
        cut = lower_edge < short * (1 - 1e-9)
        levels = np.where(cut, np.nan, sec.level_db) if cut.any() else sec.level_db
        table = self.support_tables[self.register.name_at(sec.chainage_m)]
        excess = None
        if table is not None:
            # the sleeper-passing sidebands' share of each band, out of the level
            excess = table.band_excess_db(sec.level_wavelength_m, sec.speed_ms)
            levels = levels - excess
        return dataclasses.replace(sec, level_db=levels, shortest_measured_m=short,
                                   support_excess_db=excess)

    def roughness_label(self) -> dict[str, object]:
        """What the geometry and the levels show, for every output (report, profile)."""
        p = self.contact
        rail = self.settings.roughness == "rail"
        return {
            "shows": "rail roughness" if rail else "effective roughness",
            "meaning": ("the rail, the contact patch's averaging undone where it attenuates "
                        f"by at most {p.limit_db:g} dB" if rail else
                        "the rail as the wheel felt it, averaged under the contact patch"),
            "contact_half_length_m": p.half_length_m,
            "contact_limit_db": p.limit_db if rail else None,
            "not_resolvable_below_m": p.limit_wavelength_m if rail else None,
            "support_modulation": self.support_label(),
        }

    def support_label(self) -> dict[str, object] | None:
        """The default track model's sleeper-passing modulation excess (dB by frequency),
        taken out of every 1/3-octave level; None on continuous support."""
        table = self.support_tables[self.register.default]
        if table is None:
            return None
        rail = self.supports[self.register.default]
        assert rail is not None
        return {"spacing_m": rail.spacing_m, "pinned_pinned_hz": round(rail.pinned_pinned_hz(), 1),
                "rail_loss_factor": rail.rail_loss_factor,
                **table.label(self.settings.support_excess_db)}

    def take_deferred(self) -> list[tuple[int, DistanceGrid]]:
        """The geometry pieces not yet analysed (with :attr:`defer_analysis`), in order."""
        out, self._deferred = self._deferred, []
        return out

    def _is_sleeper_passing(self, f: Finding) -> bool:
        """:func:`~corrmeas.analysis.findings.is_sleeper_passing` with the sleeper spacing
        of the track model in force at the finding."""
        model = self.register.models[self.register.name_at(f.chainage_m)]
        return is_sleeper_passing(f, model.sleeper_spacing_m)

    def _chainage(self, sample_index: NDArray[np.int64], final: bool) -> NDArray[np.float64]:
        """Chainage of events. Inside an odometer gap there is no measured position: an
        event there is placed by linear interpolation between the latches either side
        of the gap (only events; geometry there stays missing)."""
        d, _ = self.tracker.positions(sample_index, end_of_input=final)
        blind = np.isnan(d)
        if blind.any():
            for a, b in self.tracker.gaps:
                sel = blind & (sample_index > a) & (sample_index < b)
                if not sel.any():
                    continue
                ends, _ = self.tracker.positions(np.array([a, b], np.int64), end_of_input=final)
                if np.isfinite(ends).all():
                    d[sel] = ends[0] + (ends[1] - ends[0]) * (sample_index[sel] - a) / (b - a)
        return self.cfg.run.at(d)

    def _place(self, until: int | None, final: bool) -> None:
        """Give GPS fixes and irregularities their chainage once the odometer covers them."""
        limit = until if until is not None else -(10**18)
        keep: list[GpsFixes] = []
        for g in self.gps:
            ready = g.sample_index <= limit if not final else np.ones(g.sample_index.size, bool)
            if ready.any():
                ch = self._chainage(g.sample_index[ready], final)
                ok = np.isfinite(ch) & (g.fix_quality[ready] > 0)
                self.gps_track += list(zip(ch[ok].tolist(), g.latitude_deg[ready][ok].tolist(),
                                           g.longitude_deg[ready][ok].tolist(), strict=True))
            if not ready.all():
                keep.append(GpsFixes(g.sample_index[~ready], g.latitude_deg[~ready],
                                     g.longitude_deg[~ready], g.fix_quality[~ready]))
        self.gps = keep
        events = self.log.events
        while self._event_cursor < len(events):
            ev = events[self._event_cursor]
            if ev.sample_index is not None and ev.sample_index > limit and not final:
                break
            if ev.sample_index is not None:
                c = float(self._chainage(np.array([ev.sample_index], np.int64), final)[0])
                self.event_chainage.append((c, ev))
            self._event_cursor += 1

    def _check_status(self, status: list[StatusReport]) -> None:
        self.status += status[-1:] if status else []
        for st in status:
            cfg_fs = self.cfg.daq.sample_rate_hz
            if not math.isclose(st.sample_rate_hz, cfg_fs, rel_tol=1e-9):
                raise ConfigError(
                    f"DAQ_STATUS reports SampleRateHz = {st.sample_rate_hz:g} but the "
                    f"configuration says daq.sample_rate_hz = {cfg_fs:g}"
                )
