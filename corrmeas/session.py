"""A measuring session: the pipeline wired to its sinks, fed by any frame source.

Used by ``corrmeas replay`` and ``corrmeas live`` alike; it knows nothing of where the
frames come from. It keeps the running summary (distance, speeds, frames, every
irregularity) that ends up in the report and on the terminal.
"""

from __future__ import annotations

import json
import math
import queue
import threading
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from corrmeas import __version__, allocator
from corrmeas.analysis import Finding, Spectrogram
from corrmeas.analysis.axles import seen_by
from corrmeas.analysis.stores import RowStore
from corrmeas.config import RunConfig
from corrmeas.pipeline import GeometryPiece, Pipeline, PipelineOutput, PipelineSettings
from corrmeas.report_format import finding_dict, jsonable
from corrmeas.sinks.profile import ProfileWriter
from corrmeas.sinks.rerun_sink import RerunSink, RerunTarget
from corrmeas.standards.acceptance import DEFAULT_CRITERIA, AcceptanceCriteria, StreamingAcceptance
from corrmeas.standards.grinding import (
    GrindingRow,
    merge_rows,
    rail_stretches,
    rows_from_acceptance,
)

# the viewer shows the band values as the largest of every 5 output points (0.5 m at the
# 0.1 m output step; the report, the grinding list and --profile keep every point)
BAND_DISPLAY_POINTS = 5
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


@dataclass
class Summary:
    """The run summary (also the report's ``summary``)."""

    source: str
    frames_in: int = 0
    frames_decoded: int = 0
    frames_not_analysed: int = 0
    frames_not_analysed_overload: int = 0
    irregularities: dict[str, int] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    speed_ms: dict[str, float] = field(default_factory=dict)
    distance_m: float = 0.0
    damage: str | None = None
    findings: dict[str, int] = field(default_factory=dict)  # count per kind
    # per kind, the findings that another axle of their rail found too (rails with
    # more than one channel; corrmeas.analysis.axles)
    findings_confirmed: dict[str, int] = field(default_factory=dict)
    # per rail: the union of its channels' grinding rows (both axles of a rail measure
    # the same rail: a stretch both flag is one stretch, not two)
    grinding_rails: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def grinding_stretches(self) -> int:
        """Stretches to grind, over all rails."""
        return sum(int(r["stretches"]) for r in self.grinding_rails.values())

    @property
    def grinding_m(self) -> float:
        """Rail length to grind, m, over all rails."""
        return sum(float(r["length_m"]) for r in self.grinding_rails.values())

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "source": self.source,
            "frames": {"in": self.frames_in, "decoded": self.frames_decoded,
                       "not_analysed": self.frames_not_analysed,
                       "not_analysed_overload": self.frames_not_analysed_overload},
            "irregularities": self.irregularities,
            "channels": {str(k): v for k, v in self.channels.items()},
            "speed_ms": self.speed_ms,
            "distance_m": self.distance_m,
            "damage": self.damage,
            "findings": self.findings,
            "findings_confirmed": self.findings_confirmed,
            "grinding": {"stretches": self.grinding_stretches, "length_m": self.grinding_m,
                         "rails": self.grinding_rails},
        }

    def paragraph(self) -> str:
        """The one-paragraph summary printed at the end."""
        irr = {k: v for k, v in self.irregularities.items() if v}
        irr_text = ", ".join(f"{k} {v}" for k, v in irr.items()) or "none"
        sp = self.speed_ms
        speeds = (f"{sp['min'] * 3.6:.0f}–{sp['max'] * 3.6:.0f} km/h (mean "
                  f"{sp['mean'] * 3.6:.0f})" if sp else "no speed")
        text = (f"{self.source}: {self.distance_m:.1f} m analysed at {speeds}; "
                f"{self.frames_in} frames in, {self.frames_decoded} decoded, "
                f"{self.frames_not_analysed} not analysed; irregularities: {irr_text}.")
        found = ", ".join(f"{k} {v}" for k, v in sorted(self.findings.items())) or "none"
        conf = ", ".join(f"{k} {v}" for k, v in sorted(self.findings_confirmed.items()) if v)
        text += f" Findings: {found}" + (
            f" (also found by another axle of their rail: {conf})." if conf else ".")
        if self.grinding_stretches:
            per_rail = "; ".join(
                f"{rail} rail {r['stretches']} stretch(es), {r['length_m']:.1f} m"
                for rail, r in sorted(self.grinding_rails.items()) if r["stretches"])
            text += (f" To grind: {per_rail} (criteria grassie-rms; `corrmeas report` for "
                     "the list).")
        if self.damage:
            text += f" Damage: {self.damage}."
        return text


