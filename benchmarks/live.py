"""Live ingest over a shift: latency, frames lost, memory, CPU and recording size per window.

A **separate sender process** (as on a car, where the acquisition unit is another device)
plays a simulated run (firmware_sim linear tier, 4 channels at 25.6 kHz) in real time
onto python-can's ``udp_multicast`` bus on loopback (the ``virtual`` bus does not cross
processes); this process — the ingest, measured apart from the sender — runs
``LiveCapture`` (recording to MCAP) and a ``Session`` writing a Rerun ``.rrd`` flushed
every ``LIVE_RERUN_FLUSH_S``, with ``corrmeas live``'s pipeline settings
(``session.live_settings``; ``--wheels``: replay's, the wheels taken out).

Per window (``--window-s``, default 300 s) it prints, flushed at once so a partial run is
readable: the latency from a sample's scheduled arrival to its geometry in the flushed
``.rrd`` (p50, p99, max), frames sent / received / lost, this process's resident memory
(``VmRSS`` from ``/proc/self/status``, at the window's end and its peak), its CPU share
(user + system time over wall time, in cores), the recording's size (MCAP + ``.rrd``),
the load average and the CPU the hypervisor took from the machine in the window (``steal``
in ``/proc/stat``, in cores: a stall of every thread that no process here caused). At the
end: whether each stays flat (targets: p99 <= 300 ms in every window and at most 20 %
above the first window's; RSS within 10 % of its value at 10 minutes and under 1 GB; no
frame lost) and a projection to 8 hours from the slopes of
a straight line fitted through the windows after the first.

Usage: ``python benchmarks/live.py [--minutes 60] [--window-s 300] [--corrugated]
[--port P] [--wheels] [--tracemalloc]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import resource
import socket
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from replay import SCENARIO

from corrmeas import gcpause
from corrmeas.cli import LIVE_BATCH_S, LIVE_RERUN_FLUSH_S
from corrmeas.pipeline import PipelineSettings
from corrmeas.protocol.logformat import RunWriter
from corrmeas.session import Outputs, Session, live_settings
from corrmeas.sinks.rerun_sink import RerunTarget
from corrmeas.sources.live import LiveCapture
from firmware_sim.scenario import parse_scenario

# python-can's default IPv4 group; hop limit 1 keeps it on this host's link
GROUP = "239.74.163.2"
PORT = 43113
RCVBUF = 4 << 20  # the receive socket's buffer (bytes): a GC pause must not drop datagrams
P99_MAX_S = 0.300
P99_GROWTH = 1.20
RSS_GROWTH = 1.10
RSS_MAX_B = 1 << 30
SHIFT_H = 8.0


def _bus(port: int = PORT) -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel=GROUP, port=port, hop_limit=1, fd=True)


def scenario_text(seconds: float, corrugated: bool) -> str:
    """The replay benchmark's run; ``corrugated``: a badly corrugated line instead (a
    patch over the grinding limits on 300 m of every 500 m, both rails), the case where
    the stretches kept for the grinding decision are much of the run."""
    text = SCENARIO.format(duration=seconds)
    if not corrugated:
        return text
    one = "[[rail.left.corrugation]]\nstart_m = 2000.0\nend_m = 2400.0\n"
    assert one in text
    text = text.replace(one + "wavelength_m = 0.06\nptp_m = 40e-6\n", "")
    patches = "".join(
        f"[[rail.{rail}.corrugation]]\nstart_m = {500.0 * k + 100.0}\n"
        f"end_m = {500.0 * k + 400.0}\nwavelength_m = 0.06\nptp_m = 40e-6\n"
        for k in range(int(seconds * 80 / 3.6 // 500) + 1) for rail in ("left", "right"))
    return text.replace("[sensor]", patches + "[sensor]")


class _CountingBus:
    """The sender's bus, counting the frames it sends into shared memory."""

    def __init__(self, bus: can.BusABC, sent: Any, lag: Any, t0: float) -> None:
        self.bus = bus
        self.sent = sent
        self.lag = lag  # the latest frame's lateness behind its schedule (s), the window's max
        self.t0 = t0
        self.ts0: float | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout=timeout)
        self.sent.value += 1
        if self.ts0 is None:
            self.ts0 = msg.timestamp
        late = time.monotonic() - (self.t0 + msg.timestamp - self.ts0)
        if late > self.lag.value:
            self.lag.value = late


