"""Fault injection for the reliability tests and ``benchmarks/reliability.py``.

:func:`clean` makes the frames of a clean run (two channels, odometer, GPS, status) with
the plumbing generator; :func:`inject` applies one kind of fault to them and says exactly
what the ingest must report: the irregularity counts (every kind), the sample spans
whose geometry must be missing, and the events that must be placed at a chainage (and
those found only long after they happened, ``late``).
Every choice is drawn from a seeded generator, so a kind always gives the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np

from corrmeas.decode.irregularities import KINDS as IRREGULARITY_KINDS
from corrmeas.protocol import dbc
from corrmeas.protocol.logformat import FRAME_DTYPE, FrameFlags
from tests import framegen
from tests.test_pipeline import CFG

N = dbc.ABA_SAMPLES_PER_FRAME
FS = CFG.daq.sample_rate_hz
SPEED_MS = 10.0
CHANNELS = tuple(c.index for c in CFG.channels)  # (0, 3)
ODO = dbc.MESSAGE_IDS["ODOMETER"]
GPS = dbc.MESSAGE_IDS["GPS"]
STATUS = dbc.MESSAGE_IDS["DAQ_STATUS"]
FD_BRS = int(FrameFlags.IS_FD | FrameFlags.BITRATE_SWITCH)

KINDS = ("none", "lost_random", "lost_burst", "duplicate", "reorder", "wrong_length",
         "unknown_id", "random_payload", "channel_stops", "odometer_stops", "flagged",
         "bus_silent")
"""Fault kinds :func:`inject` knows (``bus_silent`` also makes the sender pause)."""


@dataclass(frozen=True)
class Span:
    """Sample indices [first, end) whose geometry must be missing on ``channels``.

    ``settle``: the samples were lost (the filter then settles for a while after the
    span, where geometry may be missing too); else they were only not placed (odometer).
    """

    channels: tuple[int, ...]
    first: int
    end: int
    settle: bool


@dataclass
class Faulted:
    """A run with one kind of fault, and what the ingest must make of it."""

    kind: str
    frames: np.ndarray  # what the sender puts on the bus, in bus order
    injected: int  # faults injected (frames dropped, added or altered)
    counts: dict[str, int]  # exact irregularity counts, every kind
    missing: list[Span] = field(default_factory=list)
    events: list[tuple[str, int | None, int]] = field(default_factory=list)  # kind, ch, index
    # events only found long after they happened (a silence is a silence after a while)
    late: list[tuple[str, int | None, int]] = field(default_factory=list)
    pause: tuple[int, float] | None = None  # the sender pauses (s) before frame [pos]


def clean(seconds: float = 6.0, seed: int = 1) -> np.ndarray:
    """Frames of a clean run: channels 0 and 3 at 8192 Hz, 10 m/s, odometer at 64 Hz,
    GPS at 10 Hz, status at 1 Hz."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    fr = framegen.frames({ch: rng.standard_normal(n) for ch in CHANNELS}, FS, SPEED_MS,
                         CFG.vehicle.metres_per_pulse)
    si = np.arange(0, n - n % N, int(FS / 10))
    gps = dbc.layout("GPS").encode({
        "Seq": np.arange(si.size) % 256, "FixQuality": 1, "NumSatellites": 9,
        "Latitude": 47.3769 + 1e-5 * np.arange(si.size), "Longitude": 8.5417,
        "SampleIndex": si})
    extra = np.zeros(si.size, FRAME_DTYPE)
    extra["timestamp_ns"] = np.round((si / FS + 2e-4) * 1e9).astype(np.int64)
    extra["arbitration_id"], extra["flags"], extra["length"] = GPS, FD_BRS, gps.shape[1]
    extra["data"][:, : gps.shape[1]] = gps
    out = np.concatenate([fr, extra])
    return out[np.argsort(out["timestamp_ns"], kind="stable")]


def sample_index(frames: np.ndarray) -> np.ndarray:
    """SampleIndex of every frame as generated (-1 where the ID has none we know)."""
    ids = frames["arbitration_id"]
    out = np.full(frames.size, -1, np.int64)
    for mid, first in [(i, 3) for i in dbc.ABA_IDS] + [(ODO, 6), (GPS, 10), (STATUS, 20)]:
        sel = ids == mid
        b = frames["data"][sel, first:first + 5].astype(np.int64)
        out[sel] = (b * (256 ** np.arange(5))).sum(axis=1)
    return out


