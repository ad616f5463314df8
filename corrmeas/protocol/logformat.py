"""The recorded-run file format: one MCAP file per run, the raw CAN frames in packed batches.

A run file holds the CAN frames exactly as they were on the bus, so that any
later version of the decoding and signal processing can be run on it again.
The byte-level specification, enough to write a reader in another language,
is ``docs/log-format.md``; in short:

* MCAP, profile ``"corrmeas"``, zstd-compressed chunks with CRCs, data-section
  CRC, summary with indexes;
* a ``Metadata`` record ``"corrmeas.run"`` right after the header (run
  configuration TOML verbatim, DBC SHA-256, format version, creator, start
  time) and the DBC itself as attachment ``"axlebox.dbc"``;
* channel ``"/can/raw"``, message encoding ``"corrmeas.canbatch/1"``: every
  MCAP message is a batch of frames, a packed array of :data:`FRAME_DTYPE`
  (78 bytes a frame, little-endian).

Writing: :class:`RunWriter` closes a chunk at least every ``flush_interval_s``
(1 s) and fsyncs, so a power cut loses at most about a second.

Reading: :func:`read_run` reads front to back with mcap's sequential
(non-seeking) record reader and every CRC checked, yielding each batch as a
numpy structured array. The sequential reader is the one that can recover a
damaged file: it needs neither footer nor summary and stops exactly at the
first record that does not parse or check. Everything before the damage is
yielded first; then :class:`DamagedRunError` (a
:class:`~corrmeas.errors.DamagedLogError`, exit code 1) names the byte offset.
If nothing usable precedes the damage, or the file is not a run at all,
:class:`~corrmeas.errors.LogFormatError` (exit code 2) is raised instead.

Examples
--------
>>> import tempfile, pathlib, numpy as np
>>> path = pathlib.Path(tempfile.mkdtemp()) / "run.mcap"
>>> with RunWriter(path, config_toml="[run]\\nname = 'demo'\\n") as w:
...     w.add_frames([1_000, 2_000], [0x100, 0x020], FrameFlags.IS_FD | FrameFlags.BITRATE_SWITCH,
...                  [64, 12], np.zeros((2, 64), np.uint8))
>>> run = read_run(path)
>>> run.info.config_toml
"[run]\\nname = 'demo'\\n"
>>> [len(b) for b in run]
[2]
"""

from __future__ import annotations

import datetime as _dt
import enum
import itertools
import os
import struct
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import IO, TYPE_CHECKING, Final, NamedTuple

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from corrmeas import __version__
from corrmeas.errors import DamagedLogError, DecodeError, LogFormatError
from corrmeas.protocol import dbc

if TYPE_CHECKING:
    import can

__all__ = [
    "BATCH_ENCODING",
    "DBC_ATTACHMENT",
    "FORMAT_VERSION",
    "FRAME_DTYPE",
    "MAX_RECORD_BYTES",
    "METADATA_NAME",
    "PROFILE",
    "SCHEMA_NAME",
    "TOPIC",
    "DamagedRunError",
    "FrameFlags",
    "LoadedRun",
    "Run",
    "RunInfo",
    "RunWriter",
    "SelectedFrames",
    "frames_from_messages",
    "load_run",
    "messages_from_frames",
    "read_run",
    "select_payloads",
]

FORMAT_VERSION: Final = 1
"""Version of this file format (metadata key ``format_version``)."""
PROFILE: Final = "corrmeas"
"""MCAP header profile of a run file."""
TOPIC: Final = "/can/raw"
"""Channel topic of the raw-frame batches."""
BATCH_ENCODING: Final = "corrmeas.canbatch/1"
"""MCAP message encoding of the channel and encoding of its schema."""
SCHEMA_NAME: Final = "corrmeas.CanFrameBatch"
"""MCAP schema name of the channel."""
METADATA_NAME: Final = "corrmeas.run"
"""Name of the MCAP metadata record holding the run configuration."""
DBC_ATTACHMENT: Final = dbc.DBC_NAME
"""Name of the attachment holding the DBC the run was recorded with."""
MAX_RECORD_BYTES: Final = 256 * 2**20
"""Largest MCAP record (and uncompressed chunk) a reader accepts; a longer one is damage."""

