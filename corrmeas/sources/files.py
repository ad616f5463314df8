"""Recorded runs: the project's MCAP runs, and CAN logs python-can reads (BLF, ASC, .log).

:func:`open_recording` picks the reader from the file's suffix, like python-can's
``LogReader``. A damaged file yields everything before the damage and then raises
:class:`~corrmeas.errors.DamagedLogError` (exit code 1) naming where it is; a file that
is not a run at all raises :class:`~corrmeas.errors.LogFormatError` (exit code 2).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from corrmeas.errors import DamagedLogError, LogFormatError
from corrmeas.protocol.logformat import Run, frames_from_messages, read_run

CAN_LOG_SUFFIXES = (".blf", ".asc", ".log", ".log.gz", ".asc.gz")


@dataclass
class Recording:
    """A recorded run opened for replay.

    Attributes
    ----------
    path : Path
    kind : str
        ``"mcap"`` or the CAN log format.
    config_toml : str or None
        The run configuration embedded in the file (MCAP runs), else None.
    dbc_sha256 : str or None
        The DBC the run was recorded with (MCAP runs).
    duration_s : float or None
        Span of the frame timestamps, when the file's summary tells it.
    start_time_ns : int or None
        When the run started (MCAP runs: their ``corrmeas.run`` metadata), ns since 1970.
    """

    path: Path
    kind: str
    config_toml: str | None = None
    dbc_sha256: str | None = None
    duration_s: float | None = None
    start_time_ns: int | None = None
    batch_frames: int = 2000
    run: Run | None = None  # the MCAP run, opened once (its header read once)

    def batches(self) -> Iterator[np.ndarray]:
        """Frame batches in file order (raises DamagedLogError after the last good one)."""
        if self.run is not None:
            yield from self.run
        else:
            yield from _can_log_batches(self.path, self.batch_frames)


def _mcap_duration(path: Path) -> float | None:
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        if summary is None or summary.statistics is None:
            return None
        st = summary.statistics
        return max(0.0, (st.message_end_time - st.message_start_time) / 1e9)
    except Exception:  # the summary is optional; a damaged file has none
        return None


def open_recording(path: str | os.PathLike[str]) -> Recording:
    """Open a recorded run for replay, choosing the reader from the suffix."""
    p = Path(path)
    if not p.is_file():
        raise LogFormatError(f"{p}: no such file")
    name = p.name.lower()
    if name.endswith(".mcap"):
        run = read_run(p)  # raises LogFormatError for a file that is not a run
        return Recording(p, "mcap", run.info.config_toml, run.info.dbc_sha256, _mcap_duration(p),
                         int(run.info.start_time_ns), run=run)
    for suffix in CAN_LOG_SUFFIXES:
        if name.endswith(suffix):
            return Recording(p, suffix.lstrip(".").removesuffix(".gz"))
    raise LogFormatError(
        f"{p}: unknown recording type (expected .mcap or a CAN log: "
        f"{', '.join(CAN_LOG_SUFFIXES)})"
    )


class _CutError(Exception):
    """The file ends inside a record (found after everything before it was read)."""

    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.offset, self.reason = offset, reason


class _GuardedBinary:
    """A binary file that notes the first read cut short by the end of the file.

    python-can's BLF reader takes a short read at the end of a cut file for the end of
    the file and stops without a word; this tells the two apart.
    """

    def __init__(self, f: IO[bytes]) -> None:
        self.f = f
        self.size = os.fstat(f.fileno()).st_size
        self.cut: tuple[int, int, int] | None = None  # offset, wanted, got

    def read(self, n: int = -1) -> bytes:
        at = self.f.tell()
        if n is not None and n > 0:
            left = max(0, self.size - at)
            if n > left:  # never ask for more than there is: a header may claim 4 GiB
                if 0 < left and self.cut is None:
                    self.cut = (at, n, left)
                n = left
        return self.f.read(n)

    def close(self) -> None:
        self.f.close()

    def check(self, declared_size: int | None) -> None:
        size = self.size
        if self.cut is not None:
            at, n, got = self.cut
            raise _CutError(at, f"a BLF object is cut short: {n} bytes due here, the file "
                            f"has {got}")
        if declared_size is not None and declared_size > size:
            raise _CutError(size, f"the BLF header says {declared_size} bytes, the file "
                            f"has {size}")


class _CompleteLines:
    """Iterates the complete lines of a text file; keeps an unterminated last line apart
    (a file cut inside a line: parsed, it would give a frame with part of its data)."""

    def __init__(self, f: IO[str]) -> None:
        self.f = f
        self.tail = ""

    def __iter__(self) -> _CompleteLines:
        return self

    def __next__(self) -> str:
        line = next(self.f)
        if not line.endswith("\n"):
            self.tail = line
            raise StopIteration
        return line

    def close(self) -> None:
        self.f.close()


def _check_blf_objects(data: bytes) -> None:
    """Walk the chain of objects in a (decompressed) BLF container; an object shorter
    than its own header is damage. python-can steps by the object's size and loops for
    ever on a size of 0."""
    pos = 0
    while pos + 16 <= len(data):
        at = data.find(b"LOBJ", pos, pos + 8)
        if at < 0:
            return  # python-can says what is wrong there
        size = int.from_bytes(data[at + 8: at + 12], "little")
        if size < 16:
            raise ValueError(f"a BLF object of {size} bytes (its header alone is 16)")
        pos = at + size


def _safe_blf_reader() -> Any:
    """python-can's BLF reader, checking each container first (made on first use)."""
    import can

    class SafeBLFReader(can.BLFReader):
        def _parse_container(self, data: bytes) -> Iterator[can.Message]:
            _check_blf_objects(getattr(self, "_tail", b"") + data)
            yield from super()._parse_container(data)

    return SafeBLFReader