def _die_with_parent() -> None:
    """SIGTERM this process when the benchmark's process ends (killed: else the sender
    would go on loading the machine); Linux's prctl(PR_SET_PDEATHSIG), nothing elsewhere."""
    import contextlib
    import ctypes
    import signal

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


def _sender(text: str, port: int, t0: float, sent: Any, lag: Any) -> None:
    """The sender process: the simulated run, paced from ``t0`` (``time.monotonic``, one
    clock for every process on Linux) whatever the first block's computation costs."""
    from firmware_sim.run import send

    _die_with_parent()
    sc = parse_scenario(text, where="live benchmark")
    bus = _bus(port)
    first = [True]

    def clock() -> float:
        if first[0]:  # the schedule starts at t0: frames computed late are sent late
            first[0] = False
            time.sleep(max(0.0, t0 - time.monotonic()))
            return t0
        return time.monotonic()

    try:
        send(sc, _CountingBus(bus, sent, lag, t0), physics="linear", clock=clock)  # type: ignore[arg-type]
    finally:
        bus.shutdown()


def _rss_b() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)  # this process only, not the sender
    return r.ru_utime + r.ru_stime


@dataclass
class Window:
    """One window's figures."""

    end_s: float
    p50_s: float
    p99_s: float
    max_s: float
    sent: int
    received: int
    rss_b: int
    rss_peak_b: int
    cpu: float
    size_b: int
    load: float
    sender_lag_s: float
    lost: int  # the decoder's frames_lost (gaps in the sample counters) in the window
    not_analysed: int  # so far: frames the capture dropped from processing (overload)
    feed_p99_s: float = float("nan")  # one batch's processing (Session.feed), wall time
    age_p99_s: float = float("nan")  # a batch's oldest frame, kernel arrival → feed start
    gc_max_s: float = 0.0  # the collector's longest pass (any generation)
    gc_full: int = 0  # full (generation 2) passes
    traced_b: int = -1
    steal: float = float("nan")  # the machine's CPU taken by the hypervisor, cores (all CPUs)


@dataclass
class Meter:
    """Samples the ingest process and closes windows as the run goes."""

    t0: float
    window_s: float
    files: tuple[Path, ...]
    sent: Any
    lag: Any
    capture: LiveCapture
    lost: Any  # () -> the decoder's frames_lost so far
    latencies: list[tuple[float, float]] = field(default_factory=list)  # (time, latency)
    feeds: list[float] = field(default_factory=list)  # each batch's Session.feed (s)
    ages: list[float] = field(default_factory=list)  # each batch's oldest frame's age (s)
    gc: gcpause.GcPauses = field(default_factory=lambda: gcpause.GcPauses().start())
    windows: list[Window] = field(default_factory=list)
    rss_at_10min_b: int = 0
    _peak: int = 0
    _cpu0: float = field(default_factory=_cpu_s)
    _wall0: float = field(default_factory=time.monotonic)
    _steal0: float = field(default_factory=lambda: _steal_s())
    _sent0: int = 0
    _received0: int = 0
    _lost0: int = 0

    def sample(self, final: bool = False) -> None:
        now = time.monotonic()
        rss = _rss_b()
        self._peak = max(self._peak, rss)
        if now - self.t0 >= 600 and not self.rss_at_10min_b and self.windows:
            self.rss_at_10min_b = rss  # the reference of a longer run (the 10 min)
        end = self.t0 + (len(self.windows) + 1) * self.window_s
        if now >= end or (final and now > end - self.window_s + 10.0):
            self._close(now, rss)

    def _close(self, now: float, rss: float) -> None:
        start = self.t0 + len(self.windows) * self.window_s + (10.0 if not self.windows else 0)
        lat = np.array([v for t, v in self.latencies if t >= start] or [np.nan])
        self.latencies.clear()
        cpu = _cpu_s()
        steal = _steal_s()
        sent, received = int(self.sent.value), self.capture.stats.frames_received
        lost = int(self.lost())
        feeds = np.array(self.feeds or [np.nan])
        ages = np.array(self.ages or [np.nan])
        self.feeds.clear()
        self.ages.clear()
        passes = self.gc.take()
        import tracemalloc

        w = Window(end_s=now - self.t0, p50_s=float(np.percentile(lat, 50)),
                   p99_s=float(np.percentile(lat, 99)), max_s=float(lat.max()),
                   sent=sent - self._sent0, received=received - self._received0,
                   lost=lost - self._lost0, not_analysed=self.capture.stats.dropped_frames,
                   rss_b=int(rss), rss_peak_b=self._peak,
                   cpu=(cpu - self._cpu0) / (now - self._wall0),
                   size_b=sum(p.stat().st_size for p in self.files if p.exists()),
                   load=os.getloadavg()[0], sender_lag_s=float(self.lag.value),
                   feed_p99_s=float(np.percentile(feeds, 99)),
                   age_p99_s=float(np.percentile(ages, 99)),
                   gc_max_s=max(p.max_s for p in passes), gc_full=passes[2].count,
                   traced_b=tracemalloc.get_traced_memory()[0]
                   if tracemalloc.is_tracing() else -1,
                   steal=(steal - self._steal0) / (now - self._wall0))
        self.windows.append(w)
        self._peak, self._cpu0, self._wall0, self._steal0 = 0, cpu, now, steal
        self._sent0, self._received0, self._lost0 = sent, received, lost
        self.lag.value = 0.0
        _print_window(len(self.windows), w)


