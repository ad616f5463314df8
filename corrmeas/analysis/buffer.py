"""The samples of a run that the analysis still needs, fed chunk by chunk.

:class:`RunBuffer` checks that each chunk continues the run (rail, grid step, chainage
mapping, no hole), keeps the samples from the oldest one a later block needs and hands
out any range of run samples; :class:`Block` is the range one block reads (the block and
its context), with the counts of unusable samples its computations share.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.analysis.profile import Grid, Profile

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Samples = tuple[FloatArray, BoolArray, FloatArray]
"""Heights (m, 0 where unusable), usable, speed (m/s, NaN: none) of a range of samples."""


class RunBuffer:
    """The run's samples from ``start`` on: the chunks received, joined when read.

    Attributes
    ----------
    grid : Grid or None
        The run's grid (from its first chunk).
    n : int
        Samples received so far.
    has_speed : bool
        Whether any chunk carried a speed.
    finished : bool
        Set by the analyzer at the end of input (a range beyond ``n`` may be read then).
    """

    def __init__(self) -> None:
        self.grid: Grid | None = None
        self.n = 0
        self.has_speed = False
        self.finished = False
        self._buf0 = 0
        self._buf_h = np.zeros(0)
        self._buf_v = np.zeros(0, dtype=bool)
        self._buf_s = np.zeros(0)
        self._pending: list[Samples] = []
        self._borrowed = 0  # pending entries from this push whose heights are the caller's

    @property
    def held(self) -> int:
        """Samples held in memory now."""
        return int(self._buf_h.size + sum(p[0].size for p in self._pending))

    def accept(self, chunk: Profile) -> None:
        """Take the next chunk of the run (checked to continue it)."""
        if not isinstance(chunk, Profile):
            raise AnalysisInputError(f"push() takes a Profile, got {type(chunk).__name__}")
        if self.grid is None:
            self.grid = Grid.of(chunk)
            self.has_speed = chunk.speed_ms is not None
        else:
            self._check_continues(chunk, self.grid)
        if chunk.n_samples == 0:
            return
        speed = chunk.speed_ms if chunk.speed_ms is not None else np.full(chunk.n_samples, np.nan)
        self.has_speed = self.has_speed or chunk.speed_ms is not None
        usable = chunk.usable
        # all usable: the heights are copied only when the buffer is assembled (or at
        # the end of push(), if they are still pending then); else zero-filled now
        if usable.all():
            self._pending.append((chunk.height_m, usable, speed))
            self._borrowed += 1
        else:
            self._pending.append((np.where(usable, chunk.height_m, 0.0), usable, speed))
        self.n += chunk.n_samples

    def _check_continues(self, chunk: Profile, g: Grid) -> None:
        if chunk.rail != g.rail:
            raise AnalysisInputError(f"chunk is for rail {chunk.rail!r}, the run is {g.rail!r}")
        if abs(chunk.dx_m - g.dx_m) > 1e-9 * g.dx_m:
            raise AnalysisInputError(f"chunk dx_m={chunk.dx_m} differs from the run's {g.dx_m}")
        if (chunk.chainage_start_m, chunk.chainage_sign) != (
            g.chainage_start_m,
            g.chainage_sign,
        ):
            raise AnalysisInputError("chunk has a different chainage mapping from the run")
        expected = g.x(self.n)
        if abs(chunk.x0_m - expected) > 1e-3 * g.dx_m:
            raise AnalysisInputError(
                f"chunk starts at x0_m={chunk.x0_m} m, expected {expected} m: chunks must be "
                "consecutive (mark gaps with valid=False)"
            )

    def _consolidate(self) -> None:
        if self._pending:
            self._buf_h = np.concatenate([self._buf_h] + [p[0] for p in self._pending])
            self._buf_v = np.concatenate([self._buf_v] + [p[1] for p in self._pending])
            self._buf_s = np.concatenate([self._buf_s] + [p[2] for p in self._pending])
            self._pending = []
            self._borrowed = 0

    def get(self, lo: int, hi: int) -> Samples:
        """Run samples ``[lo, hi)``; outside the data: height 0, invalid, speed NaN."""
        self._consolidate()
        assert max(lo, 0) >= self._buf0 or hi <= 0, "data needed was already dropped"
        # before the end every block must find all its data: else chunking would matter
        assert self.finished or hi <= self.n, "block processed before its context arrived"
        a = max(lo, self._buf0)
        b = min(hi, self._buf0 + self._buf_h.size)
        if a == lo and b == hi:  # all inside the buffer: read-only views
            i, k = a - self._buf0, b - self._buf0
            hv, vv, sv = self._buf_h[i:k], self._buf_v[i:k], self._buf_s[i:k]
            for x in (hv, vv, sv):
                x.flags.writeable = False
            return hv, vv, sv
        n = hi - lo
        h = np.zeros(n)
        v = np.zeros(n, dtype=bool)
        s = np.full(n, np.nan)
        if b > a:
            h[a - lo : b - lo] = self._buf_h[a - self._buf0 : b - self._buf0]
            v[a - lo : b - lo] = self._buf_v[a - self._buf0 : b - self._buf0]
            s[a - lo : b - lo] = self._buf_s[a - self._buf0 : b - self._buf0]
        return h, v, s

    def trim(self, keep_from: int) -> None:
        """Drop the samples before ``keep_from`` (a view; :meth:`compact` frees them)."""
        self._consolidate()
        drop = keep_from - self._buf0
        if drop > 0:
            self._buf_h = self._buf_h[drop:]
            self._buf_v = self._buf_v[drop:]
            self._buf_s = self._buf_s[drop:]
            self._buf0 = keep_from

    def compact(self) -> None:
        """Copy the kept samples out of the (larger) arrays they are views of, and own the
        heights of chunks still pending (which may be the caller's arrays)."""
        if self._borrowed:  # only the entries of this push can be borrowed
            k = len(self._pending) - self._borrowed
            self._pending[k:] = [(np.array(h), v, sp) for h, v, sp in self._pending[k:]]
            self._borrowed = 0
        if self._buf_h.base is not None:
            self._buf_h = self._buf_h.copy()
            self._buf_v = self._buf_v.copy()
            self._buf_s = self._buf_s.copy()


def bad_counts(v: BoolArray) -> NDArray[np.int64] | None:
    """Cumulative count of unusable samples, 0 prepended; None if all are usable."""
    return None if v.all() else np.concatenate(([0], np.cumsum(~v, dtype=np.int64)))


Getter = Callable[[int, int], Samples]


class Block:
    """The run samples one block needs (the block and its context), as returned by
    :meth:`RunBuffer.get`.

    ``get`` hands out views of them; a range outside (not needed with the default
    settings) is read through ``fallback``, the buffer's :meth:`RunBuffer.get`.
    """

    def __init__(
        self, lo: int, h: FloatArray, v: BoolArray, s: FloatArray, fallback: Getter
    ) -> None:
        self.lo = lo
        self.h = h
        self.v = v
        self.s = s
        self._fallback = fallback
        self._bad: NDArray[np.int64] | None = None
        self._speed_finite: bool | None = None

    def get(self, lo: int, hi: int) -> tuple[FloatArray, BoolArray, FloatArray]:
        """Run samples ``[lo, hi)``; outside the data: height 0, invalid, speed NaN."""
        a, b = lo - self.lo, hi - self.lo
        if a < 0 or b > self.h.size:
            return self._fallback(lo, hi)
        return self.h[a:b], self.v[a:b], self.s[a:b]

    def rows(self, starts: NDArray[np.intp], n: int, *, speed: bool = False) -> FloatArray:
        """Samples ``[start, start + n)`` for each start, as rows (a view if evenly spaced)."""
        x = self.s if speed else self.h
        offs = starts - self.lo
        if offs.size > 1 and np.all(np.diff(offs) == offs[1] - offs[0]) and offs[1] > offs[0]:
            view = sliding_window_view(x, n)
            return np.asarray(view[offs[0] : offs[-1] + 1 : offs[1] - offs[0]])
        return np.asarray(x[offs[:, None] + np.arange(n)])

    @property
    def speed_finite(self) -> bool:
        """Whether every speed of the block is finite."""
        if self._speed_finite is None:
            self._speed_finite = bool(np.isfinite(self.s).all())
        return self._speed_finite

    def bad_between(self, lo: int, hi: int) -> NDArray[np.int64] | None:
        """Cumulative count of unusable samples of ``[lo, hi)``, 0 prepended; None if none."""
        a, b = lo - self.lo, hi - self.lo
        if a < 0 or b > self.h.size:
            v = self.get(lo, hi)[1]
            return bad_counts(v)
        c = self.bad[a : b + 1]
        if c[-1] == c[0]:
            return None
        return np.asarray(c - c[0], dtype=np.int64)

    @property
    def bad(self) -> NDArray[np.int64]:
        """Cumulative count of unusable samples, with 0 prepended."""
        if self._bad is None:
            if self.v.all():
                self._bad = np.zeros(self.v.size + 1, dtype=np.int64)
            else:
                self._bad = np.concatenate(([0], np.cumsum(~self.v, dtype=np.int64)))
        return self._bad

    def valid_count(self, starts: NDArray[np.intp], n: int) -> NDArray[np.int64]:
        """Usable samples in ``[start, start + n)`` for each run sample ``start``."""
        a = starts - self.lo
        return np.asarray(n - (self.bad[a + n] - self.bad[a]), dtype=np.int64)
