"""One recorded run over several processes: each segment (:mod:`corrmeas.segments`) in a
worker process, merged by ownership, the run-level decisions made once.

A worker runs the whole chain (:class:`~corrmeas.pipeline.Pipeline`) over its segment's
read window and keeps only what the segment owns: geometry points by grid index, band
output points, sections, findings and GPS fixes by their place on the path,
irregularities by their sample index, the wheel stage's revolutions by their first grid
index (summed: :meth:`~corrmeas.dsp.wheelsync.WheelSeparator.estimate` is a mean over
them), the axle agreement by its 8192-point block. It writes its owned geometry to a
part of the Parquet profile and of the Rerun recording (the run's recording id: the
parts open as one recording, and are merged into one file).

The parent then does what :meth:`~corrmeas.session.Session.close` does, once, on the
merged data: the streaming acceptance over the band traces in order (the grinding
decision), the wheel reports from the summed revolutions, the summary, the report.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from corrmeas.analysis import BandTrace, Finding
from corrmeas.analysis.agreement import AxleAgreement
from corrmeas.analysis.analyzer import AnalysisState
from corrmeas.analysis.parts import Joiner, owned
from corrmeas.analysis.plan import Plan
from corrmeas.analysis.spectrum import SectionSpectrum
from corrmeas.chainage import distance_at
from corrmeas.config import RunConfig
from corrmeas.decode.irregularities import Irregularity
from corrmeas.dsp.distance import DistanceGrid
from corrmeas.errors import ConfigError
from corrmeas.pipeline import GeometryPiece, Pipeline, PipelineOutput, PipelineSettings
from corrmeas.segments import Latches, Segment, longer_lead, mcap_window
from corrmeas.session import Outputs, Session
from corrmeas.sinks.profile import ProfileWriter
from corrmeas.sinks.rerun_sink import RerunSink, RerunTarget

#: longest default segment, s of run: a quarter of an hour, so that the leads (about
#: 500 m at the defaults, 23 s at 80 km/h, ~1.1 s of a worker's time) are ~3 % of what it
#: processes, while the progress display advances every few tens of seconds and a segment
#: done again (a gap in its lead-in) costs little. A worker's memory does not grow with
#: its segment's length: it hands on what it owns in pieces (:data:`PIECE_S`)
SEGMENT_S = 900.0
#: a worker hands on what its segment owns every this many seconds of run (a piece, in a
#: file beside the outputs that the parent merges in order, then deletes): its memory is
#: that of one replay and of one piece, not of its segment's results
PIECE_S = 60.0
#: phases of :attr:`SplitResult.phases_s`: the latch pass (with the workers' start), the
#: parent's merges in all, and after the last worker's end (its merge)
LATCH = "latch pass (the workers starting)"
MERGES = "merges (beside the workers, and after the last)"
TAIL = "after the last worker (its merge)"
_BIG = 1 << 62


@dataclass
class SegmentResult:
    """What one segment owns (see the module docstring), for the merge."""

    index: int
    points: dict[int, int] = field(default_factory=dict)
    first_last: dict[int, tuple[float, float]] = field(default_factory=dict)
    speed: tuple[float, int, float, float] = (0.0, 0, math.inf, -math.inf)
    last: tuple[float, float] = (math.nan, math.nan)
    agreement: dict[str, tuple[Any, Any, int]] = field(default_factory=dict)
    findings: list[tuple[int, Finding]] = field(default_factory=list)
    sleeper_passing: list[tuple[int, Finding]] = field(default_factory=list)
    bands: list[tuple[int, BandTrace]] = field(default_factory=list)
    sections: list[tuple[int, SectionSpectrum]] = field(default_factory=list)  # with --rrd
    events: list[Irregularity] = field(default_factory=list)
    event_chainage: list[tuple[float, Irregularity]] = field(default_factory=list)
    gps_track: list[tuple[float, float, float]] = field(default_factory=list)
    frames_in: int = 0
    frames_decoded: int = 0
    samples: dict[int, tuple[int, int]] = field(default_factory=dict)
    #: the wheel stage's sums over the revolutions it owns (WheelSeparator.sums)
    wheel: dict[int, tuple[Any, Any, int, int | None, int | None]] = field(default_factory=dict)
    analysis: dict[int, AnalysisState] = field(default_factory=dict)
    profile_points: int = 0
    wall_s: float = 0.0
    lead_wall_s: float = 0.0  # of which before the segment's own start (the lead-in)
    out_wall_s: float = 0.0  # and after its end (the lead-out and the end of the run)
    #: valid wheel revolutions the lead-in lacked (a gap in it): then done again with more
    short_of: int = 0
    retries: int = 0  # times the segment was done again from further back (short_of)
    cpu_s: float = 0.0
    pid: int = 0  # the worker process, and its peak resident memory so far (VmHWM), MB
    peak_rss_mb: float = 0.0
    ended_at: float = 0.0  # when the worker was done (``time.time()``)
    #: the files of the pieces handed on before the rest (:class:`Piece`), in order
    pieces: list[str] = field(default_factory=list)


@dataclass
class Piece:
    """What a segment owns and grows with its length, handed on in order every
    :data:`PIECE_S` of run: the lists of :class:`SegmentResult` of the same names."""

    findings: list[tuple[int, Finding]]
    sleeper_passing: list[tuple[int, Finding]]
    bands: list[tuple[int, BandTrace]]
    sections: list[tuple[int, SectionSpectrum]]


def _hand_on(res: SegmentResult, where: Path) -> None:
    """Write what ``res`` holds of the growing lists to the next piece's file, and empty
    them."""
    import pickle

    piece = Piece(res.findings, res.sleeper_passing, res.bands, res.sections)
    name = where / f"piece-{res.index:05d}-{len(res.pieces):05d}.pkl"
    with open(name, "wb") as f:
        pickle.dump(piece, f, protocol=pickle.HIGHEST_PROTOCOL)
    res.pieces.append(str(name))
    res.findings, res.sleeper_passing, res.bands, res.sections = [], [], [], []


def _slice_grid(g: DistanceGrid, a: int, b: int) -> DistanceGrid:
    return DistanceGrid(g.dx_m, g.first_index + a, g.values[a:b], g.speed_ms[a:b],
                        None if g.phase_m is None else g.phase_m[a:b])


def _slice_trace(t: BandTrace, m: np.ndarray) -> BandTrace:
    return BandTrace(t.rail, t.bands, t.x_m[m], t.chainage_m[m], t.ptp_m[:, m], t.rms_m[:, m],
                     t.valid[:, m])


class _Owner:
    """The ownership filter of one segment, and the accounting of what it keeps."""

    def __init__(self, seg: Segment, cfg: RunConfig, s: PipelineSettings,
                 res: SegmentResult) -> None:
        self.seg, self.cfg, self.dx, self.res = seg, cfg, s.dx_m, res
        self.keep_sections = False
        self.lo = -_BIG if seg.own_from is None else seg.own_from
        self.hi = _BIG if seg.own_to is None else seg.own_to
        rails: dict[str, list[int]] = {}
        for c in cfg.channels:
            rails.setdefault(c.rail, []).append(c.index)
        self.agreement = AxleAgreement({r: tuple(ch) for r, ch in rails.items()}, s.dx_m)
        n = self.agreement.block
        self.ag_lo, self.ag_hi = -(-self.lo // n) * n, -(-self.hi // n) * n

    def path_owned(self, x_m: float) -> bool:
        j = math.floor(x_m / self.dx + 1e-9)
        return self.lo <= j < self.hi

    def _finding_owned(self, f: Finding) -> bool:
        c0, sign = self.cfg.run.start_chainage_m, self.cfg.run.sign
        x = float(distance_at(f.start_m if sign > 0 else f.end_m, c0, sign))
        return self.path_owned(x)

    def filter(self, out: PipelineOutput) -> PipelineOutput:
        """The part of ``out`` this segment owns (accounted on the way)."""
        own = PipelineOutput()
        for p in out.geometry:
            g = p.grid
            a = min(max(self.lo - g.first_index, 0), g.values.size)
            b = min(max(self.hi - g.first_index, 0), g.values.size)
            if b > a:
                q = GeometryPiece(p.channel, p.rail, _slice_grid(g, a, b), p.chainage_start_m,
                                  p.chainage_sign)
                own.geometry.append(q)
                self._account(q)
            a = min(max(self.ag_lo - g.first_index, 0), g.values.size)
            b = min(max(self.ag_hi - g.first_index, 0), g.values.size)
            if b > a:
                self.agreement.push(p.channel, g.first_index + a, g.values[a:b])
        for ch, t in out.bands:
            j = np.floor(t.x_m / self.dx + 1e-9).astype(np.int64)
            m = (j >= self.lo) & (j < self.hi)
            if m.any():
                own.bands.append((ch, _slice_trace(t, m)))
        own.sections = [(ch, sec) for ch, sec in out.sections
                        if self.path_owned(sec.path_start_m)]
        own.findings = [(ch, f) for ch, f in out.findings if self._finding_owned(f)]
        own.sleeper_passing = [(ch, f) for ch, f in out.sleeper_passing
                               if self._finding_owned(f)]
        own.wheel = out.wheel
        if self.keep_sections:  # the spectrogram is drawn at the run's end, from them all
            self.res.sections += [(ch, sec) for ch, sec in own.sections if sec.valid]
        self.res.findings += own.findings
        self.res.sleeper_passing += own.sleeper_passing
        self.res.bands += own.bands
        return own

    def _account(self, p: GeometryPiece) -> None:
        r = self.res
        n = p.grid.values.size
        r.points[p.channel] = r.points.get(p.channel, 0) + n
        ch = p.chainage_at(np.array([0, n - 1]))
        first = r.first_last.get(p.channel, (float(ch[0]), 0.0))[0]
        r.first_last[p.channel] = (first, float(ch[-1]))
        v = p.grid.speed_ms
        s, k, lo, hi = r.speed
        r.speed = (s + float(v.sum()), k + v.size, min(lo, float(v.min())), max(hi, float(v.max())))
        r.last = (float(ch[-1]), float(v[-1]))


def _seeded(pipe: Pipeline, seg: Segment) -> None:
    """Seed the pipeline's odometers with the run's latch before the first decoded one."""
    if seg.seed_table is None:
        return
    si_tab, cnt_tab, d_tab = seg.seed_table
    plain = pipe._odometer

    def first(odo: Any) -> None:
        if odo.sample_index.size:
            i = int(np.searchsorted(si_tab, int(np.min(odo.sample_index)))) - 1
            if i >= 0:
                for t in (pipe.tracker, pipe.phase_tracker):
                    if t is not None:
                        t.seed(int(si_tab[i]), int(cnt_tab[i]), int(d_tab[i]))
            pipe._odometer = plain  # type: ignore[method-assign]
        plain(odo)

    pipe._odometer = first  # type: ignore[method-assign]


def _sinks(cfg: RunConfig, pipe: Pipeline, name: str, profile: Path | None,
           rrd: Path | None) -> list[Any]:
    out: list[Any] = []
    if profile is not None:
        out.append(ProfileWriter(profile, pipe.settings.dx_m, cfg.run.start_chainage_m,
                                 cfg.run.sign, roughness=pipe.roughness_label()))
    if rrd is not None:
        first_axle = min(c.axle for c in cfg.channels)
        out.append(RerunSink(RerunTarget(rrd=rrd), recording_name=name,
                             rails=[(c.index, c.rail) for c in cfg.channels],
                             band_names=[b.name for b in pipe.settings.analysis.bands],
                             spectra_of={c.index for c in cfg.channels if c.axle == first_axle}))
    return out


def _analyse_from(pipe: Pipeline, first: int) -> None:
    """Analyse only the geometry pieces that reach grid index ``first`` (the first the
    segment's analysis reads): the lead-in before it only settles the filters, the
    odometer and the wheel stage, and its analysis would be thrown away. The analysis
    then starts at the block ``first``'s piece lies in, invalid before that piece, as a
    run's analysis does at the run's start; what the owned blocks read (from ``first``
    on) is the run's geometry either way."""
    plain = pipe.analyse

    def analyse(ch: int, grid: DistanceGrid, into: PipelineOutput) -> None:
        if grid.first_index + grid.values.size > first:
            plain(ch, grid, into)

    pipe.analyse = analyse  # type: ignore[method-assign]


def _cut(batch: np.ndarray, seg: Segment) -> list[tuple[str, np.ndarray]]:
    """A batch cut at the segment's own start and end (frame time): lead-in, own, lead-out."""
    t = batch["timestamp_ns"]
    a = 0 if seg.time_from_ns is None else int(np.searchsorted(t, seg.time_from_ns))
    b = t.size if seg.time_to_ns is None else int(np.searchsorted(t, seg.time_to_ns))
    b = max(a, b)
    return [(w, x) for w, x in (("in", batch[:a]), ("own", batch[a:b]), ("out", batch[b:]))
            if x.size]


def _timings(r: SegmentResult) -> SegmentResult:
    """``r`` with only its timings and counts (what the benchmark reads)."""
    return SegmentResult(r.index, frames_in=r.frames_in, frames_decoded=r.frames_decoded,
                         profile_points=r.profile_points, wall_s=r.wall_s,
                         lead_wall_s=r.lead_wall_s, out_wall_s=r.out_wall_s, cpu_s=r.cpu_s,
                         short_of=r.short_of, retries=r.retries, pid=r.pid,
                         peak_rss_mb=r.peak_rss_mb)


def peak_rss_mb() -> float:
    """This process's peak resident memory (``VmHWM`` of ``/proc/self/status``), MB; 0
    where there is none (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _held(pipe: Pipeline) -> int:
    """Frames the decoder's gates hold for the next push (one per stream at most): they
    are decoded with the next push, but belong where they arrived."""
    return sum(g.held is not None for g in pipe.decoder._gates.values())


def process_segment(path: Path, cfg: RunConfig, settings: PipelineSettings | None,
                    seg: Segment, name: str, profile: Path | None, rrd: Path | None,
                    batch_frames: int, pieces: Path | None = None,
                    piece_s: float = PIECE_S) -> SegmentResult:
    """Process one segment of a run (in a worker process); see the module docstring.
    With ``pieces`` (a folder), what it owns is handed on there every ``piece_s`` of run
    (:class:`Piece`)."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = SegmentResult(seg.index)
    pipe = Pipeline(cfg, settings)
    _seeded(pipe, seg)
    pipe._wheel_results = lambda res: None  # type: ignore[method-assign]  # the parent's
    lo_j = -_BIG if seg.own_from is None else seg.own_from
    hi_j = _BIG if seg.own_to is None else seg.own_to
    plan = Plan.make(pipe.settings.analysis, pipe.settings.dx_m, cfg.vehicle.circumference_m)
    # the first geometry the segment's analysis reads: the context before the block its
    # first owned point lies in (the blocks lie on multiples of the block, docs/scale.md)
    exact_from = lo_j - lo_j % plan.block - plan.before
    for sep in pipe.separators.values():
        sep.count_range = (lo_j, hi_j)
        sep.settle_mark = None if seg.own_from is None else exact_from
        if seg.exact_from is not None:
            sep.settle_from = seg.exact_from
    for chain in pipe.chains.values():
        chain.count_range = (-_BIG if seg.sample_from is None else seg.sample_from,
                             _BIG if seg.sample_to is None else seg.sample_to)
    if seg.own_from is not None:
        _analyse_from(pipe, exact_from)
    owner = _Owner(seg, cfg, pipe.settings, res)
    owner.keep_sections = rrd is not None
    sinks = _sinks(cfg, pipe, name, profile, rrd)
    started = seg.own_from is None
    decoded = 0  # frames decoded from the segment's own start, less the lead-in's held ones
    next_piece: int | None = None  # frame time at which the next piece is handed on
    for batch in mcap_window(path, seg.read_from_ns, seg.read_to_ns, batch_frames):
        if pieces is not None and started and batch.size:
            last = int(batch["timestamp_ns"][-1])
            if next_piece is None:
                next_piece = last + round(piece_s * 1e9)
            elif last >= next_piece:
                _hand_on(res, pieces)
                next_piece = last + round(piece_s * 1e9)
        for where, part in _cut(batch, seg):
            if where == "own" and not started:
                started = True
                res.lead_wall_s = time.perf_counter() - t0
                decoded = pipe.decoder.frames_decoded + _held(pipe)
            if where == "out" and not res.out_wall_s:
                res.frames_decoded = pipe.decoder.frames_decoded + _held(pipe) - decoded
                res.out_wall_s = time.perf_counter()  # made a duration at the end
            if where == "own":
                res.frames_in += part.size
            out = owner.filter(pipe.push(part))
            for s in sinks:
                s.on_output(out)
    if seg.time_to_ns is not None and not res.out_wall_s:  # nothing read after its end
        res.frames_decoded = pipe.decoder.frames_decoded + _held(pipe) - decoded
    pipe.analysis_states = {}
    out = owner.filter(pipe.finish())
    if seg.time_to_ns is None:  # the last segment: what the end flushes is its own
        res.frames_decoded = pipe.decoder.frames_decoded - decoded
    res.analysis = {ch: owned(st, seg.own_from, seg.own_to)
                    for ch, st in pipe.analysis_states.items()}
    for s in sinks:
        s.on_output(out)
        s.close(None)
    _collect(pipe, seg, owner, res)
    w = pipe.settings.wheels
    if seg.own_from is not None and w.enabled and any(
            sep.stats.count for sep in pipe.separators.values()):
        res.short_of = max(0, max(w.revolutions + 2 * w.update_every - sep.settled_revolutions
                                  for sep in pipe.separators.values()))
    for s in sinks:
        if isinstance(s, ProfileWriter):
            res.profile_points = s.points
    end = time.perf_counter()
    res.wall_s, res.cpu_s = end - t0, time.process_time() - c0
    res.ended_at = time.time()
    res.pid, res.peak_rss_mb = os.getpid(), peak_rss_mb()
    res.out_wall_s = end - res.out_wall_s if res.out_wall_s else 0.0
    return res


def _collect(pipe: Pipeline, seg: Segment, owner: _Owner, res: SegmentResult) -> None:
    """The pipeline-level accounting the segment owns."""
    res.events = [e for e in pipe.log.events if seg.owns_sample(e.sample_index)]
    res.event_chainage = [(c, e) for c, e in pipe.event_chainage
                          if seg.owns_sample(e.sample_index)]
    c0, sign = pipe.cfg.run.start_chainage_m, pipe.cfg.run.sign
    res.gps_track = [g for g in pipe.gps_track
                     if owner.path_owned(float(distance_at(g[0], c0, sign)))]
    res.samples = {ch: (c.samples_in, c.samples_unplaced) for ch, c in pipe.chains.items()}
    res.wheel = {ch: s.sums() for ch, s in pipe.separators.items()}
    res.agreement = {r: (p.sums, p.cross, p.blocks) for r, p in owner.agreement._pairs.items()}


def _merge_lists(session: Session, r: SegmentResult | Piece) -> None:
    """Add a segment's (or a piece's) growing lists to the parent's session, in order."""
    session.findings += r.findings
    if session.rerun is not None:
        session.rerun._keep_spectrogram(r.sections)
    session.sleeper_passing += r.sleeper_passing
    for ch, trace in r.bands:
        session._keep_flagged(ch, session._acceptance[ch].push(trace))


def merge_into(session: Session, r: SegmentResult) -> None:
    """Add one segment's owned results to the parent's session (segments in order): its
    pieces first (each file deleted once merged), then the rest."""
    import pickle

    for name in r.pieces:
        with open(name, "rb") as f:
            _merge_lists(session, pickle.load(f))
        os.unlink(name)
    r.pieces = []
    for ch, n in r.points.items():
        st = session._stats[ch]
        st.points += n
        a, b = r.first_last[ch]
        if math.isnan(st.first_chainage):
            st.first_chainage = a
        st.last_chainage = b
    s, k, lo, hi = r.speed
    session._speed_sum += s
    session._speed_n += k
    session._speed_min = min(session._speed_min, lo)
    session._speed_max = max(session._speed_max, hi)
    if k:
        session.last_chainage_m, session.last_speed_ms = r.last
    for rail, (sums, cross, blocks) in r.agreement.items():
        p = session.agreement._pairs[rail]
        p.sums += sums
        p.cross += cross
        p.blocks += blocks
    _merge_lists(session, r)
    pipe = session.pipeline
    for ev in r.events:
        pipe.log.add(ev)
    pipe._event_cursor = len(pipe.log.events)  # placed already, by their segment
    pipe.event_chainage += r.event_chainage
    pipe.gps_track += r.gps_track
    pipe.decoder.frames_in += r.frames_in
    pipe.decoder.frames_decoded += r.frames_decoded
    for ch, (n_in, n_un) in r.samples.items():
        pipe.chains[ch].samples_in += n_in
        pipe.chains[ch].samples_unplaced += n_un
    for ch, sums in r.wheel.items():  # in the run's order
        pipe.separators[ch].add_sums(*sums)


def rerun_binary() -> str:
    """The ``rerun`` command beside this interpreter (else on PATH)."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else (shutil.which("rerun") or "rerun")


def merge_rrd(parts: list[Path], out: Path) -> None:
    """``rerun rrd merge PARTS -o OUT``: the segments' recordings (one recording id) as one
    file."""
    tmp = out.with_name(f".{out.name}.merge.tmp")
    done = subprocess.run([rerun_binary(), "rrd", "merge", *map(str, parts), "-o", str(tmp)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ConfigError(f"{out}: rerun rrd merge failed ({done.stderr.strip()[-300:]})")
    os.replace(tmp, out)


def merge_profiles(parts: list[Path], out: Path) -> None:
    """The segments' Parquet profiles, in order, as one file (row groups copied)."""
    import pyarrow.parquet as pq

    tmp = out.with_name(f".{out.name}.merge.tmp")
    writer = None
    try:
        for p in parts:
            f = pq.ParquetFile(str(p))
            if writer is None:
                writer = pq.ParquetWriter(str(tmp), f.schema_arrow, compression="zstd")
            for i in range(f.num_row_groups):
                writer.write_table(f.read_row_group(i))
    finally:
        if writer is not None:
            writer.close()
    os.replace(tmp, out)


def _part(parts: Path, kind: str, seg: Segment, wanted: bool) -> Path | None:
    if not wanted:
        return None
    return parts / (f"profile-{seg.index:05d}.parquet" if kind == "profile"
                    else f"rerun-{seg.index:05d}.rrd")


def _context() -> Any:
    """The worker processes' start method.

    ``fork`` where this process runs no thread but its main one (Linux): the pool's
    processes are all forked at its first submit (:func:`start_workers`), before the
    pool's manager thread and before this process starts anything else (the Rerun
    writer's threads, a progress bar), and they have the chain imported from the start
    (~20 ms each, against 1–1.5 s for a server process to import it). Otherwise
    ``forkserver`` (a clean server process that imports the chain once, each worker forked
    from it): forking a process that runs other threads would copy their locks in
    whatever state they are, and ``spawn`` would import the chain again in every worker."""
    import multiprocessing

    if (sys.platform.startswith("linux") and threading.active_count() == 1
            and "fork" in multiprocessing.get_all_start_methods()):
        return multiprocessing.get_context("fork")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["corrmeas.parallel"])
    return ctx


