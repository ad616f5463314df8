"""Run-length records kept on disk: the analysis' memory does not grow with the run.

:class:`EnvelopeStore` holds the candidates' narrow-band envelopes, :class:`RowStore`
per-section rows (the wheel line powers, the 1/3-octave levels of the spectrogram).
Both live in anonymous temporary files (gone when the process ends) and round-trip
their values bit for bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.model import Envelope

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class EnvelopeStore:
    """Candidate envelopes kept in an anonymous temporary file instead of memory.

    A run's candidates grow with its length (on rough rail, a few hundred per minute of
    4-channel data); only the few that form patches are read back at the end. Values
    round-trip bit for bit.
    """

    _ITEM = (8, 8, 8, 1, 1)  # rms, ptp, amplitude (float64); ok, ok_amplitude (bool)

    def __init__(self) -> None:
        import tempfile

        self._file = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the store
        self._end = 0

    def put(self, env: Envelope) -> StoredEnvelope:
        """Write an envelope; a reference that reads it back on access."""
        n = env.rms_m.size
        parts = (np.asarray(env.rms_m, np.float64), np.asarray(env.ptp_m, np.float64),
                 np.asarray(env.amplitude_m, np.float64), np.asarray(env.ok, np.bool_),
                 np.asarray(env.ok_amplitude, np.bool_))
        if any(p.size != n for p in parts):
            raise ValueError("envelope arrays differ in length")
        self._file.seek(self._end)
        for p in parts:
            self._file.write(np.ascontiguousarray(p).tobytes())
        ref = StoredEnvelope(self, self._end, n, env.first, env.step)
        self._end += n * sum(self._ITEM)
        return ref

    def read(self, offset: int, n: int, k: int) -> NDArray[np.generic]:
        """Array ``k`` (0–4, in :class:`Envelope` field order) of the envelope at ``offset``."""
        start = offset + n * sum(self._ITEM[:k])
        self._file.seek(start)
        raw = self._file.read(n * self._ITEM[k])
        return np.frombuffer(raw, np.float64 if k < 3 else np.bool_)


class RowStore:
    """An append-only 2-D float64 array kept in an anonymous temporary file.

    The per-section wheel line powers of a run grow with its length; they are needed
    whole only at the end (the run's wheel verdict). They are read back with file
    reads, a row or a few columns at a time (``store[i]``, ``store[:, cols]``), never
    memory-mapped: the pages of a mapped file count in the process's resident memory,
    and a 60-minute run's matrices would add their whole size to the peak at the end.
    """

    ndim = 2
    _CHUNK_ROWS = 4096  # rows per read when gathering columns

    def __init__(self, width: int) -> None:
        import tempfile

        self.width = int(width)
        self._file = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the store
        self.n_rows = 0

    def __len__(self) -> int:
        return self.n_rows

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, width)``."""
        return self.n_rows, self.width

    def append(self, row: FloatArray) -> None:
        """Add one row (``width`` values)."""
        r = np.ascontiguousarray(row, dtype=np.float64)
        if r.shape != (self.width,):
            raise ValueError(f"row of shape {r.shape}, expected ({self.width},)")
        self._file.seek(self.n_rows * self.width * 8)
        self._file.write(r.tobytes())
        self.n_rows += 1

    def rows(self, start: int, stop: int) -> FloatArray:
        """Rows ``[start, stop)`` (clipped to the rows there are), a new array."""
        start, stop = max(0, start), min(stop, self.n_rows)
        if stop <= start or self.width == 0:
            return np.zeros((max(0, stop - start), self.width))
        self._file.flush()
        self._file.seek(start * self.width * 8)
        raw = self._file.read((stop - start) * self.width * 8)
        return np.frombuffer(raw, np.float64).reshape(stop - start, self.width).copy()

    def __getitem__(self, key: object) -> FloatArray:
        """``store[i]`` (one row) or ``store[:, cols]`` (every row, some columns)."""
        if isinstance(key, (int, np.integer)):
            i = int(key) + (self.n_rows if key < 0 else 0)
            if not 0 <= i < self.n_rows:
                raise IndexError(f"row {key} of a store of {self.n_rows} rows")
            return self.rows(i, i + 1)[0]
        if isinstance(key, tuple) and len(key) == 2 and key[0] == slice(None):
            cols = key[1]
            out = [self.rows(r, r + self._CHUNK_ROWS)[:, cols]
                   for r in range(0, self.n_rows, self._CHUNK_ROWS)]
            if not out:
                return np.zeros((0, self.width))[:, cols]
            return np.concatenate(out)
        raise TypeError("a RowStore takes store[i] or store[:, cols]")

    def array(self) -> FloatArray:
        """All rows, shape ``(n_rows, width)``, as an array in memory."""
        return self.rows(0, self.n_rows)


class StoredEnvelope:
    """An :class:`Envelope` in an :class:`EnvelopeStore` (same attributes, read on access)."""

    __slots__ = ("_n", "_offset", "_store", "first", "step")

    def __init__(self, store: EnvelopeStore, offset: int, n: int, first: int, step: int) -> None:
        self._store, self._offset, self._n = store, offset, n
        self.first, self.step = first, step

    @property
    def rms_m(self) -> FloatArray:
        return np.asarray(self._store.read(self._offset, self._n, 0), np.float64)

    @property
    def ptp_m(self) -> FloatArray:
        return np.asarray(self._store.read(self._offset, self._n, 1), np.float64)

    @property
    def amplitude_m(self) -> FloatArray:
        return np.asarray(self._store.read(self._offset, self._n, 2), np.float64)

    @property
    def ok(self) -> BoolArray:
        return np.asarray(self._store.read(self._offset, self._n, 3), np.bool_)

    @property
    def ok_amplitude(self) -> BoolArray:
        return np.asarray(self._store.read(self._offset, self._n, 4), np.bool_)
