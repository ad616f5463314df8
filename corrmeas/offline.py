"""Replay of one recorded run: the one path every offline use goes through.

:func:`replay` opens a recorded run (the project's MCAP, or a CAN log python-can reads),
resolves its configuration, feeds its frames through a :class:`~corrmeas.session.Session`
and returns a :class:`ReplayResult`: the summary, the findings, the grinding stretches
and the report, in memory, whether or not files were asked for. ``corrmeas replay`` and
``corrmeas compare``/``diagnose`` (on an ``.mcap`` run) call it; so can a notebook::

    >>> import corrmeas
    >>> r = corrmeas.replay("logs/tram-urban.mcap")          # doctest: +SKIP
    >>> r.findings_table().to_pandas()                       # doctest: +SKIP

A damaged file is processed up to the damage (``result.damage`` says where); an unusable
one raises :class:`~corrmeas.errors.CorrmeasError` with a one-line message.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from corrmeas import allocator
from corrmeas.analysis import Finding
from corrmeas.config import RunConfig, load_config, parse_config
from corrmeas.errors import ConfigError, DamagedLogError
from corrmeas.outputs import check_output
from corrmeas.pipeline import PipelineSettings
from corrmeas.protocol.dbc import DBC_SHA256
from corrmeas.report_format import Summary
from corrmeas.reporting.inputs import ChannelProfile
from corrmeas.session import Outputs, Session
from corrmeas.sinks.base import Sink
from corrmeas.sinks.profile import ProfileKeeper
from corrmeas.sinks.rerun_sink import RerunTarget
from corrmeas.sources.files import Recording, open_recording
from corrmeas.standards.grinding import GrindingRow

DEFAULT_BATCH_FRAMES = 16384
"""Frames per batch fed to the pipeline (fewer, larger FFTs than the file's own batches)."""


@dataclass
class ReplayResult:
    """What a replay found, in memory.

    Attributes
    ----------
    path : Path
        The recorded run.
    config : RunConfig
        The configuration it was processed with (``--vehicle`` or the one it carries).
    summary : Summary
        Distance, speeds, frames, irregularities, finding counts, grinding per rail.
    findings : list of (int, Finding)
        ``(channel, finding)``, ordered by chainage.
    seen_by : list of tuple of int
        Per finding, the channels of its rail that found it too (itself included).
    grinding : list of GrindingRow
        The stretches to grind.
    report : dict
        The report, exactly as ``--report`` writes it (JSON-ready).
    damage : str or None
        Where the file is damaged (everything before it was processed), else None.
    profile_points : int
        Grid points written to ``profile`` (0 when none was asked for).

    With ``replay(..., keep_profiles=True)``, :meth:`profiles` hands over the geometry.
    """

    path: Path
    config: RunConfig
    summary: Summary
    findings: list[tuple[int, Finding]]
    seen_by: list[tuple[int, ...]]
    grinding: list[GrindingRow]
    report: dict[str, Any] = field(repr=False)
    damage: str | None = None
    profile_points: int = 0
    _kept: ProfileKeeper | None = field(default=None, repr=False, compare=False)

    def profiles(self) -> list[ChannelProfile]:
        """The reconstructed geometry, one
        :class:`~corrmeas.reporting.inputs.ChannelProfile` per channel with points (by
        channel), equal to what ``profile=`` writes and
        :func:`~corrmeas.reporting.inputs.read_profiles` reads back. Needs
        ``replay(..., keep_profiles=True)``; each call reads the kept points anew."""
        if self._kept is None:
            raise ValueError("the profiles were not kept: replay(..., keep_profiles=True)")
        return [ChannelProfile(ch, prof, f"{self.path} (replayed)")
                for ch, prof in self._kept.profiles()]

    def findings_table(self) -> Any:
        """The report's findings as a ``pyarrow.Table`` (one row per finding; SI lengths,
        µm in ``*_um`` columns); ``.to_pandas()`` gives a DataFrame where pandas is
        installed."""
        import pyarrow as pa

        rows = self.report["findings"]
        if not rows:
            return pa.table({})
        return pa.Table.from_pylist(rows)


def configuration(rec: Recording, vehicle: str | os.PathLike[str] | RunConfig | None
                  ) -> RunConfig:
    """The run configuration to process ``rec`` with, and a check that this version decodes
    what it was recorded with.

    ``vehicle`` (a TOML path or a :class:`RunConfig`) wins over the configuration an MCAP
    run carries; a CAN log carries none, so it must be given.
    """
    if rec.dbc_sha256 is not None and rec.dbc_sha256 != DBC_SHA256:
        raise ConfigError(f"{rec.path}: recorded with a different DBC (sha256 "
                          f"{rec.dbc_sha256[:12]}…, this version decodes {DBC_SHA256[:12]}…)")
    if isinstance(vehicle, RunConfig):
        return vehicle
    if vehicle is not None:
        return load_config(Path(vehicle))
    if rec.config_toml:
        return parse_config(rec.config_toml, where=f"{rec.path} (embedded configuration)")
    raise ConfigError(f"{rec.path}: a {rec.kind} log carries no run configuration; "
                      "give one with --vehicle FILE.toml")


def replay(
    run: str | os.PathLike[str] | Recording,
    vehicle: str | os.PathLike[str] | RunConfig | None = None,
    *,
    rerun: RerunTarget | None = None,
    report: str | os.PathLike[str] | None = None,
    profile: str | os.PathLike[str] | None = None,
    batch_frames: int | None = DEFAULT_BATCH_FRAMES,
    on_batch: Callable[[Session, np.ndarray], None] | None = None,
    sinks: Sequence[Sink] = (),
    keep_profiles: bool = False,
    workers: int = 1,
    segment_s: float | None = None,
    settings: PipelineSettings | None = None,
    on_segment: Callable[[int, int, float], None] | None = None,
) -> ReplayResult:
    """Replay a recorded run through the measurement chain.

    Parameters
    ----------
    run : path or Recording
        An MCAP run or a CAN log (BLF, ASC, candump ``.log``), or one already opened.
    vehicle : path, RunConfig or None
        The vehicle/run configuration; default: the one the run carries.
    rerun : RerunTarget, optional
        Where the Rerun recording goes (an ``.rrd`` file, a viewer); none by default.
    report, profile : path, optional
        Also write the JSON report / the Parquet geometry profile there.
    batch_frames : int or None
        Join the file's batches into ones of at least this many frames; None feeds them
        as they are read.
    on_batch : callable, optional
        ``on_batch(session, batch)`` after each batch (progress display).
    sinks : sequence of Sink
        More sinks (:class:`~corrmeas.sinks.base.Sink`): each is given every pipeline
        output and, once, the run's end; an error one raises stops the replay with it.
    keep_profiles : bool
        Keep the geometry (in a temporary file, not in memory) for
        :meth:`ReplayResult.profiles`; off by default.
    workers : int
        Worker processes (1: this process, the plain path). With more, the run is cut
        into time segments processed apart and merged (:mod:`corrmeas.parallel`,
        docs/scale.md; a CAN log or a damaged MCAP run is read once into a temporary MCAP
        copy first); ``sinks``, ``keep_profiles`` and a live viewer need ``workers=1``.
    segment_s : float, optional
        Segment length with ``workers`` > 1, s of run (default: at most
        :data:`corrmeas.parallel.SEGMENT_S`, 900 s, so that the segments are a multiple of
        ``workers``).
    settings : PipelineSettings, optional
        The processing settings (default: ``PipelineSettings()``, docs/processing.md).
    on_segment : callable, optional
        With ``workers`` > 1: ``on_segment(done, segments, run_s)`` once the run is cut
        (``done`` 0) and after each segment is merged (``run_s``: the seconds of run the
        merged segments cover), for a progress display; ``on_batch`` is not called then.

    Returns
    -------
    ReplayResult
    """
    for where, what in ((report, "report"), (profile, "profile"),
                        (rerun.rrd if rerun is not None else None, "Rerun recording")):
        if where is not None:  # before any work: never fail at the end of a long run
            check_output(where, what)
    rec = run if isinstance(run, Recording) else open_recording(run)
    cfg = configuration(rec, vehicle)
    outputs = Outputs(rerun=rerun, report=Path(report) if report is not None else None,
                      profile=Path(profile) if profile is not None else None)
    allocator.tune()  # memory does not creep up with the run's length
    if workers != 1:
        from corrmeas.parallel import replay_split

        r = replay_split(rec, cfg, outputs, workers=workers, segment_s=segment_s,
                         batch_frames=batch_frames or DEFAULT_BATCH_FRAMES,
                         extra=bool(sinks) or keep_profiles, settings=settings,
                         on_segment=on_segment)
        return ReplayResult(rec.path, cfg, r.summary, r.findings, r.seen_by, r.grinding,
                            r.report, r.damage, r.profile_points)
    kept = ProfileKeeper() if keep_profiles else None
    session = Session(cfg, outputs, source=str(rec.path), start_time_ns=rec.start_time_ns,
                      sinks=[*sinks, kept] if kept is not None else sinks, settings=settings)
    batches = rec.batches() if batch_frames is None else _coalesce(rec.batches(), batch_frames)
    damage: str | None = None
    try:
        for batch in batches:
            session.feed(batch)
            if on_batch is not None:
                on_batch(session, batch)
    except DamagedLogError as err:
        damage = str(err)
    summary = session.close(damage=damage)
    # plain JSON values, exactly what the report file holds (the text close() made once)
    report_data = json.loads(session.report_text)
    return ReplayResult(rec.path, cfg, summary, list(session.findings), list(session.seen_by),
                        list(session.grinding), report_data, damage,
                        session.profile.points if session.profile is not None else 0, kept)


def _coalesce(batches: Iterator[np.ndarray], frames: int) -> Iterator[np.ndarray]:
    """Join small batches into ones of at least ``frames`` frames (fewer, larger FFTs)."""
    pending: list[np.ndarray] = []
    n = 0
    try:
        for b in batches:
            pending.append(b)
            n += b.size
            if n >= frames:
                yield np.concatenate(pending)
                pending, n = [], 0
    except DamagedLogError:  # what was read before the damage is processed first
        if pending:
            yield np.concatenate(pending)
        raise
    if pending:
        yield np.concatenate(pending)