def _ready() -> None:
    """A first task for each worker: the pool's processes start as soon as it is made."""


def start_workers(pool: ProcessPoolExecutor, workers: int,
                  method: str = "forkserver") -> threading.Thread | None:
    """Start the pool's processes (a no-op task each). Forked from this process
    (``method`` "fork") they start here and now, all at the first submit, before any
    thread does (None is returned). From a forkserver, in a thread: ``submit`` starts a
    process and waits for the server, which imports the chain first (a second or more),
    so this process reads the run meanwhile."""
    if method == "fork":
        for _ in range(workers):
            pool.submit(_ready)
        return None
    th = threading.Thread(target=lambda: [pool.submit(_ready) for _ in range(workers)],
                          name="corrmeas-workers-start", daemon=True)
    th.start()
    return th


def parallel_latches(pool: ProcessPoolExecutor, path: Path, cfg: RunConfig, workers: int,
                     starting: threading.Thread | None = None) -> Latches:
    """The latch pass in parts (windows of log time, :func:`~corrmeas.segments.latch_rows`),
    joined in order: this process reads them from the first while the workers start
    (``starting``), then the rest are queued to the pool from the last and this process
    goes on taking them from the first, each one whose task it can still cancel (not yet
    picked up). One pass here if the run has no statistics to cut it by; raises
    :class:`DamagedChunkError` if a window cannot be read."""
    from corrmeas.segments import LatchRows, latch_rows, latch_windows, latches_of, read_latches

    windows = latch_windows(path, 4 * workers)
    if windows is None:
        return read_latches(path, cfg)
    parts: list[LatchRows] = []
    futures: dict[int, Future[LatchRows]] = {}
    try:
        while starting is not None and starting.is_alive() and len(parts) < len(windows):
            parts.append(latch_rows(path, *windows[len(parts)]))
        rest = range(len(parts), len(windows))
        futures = {k: pool.submit(latch_rows, path, *windows[k]) for k in reversed(rest)}
        for k in rest:
            f = futures[k]
            parts.append(latch_rows(path, *windows[k]) if f.cancel() else f.result())
    except Exception as err:  # any codec's error on a damaged chunk (zstd, lz4, CRC)
        for f in futures.values():
            f.cancel()
        raise DamagedChunkError(str(err)) from err
    return latches_of(parts, cfg, path)