class Session:
    """Pipeline + sinks for one run."""

    def __init__(self, cfg: RunConfig, outputs: Outputs, *, source: str,
                 settings: PipelineSettings | None = None) -> None:
        self.cfg = cfg
        self.outputs = outputs
        self.pipeline = Pipeline(cfg, settings)
        self._frames_since_trim = 0
        self.summary = Summary(source=source)
        self._stats = {c.index: _ChannelStats() for c in cfg.channels}
        self._speed_sum = 0.0
        self._speed_n = 0
        self._speed_min = math.inf
        self._speed_max = -math.inf
        self.rerun: RerunSink | None = None
        if outputs.rerun is not None:
            self.rerun = RerunSink(outputs.rerun, recording_name=Path(source).stem,
                                   rails=[(c.index, c.rail) for c in cfg.channels],
                                   band_names=[b.name for b in
                                               self.pipeline.settings.analysis.bands],
                                   flush_interval_s=outputs.rerun_flush_s)
        self.profile: ProfileWriter | None = None
        if outputs.profile is not None:
            self.profile = ProfileWriter(outputs.profile, self.pipeline.settings.dx_m,
                                         cfg.run.start_chainage_m, cfg.run.sign)
        self.last_chainage_m = math.nan
        self.last_speed_ms = math.nan
        self.findings: list[tuple[int, Finding]] = []
        self.seen_by: list[tuple[int, ...]] = []  # per finding, at close
        self.sleeper_passing: list[tuple[int, Finding]] = []
        first_axle = min(c.axle for c in cfg.channels)
        self._spectrum_channels = {c.index for c in cfg.channels if c.axle == first_axle}
        # the spectrogram's columns, compact and on disk (not the sections: they grow
        # with the run): channel -> (mid path m, chainage m, levels dB rows)
        self._spectro: dict[int, tuple[array[float], array[float], RowStore]] = {}
        self._spectro_wavelength: dict[int, np.ndarray] = {}
        self._acceptance = {c.index: StreamingAcceptance(outputs.criteria, rail=c.rail,
                                                         channel=c.index)
                            for c in cfg.channels}
        self._grinding_rows: list[GrindingRow] = []
        self.grinding: list[GrindingRow] = []
        self.report_text = ""  # the JSON report, made by close()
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

    def _sink(self, res: PipelineOutput) -> None:
        if res.geometry:
            self._account(res.geometry)
            if self.profile is not None:
                self.profile.write(res.geometry)
        self.findings += res.findings
        self.sleeper_passing += res.sleeper_passing
        for ch, sec in res.sections:
            if sec.valid:
                if ch not in self._spectro:
                    self._spectro[ch] = (array("d"), array("d"), RowStore(sec.level_db.size))
                mid, chain, lev = self._spectro[ch]
                mid.append(0.5 * (sec.path_start_m + sec.path_end_m))
                chain.append(sec.chainage_m)
                lev.append(sec.level_db)
                self._spectro_wavelength.setdefault(ch, np.asarray(sec.level_wavelength_m))
        for ch, trace in res.bands:
            for result in self._acceptance[ch].push(trace):
                self._grinding_rows += rows_from_acceptance(result)
        if self.rerun is None:
            return
        if res.geometry:
            self.rerun.geometry(res.geometry)
        rail = {c.index: c.rail for c in self.cfg.channels}
        for ch, trace in res.bands:
            for i, band in enumerate(trace.bands):
                ok = trace.valid[i]
                self.rerun.scalars(ch, rail[ch], f"band/{band.name}/p2p_um",
                                   trace.chainage_m[ok], trace.ptp_m[i][ok] * 1e6,
                                   decimate=BAND_DISPLAY_POINTS)
                self.rerun.scalars(ch, rail[ch], f"band/{band.name}/rms_um",
                                   trace.chainage_m[ok], trace.rms_m[i][ok] * 1e6,
                                   decimate=BAND_DISPLAY_POINTS)
        secs = [(ch, s) for ch, s in res.sections if s.valid]
        for ch in {c for c, _ in secs}:
            mine = [s for c, s in secs if c == ch]
            self.rerun.scalars(ch, rail[ch], "dominant_wavelength_mm",
                               np.array([s.chainage_m for s in mine]),
                               np.array([s.dominant_wavelength_m * 1e3 for s in mine]))
            if ch in self._spectrum_channels:  # one channel per rail, non-overlapping sections
                for s in mine:
                    if s.index % 2 == 0:
                        self.rerun.spectrum(ch, rail[ch], s.chainage_m, s.level_db,
                                            s.level_wavelength_m)

    def _account(self, pieces: list[GeometryPiece]) -> None:
        for p in pieces:
            st = self._stats[p.channel]
            st.points += p.grid.values.size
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

    def close(self, *, damage: str | None = None) -> Summary:
        """End of input: finish processing, close sinks, write the report."""
        self._stop_worker()
        self._sink(self.pipeline.finish())
        for acc in self._acceptance.values():
            for result in acc.finish():
                self._grinding_rows += rows_from_acceptance(result)
        self.grinding = merge_rows(self._grinding_rows, self.outputs.grinding_gap_m)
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
        self.summary.grinding_rails = rail_stretches(self._grinding_rows,
                                                     self.outputs.grinding_gap_m)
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
        if self._speed_n:
            s.speed_ms = {"min": self._speed_min, "max": self._speed_max,
                          "mean": self._speed_sum / self._speed_n}
        if self.profile is not None:
            self.profile.close()
        if self.rerun is not None:
            self._log_at_close()
            self.rerun.close()
        self.report_text = json.dumps(self.report_dict(fs), indent=2, allow_nan=False,
                                      default=jsonable) + "\n"
        if self.outputs.report is not None:
            self.outputs.report.write_text(self.report_text, encoding="utf-8")
        return s

    def _log_at_close(self) -> None:
        assert self.rerun is not None
        placed = [(c, e) for c, e in self.pipeline.event_chainage if math.isfinite(c)]
        self.rerun.text("irregularities", [c for c, _ in placed],
                        [f"{e.kind} ch{e.channel}: {e.count} {e.detail}".strip()
                         for _, e in placed], ["WARN"] * len(placed))
        fnd = sorted(((ch, f, seen) for (ch, f), seen in
                      zip(self.findings, self.seen_by, strict=True)),
                     key=lambda c: c[1].chainage_m)
        texts = [finding_text(ch, f, seen) for ch, f, seen in fnd]
        self.rerun.text("findings", [f.chainage_m for _, f, _ in fnd], texts,
                        ["ERROR" if f.severity == "high" else "WARN" if f.severity == "medium"
                         else "INFO" for _, f, _ in fnd])
        self.rerun.grinding([
            (r.channel if r.channel is not None else -1, r.rail, r.start_m, r.end_m,
             r.worst_value_m / r.limit_m,
             f"grind {r.rail} (ch{r.channel}) {min(r.start_m, r.end_m):.0f}–"
             f"{max(r.start_m, r.end_m):.0f} m: {r.metric} {r.worst_band} "
             f"{r.worst_value_m * 1e6:.1f} µm > {r.limit_m * 1e6:.3g} µm")
            for r in self.grinding])
        for c in self.cfg.channels:
            if c.index in self._spectro:
                mid, chain, lev = self._spectro[c.index]
                sg = Spectrogram(np.array(mid), np.array(chain),
                                 self._spectro_wavelength[c.index], lev.array())
                self.rerun.spectrogram(c.index, c.rail, sg.level_db.T, sg.wavelength_m)
        track = self.pipeline.gps_track
        if track and fnd:
            gc = np.array([t[0] for t in track])
            order = np.argsort(gc)
            at = [f.chainage_m for _, f, _ in fnd]
            lat = np.interp(at, gc[order], np.array([t[1] for t in track])[order])
            lon = np.interp(at, gc[order], np.array([t[2] for t in track])[order])
            self.rerun.geo_points(np.column_stack([lat, lon]), texts)

    def report_dict(self, fs: float) -> dict[str, Any]:
        """The report (findings and the run summary) as a JSON-ready dict; :meth:`close`
        makes it ``report_text`` once and writes that where ``outputs.report`` says."""
        return {
            "corrmeas_version": __version__,
            "units": {"length": "m", "speed": "m/s", "amplitude": "µm (fields *_um)"},
            "findings": [finding_dict(ch, f, seen) for (ch, f), seen in
                         zip(self.findings, self.seen_by, strict=True)],
            "summary": self.summary.as_dict(),
            "sleeper_passing": [finding_dict(ch, f) for ch, f in self.sleeper_passing],
            "grinding": [grinding_dict(r) for r in self.grinding],
            "sample_rate_hz": fs,
        }