FRAME_DTYPE: Final = np.dtype(
    [
        ("timestamp_ns", "<i8"),
        ("arbitration_id", "<u4"),
        ("flags", "u1"),
        ("length", "u1"),
        ("data", "u1", (64,)),
    ]
)
"""One frame in a batch: 78 bytes, packed, little-endian (``docs/log-format.md``)."""

_VALID_LENGTHS: Final = np.array([*range(9), 12, 16, 20, 24, 32, 48, 64])
_METADATA_KEYS: Final = (
    "format_version",
    "creator",
    "start_time_ns",
    "start_time_utc",
    "dbc_sha256",
    "dbc_name",
    "config_toml",
)

SCHEMA_TEXT: Final = f"""\
{SCHEMA_NAME} ({BATCH_ENCODING}): a batch of raw CAN / CAN FD frames.
Message data = N consecutive packed little-endian records of {FRAME_DTYPE.itemsize} bytes:
  offset 0  int64   timestamp_ns    receive time, ns (Unix epoch unless stated otherwise)
  offset 8  uint32  arbitration_id  11-bit or 29-bit identifier
  offset 12 uint8   flags           bit0 is_fd, bit1 bitrate_switch, bit2 error_state_indicator,
                                    bit3 is_extended_id, bit4 is_remote, bit5 is_error_frame
  offset 13 uint8   length          data length in bytes, 0..64
  offset 14 uint8[64] data          payload, zero-padded after `length` bytes
N = len(message data) / {FRAME_DTYPE.itemsize}. Decode payloads with the DBC attached as
'{DBC_ATTACHMENT}' (SHA-256 in metadata '{METADATA_NAME}').
"""


class FrameFlags(enum.IntFlag):
    """Bits of :data:`FRAME_DTYPE` ``flags`` (python-can ``Message`` attributes)."""

    NONE = 0
    IS_FD = 0x01
    BITRATE_SWITCH = 0x02
    ERROR_STATE_INDICATOR = 0x04
    IS_EXTENDED_ID = 0x08
    IS_REMOTE = 0x10
    IS_ERROR_FRAME = 0x20


_FD_BRS: Final = int(FrameFlags.IS_FD | FrameFlags.BITRATE_SWITCH)

NOT_ANALYSED_FLAG: Final = 0x80
"""A ``flags`` bit that is never in a file (the writer rejects bits 6–7): set by a live
capture on the frames it dropped from processing under overload (they are recorded as
they came). The decoder takes their clock, odometer and status as usual and their samples
as missing, counted ``not_analysed``: a hole it can tell from frames lost on the bus."""


class DamagedRunError(DamagedLogError):
    """A run file is damaged; every batch before :attr:`offset` was read.

    Attributes
    ----------
    path : str
    offset : int
        Byte offset of the first record that failed to read or check.
    reason : str
        What was wrong there.
    batches, frames : int
        Batches and frames read before the damage.
    """

    def __init__(self, path: str, offset: int, reason: str, batches: int, frames: int) -> None:
        self.path, self.offset, self.reason = path, offset, reason
        self.batches, self.frames = batches, frames
        super().__init__(
            f"{path}: damaged at byte {offset} ({reason}); "
            f"the {batches} batches ({frames} frames) before it were read"
        )


# ------------------------------------------------------------------------ frames


def frames_from_messages(messages: Iterable[can.Message]) -> np.ndarray:
    """Convert python-can messages into a :data:`FRAME_DTYPE` array (slow path).

    ``timestamp`` (s, float) becomes integer ns; payloads are zero-padded.
    """
    msgs = list(messages)
    out = np.zeros(len(msgs), dtype=FRAME_DTYPE)
    for i, m in enumerate(msgs):
        data = bytes(m.data or b"")
        if len(data) > 64:
            raise ValueError(f"message {i} has {len(data)} data bytes; at most 64 fit")
        flags = (
            FrameFlags.IS_FD * bool(m.is_fd)
            | FrameFlags.BITRATE_SWITCH * bool(m.bitrate_switch)
            | FrameFlags.ERROR_STATE_INDICATOR * bool(m.error_state_indicator)
            | FrameFlags.IS_EXTENDED_ID * bool(m.is_extended_id)
            | FrameFlags.IS_REMOTE * bool(m.is_remote_frame)
            | FrameFlags.IS_ERROR_FRAME * bool(m.is_error_frame)
        )
        out["timestamp_ns"][i] = round(m.timestamp * 1e9)
        out["arbitration_id"][i] = m.arbitration_id
        out["flags"][i] = int(flags)
        out["length"][i] = m.dlc if m.is_remote_frame else len(data)
        out["data"][i, : len(data)] = np.frombuffer(data, dtype=np.uint8)
    return out