class DamagedChunkError(Exception):
    """A chunk of an indexed MCAP run could not be read (a flipped byte: the codec's or
    the CRC's error): the run is then read once, up to the damage, into a clean copy."""


def run_segments(pool: ProcessPoolExecutor, path: Path, cfg: RunConfig,
                 settings: PipelineSettings | None, segs: list[Segment], lat: Latches,
                 workers: int, name: str, parts: Path, profile: bool, rrd: bool,
                 batch_frames: int) -> Any:
    """Process the segments on the pool's ``workers`` processes; yield their results in
    order. At most ``workers + 1`` segments are in flight (on disk: their pieces; in
    memory: what each holds at its end)."""
    pending: deque[Future[SegmentResult]] = deque()
    todo = iter(segs)

    def submit() -> None:
        seg = next(todo, None)
        if seg is not None:
            pending.append(pool.submit(
                process_segment, path, cfg, settings, seg, name,
                _part(parts, "profile", seg, profile), _part(parts, "rerun", seg, rrd),
                batch_frames, parts, PIECE_S))

    for _ in range(workers + 1):
        submit()
    while pending:
        r = pending.popleft().result()
        seg = segs[r.index]
        tries = 0
        while r.short_of and seg.read_from_ns is not None and tries < 4:
            # the lead-in held a gap: fewer valid revolutions than the wheel stage's
            # window before the segment; read further back, in this process's turn
            seg = longer_lead(seg, lat, r.short_of)
            for piece in r.pieces:  # (the try's pieces: done again, and written again)
                os.unlink(piece)
            r = pool.submit(process_segment, path, cfg, settings, seg, name,
                            _part(parts, "profile", seg, profile),
                            _part(parts, "rerun", seg, rrd), batch_frames, parts,
                            PIECE_S).result()
            tries += 1
        r.retries = tries
        submit()
        yield r