def _zero_counts() -> dict[str, int]:
    return dict.fromkeys(IRREGULARITY_KINDS, 0)


def _aba_positions(frames: np.ndarray, ch: int) -> np.ndarray:
    return np.flatnonzero(frames["arbitration_id"] == dbc.ABA_IDS[ch])


def _spread(rng: np.random.Generator, lo: int, hi: int, k: int, spacing: int) -> np.ndarray:
    """k sorted integers in [lo, hi) at least ``spacing`` apart."""
    while True:
        picks = np.sort(rng.choice(np.arange(lo, hi), k, replace=False))
        if k < 2 or np.diff(picks).min() >= spacing:
            return picks


def _frame(mid: int, payload: np.ndarray, ts: int, flags: int = FD_BRS) -> np.ndarray:
    f = np.zeros(1, FRAME_DTYPE)
    f["timestamp_ns"], f["arbitration_id"], f["flags"] = ts, mid, flags
    f["length"] = payload.size
    f["data"][0, : payload.size] = payload
    return f


def _insert(frames: np.ndarray, at: np.ndarray, new: list[np.ndarray]) -> np.ndarray:
    """Insert ``new[i]`` before position ``at[i]`` (positions in the original array)."""
    order = np.argsort(at, kind="stable")
    parts, prev = [], 0
    for i in order:
        parts += [frames[prev:at[i]], new[i]]
        prev = int(at[i])
    parts.append(frames[prev:])
    return np.concatenate(parts)


def _lost_span(frames: np.ndarray, drop: np.ndarray) -> list[Span]:
    """Spans of samples lost with the dropped ABA frames, per channel."""
    si = sample_index(frames)
    spans = []
    for ch in CHANNELS:
        k = np.sort(si[drop & (frames["arbitration_id"] == dbc.ABA_IDS[ch])])
        if k.size:
            breaks = np.flatnonzero(np.diff(k) != N) + 1
            for part in np.split(k, breaks):
                spans.append(Span((ch,), int(part[0]), int(part[-1]) + N, True))
    return spans


def _odo_gap(frames: np.ndarray, keep: np.ndarray) -> tuple[int, int]:
    """The latches either side of the widest odometer gap left by ``keep``."""
    odo = np.sort(sample_index(frames)[keep & (frames["arbitration_id"] == ODO)])
    i = int(np.argmax(np.diff(odo)))
    return int(odo[i]), int(odo[i + 1])


