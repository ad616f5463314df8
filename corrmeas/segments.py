"""One recorded run cut into time segments that are processed apart: the plan, and one
segment's processing.

A segment owns the stretch ``[own_from, own_to)`` of the run's distance grid (grid index,
the same for every channel) and the sample indices ``[sample_from, sample_to)`` of the
acquisition clock; it is *read* from a lead-in before its start to a lead-out after its
end, so that every stateful stage has settled on what it owns (docs/scale.md):

- the odometer continues the run's own path distance: the tracker is seeded with the
  latch before the segment's first one (its raw count and the run's distance there,
  from :func:`plan_segments`' pass over the odometer frames);
- the geometry filter (``filter_duration_s``), the odometers' smoothing windows and the
  resampling kernel need seconds; the wheel stage needs its window of ``revolutions``
  valid revolutions plus one update block (``update_every``; its updates are keyed to the
  revolution number, :mod:`corrmeas.dsp.wheelsync`); the analysis needs its block
  context (:class:`~corrmeas.analysis.plan.Plan`: ``before``), its blocks falling on
  multiples of ``block_m`` of the path whatever the first piece
  (:class:`corrmeas.pipeline._ChannelAnalysis`);
- the lead-out carries on past the segment's end for the same context after it and the
  axles behind the odometer wheel.

The whole-run accounting (summary, grinding decision, wheel reports) is made once from
the merged segments by :mod:`corrmeas.parallel`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.plan import Plan
from corrmeas.config import RunConfig
from corrmeas.errors import DamagedLogError, LogFormatError
from corrmeas.pipeline import PipelineSettings
from corrmeas.protocol import dbc
from corrmeas.protocol.logformat import FRAME_DTYPE, read_run, select_payloads

#: the odometer message's identifier and payload length (the DBC's)
_ODO_ID = dbc.MESSAGE_IDS["ODOMETER"]
_ODO_LEN = 12


@dataclass(frozen=True)
class Latches:
    """The run's odometer latches as the tracker takes them (sorted, each SampleIndex
    once): frame time (ns), SampleIndex, raw count, the signed pulses since the first
    latch, the run's path distance (m) and its running maximum (the distance reached, m)."""

    time_ns: NDArray[np.int64]
    sample_index: NDArray[np.int64]
    count: NDArray[np.int64]
    pulses: NDArray[np.int64]
    distance_m: NDArray[np.float64]
    reached_m: NDArray[np.float64]


