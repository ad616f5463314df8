"""A measuring session: the pipeline wired to its sinks, fed by any frame source.

Used by ``corrmeas replay`` and ``corrmeas live`` alike; it knows nothing of where the
frames come from. Every pipeline output goes to every sink
(:class:`~corrmeas.sinks.base.Sink`: the Rerun recording, the Parquet profile, the JSON
report and any given); the session keeps what the run's end needs — the running summary
(distance, speeds, frames, every irregularity), the findings and which axles found them,
the streaming acceptance (the grinding rows) — and tells the sinks at close
(:class:`~corrmeas.sinks.base.RunEnd`). Live, it runs the analysis in a worker thread.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from corrmeas import __version__, allocator
from corrmeas.analysis import Finding
from corrmeas.analysis.agreement import AxleAgreement
from corrmeas.analysis.axles import seen_by
from corrmeas.analysis.stores import TraceStore
from corrmeas.analysis.wheelprofile import WheelReport
from corrmeas.config import RunConfig
from corrmeas.pipeline import GeometryPiece, Pipeline, PipelineOutput, PipelineSettings
from corrmeas.report_format import ReportFinding, Summary, run_info
from corrmeas.sinks.base import RunEnd, Sink
from corrmeas.sinks.profile import ProfileWriter
from corrmeas.sinks.report import ReportSink
from corrmeas.sinks.rerun_sink import RerunSink, RerunTarget
from corrmeas.standards.acceptance import (
    DEFAULT_CRITERIA,
    AcceptanceCriteria,
    AcceptanceResult,
    StreamingAcceptance,
    evaluate,
)
from corrmeas.standards.fixedfrequency import of_run
from corrmeas.standards.grinding import GrindingDecision, GrindingRow, decide
from corrmeas.standards.odometry import check_odometry

# frames between malloc_trim calls: ~35 s of a 4-channel 25.6 kHz run (every 8 replay
# batches; live, where batches are 0.1 s, not so often that it delays the publishing)
TRIM_EVERY_FRAMES = 130_000


@dataclass(frozen=True)
class Outputs:
    """Where results go (all optional)."""

    rerun: RerunTarget | None = None
    report: Path | None = None
    profile: Path | None = None
    criteria: AcceptanceCriteria = DEFAULT_CRITERIA  # for the grinding stretches
    rerun_flush_s: float | None = None  # live: hand series to Rerun at least this often
    analysis_thread: bool = False  # live: analyse in a worker thread, publish geometry first
    grinding_gap_m: float = 10.0


@dataclass
class _ChannelStats:
    points: int = 0
    first_chainage: float = math.nan
    last_chainage: float = math.nan


LIVE_ODOMETER_SMOOTHING_S = 0.1
"""``corrmeas live``'s odometer smoothing (replay: 0.2 s). A position is final once the
Savitzky–Golay window round it is in: half the window and one latch later, 0.06 s at
100 Hz latches instead of 0.11 s, a term of the live latency. The cost, measured on
quantised tacho latches (0.92 m wheel, 1024 pulses, 100 Hz; docs/processing.md): the
position error's RMS 0.19–0.55 mm instead of 0.10–0.25 mm (under the 1 mm grid step; a
slow error, a shift of the waves, not a smear), the speed's relative RMS error
0.03–0.12 % from 15 to 120 km/h instead of 0.005–0.05 % (a wavelength is read wrong by
as much). Replay keeps the finer 0.2 s."""


def live_settings() -> PipelineSettings:
    """The pipeline settings of ``corrmeas live``: the wheels are not taken out of the
    rail, and the odometer is smoothed over :data:`LIVE_ODOMETER_SMOOTHING_S`. The wheel
    stage needs the wheel's phase from an odometer smoothed over 1 s, whose positions are
    final only half a second after the fact, and its first 64 revolutions wait for their
    estimate: with it, the live geometry's latency is 0.64 s at p50
    (without, 0.25 s; ``benchmarks/live.py --wheels``, 2026-12-21), over the 0.3 s the
    on-board view is held to. Replaying the recorded run gives the rail estimate; the
    on-board view shows the measured geometry (the report says so). Nor do samples wait
    for the geometry filter's aligned pieces (``filter_chunk``): live shows them as soon as
    the odometer has placed them."""
    s = PipelineSettings()
    return dataclasses.replace(s, wheels=dataclasses.replace(s.wheels, enabled=False),
                               filter_chunk=0,  # nothing waits for the filter's pieces
                               odometer_smoothing_s=LIVE_ODOMETER_SMOOTHING_S)


class Session:
    """Pipeline + sinks for one run."""

    def __init__(self, cfg: RunConfig, outputs: Outputs, *, source: str,
                 settings: PipelineSettings | None = None, sinks: Sequence[Sink] = (),
                 start_time_ns: int | None = None) -> None:
        """``outputs`` makes the project's sinks; ``sinks`` are more (told after the
        profile and the Rerun recording, before the report); ``start_time_ns``: when the
        run was recorded (UTC, ns; the summary's ``run.start_time``)."""
        self.cfg = cfg
        self.outputs = outputs
        self.pipeline = Pipeline(cfg, settings)
        self._frames_since_trim = 0
        self.summary = Summary(source=source, run=run_info(
            vehicle=cfg.vehicle.name, line=cfg.run.line, track=cfg.run.track_id,
            direction=cfg.run.direction, start_chainage_m=cfg.run.start_chainage_m,
            config_toml=cfg.text, start_time_ns=start_time_ns, version=__version__))
        self._stats = {c.index: _ChannelStats() for c in cfg.channels}
        self._speed_sum = 0.0
        self._speed_n = 0
        self._speed_min = math.inf
        self._speed_max = -math.inf
        first_axle = min(c.axle for c in cfg.channels)
        self.rerun: RerunSink | None = None
        if outputs.rerun is not None:
            self.rerun = RerunSink(outputs.rerun, recording_name=Path(source).stem,
                                   rails=[(c.index, c.rail) for c in cfg.channels],
                                   band_names=[b.name for b in
                                               self.pipeline.settings.analysis.bands],
                                   spectra_of={c.index for c in cfg.channels
                                               if c.axle == first_axle},
                                   flush_interval_s=outputs.rerun_flush_s)
        self.profile: ProfileWriter | None = None
        if outputs.profile is not None:
            self.profile = ProfileWriter(outputs.profile, self.pipeline.settings.dx_m,
                                         cfg.run.start_chainage_m, cfg.run.sign,
                                         roughness=self.pipeline.roughness_label())
        self.report = ReportSink(outputs.report)
        self.sinks: list[Sink] = [*(s for s in (self.profile, self.rerun) if s is not None),
                                  *sinks, self.report]
        self.last_chainage_m = math.nan
        self.last_speed_ms = math.nan
        self.findings: list[tuple[int, Finding]] = []
        self.wheels: dict[int, WheelReport] = {}  # at the end: each separated wheel
        rails: dict[str, list[int]] = {}
        for c in cfg.channels:
            rails.setdefault(c.rail, []).append(c.index)
        self.agreement = AxleAgreement({r: tuple(ch) for r, ch in rails.items()},
                                       self.pipeline.settings.dx_m)
        self.seen_by: list[tuple[int, ...]] = []  # per finding, at close
        self.sleeper_passing: list[tuple[int, Finding]] = []
        self._acceptance = {c.index: StreamingAcceptance(outputs.criteria, rail=c.rail,
                                                         channel=c.index)
                            for c in cfg.channels}
        # per channel, the band values of the judged stretches with a value over a limit
        # (the only ones that can fail, with or without the isolated defects), on disk:
        # on a badly corrugated line they are much of the run
        self._flagged: dict[int, TraceStore] = {}
        self.grinding: list[GrindingRow] = []
        self.grinding_decision: GrindingDecision | None = None
        self._worker: threading.Thread | None = None
        self._worker_error: BaseException | None = None
        self._work: queue.Queue[tuple[int, Any] | None] = queue.Queue(maxsize=256)
        self._analysed: queue.Queue[PipelineOutput] = queue.Queue()
        if outputs.analysis_thread:
            self.pipeline.defer_analysis = True
            self._worker = threading.Thread(target=self._analysis_worker,
                                            name="corrmeas-analysis", daemon=True)
            self._worker.start()

    def feed(self, frames: np.ndarray) -> PipelineOutput:
        """Process one batch of raw frames."""
        res = self.pipeline.push(frames)
        self._sink(res)
        self._frames_since_trim += frames.size
        if self._frames_since_trim >= TRIM_EVERY_FRAMES:
            self._frames_since_trim = 0
            allocator.trim()  # free heap pages back to the system: memory flat over the run
        if self._worker is not None:
            for item in self.pipeline.take_deferred():
                while True:  # bounded: a slow analysis holds the feeder back
                    if self._worker_error is not None:
                        raise self._worker_error
                    try:
                        self._work.put(item, timeout=0.5)
                        break
                    except queue.Full:
                        continue
            self._drain()
        if self.rerun is not None:
            self.rerun.flush_if_due()
        return res

    def _analysis_worker(self) -> None:
        """Live: analyse the geometry pieces in order, off the publishing thread."""
        while True:
            item = self._work.get()
            if item is None:
                return
            res = PipelineOutput()
            try:
                self.pipeline.analyse(*item, res)
            except BaseException as err:  # surfaced by close(), never lost
                self._worker_error = err
                return
            self._analysed.put(res)

    def _drain(self) -> None:
        """Sink what the analysis worker has finished (in the feeding thread)."""
        while True:
            try:
                res = self._analysed.get_nowait()
            except queue.Empty:
                return
            self._sink(res)

    def _stop_worker(self) -> None:
        if self._worker is None:
            return
        self._work.put(None)
        self._worker.join()
        self._worker = None
        self._drain()
        if self._worker_error is not None:
            raise self._worker_error

    @property
    def report_text(self) -> str:
        """The JSON report, made once by :meth:`close` ("" before)."""
        return self.report.text

    def _sink(self, res: PipelineOutput) -> None:
        if res.geometry:
            self._account(res.geometry)
        self.findings += res.findings
        self.wheels.update(res.wheels)
        self.sleeper_passing += res.sleeper_passing
        for ch, trace in res.bands:
            self._keep_flagged(ch, self._acceptance[ch].push(trace))
        for sink in self.sinks:
            sink.on_output(res)

    def _keep_flagged(self, channel: int, results: list[AcceptanceResult]) -> None:
        for r in results:
            if any(v.over_fraction > 0 for st in r.stretches for v in st.verdicts):
                if channel not in self._flagged:
                    self._flagged[channel] = TraceStore(r.trace.rail, r.trace.bands)
                self._flagged[channel].append(r.trace)

    def _decide_grinding(self) -> GrindingDecision:
        """The run's grinding decision (:func:`~corrmeas.standards.grinding.decide`): the
        flagged stretches of each channel judged as one trace, with the run's findings
        (its isolated defects kept out, and the components its own corrugation patches
        show to be fixed-frequency: :func:`~corrmeas.standards.fixedfrequency.of_run`)."""
        crit = self.outputs.criteria
        acceptance = []
        for c in self.cfg.channels:
            store = self._flagged.get(c.index)
            if store is not None and store.n_points:
                acceptance.append(evaluate(store.trace(), crit, channel=c.index))
        findings = [ReportFinding.of(ch, f) for ch, f in self.findings]
        return decide(acceptance, findings, crit, gap_m=self.outputs.grinding_gap_m,
                      fixed_frequency=of_run(findings))

    def _sleeper_lines(self) -> list[tuple[float, float]]:
        """``(measured wavelength, sleeper spacing of the track in force)`` per
        sleeper-passing finding."""
        reg = self.pipeline.register
        out = []
        for _, f in self.sleeper_passing:
            if f.dominant_wavelength_m is None:
                continue
            code = int(reg.codes(np.array([f.chainage_m]))[0])
            spacing = reg.models[reg.order[code]].sleeper_spacing_m
            if spacing is not None:
                out.append((f.dominant_wavelength_m, spacing))
        return out

    def _account(self, pieces: list[GeometryPiece]) -> None:
        for p in pieces:
            st = self._stats[p.channel]
            st.points += p.grid.values.size
            self.agreement.push(p.channel, p.grid.first_index, p.grid.values)
            ch = p.chainage_at(np.array([0, p.grid.values.size - 1]))
            if math.isnan(st.first_chainage):
                st.first_chainage = float(ch[0])
            st.last_chainage = float(ch[-1])
            v = p.grid.speed_ms
            self._speed_sum += float(v.sum())
            self._speed_n += v.size
            self._speed_min = min(self._speed_min, float(v.min()))
            self._speed_max = max(self._speed_max, float(v.max()))
            self.last_chainage_m, self.last_speed_ms = float(ch[-1]), float(v[-1])

    def _rail_estimate(self) -> str:
        """How the rail's geometry was told from the wheels' (the report says it)."""
        w = self.pipeline.settings.wheels
        if not w.enabled:
            return "as measured: the wheels' own profile is not taken out (disabled)"
        gone = [c.index for c in self.cfg.channels if c.index in self.wheels]
        left = [c.index for c in self.cfg.channels if c.index not in self.wheels]
        text = (f"measured geometry minus each wheel's revolution-synchronous average over "
                f"{w.revolutions} revolutions (channels {gone})" if gone else "as measured")
        if left:
            text += (f"; channels {left}: as measured, fewer than {w.min_revolutions} "
                     "complete revolutions to average")
        return text

    def close(self, *, damage: str | None = None) -> Summary:
        """End of input: finish processing, do the accounting, tell every sink the run's
        end (:class:`~corrmeas.sinks.base.RunEnd`; the report sink makes and writes the
        report)."""
        self._stop_worker()
        self._sink(self.pipeline.finish())
        for ch, acc in self._acceptance.items():
            self._keep_flagged(ch, acc.finish())
        kinds: dict[str, int] = {}
        confirmed: dict[str, int] = {}
        rails: dict[str, list[int]] = {}
        for c in self.cfg.channels:
            rails.setdefault(c.rail, []).append(c.index)
        self.findings.sort(key=lambda cf: (cf[1].start_m, cf[1].end_m, cf[0]))
        self.seen_by = seen_by(self.findings, rails)
        for (_, f), seen in zip(self.findings, self.seen_by, strict=True):
            kinds[f.kind] = kinds.get(f.kind, 0) + 1
            if len(rails.get(f.rail, ())) > 1 and f.kind != "wheel":
                confirmed[f.kind] = confirmed.get(f.kind, 0) + (len(seen) > 1)
        self.summary.findings = kinds
        self.summary.findings_confirmed = confirmed
        self.grinding_decision = decision = self._decide_grinding()
        self.grinding = list(decision.rows)
        self.summary.grinding_rails = decision.rails
        self.summary.grinding_criteria = decision.criteria_name
        self.summary.grinding_criteria_text = decision.criteria_text
        self.summary.grinding_not_ground = [c.as_dict() for c in decision.fixed_frequency]
        p = self.pipeline
        s = self.summary
        s.frames_in = p.decoder.frames_in
        s.frames_decoded = p.decoder.frames_decoded
        s.irregularities = p.log.summary()
        s.damage = damage
        dx = p.settings.dx_m
        fs = self.cfg.daq.sample_rate_hz
        unplaced = 0
        for c in self.cfg.channels:
            st = self._stats[c.index]
            chain = p.chains[c.index]
            unplaced += chain.samples_unplaced
            s.channels[c.index] = {
                "rail": c.rail, "axle": c.axle,
                "analysed_m": st.points * dx,
                "chainage_from_m": None if math.isnan(st.first_chainage) else st.first_chainage,
                "chainage_to_m": None if math.isnan(st.last_chainage) else st.last_chainage,
                "samples": chain.samples_in,
                "samples_unplaced": chain.samples_unplaced,
            }
        s.frames_not_analysed = round(unplaced / 28)
        s.distance_m = max((st.points for st in self._stats.values()), default=0) * dx
        s.odometry = check_odometry(p.gps_track, self._sleeper_lines()).as_dict()
        if self._speed_n:
            s.speed_ms = {"min": self._speed_min, "max": self._speed_max,
                          "mean": self._speed_sum / self._speed_n}
        run = RunEnd(summary=s, findings=tuple(self.findings), seen_by=tuple(self.seen_by),
                     sleeper_passing=tuple(self.sleeper_passing),
                     grinding=tuple(self.grinding), grinding_decision=decision,
                     events=tuple(p.event_chainage), gps_track=tuple(p.gps_track),
                     sample_rate_hz=fs, roughness=p.roughness_label(),
                     wheels=tuple(self.wheels[c] for c in sorted(self.wheels)),
                     rail_estimate=self._rail_estimate(),
                     axle_agreement=tuple(self.agreement.result()))
        for sink in self.sinks:
            sink.close(run)
        return s
