"""Live ingest on python-can's virtual bus: frames lost and arrival → geometry latency.

A sender thread plays a simulated run (firmware_sim linear tier, 4 channels at 25.6 kHz)
onto a virtual bus in real time; ``LiveCapture`` (recording to MCAP) and a ``Session``
process it as it comes. Prints frames sent / received / recorded / lost and the latency
from a sample's arrival to its geometry being published (p50, p99; target p99 < 500 ms),
over ``--seconds`` (default 60). Usage: ``python benchmarks/live.py [--seconds 60]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from replay import SCENARIO

from corrmeas.cli import LIVE_RERUN_FLUSH_S
from corrmeas.protocol.logformat import RunWriter, messages_from_frames
from corrmeas.session import Outputs, Session
from corrmeas.sinks.rerun_sink import RerunTarget
from corrmeas.sources.live import LiveCapture
from firmware_sim.run import frames as sim_frames
from firmware_sim.scenario import parse_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    sc = parse_scenario(SCENARIO.format(duration=args.seconds), where="live benchmark")
    frames = sim_frames(sc, physics="linear")
    fs = sc.fs_hz
    msgs = list(messages_from_frames(frames))
    print(f"{len(msgs)} frames to send over {args.seconds:g} s "
          f"({len(msgs) / args.seconds:.0f} frames/s)")
    rx = can.Bus(interface="virtual", channel="corrmeas-bench", fd=True)
    tx = can.Bus(interface="virtual", channel="corrmeas-bench", fd=True)
    with tempfile.TemporaryDirectory() as tmp:
        rec = RunWriter(Path(tmp) / "live.mcap", config_toml=sc.config_toml, fsync=False)
        cap = LiveCapture(rx, rec).start()
        session = Session(sc.config, Outputs(rerun=RerunTarget(rrd=Path(tmp) / "live.rrd"),
                                             rerun_flush_s=LIVE_RERUN_FLUSH_S,
                                             analysis_thread=True),
                          source="virtual bus")
        t0 = time.monotonic() + 0.5
        sent = [0]

        def send() -> None:
            last_ts = frames["timestamp_ns"][0]
            for i, m in enumerate(msgs):
                due = t0 + (frames["timestamp_ns"][i] - last_ts) / 1e9
                delay = due - time.monotonic()
                if delay > 0.002:
                    time.sleep(delay)
                tx.send(m)
                sent[0] += 1

        # "published" = handed to the Rerun SDK and written: at each flush of the sink,
        # everything processed so far is published; the latency that counts is that of
        # the oldest sample in the flush (it arrived first)
        latencies: list[float] = []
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
                    latencies.append(time.monotonic() - (t0 + published[0] / fs))
                    published[0] = upto

        sink.flush_series = timed_flush  # type: ignore[method-assign]
        th = threading.Thread(target=send, daemon=True)
        th.start()
        for batch in cap.batches(poll_s=0.1):
            if batch.size:
                session.feed(batch)
            if not th.is_alive() and time.monotonic() - cap.last_frame_wall_s > 1.0:
                cap.stop()
        summary = session.close()
        rec.close()
        st = cap.stats
        tx.shutdown()
        rx.shutdown()
    lat = np.array(latencies[len(latencies) // 20:])  # after the first few seconds
    print(f"sent {sent[0]}, received {st.frames_received}, recorded {st.frames_recorded}, "
          f"lost {sent[0] - st.frames_received}, not analysed (overload) {st.dropped_frames}; "
          f"decoder: frames_lost {summary.irregularities['frames_lost']}")
    print(f"latency arrival -> geometry in Rerun (.rrd, flushed every "
          f"{LIVE_RERUN_FLUSH_S:g} s; the oldest sample of each flush): "
          f"p50 {np.percentile(lat, 50) * 1e3:.0f} ms, "
          f"p99 {np.percentile(lat, 99) * 1e3:.0f} ms, max {lat.max() * 1e3:.0f} ms "
          f"(target p99 < 500 ms)")


if __name__ == "__main__":
    main()