def messages_from_frames(frames: np.ndarray) -> Iterator[can.Message]:
    """Yield python-can messages for a :data:`FRAME_DTYPE` array (e.g. to replay a run)."""
    import can  # lazy: only replay needs python-can objects

    for f in frames:
        flags = int(f["flags"])
        n = int(f["length"])
        remote = bool(flags & FrameFlags.IS_REMOTE)
        yield can.Message(
            timestamp=int(f["timestamp_ns"]) / 1e9,
            arbitration_id=int(f["arbitration_id"]),
            is_extended_id=bool(flags & FrameFlags.IS_EXTENDED_ID),
            is_remote_frame=remote,
            is_error_frame=bool(flags & FrameFlags.IS_ERROR_FRAME),
            is_fd=bool(flags & FrameFlags.IS_FD),
            bitrate_switch=bool(flags & FrameFlags.BITRATE_SWITCH),
            error_state_indicator=bool(flags & FrameFlags.ERROR_STATE_INDICATOR),
            dlc=n,
            data=None if remote else f["data"][:n].tobytes(),
        )


class SelectedFrames(NamedTuple):
    """The frames of one message out of a batch (see :func:`select_payloads`)."""

    timestamp_ns: npt.NDArray[np.int64]
    payloads: npt.NDArray[np.uint8]


def select_payloads(frames: np.ndarray, frame_id: int, length: int) -> SelectedFrames:
    """Pick the 11-bit data frames with ``frame_id`` and return their payloads.

    Parameters
    ----------
    frames : ndarray of FRAME_DTYPE
    frame_id : int
        11-bit arbitration ID.
    length : int
        Expected payload length in bytes (the DBC's).

    Returns
    -------
    SelectedFrames
        ``timestamp_ns`` (N,) and ``payloads`` (N, length) uint8, copies.

    Raises
    ------
    corrmeas.errors.DecodeError
        A selected frame has another length.
    """
    special = FrameFlags.IS_EXTENDED_ID | FrameFlags.IS_REMOTE | FrameFlags.IS_ERROR_FRAME
    mask = (frames["arbitration_id"] == frame_id) & ((frames["flags"] & int(special)) == 0)
    picked = frames[mask]
    bad = picked["length"] != length
    if bad.any():
        raise DecodeError(
            f"{bad.sum()} frames with ID 0x{frame_id:03X} have length "
            f"{int(picked['length'][bad][0])}, expected {length}"
        )
    return SelectedFrames(picked["timestamp_ns"].copy(), picked["data"][:, :length].copy())


# ------------------------------------------------------------------------ writing


def _check_frames(frames: np.ndarray) -> None:
    if frames["timestamp_ns"].min() < 0:
        raise ValueError("timestamps must be ≥ 0 ns")
    if not np.isin(frames["length"], _VALID_LENGTHS).all():
        raise ValueError("frame lengths must be CAN FD data lengths (0..8, 12, ..., 64)")
    fl = frames["flags"]
    if (fl & ~np.uint8(0x3F)).any():
        raise ValueError("flags must be FrameFlags bits (0..0x3F)")
    ext = (fl & int(FrameFlags.IS_EXTENDED_ID)) != 0
    if (frames["arbitration_id"] >= np.where(ext, 1 << 29, 1 << 11)).any():
        raise ValueError("arbitration_ids out of range (11 bit, or 29 bit with IS_EXTENDED_ID)")