def _open_can_log(path: Path) -> tuple[Any, _GuardedBinary | _CompleteLines]:
    import gzip
    import locale

    import can

    name = path.name.lower()
    plain = name.removesuffix(".gz")
    if plain.endswith(".blf") and plain == name:
        guard = _GuardedBinary(path.open("rb"))
        return _safe_blf_reader()(guard), guard
    text: IO[str] = gzip.open(path, "rt") if name.endswith(".gz") else \
        path.open(encoding=locale.getpreferredencoding(False))  # noqa: SIM115 (guard closes)
    lines = _CompleteLines(text)
    if plain.endswith(".asc"):
        return can.ASCReader(lines, relative_timestamp=False), lines  # type: ignore[arg-type]
    if plain.endswith(".log"):
        return can.CanutilsLogReader(lines), lines  # type: ignore[arg-type]
    text.close()
    raise LogFormatError(f"{path}: unknown CAN log type")


def _check_message(msg: Any) -> None:
    """Raise ValueError for a message no CAN frame can be (damage in the log)."""
    if len(msg.data or b"") > 64:
        raise ValueError(f"a frame with {len(msg.data)} data bytes")
    if not 0 <= msg.arbitration_id < 2**29:
        raise ValueError(f"identifier 0x{msg.arbitration_id:X} out of range")
    if not abs(msg.timestamp) < 2**62 / 1e9:  # also NaN
        raise ValueError(f"timestamp {msg.timestamp!r} s")
    if msg.is_remote_frame and not 0 <= msg.dlc <= 64:
        raise ValueError(f"remote frame with DLC {msg.dlc}")


def _can_log_batches(path: Path, batch_frames: int) -> Iterator[np.ndarray]:
    import can

    count = 0
    msgs: list[can.Message] = []
    try:
        reader, guard = _open_can_log(path)
        with contextlib.closing(guard):
            for msg in reader:
                if msg.is_error_frame:
                    continue
                _check_message(msg)
                msgs.append(msg)
                if len(msgs) >= batch_frames:
                    count += len(msgs)
                    yield frames_from_messages(msgs)
                    msgs = []
            if isinstance(guard, _GuardedBinary):
                guard.check(getattr(reader, "file_size", None))
            elif guard.tail:
                gz = path.name.lower().endswith(".gz")
                raise _CutError(-1 if gz else path.stat().st_size - len(guard.tail.encode()),
                                "the file ends inside a line (its last line is incomplete)")
    except LogFormatError:
        raise
    except Exception as err:  # python-can's readers raise many kinds on a damaged file
        if msgs:
            count += len(msgs)
            yield frames_from_messages(msgs)
        where = f"at byte {err.offset} " if isinstance(err, _CutError) and err.offset >= 0 else ""
        what = err.reason if isinstance(err, _CutError) else f"{type(err).__name__}: {err}"
        if count == 0:
            raise LogFormatError(f"{path}: not a readable CAN log ({where}{what})") from err
        raise DamagedLogError(f"{path}: damaged {where}after {count} frames ({what})") from err
    if msgs:
        count += len(msgs)
        yield frames_from_messages(msgs)
    if count == 0:
        raise LogFormatError(f"{path}: no CAN frames in the file")

