"""Keep the garbage collector's full passes off a live ingest's path, and time its pauses.

CPython's cyclic collector stops the interpreter while it runs (all threads: it holds the
GIL). A collection of the oldest generation walks every tracked container the process
has — after a live ingest's imports (numpy, scipy, the Rerun SDK, pyarrow, python-can) and
its set-up about 120 000 of them — and took 170–520 ms on this project's 2-core test
machine under load, one such pass more than the whole latency budget of a window's p99.
Those objects are the start-up's and live for the whole run: none of them is garbage.

:func:`settle` collects once and moves every object that survived into the collector's
permanent generation (:func:`gc.freeze`, Python ≥ 3.7; "ignore them in all the future
collections", the Python documentation of :mod:`gc`), so later full passes walk only what
the run itself has made since, which the bounded live state keeps small. Nothing is
leaked by it: frozen objects are still freed by reference counting when released; only
a reference *cycle* among them would wait (:func:`gc.unfreeze` returns them).

:class:`GcPauses` times the collector's passes per generation (:data:`gc.callbacks`)
for the live benchmark.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from typing import Any


def settle() -> int:
    """Collect once and freeze what survived (call once the set-up is done, before the
    data flows); the number of objects frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def release() -> None:
    """Undo :func:`settle` (at the end of a live run: a process that goes on, such as a
    test session calling the CLI in process, gets its collector back as it was)."""
    gc.unfreeze()


@dataclass
class PauseStats:
    """The collector's passes of one generation since the last :meth:`GcPauses.take`."""

    count: int = 0
    total_s: float = 0.0
    max_s: float = 0.0


@dataclass
class GcPauses:
    """Times every pass of the cyclic collector, per generation (0, 1, 2)."""

    stats: list[PauseStats] = field(default_factory=lambda: [PauseStats() for _ in range(3)])
    _t0: float = 0.0

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        dt = time.perf_counter() - self._t0
        st = self.stats[int(info["generation"])]
        st.count += 1
        st.total_s += dt
        st.max_s = max(st.max_s, dt)

    def start(self) -> GcPauses:
        """Start timing (installs the callback)."""
        if self._callback not in gc.callbacks:
            gc.callbacks.append(self._callback)
        return self

    def stop(self) -> None:
        """Stop timing."""
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)

    def take(self) -> list[PauseStats]:
        """The passes so far, per generation; starts counting afresh."""
        out, self.stats = self.stats, [PauseStats() for _ in range(3)]
        return out
