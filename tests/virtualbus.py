"""Waiting for a receiver on python-can's ``virtual`` bus.

The virtual bus delivers a frame only to the buses open on its channel when it is sent:
a sender that starts before ``corrmeas live`` has opened its bus loses the frames (a fixed
sleep did, on a busy machine).
"""

from __future__ import annotations

import threading
import time

from can.interfaces import virtual


def has_receiver(channel: str) -> bool:
    """Whether a bus is open on the virtual ``channel``."""
    with virtual.channels_lock:
        return bool(virtual.channels.get(channel))


def wait_for_receiver(channel: str, thread: threading.Thread | None = None,
                      timeout_s: float = 60.0) -> None:
    """Until a bus is open on ``channel``; AssertionError after ``timeout_s``, or at once
    when ``thread`` (the one that should open it) has ended."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and (thread is None or thread.is_alive()):
        if has_receiver(channel):
            return
        time.sleep(0.01)
    raise AssertionError(f"no receiver opened the virtual channel {channel!r}")
