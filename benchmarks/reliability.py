"""Reliability of live ingest: every fault kind on the bus, and overload; recorded = arrived.

For each fault kind of ``tests/faults.py`` (and an interface going down for about a second,
and overload), a sender plays a run with the fault onto python-can's ``virtual`` bus;
``LiveCapture`` records every frame that arrives into an MCAP run and hands batches to a
``Session`` through its bounded queue, as ``corrmeas live`` does. The table gives, per
kind: faults injected, frames the unit produced (the clean run), frames put on the bus,
frames that arrived (the receiving bus counts them), recorded (read back from the MCAP),
analysed (fed to the pipeline), not analysed (dropped from processing under overload),
the sample frames the report counts lost, and its other irregularities.
Exit status 1 if in any case the recording is not exactly the frames that arrived.

The overload case is 8 channels at 51.2 kHz (14,629 sample frames/s, three times what
one CAN FD bus carries: a worst case) sent in real time, processed on this machine with a
queue of 8 batches; ``--slow S`` adds S seconds of work per processed batch, a slower
machine. The ``bus_silent`` kind waits 5 s of wall time.

Usage: ``python benchmarks/reliability.py [--seconds-overload 5] [--slow 0] [--skip-silent]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
from can.interfaces import virtual

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corrmeas.config import parse_config
from corrmeas.protocol.logformat import RunWriter, load_run, messages_from_frames
from corrmeas.session import Outputs, Session
from corrmeas.sources.live import LiveCapture
from tests import faults, framegen
from tests.test_pipeline import CFG, CFG_TEXT


@dataclass
class Row:
    kind: str
    injected: int
    produced: int  # frames of the clean run (what the unit made)
    sent: int
    arrived: int
    recorded: int
    analysed: int
    not_analysed: int
    irregularities: dict[str, int]
    same: bool  # the recording is exactly the frames that arrived, in order
    seconds: float


class CountingBus:
    """A virtual bus that keeps what it delivered (the frames that arrived)."""

    def __init__(self, channel: str) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel, fd=True)
        self.arrived: list[can.Message] = []

    def recv(self, timeout=None):
        msg = self.inner.recv(timeout)
        if msg is not None:
            self.arrived.append(msg)
        return msg

    def shutdown(self) -> None:
        self.inner.shutdown()


def _frames_of(msgs: list[can.Message]) -> np.ndarray:
    from corrmeas.protocol.logformat import frames_from_messages

    return frames_from_messages(msgs)


def _same(recorded: np.ndarray, arrived: np.ndarray) -> bool:
    if recorded.size != arrived.size:
        return False
    return all(np.array_equal(recorded[c], arrived[c])
               for c in ("arbitration_id", "flags", "length", "data"))


def ingest(kind: str, frames: np.ndarray, cfg, cfg_text: str, *, pause=None, injected=0,
           bus=None, opener=None, queue_batches=512, slow_s=0.0, realtime_fs=None,
           idle_s=1.0, sender=None, arrived_frames=None, produced=None) -> Row:
    """Play ``frames`` onto a fresh virtual channel and ingest them as ``corrmeas live``."""
    channel = f"bench-{kind}-{time.monotonic_ns()}"
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run.mcap"
        recorder = RunWriter(run, config_toml=cfg_text)
        rx = bus(channel) if bus is not None else CountingBus(channel)
        session = Session(cfg, Outputs(), source=kind)
        capture = LiveCapture(rx, recorder, queue_batches=queue_batches,
                              bus_factory=(lambda: opener(channel)) if opener else None).start()
        t0 = time.monotonic()
        play = sender or (lambda: _play(channel, frames, pause, realtime_fs))
        thread = threading.Thread(target=play, daemon=True)
        thread.start()
        for batch in capture.batches():
            if batch.size:
                if slow_s:
                    time.sleep(slow_s)
                session.feed(batch)
            if not thread.is_alive() and time.monotonic() - capture.last_frame_wall_s > idle_s:
                capture.stop()
        capture.stop()
        with_bus = capture.bus
        recorder.close()
        with_bus.shutdown()
        summary = session.close()
        seconds = time.monotonic() - t0
        recorded = load_run(run).frames
        arrived = arrived_frames if arrived_frames is not None else _frames_of(rx.arrived)
        st = capture.stats
        return Row(kind, injected, produced or frames.size, frames.size, arrived.size,
                   recorded.size, st.frames_queued,
                   st.dropped_frames, {k: v for k, v in summary.irregularities.items() if v},
                   _same(recorded, arrived), seconds)


def _play(channel: str, frames: np.ndarray, pause=None, realtime_fs=None) -> None:
    while channel not in virtual.channels:
        time.sleep(0.01)
    t_data = frames["timestamp_ns"] / 1e9
    with can.Bus(interface="virtual", channel=channel, fd=True) as bus:
        t0 = time.monotonic()
        for i, msg in enumerate(messages_from_frames(frames)):
            if pause is not None and i == pause[0]:
                time.sleep(pause[1])
                t0 += pause[1]
            if realtime_fs and i % 64 == 0:
                lag = t_data[i] - t_data[0] - (time.monotonic() - t0)
                if lag > 0:
                    time.sleep(lag)
            bus.send(msg)


def link_down_row() -> Row:
    """The interface goes down for about a second (1 s of frames lost) and comes back."""
    clean = faults.clean()
    lost = faults.inject("lost_burst", clean)
    a = int(np.argmax(clean["timestamp_ns"] / 1e9 >= 2.0))
    b = a + clean.size - lost.frames.size
    link = faults.Link(down_after=a)
    buses: list[faults.FlakyBus] = []

    def opener(channel: str) -> faults.FlakyBus:
        link.opens += 1
        link.down = False
        buses.append(faults.FlakyBus(channel, link))
        return buses[-1]

    channel_box: dict[str, str] = {}

    def bus(channel: str) -> faults.FlakyBus:
        channel_box["c"] = channel
        return opener(channel)

    def sender() -> None:
        channel = channel_box["c"]
        with can.Bus(interface="virtual", channel=channel, fd=True) as tx:
            msgs = list(messages_from_frames(clean))
            for m in msgs[:b]:
                tx.send(m)
            while len(link.discarded) < b - a or link.opens < 2:
                time.sleep(0.01)
            for m in msgs[b:]:
                tx.send(m)

    row = ingest("link_down", clean, CFG, CFG_TEXT, bus=bus, opener=opener,
                 injected=b - a, sender=sender, idle_s=3.0,
                 arrived_frames=np.concatenate([clean[:a], clean[b:]]))
    row.same = row.same and row.arrived == link.delivered
    return row


def overload_row(seconds: float, slow_s: float) -> Row:
    """8 channels at 51.2 kHz in real time into a queue of 8 batches."""
    text = CFG_TEXT.replace("sample_rate_hz = 8192", "sample_rate_hz = 51200")
    chans = "".join(f'[[channel]]\nindex = {i}\nrail = "{("left", "right")[i % 2]}"\n'
                    for i in range(8))
    text = text.replace('[[channel]]\nindex = 0\nrail = "left"\n[[channel]]\nindex = 3\n'
                        'rail = "right"\n', chans)
    cfg = parse_config(text)
    fs = cfg.daq.sample_rate_hz
    rng = np.random.default_rng(4)
    n = int(seconds * fs)
    frames = framegen.frames({i: rng.standard_normal(n) for i in range(8)}, fs, 20.0,
                             cfg.vehicle.metres_per_pulse)
    return ingest("overload 8ch×51.2kHz", frames, cfg, text, queue_batches=8,
                  slow_s=slow_s, realtime_fs=fs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds-overload", type=float, default=5.0)
    ap.add_argument("--slow", type=float, default=0.0, help="s of extra work per batch")
    ap.add_argument("--skip-silent", action="store_true", help="leave out bus_silent (5 s)")
    args = ap.parse_args()
    rows = []
    base = faults.clean()
    for kind in faults.KINDS:
        if kind == "bus_silent" and args.skip_silent:
            continue
        clean = faults.clean(8.0) if kind == "bus_silent" else base
        f = faults.inject(kind, clean)
        rows.append(ingest(kind, f.frames, CFG, CFG_TEXT, pause=f.pause, injected=f.injected,
                           idle_s=1.0, produced=clean.size))
        print(f"  {kind}: {rows[-1].seconds:.1f} s", file=sys.stderr)
    rows.append(link_down_row())
    rows.append(overload_row(args.seconds_overload, args.slow))
    head = ("kind", "faults", "produced", "sent", "arrived", "recorded", "analysed",
            "not analysed", "lost (reported)", "other irregularities", "recorded = arrived")
    table = [head] + [
        (r.kind, str(r.injected), str(r.produced), str(r.sent), str(r.arrived), str(r.recorded),
         str(r.analysed), f"{r.not_analysed} ({r.not_analysed / r.sent:.0%})",
         str(r.irregularities.get("frames_lost", 0)),
         ", ".join(f"{k} {v}" for k, v in r.irregularities.items() if k != "frames_lost")
         or "none", "yes" if r.same else "NO") for r in rows]
    widths = [max(len(t[i]) for t in table) for i in range(len(head))]
    for i, t in enumerate(table):
        print("| " + " | ".join(c.ljust(w) for c, w in zip(t, widths, strict=True)) + " |")
        if i == 0:
            print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    bad = [r.kind for r in rows if not r.same]
    if bad:
        print(f"recorded != arrived for: {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