def inject(kind: str, frames: np.ndarray | None = None, seed: int = 2) -> Faulted:
    """Apply one kind of fault (see :data:`KINDS`) to a clean run's frames (default:
    :func:`clean`, 8 s for ``bus_silent``)."""
    fr = clean(8.0 if kind == "bus_silent" else 6.0) if frames is None else frames
    rng = np.random.default_rng(seed)
    counts = _zero_counts()
    ids = fr["arbitration_id"]
    si = sample_index(fr)
    if kind == "none":
        return Faulted(kind, fr.copy(), 0, counts)

    if kind == "lost_random":  # 5 frames per channel, apart; 6 odometer latches (harmless)
        drop = np.zeros(fr.size, bool)
        for ch in CHANNELS:
            pos = _aba_positions(fr, ch)
            drop[pos[_spread(rng, 60, pos.size - 60, 5, 150)]] = True
        odo = np.flatnonzero(ids == ODO)
        drop[odo[_spread(rng, 10, odo.size - 10, 6, 3)]] = True
        spans = _lost_span(fr, drop)
        counts["frames_lost"] = 10
        return Faulted(kind, fr[~drop], int(drop.sum()), counts, spans,
                       [("frames_lost", s.channels[0], s.first) for s in spans])

    if kind in ("lost_burst", "bus_silent"):  # every frame of 1 s (5 s: the bus is silent)
        t0, t1 = (2.0, 3.0) if kind == "lost_burst" else (1.5, 6.5)
        t = fr["timestamp_ns"] / 1e9
        if t[-1] < t1 + 1.0:
            raise ValueError(f"{kind} needs a run of at least {t1 + 1.0} s")
        drop = (t >= t0) & (t < t1)
        spans = _lost_span(fr, drop)
        a, b = _odo_gap(fr, ~drop)
        spans.append(Span(CHANNELS, a + 1, b, False))
        counts["frames_lost"] = int(sum(s.end - s.first for s in spans if s.settle) // N)
        counts["odometer_gap"] = 1
        events = [("frames_lost", s.channels[0], s.first) for s in spans if s.settle]
        events.append(("odometer_gap", None, a))
        pause = (int(np.argmax(drop)), 5.0) if kind == "bus_silent" else None
        return Faulted(kind, fr[~drop], int(drop.sum()), counts, spans, events, pause=pause)

    if kind == "duplicate":  # 5 ABA frames per channel sent twice; 3 latches; 1 status
        dups, events = [], []
        for ch in CHANNELS:
            pos = _aba_positions(fr, ch)
            dups += pos[_spread(rng, 20, pos.size - 20, 5, 10)].tolist()
        odo = np.flatnonzero(ids == ODO)
        dups += odo[_spread(rng, 5, odo.size - 5, 3, 3)].tolist()
        dups.append(int(np.flatnonzero(ids == STATUS)[2]))
        events = [("duplicate", dbc.aba_channel(int(ids[p])), int(si[p])) for p in dups
                  if ids[p] != STATUS]
        at = np.array(dups) + 1
        out = _insert(fr, at, [fr[p:p + 1].copy() for p in dups])
        counts["duplicate"] = 13
        return Faulted(kind, out, len(dups), counts, [], events)

    if kind == "reorder":  # 5 ABA frames per channel swapped with their successor; 2 latches
        out = fr.copy()
        events = []
        for mid in [dbc.ABA_IDS[ch] for ch in CHANNELS] + [ODO]:
            pos = np.flatnonzero(ids == mid)
            k = 5 if mid != ODO else 2
            for j in _spread(rng, 20, pos.size - 20, k, 10):
                a, b = pos[j], pos[j + 1]
                out[[a, b]] = out[[b, a]]
                events.append(("out_of_order", dbc.aba_channel(int(mid)), int(si[a])))
        counts["out_of_order"] = 12
        return Faulted(kind, out, 12, counts, [], events)

    if kind == "wrong_length":  # 3 ABA frames per channel, 2 latches, 1 status
        out = fr.copy()
        bad = []
        for ch in CHANNELS:
            pos = _aba_positions(fr, ch)
            bad += pos[_spread(rng, 60, pos.size - 60, 3, 150)].tolist()
        odo = np.flatnonzero(ids == ODO)
        bad += odo[_spread(rng, 10, odo.size - 10, 2, 3)].tolist()
        bad.append(int(np.flatnonzero(ids == STATUS)[3]))
        for p, n in zip(bad, [48, 8, 12, 32, 20, 0, 16, 24, 8], strict=True):
            out["length"][p] = n
            out["data"][p, n:] = 0
        drop = np.zeros(fr.size, bool)
        drop[bad] = True
        spans = _lost_span(fr, drop)
        counts["wrong_length"] = 9
        counts["frames_lost"] = 6
        events = [("wrong_length", dbc.aba_channel(int(ids[p])), int(si[p])) for p in bad]
        events += [("frames_lost", s.channels[0], s.first) for s in spans]
        return Faulted(kind, out, 9, counts, spans, events)

    if kind == "unknown_id":  # 20 frames of foreign devices (standard and extended IDs)
        at = _spread(rng, 100, fr.size - 100, 20, 5)
        foreign = [0x001, 0x040, 0x0FF, 0x108, 0x555, 0x7FF, 0x100, 0x1ABCDEF]
        new = []
        for i, p in enumerate(at):
            mid = foreign[i % len(foreign)]
            ext = mid > 0x7FF or i % len(foreign) == 6  # 0x100 extended is not ABA_0
            n = int(rng.choice([0, 3, 8, 12, 64]))
            flags = FD_BRS | (int(FrameFlags.IS_EXTENDED_ID) if ext else 0)
            new.append(_frame(mid, rng.integers(0, 256, n, np.uint8),
                              int(fr["timestamp_ns"][p]), flags))
        counts["unknown_id"] = 20
        events = [("unknown_id", None, int(_clock_before(fr, si, p))) for p in at]
        return Faulted(kind, _insert(fr, at, new), 20, counts, [], events)

    if kind == "random_payload":  # 17 frames of random bytes added, 4 payloads replaced
        plan = [dbc.ABA_IDS[0]] * 5 + [dbc.ABA_IDS[3]] * 5 + [ODO] * 3 + [GPS] * 2 + [STATUS] * 2
        at = _spread(rng, 100, fr.size - 100, len(plan), 5)
        new = [_frame(mid, rng.integers(0, 256, dbc.layout(mid).length, np.uint8),
                      int(fr["timestamp_ns"][p])) for mid, p in zip(plan, at, strict=True)]
        events = [("bad_payload", None, int(_clock_before(fr, si, p))) for p in at]
        out = fr.copy()
        drop = np.zeros(fr.size, bool)
        for ch in CHANNELS:
            pos = _aba_positions(fr, ch)
            for p in pos[_spread(rng, 60, pos.size - 60, 2, 150)]:
                out["data"][p] = rng.integers(0, 256, 64, np.uint8)
                drop[p] = True
                events.append(("bad_payload", None, int(_clock_before(fr, si, p))))
        spans = _lost_span(fr, drop)
        events += [("frames_lost", s.channels[0], s.first) for s in spans]
        counts["bad_payload"] = 21
        counts["frames_lost"] = 4
        return Faulted(kind, _insert(out, at, new), 21, counts, spans, events)

    if kind == "channel_stops":  # channel 3 sends nothing for 1.5 s, then resumes
        drop = (ids == dbc.ABA_IDS[3]) & (si >= int(2.0 * FS)) & (si < int(3.5 * FS))
        spans = _lost_span(fr, drop)
        counts["channel_silent"] = 1
        counts["frames_lost"] = int(drop.sum())
        late = [("channel_silent", 3, spans[0].first), ("frames_lost", 3, spans[0].first)]
        return Faulted(kind, fr[~drop], int(drop.sum()), counts, spans, [], late)

    if kind == "odometer_stops":  # no odometer for 1.5 s, accelerations continue
        drop = (ids == ODO) & (si >= int(2.0 * FS)) & (si < int(3.5 * FS))
        a, b = _odo_gap(fr, ~drop)
        counts["odometer_gap"] = 1
        return Faulted(kind, fr[~drop], int(drop.sum()), counts,
                       [Span(CHANNELS, a + 1, b, False)], [("odometer_gap", None, a)])

    if kind == "flagged":  # frames the DAQ flags not valid: their samples become NaN
        out = fr.copy()
        bad = []
        for ch, flag in ((0, dbc.AbaFlags.SENSOR_FAULT), (3, dbc.AbaFlags.OVERRANGE)):
            pos = _aba_positions(fr, ch)
            for p in pos[_spread(rng, 60, pos.size - 60, 4, 150)]:
                out["data"][p, 1] |= int(flag)
                bad.append(int(p))
        drop = np.zeros(fr.size, bool)
        drop[bad] = True
        spans = _lost_span(fr, drop)
        counts["sensor_fault"] = 8
        events = [("sensor_fault", s.channels[0], s.first) for s in spans]
        return Faulted(kind, out, 8, counts, spans, events)

    raise ValueError(f"unknown fault kind {kind!r}")


def _clock_before(frames: np.ndarray, si: np.ndarray, pos: int) -> int:
    """SampleIndex of the last ABA or odometer frame before bus position ``pos``."""
    ids = frames["arbitration_id"][:pos]
    sel = np.isin(ids, [*(dbc.ABA_IDS[ch] for ch in CHANNELS), ODO])
    return int(si[:pos][sel][-1])


# ---------------------------------------------------------------- a link that fails


class Link:
    """The state of a :class:`FlakyBus`'s link, shared with the test."""

    def __init__(self, down_after: int) -> None:
        self.down_after = down_after  # the link goes down after delivering so many frames
        self.down = False
        self.opens = 0
        self.delivered = 0
        self.discarded: list[can.Message] = []


class FlakyBus:
    """A virtual bus whose interface goes down after ``down_after`` frames: recv raises
    CanOperationError and what is on the wire meanwhile is lost; reopened, it works."""

    def __init__(self, channel: str, link: Link) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel, fd=True)
        self.link = link

    def recv(self, timeout=None):
        if self.link.down:
            while (m := self.inner.recv(0)) is not None:
                self.link.discarded.append(m)
            raise can.CanOperationError("Network is down (test)")
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.link.delivered += 1
            self.link.down = self.link.delivered == self.link.down_after
        return msg

    def shutdown(self) -> None:
        self.inner.shutdown()
