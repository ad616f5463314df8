"""Live capture from a python-can bus: record everything, analyse what we can.

A receiver thread reads the bus, groups frames into small batches (at most
``batch_s`` old), hands each batch **first to the recorder** — every frame that
arrived is written, whatever happens downstream — and then offers it to the
processing queue. The queue is bounded: when processing falls behind, batches are
dropped from *processing only* and counted (``dropped_frames``); the recording is
never affected. A dropped batch still goes to the processing side, marked
(:data:`~corrmeas.protocol.logformat.NOT_ANALYSED_FLAG`), in front of the next batch that
fits: the decoder takes its clock and odometer and counts its samples ``not_analysed``,
so the report tells frames skipped under overload from frames lost on the bus, and the
chainage has no hole. The recorder flushes a chunk at least every second, also on a quiet
bus, so a power cut loses at most about a second.

A bus error (interface down, controller error) is counted and the receiver keeps
trying; with a ``bus_factory`` it reopens the bus after ``reopen_after_s``. The recorder
keeps flushing while the bus is failing. Error frames (the controller's notifications,
not data) are counted, not recorded.

A frame the run format cannot hold as it came (a length that is no CAN FD data length,
which only a software bus can deliver) is recorded with its length rounded up to the
next CAN FD length, as a controller would put it on the wire, and counted
(``frames_padded``): one odd frame never costs the recording of its batch.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from corrmeas.protocol.logformat import (
    FRAME_DTYPE,
    NOT_ANALYSED_FLAG,
    RunWriter,
    frames_from_messages,
)

_FD_LENGTHS = np.array([*range(9), 12, 16, 20, 24, 32, 48, 64])
_MAX_MESSAGES = 20


@dataclass
class CaptureStats:
    """Counters of a live capture (read them after :meth:`LiveCapture.stop`)."""

    frames_received: int = 0
    frames_recorded: int = 0
    frames_queued: int = 0
    dropped_frames: int = 0
    dropped_batches: int = 0
    bus_errors: int = 0
    reopens: int = 0
    error_frames: int = 0
    frames_padded: int = 0  # recorded with the length rounded up to a CAN FD length
    frames_unrecordable: int = 0  # more than 64 data bytes: no CAN frame, not recorded
    error_messages: list[str] = field(default_factory=list)
    # wall time of each queued batch (the latest 100 000: bounded on a 24 h run)
    arrival_s: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))

    def note(self, text: str) -> None:
        """Keep an error message (the first few only)."""
        if len(self.error_messages) < _MAX_MESSAGES:
            self.error_messages.append(text)


class LiveCapture:
    """Receive, record and queue frames from a bus in a background thread.

    Parameters
    ----------
    bus : can.BusABC
        An open python-can bus (CAN FD).
    recorder : RunWriter or None
        Where every received frame is written.
    queue_batches : int
        Bound of the processing queue, in batches.
    batch_s : float
        Longest time a frame waits before its batch is handed on. Each batch costs the
        processing a fixed overhead per channel and stage, whatever its size: at 0.1 s a
        4-channel 25.6 kHz ingest takes about a third of the CPU it took at 0.02 s
        (``benchmarks/live.py``). ``corrmeas live`` uses 0.05 s
        (:data:`corrmeas.cli.LIVE_BATCH_S`): the batch is a term of the on-board view's
        latency, and half of it costs the processing ~0.02–0.05 of a core more.
    bus_factory : callable, optional
        Reopens the bus after repeated errors.
    max_skipped_frames : int
        Dropped frames kept (marked) for the processing side while the queue is full;
        beyond, the oldest are forgotten and their holes reported as frames lost.
    """

    def __init__(self, bus: Any, recorder: RunWriter | None = None, *, queue_batches: int = 512,
                 batch_s: float = 0.1, max_batch: int = 1024,
                 bus_factory: Callable[[], Any] | None = None, reopen_after_s: float = 1.0,
                 max_skipped_frames: int = 200_000) -> None:
        self.bus = bus
        self.recorder = recorder
        self.batch_s = batch_s
        self.max_batch = max_batch
        self.bus_factory = bus_factory
        self.reopen_after_s = reopen_after_s
        self.queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=queue_batches)
        self.max_skipped_frames = max_skipped_frames
        self._skipped: deque[np.ndarray] = deque()  # dropped batches not yet handed on, marked
        self._n_skipped = 0
        self.stats = CaptureStats()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="corrmeas-rx", daemon=True)
        self.last_frame_wall_s = time.monotonic()
        self.error: BaseException | None = None

    def start(self) -> LiveCapture:
        """Start the receiver thread."""
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.5) -> None:
        """Stop receiving, hand on what is pending, and end the batch stream."""
        self._stop.set()
        self._thread.join(timeout_s)

    def _frames(self, msgs: list[Any]) -> np.ndarray:
        try:
            frames = frames_from_messages(msgs)
        except (ValueError, OverflowError):  # a message no CAN bus can carry (> 64 bytes)
            parts = []
            for m in msgs:
                with contextlib.suppress(ValueError, OverflowError):
                    parts.append(frames_from_messages([m]))
            self.stats.frames_unrecordable += len(msgs) - len(parts)
            self.stats.note(f"{len(msgs) - len(parts)} messages no CAN frame can hold")
            frames = np.concatenate(parts) if parts else np.zeros(0, FRAME_DTYPE)
        ext = (frames["flags"] & 0x08) != 0
        no_id = frames["arbitration_id"] >= np.where(ext, 1 << 29, 1 << 11)
        if no_id.any():  # an identifier no CAN bus can carry
            self.stats.frames_unrecordable += int(no_id.sum())
            self.stats.note(f"{int(no_id.sum())} messages with an identifier out of range")
            frames = frames[~no_id]
        frames["timestamp_ns"] = np.maximum(frames["timestamp_ns"], 0)
        odd = ~np.isin(frames["length"], _FD_LENGTHS)
        if odd.any():
            frames["length"][odd] = _FD_LENGTHS[np.searchsorted(_FD_LENGTHS,
                                                                frames["length"][odd])]
            self.stats.frames_padded += int(odd.sum())
            self.stats.note(f"{int(odd.sum())} frames with a length that is no CAN FD "
                            "length, recorded padded to the next one")
        return frames

    def _hand_on(self, msgs: list[Any]) -> None:
        frames = self._frames(msgs) if msgs else np.zeros(0, FRAME_DTYPE)
        self.stats.frames_received += len(msgs)
        if self.recorder is not None:
            self.recorder.add_batch(frames)
            self.stats.frames_recorded += frames.size
        # this thread is the queue's only producer: room seen here is still there below
        if self.queue.full():
            self.stats.dropped_frames += frames.size
            self.stats.dropped_batches += 1
            self._skip(frames)
            return
        # the frames dropped before go first, marked, in arrival order (joined only now
        # that they are handed on, not at every batch dropped while the queue is full)
        kept = self._take_skipped()
        self.queue.put_nowait(np.concatenate([*kept, frames]) if kept else frames)
        self.stats.frames_queued += frames.size
        self.stats.arrival_s.append(time.monotonic())

    def _take_skipped(self) -> list[np.ndarray]:
        """The dropped batches kept so far (marked), oldest first; none are kept after."""
        kept = list(self._skipped)
        self._skipped.clear()
        self._n_skipped = 0
        return kept

    def _skip(self, frames: np.ndarray) -> None:
        """Keep a dropped batch, marked ``NOT_ANALYSED_FLAG``, for the processing side (its
        odometer and clock keep the chainage whole; its samples count as not analysed, not
        lost). At most ``max_skipped_frames`` are kept: beyond, the oldest are forgotten and
        their holes are reported as frames lost."""
        marked = frames.copy()
        marked["flags"] |= NOT_ANALYSED_FLAG
        self._skipped.append(marked)
        self._n_skipped += marked.size
        while self._n_skipped > self.max_skipped_frames and len(self._skipped) > 1:
            self._n_skipped -= self._skipped.popleft().size

    def _loop(self) -> None:
        msgs: list[Any] = []
        first = 0.0
        failing_since: float | None = None
        try:
            while not self._stop.is_set():
                try:
                    msg = self.bus.recv(timeout=self.batch_s / 2)
                    failing_since = None
                except Exception as err:  # python-can raises CanError subclasses and OSError
                    self.stats.bus_errors += 1
                    self.stats.note(f"{type(err).__name__}: {err}")
                    now = time.monotonic()
                    failing_since = failing_since or now
                    if self.bus_factory is not None and now - failing_since > self.reopen_after_s:
                        self._reopen()
                        failing_since = None
                    if msgs:  # what arrived before the failure is recorded now
                        self._hand_on(msgs)
                        msgs = []
                    if self.recorder is not None:
                        self.recorder.flush_if_due()
                    time.sleep(0.05)
                    continue
                now = time.monotonic()
                if msg is not None and msg.is_error_frame:
                    self.stats.error_frames += 1
                    msg = None
                if msg is not None:
                    if not msgs:
                        first = now
                    msgs.append(msg)
                    self.last_frame_wall_s = now
                if msgs and (len(msgs) >= self.max_batch or now - first >= self.batch_s
                             or msg is None):
                    self._hand_on(msgs)
                    msgs = []
                if self.recorder is not None:
                    self.recorder.flush_if_due()
            if msgs:
                self._hand_on(msgs)
        except BaseException as err:  # surfaced to the consumer, never lost silently
            self.error = err
        finally:
            kept = self._take_skipped()
            if kept:  # the last dropped batches: waits, as the end of stream does
                self.queue.put(np.concatenate(kept))
            self.queue.put(None)  # end of stream (blocks only if the consumer is gone)

    def _reopen(self) -> None:
        assert self.bus_factory is not None
        with contextlib.suppress(Exception):
            self.bus.shutdown()
        try:
            self.bus = self.bus_factory()
            self.stats.reopens += 1
        except Exception as err:
            self.stats.note(f"reopen failed: {err}")

    def batches(self, poll_s: float = 0.2) -> Iterator[np.ndarray]:
        """Consumer side: batches until the capture has stopped and the queue is drained.

        An empty batch is yielded every ``poll_s`` while nothing arrives, so the consumer
        can check its own stop conditions on a quiet bus.
        """
        from corrmeas.protocol.logformat import FRAME_DTYPE

        while True:
            try:
                item = self.queue.get(timeout=poll_s)
            except queue.Empty:
                yield np.zeros(0, FRAME_DTYPE)
                continue
            if item is None:
                if self.error is not None:
                    raise self.error
                return
            yield item
