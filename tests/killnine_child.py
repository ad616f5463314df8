"""A ``corrmeas live`` process fed from inside itself, for the kill -9 test.

python-can's ``virtual`` bus does not cross processes, and its ``udp_multicast``
interface needs ``msgpack`` (not a dependency of this project, not installed here). So
this process runs the real ``corrmeas live`` (``corrmeas.cli.main``) on a virtual
channel and, in a thread, plays a run onto that channel in real time, appending
``<frames sent> <CLOCK_MONOTONIC>`` to a progress file every 20 frames (written with
``os.write``, so it survives SIGKILL). The frames are :func:`tests.faults.clean` of the
given length: the test makes the same ones to compare with what was recorded.

Usage: ``python3 tests/killnine_child.py SECONDS PROGRESS -- LIVE-ARGS...``
(``--interface virtual --channel C`` are in LIVE-ARGS).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _play(channel: str, seconds: float, progress: str) -> None:
    import can
    from can.interfaces import virtual

    from corrmeas.protocol.logformat import messages_from_frames
    from tests import faults

    frames = faults.clean(seconds)
    fd = os.open(progress, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    while channel not in virtual.channels:  # corrmeas live has opened its bus
        time.sleep(0.01)
    t_data = frames["timestamp_ns"] / 1e9
    with can.Bus(interface="virtual", channel=channel, fd=True) as bus:
        t0 = time.monotonic()
        for i, msg in enumerate(messages_from_frames(frames)):
            lag = t_data[i] - t_data[0] - (time.monotonic() - t0)
            if lag > 0:
                time.sleep(lag)
            bus.send(msg)
            if (i + 1) % 20 == 0 or i + 1 == frames.size:
                os.write(fd, f"{i + 1} {time.monotonic():.6f}\n".encode())


def main() -> int:
    seconds, progress, sep, *live = sys.argv[1:]
    assert sep == "--"
    channel = live[live.index("--channel") + 1]
    threading.Thread(target=_play, args=(channel, float(seconds), progress),
                     daemon=True).start()
    from corrmeas.cli import main as corrmeas_main

    return corrmeas_main(live)


if __name__ == "__main__":
    sys.exit(main())