def new_parts_dir(near: Path | None) -> Path:
    """A temporary folder for the segments' parts (beside the output, if given)."""
    return Path(tempfile.mkdtemp(prefix=".corrmeas-parts-",
                                 dir=None if near is None else near.parent))


def parent_outputs(outputs: Outputs, parts: Path) -> Outputs:
    """The parent session's outputs: the report; its Rerun part (the run-end entities)."""
    rerun = None if outputs.rerun is None else RerunTarget(rrd=parts / "rerun-end.rrd")
    return Outputs(rerun=rerun, report=outputs.report, criteria=outputs.criteria,
                   grinding_gap_m=outputs.grinding_gap_m)


@dataclass
class SplitResult:
    """What :func:`replay_split` gives :func:`corrmeas.offline.replay` to return."""

    summary: Any
    findings: list[tuple[int, Finding]]
    seen_by: list[tuple[int, ...]]
    grinding: list[Any]
    report: dict[str, Any]
    profile_points: int
    segments: list[SegmentResult]
    #: wall time outside the workers' processing (plan, the merge after the last worker,
    #: close)
    serial_s: float
    phases_s: dict[str, float]  # the latch pass, the merges, the close, the files' merges
    damage: str | None = None  # where the run is damaged (processed up to there)
    start_method: str = ""  # how the worker processes were started (fork, forkserver)