def grinding_dict(r: GrindingRow) -> dict[str, Any]:
    """A grinding stretch as a report entry (m; µm in ``*_um``)."""
    return {"rail": r.rail, "channel": r.channel, "start_m": r.start_m, "end_m": r.end_m,
            "length_m": abs(r.end_m - r.start_m), "worst_band": r.worst_band,
            "metric": r.metric, "worst_value_um": r.worst_value_m * 1e6,
            "limit_um": r.limit_m * 1e6,
            "over_limit_pct": None if r.over_limit_fraction is None
            else r.over_limit_fraction * 100.0,
            "criterion": "; ".join(r.criteria)}


def finding_text(channel: int, f: Finding, seen_by_channels: tuple[int, ...] | None = None
                 ) -> str:
    """One line describing a finding, for the timeline (with the other channels of its
    rail that found it too)."""
    if f.kind == "corrugation" and f.dominant_wavelength_m is not None:
        what = (f"corrugation λ = {f.dominant_wavelength_m * 1e3:.0f} mm ({f.band}), "
                f"{f.peak_to_peak_um or 0:.0f} µm p-p")
    elif f.kind == "wheel":
        what = f"wheel defect (orders {list(f.harmonics)})"
    else:
        what = f"{f.kind}, depth {f.depth_um or 0:.0f} µm over {f.length_m * 1e3:.0f} mm"
    others = [c for c in (seen_by_channels or ()) if c != channel]
    also = f"; also ch{', ch'.join(map(str, others))}" if others else ""
    return (f"{f.rail} rail (ch{channel}{also}): {what}, {f.start_m:.1f}–{f.end_m:.1f} m, "
            f"{f.severity}")