class RunWriter:
    """Write a run file; a context manager.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (refused if it exists, unless ``overwrite``).
    config_toml : str
        The vehicle/run configuration, stored verbatim.
    creator : str, optional
        Who wrote the file; default ``"corrmeas <version>"``.
    start_time_ns : int, optional
        Run start, ns since the Unix epoch; default now.
    extra_metadata : mapping of str to str, optional
        More ``corrmeas.run`` metadata (must not reuse a reserved key).
    batch_frames : int
        Frames per MCAP message (batch), 1..65536; default 500.
    flush_interval_s : float
        Longest time frames stay in memory: :meth:`add_frames` and
        :meth:`flush_if_due` close the chunk and fsync once this has passed
        since the last flush; default 1 s.
    chunk_size : int
        MCAP chunk size limit in bytes (a chunk also closes on every flush).
    fsync : bool
        ``os.fsync`` on every flush, so that the data survive a power cut.
    overwrite : bool
        Replace an existing file.
    clock : callable, optional
        Monotonic time in s (for tests); default :func:`time.monotonic`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "r.mcap"
    >>> with RunWriter(p, config_toml="") as w:
    ...     w.frames_written
    0
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        config_toml: str = "",
        creator: str | None = None,
        start_time_ns: int | None = None,
        extra_metadata: Mapping[str, str] | None = None,
        batch_frames: int = 500,
        flush_interval_s: float = 1.0,
        chunk_size: int = 2**20,
        fsync: bool = True,
        overwrite: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= batch_frames <= 65536:
            raise ValueError(f"batch_frames must be 1..65536, got {batch_frames=}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s=}")
        if not 1 <= chunk_size <= MAX_RECORD_BYTES // 2:
            raise ValueError(f"chunk_size must be 1..{MAX_RECORD_BYTES // 2}, got {chunk_size=}")
        start = time.time_ns() if start_time_ns is None else int(start_time_ns)
        if start < 0:
            raise ValueError(f"start_time_ns must be ≥ 0, got {start_time_ns=}")
        meta = {
            "format_version": str(FORMAT_VERSION),
            "creator": creator if creator is not None else f"corrmeas {__version__}",
            "start_time_ns": str(start),
            "start_time_utc": _dt.datetime.fromtimestamp(start / 1e9, _dt.UTC).isoformat(),
            "dbc_sha256": dbc.DBC_SHA256,
            "dbc_name": dbc.DBC_NAME,
            "config_toml": config_toml,
        }
        for key, value in (extra_metadata or {}).items():
            if key in meta:
                raise ValueError(f"extra_metadata may not set the reserved key {key!r}")
            if not isinstance(key, str) or not isinstance(value, str):
                raise ValueError(f"extra_metadata must map str to str, got {key!r}: {value!r}")
            meta[key] = value

        self.path = os.fspath(path)
        self._batch_frames = batch_frames
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._clock = clock
        self._pending: list[np.ndarray] = []
        self._pending_frames = 0
        self._batches = 0
        self._frames = 0
        self._closed = False
        self._file: IO[bytes] = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        try:
            self._mcap = Writer(
                self._file,
                chunk_size=chunk_size,
                compression=CompressionType.ZSTD,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            self._mcap.start(profile=PROFILE, library=f"corrmeas/{__version__}")
            self._mcap.add_metadata(METADATA_NAME, meta)
            self._mcap.add_attachment(
                create_time=start,
                log_time=start,
                name=DBC_ATTACHMENT,
                media_type="text/plain",
                data=dbc.DBC_BYTES,
            )
            schema_id = self._mcap.register_schema(
                name=SCHEMA_NAME, encoding=BATCH_ENCODING, data=SCHEMA_TEXT.encode()
            )
            self._channel_id = self._mcap.register_channel(
                topic=TOPIC,
                message_encoding=BATCH_ENCODING,
                schema_id=schema_id,
                metadata={"frame_size": str(FRAME_DTYPE.itemsize), "dbc_sha256": dbc.DBC_SHA256},
            )
            self._sync()
        except BaseException:
            self._file.close()
            raise
        self._last_flush = clock()

    # -- context manager
    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def frames_written(self) -> int:
        """Frames handed to the MCAP writer so far (excluding the pending batch)."""
        return self._frames

    @property
    def batches_written(self) -> int:
        """Batches (MCAP messages) written so far."""
        return self._batches

    def add_batch(self, frames: np.ndarray) -> None:
        """Append frames given as a :data:`FRAME_DTYPE` array (copied; bytes past each
        frame's ``length`` are stored as zero).

        Raises
        ------
        ValueError
            Wrong dtype or shape, negative timestamp, identifier, flags or
            length out of range, writer closed.
        """
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")
        if not isinstance(frames, np.ndarray) or frames.dtype != FRAME_DTYPE or frames.ndim != 1:
            raise ValueError("frames must be a 1-D array of FRAME_DTYPE")
        if frames.size:
            _check_frames(frames)
            batch = frames.copy()
            batch["data"][np.arange(64) >= batch["length"][:, None]] = 0
            self._pending.append(batch)
            self._pending_frames += batch.size
        if self._pending_frames >= self._batch_frames:
            pending = np.concatenate(self._pending)
            full = pending.size - pending.size % self._batch_frames
            for start in range(0, full, self._batch_frames):
                self._write_batch(pending[start : start + self._batch_frames])
            rest = pending[full:]
            self._pending = [rest] if rest.size else []
            self._pending_frames = rest.size
        self.flush_if_due()

    def add_frames(
        self,
        timestamps_ns: npt.ArrayLike,
        arbitration_ids: npt.ArrayLike,
        flags: npt.ArrayLike,
        lengths: npt.ArrayLike,
        payloads: npt.ArrayLike,
    ) -> None:
        """Append N frames given column-wise.

        Parameters
        ----------
        timestamps_ns : array_like of int, shape (N,)
            Receive times, ns since the Unix epoch.
        arbitration_ids : array_like of int, shape (N,) or scalar
        flags : array_like of int, shape (N,) or scalar
            :class:`FrameFlags` bits.
        lengths : array_like of int, shape (N,) or scalar
            Data lengths in bytes (CAN FD lengths, at most the payload width).
        payloads : array_like of uint8, shape (N, W), W ≤ 64
            Bytes past each frame's length are stored as zero.

        Raises
        ------
        ValueError
            Inconsistent shapes, out-of-range identifiers or lengths.
        """
        ts = np.asarray(timestamps_ns)
        if ts.ndim != 1 or (ts.size and ts.dtype.kind not in "iu"):
            raise ValueError(f"timestamps_ns must be 1-D integers (ns), got {ts.dtype} {ts.shape}")
        n = ts.shape[0]
        data = np.asarray(payloads)
        if data.dtype != np.uint8 or data.ndim != 2 or data.shape[0] != n or data.shape[1] > 64:
            raise ValueError(
                f"payloads must be uint8 of shape ({n}, ≤64), got {data.dtype} {data.shape}"
            )
        ids = np.broadcast_to(np.asarray(arbitration_ids, dtype=np.int64), (n,))
        fl = np.broadcast_to(np.asarray(flags, dtype=np.int64), (n,))
        ln = np.broadcast_to(np.asarray(lengths, dtype=np.int64), (n,))
        if n and (ln > data.shape[1]).any():
            raise ValueError(f"lengths exceed the payload width {data.shape[1]}")
        for label, column, top in (("arbitration_ids", ids, 2**32), ("flags", fl, 256)):
            if n and ((column < 0).any() or (column >= top).any()):
                raise ValueError(f"{label} out of range")
        frames = np.zeros(n, dtype=FRAME_DTYPE)
        frames["timestamp_ns"] = ts
        frames["arbitration_id"] = ids
        frames["flags"] = fl
        frames["length"] = np.clip(ln, 0, 255)
        frames["data"][:, : data.shape[1]] = data
        self.add_batch(frames)

    def add_message(self, message: can.Message) -> None:
        """Append one python-can message (convenience; use :meth:`add_frames` in bulk)."""
        self.add_batch(frames_from_messages([message]))

    def flush_if_due(self) -> bool:
        """Flush if ``flush_interval_s`` has passed since the last flush; return whether it did.

        Call it when no frames arrive for a while (e.g. on a receive timeout).
        """
        if self._closed or self._clock() - self._last_flush < self._flush_interval_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Write the pending partial batch, close the chunk, flush and fsync the file."""
        if self._closed:
            return
        self._write_pending()
        self._mcap.flush()
        self._sync()
        self._last_flush = self._clock()

    def close(self) -> None:
        """Write what is pending, the summary and the footer; close the file. Idempotent."""
        if self._closed:
            return
        try:
            self._write_pending()
            self._mcap.finish()
            self._sync()
        finally:
            self._closed = True
            self._file.close()

    def _write_pending(self) -> None:
        if self._pending_frames:
            self._write_batch(np.concatenate(self._pending))
        self._pending, self._pending_frames = [], 0

    def _write_batch(self, batch: np.ndarray) -> None:
        ts = batch["timestamp_ns"]
        self._mcap.add_message(
            channel_id=self._channel_id,
            log_time=int(ts.min()),
            publish_time=int(ts.max()),
            data=batch.tobytes(),
            sequence=self._batches & 0xFFFFFFFF,
        )
        self._batches += 1
        self._frames += batch.size

    def _sync(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())


# ------------------------------------------------------------------------ reading


@dataclass(frozen=True)
class RunInfo:
    """What a run file says about itself (its ``corrmeas.run`` metadata).

    Attributes
    ----------
    format_version : int
    creator : str
    start_time_ns : int
        Run start, ns since the Unix epoch.
    dbc_sha256 : str
        SHA-256 of the DBC the run was recorded with.
    config_toml : str
        The run configuration, verbatim.
    metadata : mapping of str to str
        The whole metadata record, verbatim (reserved and extra keys).
    dbc_text : str or None
        The attached DBC, if present.
    library : str
        The MCAP header's writer identification.
    """

    format_version: int
    creator: str
    start_time_ns: int
    dbc_sha256: str
    config_toml: str
    metadata: Mapping[str, str]
    dbc_text: str | None
    library: str

    @property
    def dbc_matches(self) -> bool:
        """True if the run was recorded with the DBC this package ships."""
        return self.dbc_sha256 == dbc.DBC_SHA256


class _DamageFoundError(Exception):
    def __init__(self, offset: int, reason: str) -> None:
        super().__init__(reason)
        self.offset, self.reason = offset, reason


# Everything mcap, zstandard or struct raise on bytes that are not a valid MCAP stream.
_READ_ERRORS: Final = (
    McapError,
    CRCValidationError,
    struct.error,
    zstandard.ZstdError,
    UnicodeDecodeError,
    ValueError,
    KeyError,
    IndexError,
    OverflowError,
    EOFError,
    MemoryError,
)


_OPCODES: Final = frozenset(int(op) for op in Opcode)


def _describe(err: BaseException) -> str:
    if isinstance(err, CRCValidationError):
        what = type(err.record).__name__
        if what == "DataEnd":
            return "data-section CRC mismatch: a byte before this offset is corrupt"
        return f"{what} CRC mismatch"
    if isinstance(err, EndOfFile | struct.error):
        return "truncated inside the record at this offset"
    text = str(err)
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _scan(f: IO[bytes]) -> Iterator[tuple[int, McapRecord]]:
    """Yield ``(offset, record)`` in file order, CRCs checked; raise :class:`_DamageFoundError`.

    mcap's reader skips records with unknown opcodes (forward compatibility);
    a run file has none, so one is taken for damage rather than skipped.
    """
    size = os.fstat(f.fileno()).st_size
    reader = StreamReader(
        f, emit_chunks=True, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES
    )
    records = iter(reader.records)
    after_footer = False
    while True:
        pos = f.tell()
        if 8 <= pos < size and not after_footer:
            opcode = f.read(1)[0]
            f.seek(pos)
            if opcode not in _OPCODES:
                raise _DamageFoundError(pos, f"unknown record opcode 0x{opcode:02X}")
        try:
            record = next(records)
        except StopIteration:
            return
        except _READ_ERRORS as err:
            if pos == size and pos > 8 and isinstance(err, EndOfFile):
                reason = "no footer: the file ends after a complete record (writer not closed)"
            else:
                reason = _describe(err)
            raise _DamageFoundError(pos, reason) from err
        after_footer = isinstance(record, Footer)
        yield pos, record


def _chunk_records(chunk: Chunk, pos: int) -> list[McapRecord]:
    if chunk.uncompressed_size > MAX_RECORD_BYTES:
        raise _DamageFoundError(pos, f"chunk claims {chunk.uncompressed_size} bytes uncompressed")
    try:
        if chunk.compression == "zstd":
            size = zstandard.frame_content_size(chunk.data)
            if size not in (-1, chunk.uncompressed_size):
                raise _DamageFoundError(
                    pos, "chunk's zstd frame size disagrees with the chunk header"
                )
        elif chunk.compression != "":
            raise _DamageFoundError(pos, f"unsupported chunk compression {chunk.compression!r}")
        return breakup_chunk(chunk, validate_crc=True)
    except _READ_ERRORS as err:
        raise _DamageFoundError(pos, f"chunk: {_describe(err)}") from err


def _check_summary_crc(f: IO[bytes], footer: Footer, pos: int) -> None:
    if footer.summary_crc == 0 or footer.summary_start == 0:
        return
    if not 0 < footer.summary_start <= pos:
        raise _DamageFoundError(pos, "footer points outside the file")
    resume = f.tell()
    f.seek(footer.summary_start)
    remaining = pos + 1 + 8 + 8 + 8 - footer.summary_start  # summary .. footer's offsets
    crc = 0
    while remaining:
        block = f.read(min(remaining, 2**20))
        if not block:
            raise _DamageFoundError(pos, "summary section truncated")
        crc = zlib.crc32(block, crc)
        remaining -= len(block)
    f.seek(resume)
    if crc != footer.summary_crc:
        raise _DamageFoundError(footer.summary_start, "summary CRC mismatch")


def _info_from(header: Header, meta: Metadata, dbc_text: str | None, path: str) -> RunInfo:
    m = dict(meta.metadata)
    missing = [k for k in _METADATA_KEYS if k not in m]
    if missing:
        raise LogFormatError(f"{path}: {METADATA_NAME} metadata lacks {', '.join(missing)}")
    try:
        version = int(m["format_version"])
        start = int(m["start_time_ns"])
    except ValueError as err:
        raise LogFormatError(f"{path}: malformed {METADATA_NAME} metadata ({err})") from err
    if version != FORMAT_VERSION:
        raise LogFormatError(
            f"{path}: format version {version}; this reader reads version {FORMAT_VERSION}"
        )
    return RunInfo(
        format_version=version,
        creator=m["creator"],
        start_time_ns=start,
        dbc_sha256=m["dbc_sha256"],
        config_toml=m["config_toml"],
        metadata=MappingProxyType(m),
        dbc_text=dbc_text,
        library=header.library,
    )


def _read_head(f: IO[bytes], path: str) -> tuple[RunInfo, Iterator[tuple[int, McapRecord]]]:
    """Read header, metadata and DBC attachment; return the info and the rest of the scan.

    Raises LogFormatError if the file is not a readable run.
    """
    size = os.fstat(f.fileno()).st_size
    if size == 0:
        raise LogFormatError(f"{path}: empty file (0 bytes)")
    scan = _scan(f)
    header: Header | None = None
    meta: Metadata | None = None
    dbc_text: str | None = None
    first_data: list[tuple[int, McapRecord]] = []
    try:
        for pos, record in scan:
            if header is None:
                if not isinstance(record, Header):
                    raise LogFormatError(f"{path}: no MCAP header at byte {pos}")
                if record.profile != PROFILE:
                    raise LogFormatError(
                        f"{path}: MCAP profile {record.profile!r} is not a corrmeas run"
                    )
                header = record
            elif isinstance(record, Metadata):
                if record.name == METADATA_NAME:
                    meta = record
            elif isinstance(record, Attachment):
                if record.name == DBC_ATTACHMENT:
                    dbc_text = record.data.decode("ascii", errors="replace")
                if meta is not None:
                    break
            else:
                first_data.append((pos, record))  # our writer puts metadata and DBC before it
                break
    except _DamageFoundError as err:
        if isinstance(err.__cause__, InvalidMagic) or size < 8:
            raise LogFormatError(f"{path}: not an MCAP file (no MCAP magic)") from err
        if header is None:
            raise LogFormatError(f"{path}: MCAP header unreadable ({err.reason})") from err
        raise LogFormatError(f"{path}: unreadable at byte {err.offset} ({err.reason})") from err
    if header is None:
        raise LogFormatError(f"{path}: not an MCAP file (no header)")
    if meta is None:
        raise LogFormatError(f"{path}: no {METADATA_NAME} metadata before the data")
    return _info_from(header, meta, dbc_text, path), itertools.chain(first_data, scan)


class Run:
    """A run file opened for reading (see :func:`read_run`).

    Iterating yields the frame batches in file order; each iteration reads
    the file anew. Batches are read-only :data:`FRAME_DTYPE` arrays.

    Attributes
    ----------
    path : str
    info : RunInfo
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        with _open(self.path) as f:
            self.info, _ = _read_head(f, self.path)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self._batches()

    def _batches(self) -> Iterator[np.ndarray]:
        with _open(self.path) as f:
            _, scan = _read_head(f, self.path)
            ours: dict[int, bool] = {}
            batches = frames = 0
            try:
                for pos, record in scan:
                    if isinstance(record, Chunk):
                        inner = _chunk_records(record, pos)
                    elif isinstance(record, Footer):
                        _check_summary_crc(f, record, pos)
                        continue
                    else:
                        inner = [record]
                    for rec in inner:
                        if isinstance(rec, Channel):
                            ours[rec.id] = rec.message_encoding == BATCH_ENCODING
                        elif isinstance(rec, Message):
                            batch = _decode_batch(rec, ours, pos)
                            if batch is None:
                                continue
                            if rec.sequence != batches & 0xFFFFFFFF:  # one was skipped
                                raise _DamageFoundError(
                                    pos, f"batch {rec.sequence} where batch "
                                    f"{batches & 0xFFFFFFFF} was due: a record before this "
                                    "offset is damaged")
                            batches += 1
                            frames += batch.size
                            yield batch
            except _DamageFoundError as err:
                if batches == 0:
                    raise LogFormatError(
                        f"{self.path}: damaged at byte {err.offset} ({err.reason}) "
                        "before any frame batch"
                    ) from err
                raise DamagedRunError(self.path, err.offset, err.reason, batches, frames) from err


def _decode_batch(rec: Message, ours: Mapping[int, bool], pos: int) -> np.ndarray | None:
    if rec.channel_id not in ours:
        raise _DamageFoundError(pos, f"message on unknown channel {rec.channel_id}")
    if not ours[rec.channel_id]:
        return None  # another topic: not ours to decode
    if len(rec.data) % FRAME_DTYPE.itemsize:
        raise _DamageFoundError(pos, f"batch of {len(rec.data)} bytes is not whole frames")
    batch = np.frombuffer(rec.data, dtype=FRAME_DTYPE)
    if batch.size and batch["length"].max() > 64:
        raise _DamageFoundError(pos, "frame length above 64 in a batch")
    return batch


def _open(path: str) -> IO[bytes]:
    try:
        return open(path, "rb")
    except OSError as err:
        raise LogFormatError(f"{path}: cannot open ({err.strerror or err})") from err


def read_run(path: str | os.PathLike[str]) -> Run:
    """Open a run file: its :class:`RunInfo` now, its frame batches by iterating.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Run
        ``run.info`` and ``for batch in run: ...``; a damaged file yields every
        batch before the damage, then raises :class:`DamagedRunError`.

    Raises
    ------
    corrmeas.errors.LogFormatError
        Not a readable run file (empty, not MCAP, no ``corrmeas.run``
        metadata, unknown format version), or (while iterating) damaged before
        the first batch.
    """
    return Run(path)


class LoadedRun(NamedTuple):
    """A whole run in memory (see :func:`load_run`)."""

    info: RunInfo
    frames: np.ndarray
    damage: DamagedRunError | None


def load_run(path: str | os.PathLike[str]) -> LoadedRun:
    """Read a whole run into one :data:`FRAME_DTYPE` array, reporting damage instead of raising.

    Meant for tests and short runs (a 24 h run at 8 ch × 51.2 kHz is ~100 GB).

    Returns
    -------
    LoadedRun
        ``damage`` is None for an intact file, else the :class:`DamagedRunError`
        describing what was lost (``frames`` then holds everything before it).

    Raises
    ------
    corrmeas.errors.LogFormatError
        Nothing usable (see :func:`read_run`).
    """
    run = read_run(path)
    parts: list[np.ndarray] = []
    damage: DamagedRunError | None = None
    try:
        parts.extend(run)
    except DamagedRunError as err:
        damage = err
    frames = np.concatenate(parts) if parts else np.zeros(0, dtype=FRAME_DTYPE)
    return LoadedRun(run.info, frames, damage)