def replay_split(rec: Any, cfg: RunConfig, outputs: Outputs, *, workers: int,
                 segment_s: float | None, batch_frames: int, extra: bool = False,
                 settings: PipelineSettings | None = None,
                 on_segment: Callable[[int, int, float], None] | None = None) -> SplitResult:
    """:func:`~corrmeas.offline.replay` of an MCAP run over ``workers`` processes;
    ``on_segment(done, segments, run_s)`` once the run is cut and after each segment is
    merged (progress)."""
    import json

    from corrmeas.segments import plan_segments

    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if extra:
        raise ConfigError("replay(workers > 1) takes no sinks= and no keep_profiles=")
    if outputs.rerun is not None and outputs.rerun.rrd is None:
        raise ConfigError("--workers > 1 writes the Rerun recording to a file (--rrd FILE), "
                          "not to a viewer")
    t0 = time.perf_counter()
    settings = settings or PipelineSettings()
    near = outputs.report or outputs.profile or (outputs.rerun.rrd if outputs.rerun else None)
    parts = new_parts_dir(near)
    busy = 0.0
    results: list[SegmentResult] = []
    phases: dict[str, float] = {}
    try:
        ctx = _context()
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            starting = start_workers(pool, workers, ctx.get_start_method())
            path, damage = Path(rec.path), None
            if rec.kind != "mcap" or rec.duration_s is None:  # no chunk index to seek by
                path, damage = copy_to_mcap(rec, cfg, parts / "run.mcap")
                phases["read once into an MCAP copy"] = time.perf_counter() - t0
            t_lat = time.perf_counter()
            try:
                lat = parallel_latches(pool, path, cfg, workers, starting)
            except DamagedChunkError:  # read once up to the damage, as the serial replay
                path, damage = copy_to_mcap(rec, cfg, parts / "run.mcap")
                lat = parallel_latches(pool, path, cfg, workers, starting)
            if starting is not None:
                starting.join()
            duration = float(lat.time_ns[-1] - lat.time_ns[0]) / 1e9
            segs = plan_segments(lat, cfg, settings, segment_s if segment_s is not None
                                 else balanced(duration, SEGMENT_S, workers))
            phases[LATCH] = time.perf_counter() - t_lat
            session = Session(cfg, parent_outputs(outputs, parts), source=str(rec.path),
                              start_time_ns=rec.start_time_ns, settings=settings)
            t_run = time.perf_counter()
            merging, ended = 0.0, 0.0
            joiners: dict[int, Joiner] = {}
            spans = segment_spans(segs, lat)
            if on_segment is not None:
                on_segment(0, len(segs), 0.0)
            for r in run_segments(pool, path, cfg, settings, segs, lat, workers,
                                  Path(rec.path).stem, parts, outputs.profile is not None,
                                  outputs.rerun is not None, batch_frames):
                t_merge = time.perf_counter()
                merge_into(session, r)
                for ch, st in r.analysis.items():
                    joiners.setdefault(ch, Joiner()).add(st)
                merging += time.perf_counter() - t_merge
                ended = max(ended, r.ended_at)
                results.append(_timings(r))  # the rest is merged: memory stays the session's
                if on_segment is not None:
                    on_segment(len(results), len(segs), sum(spans[: len(results)]))
            busy = time.perf_counter() - t_run
            phases[MERGES] = merging
            phases[TAIL] = min(max(0.0, time.time() - ended), busy)
        t_close = time.perf_counter()
        session.pipeline.joined_states = {ch: j.state() for ch, j in joiners.items()}
        summary = session.close(damage=damage)
        report = json.loads(session.report_text)
        points = sum(r.profile_points for r in results)
        t_files = time.perf_counter()
        phases["close (classify, decide, report)"] = t_files - t_close
        if outputs.profile is not None:
            merge_profiles([parts / f"profile-{s.index:05d}.parquet" for s in segs],
                           outputs.profile)
        if outputs.rerun is not None and outputs.rerun.rrd is not None:
            merge_rrd([parts / "rerun-end.rrd",
                       *(parts / f"rerun-{s.index:05d}.rrd" for s in segs)], outputs.rerun.rrd)
        phases["file merges"] = time.perf_counter() - t_files
    finally:
        shutil.rmtree(parts, ignore_errors=True)
    return SplitResult(summary, list(session.findings), list(session.seen_by),
                       list(session.grinding), report, points, results,
                       time.perf_counter() - t0 - busy + phases[TAIL], phases, damage,
                       ctx.get_start_method())