HEADER = ("| window | end (min) | p50 (ms) | p99 (ms) | max (ms) | sent | lost | RSS (MB) "
          "| RSS peak (MB) | CPU (cores) | recording (MB) | load 1 min | sender late (ms) "
          "| not analysed (so far) | batch age p99 (ms) | feed p99 (ms) | GC longest (ms) "
          "| GC full passes | steal (cores) |")


def _print_window(i: int, w: Window) -> None:
    if i == 1:
        print(HEADER)
        print("|" + " --- |" * (HEADER.count("|") - 1))
    traced = f" traced {w.traced_b / 1e6:.0f} MB" if w.traced_b >= 0 else ""
    print(f"| {i} | {w.end_s / 60:.1f} | {w.p50_s * 1e3:.0f} | {w.p99_s * 1e3:.0f} "
          f"| {w.max_s * 1e3:.0f} | {w.sent} | {w.lost} | {w.rss_b / 1e6:.0f} "
          f"| {w.rss_peak_b / 1e6:.0f} | {w.cpu:.2f} | {w.size_b / 1e6:.0f} "
          f"| {w.load:.2f} | {w.sender_lag_s * 1e3:.0f} | {w.not_analysed} "
          f"| {w.age_p99_s * 1e3:.0f} | {w.feed_p99_s * 1e3:.0f} | {w.gc_max_s * 1e3:.1f} "
          f"| {w.gc_full} | {w.steal:.3f} |{traced}",
          flush=True)


