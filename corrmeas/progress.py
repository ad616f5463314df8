"""Progress bars for the commands that can take more than a few seconds (tqdm, on stderr).

Shown only when stderr is a terminal (never in a pipe, a log or a test) and
``CORRMEAS_NO_PROGRESS`` is not set; ``corrmeas replay --no-progress`` turns its own off.
:class:`ReplayBar` follows a replay through its frame batches (the run's recorded time),
as ``corrmeas replay`` does, for the commands that replay runs on the way (``compare``,
``diagnose``, ``identify``, ``report`` and ``roughness`` on a recorded run).
"""

from __future__ import annotations

import os
import sys
from typing import Any


def wanted() -> bool:
    """Whether progress is shown: stderr is a terminal and CORRMEAS_NO_PROGRESS unset."""
    return sys.stderr.isatty() and not os.environ.get("CORRMEAS_NO_PROGRESS")


class ReplayBar:
    """A bar over a run's recorded seconds, fed by ``replay(..., on_batch=bar.on_batch)``.

    >>> bar = ReplayBar("replay t1", 12.0, show=False)
    >>> bar.on_batch(None, __import__("numpy").zeros(0)); bar.close()
    """

    def __init__(self, desc: str, duration_s: float | None, *, show: bool | None = None
                 ) -> None:
        self._bar: Any = None
        self._t0: int | None = None
        if show if show is not None else wanted():
            from tqdm import tqdm

            self._bar = tqdm(total=round(duration_s, 1) if duration_s else None, unit="s",
                             desc=desc, leave=False,
                             bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                             "{postfix}")

    def on_batch(self, session: Any, batch: Any) -> None:
        """Advance to the batch's last frame (the replay's ``on_batch``)."""
        if self._bar is None or not batch.size:
            return
        if self._t0 is None:
            self._t0 = int(batch["timestamp_ns"][0])
        self._bar.n = round((int(batch["timestamp_ns"][-1]) - self._t0) / 1e9, 1)
        if session is not None:
            self._bar.set_postfix_str(f"chainage {session.last_chainage_m:.0f} m, "
                                      f"{session.last_speed_ms * 3.6:.0f} km/h", refresh=False)
        self._bar.update(0)

    def close(self) -> None:
        """Remove the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def segment_progress(bar: Any, workers: int) -> Any:
    """``replay(..., workers=N, on_segment=...)``'s callback advancing ``bar`` (a tqdm
    over the run's seconds, or None: nothing shown) to the merged segments' seconds of
    run, with the segments done and the hours of data.

    >>> segment_progress(None, 2)(1, 4, 150.0)
    """

    def on_segment(done: int, total: int, run_s: float) -> None:
        if bar is None:
            return
        bar.n = round(run_s, 1)
        bar.set_postfix_str(f"segments {done}/{total} on {workers} workers, "
                            f"{run_s / 3600:.2f} h of data", refresh=False)
        bar.update(0)

    return on_segment