def segment_spans(segs: list[Segment], lat: Latches) -> list[float]:
    """Each segment's own seconds of run (from its first latch to the next one's; the
    first from the run's first latch, the last to its last)."""
    t0, t1 = int(lat.time_ns[0]), int(lat.time_ns[-1])
    return [((t1 if s.time_to_ns is None else s.time_to_ns)
             - (t0 if s.time_from_ns is None else s.time_from_ns)) / 1e9 for s in segs]


def balanced(duration_s: float, segment_s: float, workers: int) -> float:
    """The segment length at most ``segment_s`` that cuts a run of ``duration_s`` into a
    multiple of ``workers`` segments (no worker idle at the end while another works
    through a last round): 600 s, 120 s, 2 workers → 100 s (6 segments)."""
    rounds = max(1, math.ceil(duration_s / (workers * segment_s) - 1e-9))
    return max(duration_s / (rounds * workers), 1e-3)


def copy_to_mcap(rec: Any, cfg: RunConfig, out: Path) -> tuple[Path, str | None]:
    """A CAN log, or an MCAP run without its chunk index (damaged), read once into an
    MCAP copy the workers seek in: the frames as read, up to any damage (its message
    returned, as the serial replay reports it)."""
    from corrmeas.errors import DamagedLogError
    from corrmeas.protocol.logformat import RunWriter

    damage = None
    with RunWriter(out, config_toml=cfg.text, fsync=False, batch_frames=2000,
                   start_time_ns=rec.start_time_ns or 0) as w:
        try:
            for batch in rec.batches():
                if batch.size:
                    w.add_batch(np.ascontiguousarray(batch))
        except DamagedLogError as err:
            damage = str(err)
        except ValueError as err:  # a frame the MCAP run format cannot hold
            raise ConfigError(f"{rec.path}: cannot be split into segments ({err}); replay "
                              "it with --workers 1") from err
    return out, damage