def _steal_s() -> float:
    """CPU seconds the hypervisor has taken from this machine's processors since boot (the
    ``steal`` column of ``/proc/stat``): a stall of every thread with the machine idle."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _slope(ws: list[Window], values: list[float]) -> float:
    """Per hour, from a straight line through the windows after the first (the first
    holds the start-up: the imports, the SDK's first allocations)."""
    t = np.array([w.end_s for w in ws])[1:]
    v = np.array(values)[1:]
    return float(np.polyfit(t / 3600.0, v, 1)[0])


def verdicts(ws: list[Window], rss_10min_b: int) -> list[str]:
    """The flatness verdicts and the projection to a shift."""
    out = []
    p99 = [w.p99_s for w in ws]
    ok = all(p <= P99_MAX_S for p in p99) and all(p <= P99_GROWTH * p99[0] for p in p99)
    out.append(f"latency p99: {'FLAT' if ok else 'NOT FLAT'} (windows {min(p99) * 1e3:.0f}-"
               f"{max(p99) * 1e3:.0f} ms, first {p99[0] * 1e3:.0f} ms; target <= "
               f"{P99_MAX_S * 1e3:.0f} ms and <= {P99_GROWTH:.2f} x first)")
    last = ws[-1].rss_b
    longer = rss_10min_b and ws[-1].end_s > 660
    ref = rss_10min_b if longer else ws[0].rss_b
    ok = last <= RSS_GROWTH * ref and max(w.rss_peak_b for w in ws) < RSS_MAX_B
    out.append(f"RSS: {'FLAT' if ok else 'NOT FLAT'} (end {last / 1e6:.0f} MB vs "
               f"{ref / 1e6:.0f} MB at {'10 min' if longer else 'window 1'}, peak "
               f"{max(w.rss_peak_b for w in ws) / 1e6:.0f} MB; target <= "
               f"{RSS_GROWTH:.2f} x and < {RSS_MAX_B / 1e6:.0f} MB)")
    lost = sum(w.lost for w in ws)
    out.append(f"frames lost: {'OK' if lost == 0 else 'NOT OK'} ({lost} in the decoder)")
    out.append(f"not analysed (overload: processing behind, dropped from analysis only): "
               f"{ws[-1].not_analysed} frames in all")
    cpu = [w.cpu for w in ws]
    out.append(f"CPU: {min(cpu):.2f}-{max(cpu):.2f} cores per window")
    if len(ws) < 3:
        out.append("projection: needs 3 windows or more (the first holds the start-up)")
        return out
    h = ws[-1].end_s / 3600.0
    s_rss = _slope(ws, [w.rss_b for w in ws])
    s_p99 = _slope(ws, p99)
    s_size = _slope(ws, [w.size_b for w in ws])
    s_cpu = _slope(ws, cpu)
    out.append(f"projection to {SHIFT_H:g} h (slopes of windows 2..): RSS "
               f"{(last + s_rss * (SHIFT_H - h)) / 1e6:.0f} MB ({s_rss / 1e6:+.1f} MB/h), "
               f"p99 {(p99[-1] + s_p99 * (SHIFT_H - h)) * 1e3:.0f} ms "
               f"({s_p99 * 1e3:+.1f} ms/h), CPU {cpu[-1] + s_cpu * (SHIFT_H - h):.2f} cores, "
               f"recording {(ws[-1].size_b + s_size * (SHIFT_H - h)) / 1e9:.1f} GB "
               f"({s_size / 1e9:.2f} GB/h)")
    return out


def _instrument(session: Session, meter: Meter, fs: float) -> None:
    """Latency = now − scheduled arrival of the oldest sample in each flush of the sink
    ("published": handed to the Rerun SDK and written)."""
    published = [0]
    sink = session.rerun
    assert sink is not None
    flush = sink.flush_series

    def timed_flush(final: bool = False) -> None:
        flush(final=final)
        firsts = [c.first for c in session.pipeline.chains.values() if c.first is not None]
        if firsts:
            upto = min(firsts)
            if upto > published[0]:
                now = time.monotonic()
                meter.latencies.append((now, now - (meter.t0 + published[0] / fs)))
                published[0] = upto

    sink.flush_series = timed_flush  # type: ignore[method-assign]


def run(seconds: float, window_s: float, *, corrugated: bool, port: int,
        wheels: bool = False, batch_s: float | None = None, smoothing_s: float | None = None,
        freeze: bool = True) -> Meter:
    text = scenario_text(seconds, corrugated)
    sc = parse_scenario(text, where="live benchmark")
    ctx = mp.get_context("spawn")  # a fresh interpreter: the sender's memory is its own
    sent = ctx.Value("q", 0, lock=False)
    lag = ctx.Value("d", 0.0, lock=False)
    rx = _bus(port)
    # python-can's socket (no option for its buffer): up to net.core.rmem_max
    rx._multicast._socket.setsockopt(  # type: ignore[attr-defined]
        socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
    t0 = time.monotonic() + 8.0  # the sender's start-up (imports, first block) fits in it
    proc = ctx.Process(target=_sender, args=(text, port, t0, sent, lag), name="sender", daemon=True)
    proc.start()
    with tempfile.TemporaryDirectory() as tmp:
        mcap, rrd = Path(tmp) / "live.mcap", Path(tmp) / "live.rrd"
        rec = RunWriter(mcap, config_toml=sc.config_toml, fsync=False)
        cap = LiveCapture(rx, rec, batch_s=LIVE_BATCH_S if batch_s is None else batch_s)
        settings = None if wheels else live_settings()
        if smoothing_s is not None:
            settings = dataclasses.replace(settings or PipelineSettings(),
                                           odometer_smoothing_s=smoothing_s)
        session = Session(sc.config, Outputs(rerun=RerunTarget(rrd=rrd, footer=False),
                                             rerun_flush_s=LIVE_RERUN_FLUSH_S,
                                             analysis_thread=True),
                          source="udp_multicast bus", settings=settings)
        meter = Meter(t0=t0, window_s=window_s, files=(mcap, rrd), sent=sent, lag=lag, capture=cap,
                      lost=lambda: session.pipeline.log.summary()["frames_lost"])
        _instrument(session, meter, sc.fs_hz)
        frozen = gcpause.settle() if freeze else 0  # as corrmeas live does, before the data
        meter.gc.take()  # (settle's own pass is before the data: not the run's)
        cap.start()
        print(f"sender pid {proc.pid}, ingest pid {os.getpid()}; {seconds / 60:g} min, "
              f"windows of {window_s:g} s, {'corrugated' if corrugated else 'one patch'}, "
              f"udp_multicast {GROUP}:{port}; capture batches {cap.batch_s:g} s, odometer "
              f"smoothing {session.pipeline.settings.odometer_smoothing_s:g} s, "
              f"{frozen} objects frozen; {os.cpu_count()} cores, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", flush=True)
        for batch in cap.batches(poll_s=0.1):
            if batch.size:
                t_feed = time.monotonic()
                # the frames' timestamps are the kernel's receive times (udp_multicast
                # asks for SO_TIMESTAMPNS; Unix epoch)
                meter.ages.append(time.time() - int(batch["timestamp_ns"].min()) * 1e-9)
                session.feed(batch)
                meter.feeds.append(time.monotonic() - t_feed)
            meter.sample()
            if not proc.is_alive() and time.monotonic() - cap.last_frame_wall_s > 1.0:
                cap.stop()
        summary = session.close()
        rec.close()
        meter.sample(final=True)
        proc.join()
        rx.shutdown()
    st = cap.stats
    print(f"sent {sent.value}, received {st.frames_received}, recorded {st.frames_recorded}, "
          f"lost {sent.value - st.frames_received}, not analysed (overload) "
          f"{st.dropped_frames}; decoder: frames_lost {summary.irregularities['frames_lost']}")
    return meter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--window-s", type=float, default=300.0)
    ap.add_argument("--corrugated", action="store_true",
                    help="a badly corrugated line (over the grinding limits on 60 %% of it)")
    ap.add_argument("--port", type=int, default=PORT,
                    help=f"UDP port of the multicast bus (default {PORT}; one per run)")
    ap.add_argument("--wheels", action="store_true",
                    help="take the wheels out of the rail as replay does (corrmeas live does not)")
    ap.add_argument("--tracemalloc", action="store_true",
                    help="also report the Python heap (tracemalloc; slows the ingest)")
    ap.add_argument("--batch-s", type=float, default=None,
                    help=f"the capture's batch length (default: corrmeas live's, {LIVE_BATCH_S} s)")
    ap.add_argument("--smoothing-s", type=float, default=None,
                    help="the odometer's smoothing window (default: live_settings()')")
    ap.add_argument("--no-gc-freeze", action="store_true",
                    help="leave the start-up's objects to the collector (corrmeas live "
                         "freezes them: corrmeas.gcpause.settle)")
    args = ap.parse_args()
    if args.tracemalloc:
        import tracemalloc

        tracemalloc.start()
    meter = run(args.minutes * 60.0, args.window_s, corrugated=args.corrugated,
                port=args.port, wheels=args.wheels, batch_s=args.batch_s,
                smoothing_s=args.smoothing_s, freeze=not args.no_gc_freeze)
    for line in verdicts(meter.windows, meter.rss_at_10min_b):
        print(line, flush=True)


if __name__ == "__main__":
    main()