@dataclass(frozen=True)
class Segment:
    """One segment of a run (see the module docstring); None: unbounded on that side.

    ``read_from_ns``/``read_to_ns`` are message log times (the MCAP chunk index seeks by
    them); ``seed_table`` holds the latches around the read window's start (SampleIndex,
    raw count, signed pulses since the run's first latch), from which a worker seeds its
    odometers with the one before its first decoded latch."""

    index: int
    read_from_ns: int | None
    read_to_ns: int | None
    own_from: int | None
    own_to: int | None
    sample_from: int | None
    sample_to: int | None
    time_from_ns: int | None
    time_to_ns: int | None
    seed_table: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]] | None
    #: grid index from which the segment's geometry is the run's (its lead-in's seconds
    #: over), and those seconds; None: from the run's start
    exact_from: int | None = None
    settle_s: float = 0.0
    exact_margin_m: float = 0.0  # (the largest axle offset: every channel's grid)
    dx_m: float = 1e-3

    def owns_grid(self, j: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Which grid indices ``j`` this segment owns."""
        ok = np.ones(np.shape(j), bool)
        if self.own_from is not None:
            ok &= j >= self.own_from
        if self.own_to is not None:
            ok &= j < self.own_to
        return ok

    def owns_sample(self, si: int | None) -> bool:
        """Whether this segment owns the event at sample index ``si`` (an event without
        one goes to the first segment)."""
        if si is None:
            return self.index == 0
        return ((self.sample_from is None or si >= self.sample_from)
                and (self.sample_to is None or si < self.sample_to))


def lead_in(cfg: RunConfig, s: PipelineSettings) -> tuple[float, float]:
    """The lead-in a segment needs before its start: (seconds, metres), the one after the
    other.

    Seconds, first: until the geometry is the run's — the geometry filter's length (its
    history full) and one aligned piece (``filter_chunk``: the first piece pushed whole
    with a full history), the longer odometer window (its first latches are fitted at
    the edge) and one second more (the resampling kernel, the sample waits). Metres, then:
    the wheel stage's window and two update blocks of revolutions (then its history and
    estimate are the run's), the analysis' block and its context before, twice the
    largest axle offset, and 20 m."""
    seconds = (s.filter_duration_s + s.filter_chunk / cfg.daq.sample_rate_hz
               + max(s.odometer_smoothing_s, s.wheels.phase_smoothing_s) + 1.0)
    plan = Plan.make(s.analysis, s.dx_m, cfg.vehicle.circumference_m)
    wheel = ((s.wheels.revolutions + 2 * s.wheels.update_every) * cfg.vehicle.circumference_m
             if s.wheels.enabled else 0.0)
    offsets = max((abs(cfg.offset_m(c.index)) for c in cfg.channels), default=0.0)
    metres = wheel + (plan.before + plan.block) * s.dx_m + 2 * offsets + 20.0
    return seconds, metres


def lead_out(cfg: RunConfig, s: PipelineSettings) -> tuple[float, float]:
    """The lead-out a segment reads past its end: (seconds, metres): the analysis'
    context after a block (and a whole block: the segment's last block ends up to one
    block after it), twice the axle offsets, 20 m; the longer odometer window (the end of
    the input smooths its last latches otherwise) and 2 s. What waits at the end (samples
    for the odometer or for the filter's aligned piece) is processed by the end of the
    input all the same."""
    plan = Plan.make(s.analysis, s.dx_m, cfg.vehicle.circumference_m)
    offsets = max((abs(cfg.offset_m(c.index)) for c in cfg.channels), default=0.0)
    seconds = max(s.odometer_smoothing_s, s.wheels.phase_smoothing_s) + 2.0
    return seconds, (plan.after + plan.block) * s.dx_m + 2 * offsets + 20.0


LatchRows = tuple[list[NDArray[np.int64]], list[NDArray[np.uint8]]]


def read_latches(path: Path, cfg: RunConfig) -> Latches:
    """One pass over the run's frames for its odometer latches (the split's one reading
    of the whole run; :func:`latch_rows` reads it in parts, in parallel)."""
    t: list[NDArray[np.int64]] = []
    rows: list[NDArray[np.uint8]] = []
    try:
        for batch in read_run(path):
            sel = select_payloads(batch, _ODO_ID, _ODO_LEN)
            if sel.timestamp_ns.size:
                t.append(sel.timestamp_ns)
                rows.append(sel.payloads)
    except DamagedLogError:
        pass  # the segments cover what precedes the damage; each worker finds it too
    return latches_of([(t, rows)], cfg, path)


def latch_windows(path: Path, n: int) -> list[tuple[int | None, int | None]] | None:
    """``n`` consecutive windows of message log time that cover the MCAP run (the first
    open before, the last after), from its summary's statistics; None without them."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    st = None if summary is None else summary.statistics
    if st is None or st.message_count == 0 or n < 2:
        return None
    a, b = int(st.message_start_time), int(st.message_end_time)
    cuts = [a + (b - a) * k // n for k in range(1, n)]
    edges: list[int | None] = [None, *cuts, None]
    return [(edges[k], edges[k + 1]) for k in range(n)]


def latch_rows(path: Path, start_ns: int | None, end_ns: int | None) -> LatchRows:
    """The odometer frames (times, payloads) of the messages whose log time is in
    ``[start_ns, end_ns)``, read through the chunk index: one part of the latch pass (in
    a worker; :func:`latches_of` joins the parts in order)."""
    t: list[NDArray[np.int64]] = []
    rows: list[NDArray[np.uint8]] = []
    for batch in mcap_window(path, start_ns, end_ns, 1 << 16):
        sel = select_payloads(batch, _ODO_ID, _ODO_LEN)
        if sel.timestamp_ns.size:
            t.append(sel.timestamp_ns)
            rows.append(sel.payloads)
    return t, rows


def latches_of(parts: list[LatchRows], cfg: RunConfig, path: Path) -> Latches:
    """The latches from the odometer frames read (the parts in log-time order)."""
    t = [x for p in parts for x in p[0]]
    rows = [x for p in parts for x in p[1]]
    if not t:
        raise LogFormatError(f"{path}: no odometer latches to split the run by")
    o = dbc.decode_odometer(np.concatenate(rows))
    times = np.concatenate(t)
    ok = o.direction <= 1
    si, cnt = o.sample_index[ok], o.pulse_count[ok].astype(np.int64)
    rev, times = o.direction[ok] == 1, times[ok]
    order = np.argsort(si, kind="stable")
    si, cnt, rev, times = si[order], cnt[order], rev[order], times[order]
    keep = np.concatenate([[True], np.diff(si) > 0])
    si, cnt, rev, times = si[keep], cnt[keep], rev[keep], times[keep]
    d = np.diff(cnt) % (1 << 32)
    pulses = np.concatenate([[0], np.cumsum(np.where(rev[1:], -d, d))])  # as the tracker
    dist = pulses * cfg.vehicle.metres_per_pulse
    return Latches(times, si, cnt, pulses, dist, np.maximum.accumulate(dist))


def plan_segments(lat: Latches, cfg: RunConfig, s: PipelineSettings,
                  segment_s: float) -> list[Segment]:
    """Cut the run into segments of ``segment_s`` seconds of log time (the last one
    takes a remainder shorter than half a segment), each with its lead-in and lead-out."""
    t0, t1 = int(lat.time_ns[0]), int(lat.time_ns[-1])
    step = max(1, round(segment_s * 1e9))
    n = max(1, round((t1 - t0) / step))
    cuts = [t0 + k * step for k in range(1, n)]
    bounds = [int(np.searchsorted(lat.time_ns, c)) for c in cuts]  # a latch at each cut
    bounds = sorted({b for b in bounds if 0 < b < lat.time_ns.size})
    in_s, in_m = lead_in(cfg, s)
    out_s, out_m = lead_out(cfg, s)
    dx = s.dx_m
    block = Plan.make(s.analysis, dx, cfg.vehicle.circumference_m).block
    offsets = max((abs(cfg.offset_m(c.index)) for c in cfg.channels), default=0.0)
    exact = 0
    segs: list[Segment] = []
    edges: list[int | None] = [None, *bounds, None]
    for k in range(len(edges) - 1):
        a, b = edges[k], edges[k + 1]
        read_from = own_from = sample_from = time_from = None
        table = None
        if a is not None:
            start_m = float(lat.reached_m[a])
            own_from = math.ceil(start_m / dx - 1e-9)
            sample_from = int(lat.sample_index[a])
            time_from = int(lat.time_ns[a])
            # the lead-in's metres hold a whole analysis block before the segment: the
            # block the segment's first owned point lies in begins only so far before it
            need_m = in_m - (block - own_from % block) * dx
            by_m = max(0, int(np.searchsorted(lat.reached_m, start_m - need_m,
                                              side="right")) - 1)
            # the seconds before the metres: the geometry is the run's when they begin
            first = max(0, int(np.searchsorted(lat.time_ns, int(lat.time_ns[by_m])
                                               - round(in_s * 1e9))) - 1)
            exact = math.ceil((float(lat.reached_m[by_m]) + offsets) / dx)
            if first > 0:  # else read from the file's start, as the whole run
                read_from = int(lat.time_ns[first])
                lo, hi = max(0, first - 200), min(lat.time_ns.size, first + 200)
                table = (lat.sample_index[lo:hi].copy(), lat.count[lo:hi].copy(),
                         lat.pulses[lo:hi].copy())
        read_to = own_to = sample_to = time_to = None
        if b is not None:
            end_m = float(lat.reached_m[b])
            own_to = math.ceil(end_m / dx - 1e-9)
            sample_to = int(lat.sample_index[b])
            time_to = int(lat.time_ns[b])
            # (and the lead-out's a whole block after it: the block the last owned
            # point lies in ends so far after the segment's end)
            by_m = int(np.searchsorted(lat.reached_m,
                                       end_m + out_m - (block - (-own_to) % block) * dx))
            by_s = int(np.searchsorted(lat.time_ns, time_to + round(out_s * 1e9)))
            last = max(by_m, by_s)
            read_to = None if last >= lat.time_ns.size else int(lat.time_ns[last])
        segs.append(Segment(k, read_from, read_to, own_from, own_to, sample_from, sample_to,
                            time_from, time_to, table,
                            exact if read_from is not None else None, in_s, offsets, dx))
    return segs


def mcap_window(path: Path, start_ns: int | None, end_ns: int | None,
                frames: int) -> Iterator[np.ndarray]:
    """The run's frame batches whose message log time is in ``[start_ns, end_ns)``, read
    through the MCAP chunk index (``mcap``'s ``iter_messages``: ``starting_at`` and
    ``ending_before``, or the ``start_time``/``end_time`` of versions before them),
    joined into batches of at least ``frames`` frames."""
    import inspect

    from mcap.reader import make_reader

    from corrmeas.protocol.logformat import BATCH_ENCODING

    pending: list[np.ndarray] = []
    n = 0
    with path.open("rb") as f:
        reader = make_reader(f)
        names = inspect.signature(reader.iter_messages).parameters
        window: dict[str, Any] = (
            {"starting_at": start_ns, "ending_before": end_ns} if "starting_at" in names
            else {"start_time": start_ns, "end_time": end_ns})
        for _, channel, msg in reader.iter_messages(**window, log_time_order=True):
            if channel.message_encoding != BATCH_ENCODING:
                continue
            b = np.frombuffer(msg.data, dtype=FRAME_DTYPE)
            pending.append(b)
            n += b.size
            if n >= frames:
                yield np.concatenate(pending)
                pending, n = [], 0
    if pending:
        yield np.concatenate(pending)


def longer_lead(seg: Segment, lat: Latches, revolutions_short: int) -> Segment:
    """``seg`` read from further back: its lead-in lacked ``revolutions_short`` valid
    wheel revolutions (a gap in it, where no revolution is averaged); the lead-in grows by
    the distance since the read window's start again (doubled) and at least 20 s."""
    if seg.read_from_ns is None or seg.time_from_ns is None:
        return seg
    first = int(np.searchsorted(lat.time_ns, seg.read_from_ns))
    start = int(np.searchsorted(lat.time_ns, seg.time_from_ns))
    span_m = float(lat.reached_m[start] - lat.reached_m[first])
    by_m = int(np.searchsorted(lat.reached_m, lat.reached_m[first] - max(span_m, 1.0),
                               side="right")) - 1
    by_s = int(np.searchsorted(lat.time_ns, seg.read_from_ns - 20_000_000_000)) - 1
    new = max(0, min(by_m, by_s))
    if new == 0:
        return dataclasses.replace(seg, read_from_ns=None, seed_table=None, exact_from=None)
    lo, hi = max(0, new - 200), min(lat.time_ns.size, new + 200)
    table = (lat.sample_index[lo:hi].copy(), lat.count[lo:hi].copy(), lat.pulses[lo:hi].copy())
    settled = min(int(np.searchsorted(lat.time_ns, int(lat.time_ns[new])
                                      + round(seg.settle_s * 1e9))), lat.time_ns.size - 1)
    exact = math.ceil((float(lat.reached_m[settled]) + seg.exact_margin_m) / seg.dx_m)
    return dataclasses.replace(seg, read_from_ns=int(lat.time_ns[new]), seed_table=table,
                               exact_from=exact)
