"""Per-channel reassembly of sample frames by ``SampleIndex``.

Frames of one channel carry ``n`` consecutive samples starting at ``SampleIndex``. The
reassembler emits the channel's samples in sample-clock order with every
irregularity accounted for:

- in-order frames pass straight through (vectorised fast path);
- a frame that arrives early (a later SampleIndex than expected) is held in a reorder
  buffer of ``reorder_frames`` frames, so reordered frames are put back in place and
  counted ``out_of_order``, not lost;
- when the buffer is full, or at :meth:`Reassembler.flush`, the missing span is declared
  lost (``frames_lost``, with its sample index) and emitted as a **gap** — NaN samples,
  never interpolated; a frame arriving for a span already declared lost is ``late``;
- a frame whose samples were already emitted or are held is a ``duplicate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from corrmeas.decode.irregularities import Irregularity, IrregularityLog


@dataclass(frozen=True)
class SampleRun:
    """Consecutive samples of one channel from ``first_index`` on; NaN marks lost ones."""

    channel: int
    first_index: int
    samples: NDArray[np.float64]
    flags: NDArray[np.uint8]  # per sample: the frame's Flags

    @property
    def end_index(self) -> int:
        """One past the last sample index."""
        return self.first_index + int(self.samples.size)


class Reassembler:
    """Reassemble one channel's frames; see the module docstring."""

    def __init__(
        self,
        channel: int,
        samples_per_frame: int,
        log: IrregularityLog,
        *,
        reorder_frames: int = 32,
        max_gap_samples: int = 1 << 20,
    ) -> None:
        self.channel = channel
        self.n = samples_per_frame
        self.log = log
        self.reorder_frames = reorder_frames
        self.max_gap_samples = max_gap_samples
        self.next_index: int | None = None
        self._pending: dict[int, tuple[NDArray[np.float64], int]] = {}
        self._lost: list[tuple[int, int]] = []  # recent spans declared lost

    def push(
        self, sample_index: NDArray[np.int64], samples: NDArray[np.float64],
        flags: NDArray[np.uint8],
    ) -> list[SampleRun]:
        """Add frames (arrays over frames: ``samples`` is [n_frames, samples_per_frame])."""
        out: list[SampleRun] = []
        si = np.asarray(sample_index, dtype=np.int64)
        if si.size == 0:
            return out
        if self.next_index is None:
            self.next_index = int(si.min())
        expected = self.next_index + self.n * np.arange(si.size)
        if not self._pending and np.array_equal(si, expected):
            out.append(self._run(self.next_index, samples.reshape(-1), np.repeat(flags, self.n)))
            self.next_index = int(expected[-1]) + self.n
            return out
        for i in range(si.size):
            self._one(int(si[i]), samples[i], int(flags[i]), out)
        return out

    def _run(self, first: int, samples: NDArray[np.float64], flags: NDArray[np.uint8]) -> SampleRun:
        return SampleRun(self.channel, first, np.asarray(samples, float), np.asarray(flags,
                                                                                 np.uint8))

    def _one(self, idx: int, samples: NDArray[np.float64], flags: int, out: list[SampleRun]
             ) -> None:
        assert self.next_index is not None
        if idx < self.next_index:
            # already emitted (a duplicate) or inside a span declared lost (late)
            late = any(a <= idx < b for a, b in self._lost)
            self.log.add(Irregularity("late" if late else "duplicate", self.channel, idx))
            return
        if idx in self._pending:
            self.log.add(Irregularity("duplicate", self.channel, idx))
            return
        if idx > self.next_index:
            if self._pending and idx < max(self._pending):
                self.log.add(Irregularity("out_of_order", self.channel, idx))
            self._pending[idx] = (samples, flags)
            if len(self._pending) > self.reorder_frames:
                self._declare_gap(out)
            return
        # idx == next_index
        if self._pending:
            self.log.add(Irregularity("out_of_order", self.channel, idx))
        self._emit(idx, samples, flags, out)
        self._drain(out)

    def _emit(self, idx: int, samples: NDArray[np.float64], flags: int, out: list[SampleRun]
              ) -> None:
        run = self._run(idx, samples, np.full(samples.size, flags, np.uint8))
        if out and out[-1].end_index == idx:
            prev = out.pop()
            run = self._run(prev.first_index, np.concatenate([prev.samples, run.samples]),
                            np.concatenate([prev.flags, run.flags]))
        out.append(run)
        self.next_index = idx + samples.size

    def _drain(self, out: list[SampleRun]) -> None:
        while self.next_index in self._pending:
            samples, flags = self._pending.pop(self.next_index)
            self._emit(self.next_index, samples, flags, out)

    def _declare_gap(self, out: list[SampleRun]) -> None:
        assert self.next_index is not None
        for idx in [k for k in self._pending if k < self.next_index]:
            # overtaken by frames emitted since it came: it overlaps their samples (a
            # SampleIndex off the channel's frame grid, i.e. corrupt)
            del self._pending[idx]
            self.log.add(Irregularity("duplicate", self.channel, idx, 1,
                                      "overlaps samples already emitted"))
        if not self._pending:
            return
        first = min(self._pending)
        gap = first - self.next_index
        lost_frames = -(-gap // self.n)
        self.log.add(Irregularity("frames_lost", self.channel, self.next_index, lost_frames,
                                  f"{gap} samples"))
        self._lost = [*self._lost[-63:], (self.next_index, first)]
        if gap <= self.max_gap_samples:
            nan = np.full(gap, np.nan)
            self._emit(self.next_index, nan, 0, out)
        else:
            self.next_index = first
        self._drain(out)

    def flush(self) -> list[SampleRun]:
        """Declare every remaining hole lost and emit everything held."""
        out: list[SampleRun] = []
        while self._pending:
            self._declare_gap(out)
        return out
