"""``corrmeas replay RUN --workers N``: the run cut into time segments, each processed in
its own process, merged — the same results as the serial replay.

The run (tests/splitruns.py) has a corrugation patch, a weld and an odometer gap across
segment borders and a track section inside a segment; the test checks that they do lie
across the borders the split plans, then compares: the findings (kind, rail, start/end
within 1 mm, p-p within 0.1 %), the irregularity counts, the report's summary, the
grinding stretches, the ``--profile`` heights (to 1e-9 m) and the ``.rrd`` (one
recording, the geometry of every segment in it).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("RERUN_ANALYTICS", "off")

from corrmeas.cli import main
from corrmeas.errors import ConfigError
from corrmeas.offline import configuration, replay
from corrmeas.pipeline import PipelineSettings
from corrmeas.reporting.inputs import read_profiles
from corrmeas.segments import plan_segments, read_latches
from corrmeas.sources.files import open_recording
from tests.splitruns import GAP_S, SEGMENT_S, record_split_run


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_split_run(tmp_path_factory.mktemp("split"))


@pytest.fixture(scope="module")
def serial(run: Path) -> dict[str, object]:
    out = run.parent / "serial"
    out.mkdir()
    r = replay(run, report=out / "report.json", profile=out / "profile.parquet")
    return {"result": r, "dir": out}


def _findings(r: object) -> list[tuple[int, str, str, float, float, float | None, float | None]]:
    return [(c, f.kind, f.rail, f.start_m, f.end_m, f.peak_to_peak_um, f.depth_um)
            for c, f in r.findings]  # type: ignore[attr-defined]


def assert_same_findings(a: object, b: object, at_least: int = 4) -> None:
    fa, fb = _findings(a), _findings(b)
    assert len(fa) == len(fb)
    assert len(fa) >= at_least
    for x, y in zip(fa, fb, strict=True):
        assert x[:3] == y[:3]
        assert abs(x[3] - y[3]) < 1e-3
        assert abs(x[4] - y[4]) < 1e-3
        for u, v in ((x[5], y[5]), (x[6], y[6])):
            assert (u is None) == (v is None)
            if u is not None and v is not None:
                assert abs(u - v) <= 1e-3 * abs(u)


def assert_same_profiles(a: Path, b: Path) -> None:
    pa, pb = read_profiles(a), read_profiles(b)
    assert [p.channel for p in pa] == [p.channel for p in pb] == [0, 1]
    for x, y in zip(pa, pb, strict=True):
        assert x.profile.x0_m == y.profile.x0_m
        ha, hb = x.profile.height_m, y.profile.height_m
        assert ha.size == hb.size > 300_000
        assert np.array_equal(np.isnan(ha), np.isnan(hb))
        ok = ~np.isnan(ha)
        assert np.max(np.abs(ha[ok] - hb[ok])) <= 1e-9


def test_the_features_lie_across_the_segment_borders(run: Path) -> None:
    """What the comparison is about: the patch, the weld and the odometer gap straddle
    borders the split plans; the track section lies inside a segment."""
    cfg = configuration(open_recording(run), None)
    lat = read_latches(run, cfg)
    segs = plan_segments(lat, cfg, PipelineSettings(), SEGMENT_S)
    assert len(segs) == 5
    borders_m = [1000.0 + s.own_from * 1e-3 for s in segs[1:]]  # chainage increasing from 1000
    assert any(1140.0 < b < 1185.0 for b in borders_m)  # the corrugation patch
    assert any(abs(b - 1320.0) < 0.3 for b in borders_m)  # the weld (0.6 m long)
    assert not any(1230.0 <= b <= 1290.0 for b in borders_m)  # the nikex section
    t0 = lat.time_ns[0]
    borders_s = [(s.time_from_ns - t0) / 1e9 for s in segs[1:]]
    # the third cut (24 s) falls in the odometer gap: its border is the gap's end, and
    # the segment before it ends in the gap
    assert GAP_S[0] < 3 * SEGMENT_S < GAP_S[1]
    assert any(abs(b - GAP_S[1]) < 0.02 for b in borders_s)


def test_the_latch_pass_in_parts_equals_one_pass(run: Path) -> None:
    """The latch pass shared between the parent and the workers (windows of log time)
    gives the one-pass latches, every array; and the windows cover the run once."""
    from concurrent.futures import ProcessPoolExecutor

    from corrmeas.parallel import _context, parallel_latches
    from corrmeas.segments import latch_windows

    cfg = configuration(open_recording(run), None)
    one = read_latches(run, cfg)
    windows = latch_windows(run, 8)
    assert windows is not None
    assert len(windows) == 8
    assert windows[0][0] is None
    assert windows[-1][1] is None
    assert all(windows[k][1] == windows[k + 1][0] for k in range(7))
    with ProcessPoolExecutor(max_workers=2, mp_context=_context()) as pool:
        parts = parallel_latches(pool, run, cfg, 2)
    assert one.time_ns.size > 1000
    for name in ("time_ns", "sample_index", "count", "pulses", "distance_m", "reached_m"):
        assert np.array_equal(getattr(one, name), getattr(parts, name)), name


def _start_by(monkeypatch: pytest.MonkeyPatch, method: str) -> None:
    """The worker processes started by ``method`` whatever this process runs (the tests
    take both ways: :func:`corrmeas.parallel._context` picks one by the threads)."""
    import multiprocessing

    import corrmeas.parallel

    def context() -> object:
        ctx = multiprocessing.get_context(method)
        if method == "forkserver":
            ctx.set_forkserver_preload(["corrmeas.parallel"])
        return ctx

    monkeypatch.setattr(corrmeas.parallel, "_context", context)


def test_the_workers_are_forked_unless_a_thread_runs() -> None:
    """A process that runs only its main thread (``corrmeas replay``, the tqdm bar without
    its monitor thread) forks its workers; one that runs another thread starts them from a
    forkserver."""
    import pty
    import subprocess
    import sys
    import threading

    from corrmeas.parallel import _context

    code = ("import corrmeas.cli as c, argparse, threading; "
            "bar = c._progress(argparse.Namespace(no_progress=False), 10.0); "
            "from corrmeas.parallel import _context; "
            "print(threading.active_count(), _context().get_start_method())")
    term, child = pty.openpty()  # the bar's terminal
    try:
        subprocess.run([sys.executable, "-c", code], stdout=child, stderr=subprocess.DEVNULL,
                       timeout=120, check=True)
        out = os.read(term, 4096).decode()
    finally:
        os.close(child)
        os.close(term)
    assert out.split()[-2:] == ["1", "fork"], out
    stop = threading.Event()
    th = threading.Thread(target=stop.wait, daemon=True)
    th.start()
    try:
        assert _context().get_start_method() == "forkserver"
    finally:
        stop.set()
        th.join()


def test_two_workers_give_the_serial_result(run: Path, serial: dict[str, object],
                                            tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """``corrmeas replay RUN --workers 2`` against the serial replay, every output (the
    workers forked from the replaying process)."""
    _start_by(monkeypatch, "fork")

    sdir = serial["dir"]
    assert isinstance(sdir, Path)
    code = main(["replay", str(run), "--workers", "2", "--segment-s", str(SEGMENT_S),
                 "--report", str(tmp_path / "report.json"), "--profile",
                 str(tmp_path / "profile.parquet"), "--rrd", str(tmp_path / "run.rrd"),
                 "--no-progress"])
    assert code == 0
    ra = json.loads((sdir / "report.json").read_text())
    rb = json.loads((tmp_path / "report.json").read_text())
    sa, sb = ra["summary"], rb["summary"]
    assert sa["irregularities"] == sb["irregularities"]
    assert sa["irregularities"]["odometer_gap"] == 1
    assert sa["frames"] == sb["frames"]
    assert sa["channels"] == sb["channels"]
    assert sa["distance_m"] == sb["distance_m"]
    for key in ("findings", "findings_confirmed", "grinding", "odometry", "run"):
        assert sa[key] == sb[key], key
    assert sb["speed_ms"]["mean"] == pytest.approx(sa["speed_ms"]["mean"], rel=1e-12)
    assert ra["findings"] == rb["findings"]  # the report's findings: every field
    assert ra["grinding"] == rb["grinding"]
    assert ra["sleeper_passing"] == rb["sleeper_passing"]
    assert len(ra["wheels"]) == len(rb["wheels"]) == 2
    for wa, wb in zip(ra["wheels"], rb["wheels"], strict=True):  # the segments' sums added
        assert wa["revolutions"] == wb["revolutions"] > 100
        assert wa["orders"] == wb["orders"]
        for ta, tb in zip(wa["tread_roughness"], wb["tread_roughness"], strict=True):
            for key in ("level_db", "floor_db"):
                assert (ta[key] is None) == (tb[key] is None)
                if ta[key] is not None:
                    assert abs(ta[key] - tb[key]) < 1e-9, key
    assert_same_profiles(sdir / "profile.parquet", tmp_path / "profile.parquet")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no parts left

    from rerun.chunk import RrdReader

    rrd = RrdReader(str(tmp_path / "run.rrd"))
    assert [r.recording_id for r in rrd.recordings()] == ["split"]  # one recording
    chunks = list(rrd.stream().to_chunks())
    entities = {str(c.entity_path) for c in chunks}
    for leaf in ("geometry_um", "spectrogram", "band/30-100mm/p2p_um"):
        assert {f"/rail/left/ch{ch}/{leaf}" for ch in (0, 1)} <= entities, leaf
    assert {"/findings", "/grinding_list", "/wheels/report"} <= entities
    geo = [c for c in chunks if str(c.entity_path) == "/rail/left/ch0/geometry_um"]
    mm = np.concatenate([np.asarray(c.to_record_batch().column("chainage_mm")) for c in geo])
    assert mm.min() < 1_020_000
    assert mm.max() > 1_740_000
    assert np.unique(mm).size == mm.size  # no point twice (the lead-ins are not drawn)


def test_three_workers_give_the_serial_result(run: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """``replay(..., workers=3)`` with a shorter wheel window and analysis block against
    the serial replay with the same settings: the lead-in follows the settings. And a
    lead-in too short for the wheel stage's window (here made 60 m short, as a gap in it
    would: no revolution is averaged in a gap) is found by the worker and the segment
    done again from further back. The workers started from a forkserver."""
    _start_by(monkeypatch, "forkserver")
    import corrmeas.parallel
    import corrmeas.segments

    s0 = PipelineSettings()
    s = dataclasses.replace(s0, wheels=dataclasses.replace(s0.wheels, revolutions=16),
                            analysis=dataclasses.replace(s0.analysis, block_m=25.0))
    a = replay(run, settings=s, profile=tmp_path / "a.parquet")
    lead_in = corrmeas.segments.lead_in
    monkeypatch.setattr(corrmeas.segments, "lead_in",
                        lambda cfg, st: (lead_in(cfg, st)[0], lead_in(cfg, st)[1] - 60.0))
    retried: list[int] = []
    longer = corrmeas.parallel.longer_lead

    def spy(seg, lat, short):  # type: ignore[no-untyped-def]
        retried.append(short)
        return longer(seg, lat, short)

    monkeypatch.setattr(corrmeas.parallel, "longer_lead", spy)
    # what the workers own handed on in pieces of 1 s of run (batches of 2048 frames, about
    # 0.5 s): merged in order all the same
    monkeypatch.setattr(corrmeas.parallel, "PIECE_S", 1.0)
    merged: list[str] = []
    merge_lists = corrmeas.parallel._merge_lists

    def count(session, r):  # type: ignore[no-untyped-def]
        merged.append(type(r).__name__)
        merge_lists(session, r)

    monkeypatch.setattr(corrmeas.parallel, "_merge_lists", count)
    progress: list[tuple[int, int, float]] = []
    b = replay(run, settings=s, workers=3, segment_s=SEGMENT_S, profile=tmp_path / "b.parquet",
               on_segment=lambda *a: progress.append(a), batch_frames=2048)
    # the progress display's calls: once cut, then each segment merged, up to the run's end
    assert [(d, n) for d, n, _ in progress] == [(k, 5) for k in range(6)]
    seconds = [r for _, _, r in progress]
    assert seconds[0] == 0.0
    assert all(x < y for x, y in itertools.pairwise(seconds))
    lat = read_latches(run, configuration(open_recording(run), None))
    assert seconds[-1] == pytest.approx((lat.time_ns[-1] - lat.time_ns[0]) / 1e9, abs=1e-6)
    assert retried
    assert all(0 < n <= 24 for n in retried)
    assert merged.count("SegmentResult") == 5
    assert merged.count("Piece") >= 20  # (about 7 in each 8-s segment's own seconds)
    assert not list(tmp_path.glob("*/piece-*"))  # deleted once merged
    assert_same_findings(a, b)
    assert a.summary.irregularities == b.summary.irregularities
    assert [(g.rail, g.start_m, g.end_m) for g in a.grinding] == \
        [(g.rail, g.start_m, g.end_m) for g in b.grinding]
    assert_same_profiles(tmp_path / "a.parquet", tmp_path / "b.parquet")


def _short_lead() -> PipelineSettings:
    """A shorter wheel window and analysis block: a shorter lead-in (cheaper tests)."""
    s0 = PipelineSettings()
    return dataclasses.replace(s0, wheels=dataclasses.replace(s0.wheels, revolutions=16),
                               analysis=dataclasses.replace(s0.analysis, block_m=25.0))


@pytest.mark.slow
def test_a_can_log_is_read_once_and_split(run: Path, tmp_path: Path) -> None:
    """A BLF log of the run's first 17 s (no chunk index to seek in; python-can reads it,
    slowly) is read once into a temporary MCAP copy and split in 5 s segments: the serial
    replay's findings, counts and profile."""
    import can

    from corrmeas.protocol.logformat import load_run, messages_from_frames

    fr = load_run(run).frames
    fr = fr[fr["timestamp_ns"] < fr["timestamp_ns"][0] + 17_000_000_000]
    blf = tmp_path / "split.blf"
    with can.BLFWriter(str(blf)) as w:
        for m in messages_from_frames(fr):
            w.on_message_received(m)
    cfg = configuration(open_recording(run), None)
    s = _short_lead()
    a = replay(blf, cfg, settings=s, profile=tmp_path / "a.parquet")
    b = replay(blf, cfg, settings=s, workers=2, segment_s=5.0,
               profile=tmp_path / "b.parquet")
    assert_same_findings(a, b, at_least=2)
    assert a.summary.irregularities == b.summary.irregularities
    assert a.summary.frames_in == b.summary.frames_in
    assert_same_profiles(tmp_path / "a.parquet", tmp_path / "b.parquet")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the copy is gone


def _cut(data: bytes) -> bytes:
    return data[: int(len(data) * 0.8)]


def _flip(data: bytes) -> bytes:
    out = bytearray(data)
    out[int(len(out) * 0.7)] ^= 0xFF
    return bytes(out)


@pytest.mark.parametrize("damage", [_cut, _flip], ids=["cut-short", "damaged-chunk"])
def test_a_damaged_run_is_split_up_to_the_damage(run: Path, tmp_path: Path, damage) -> None:
    """An MCAP run cut short (no footer, no chunk index), or whose index is whole but one
    chunk is damaged (a flipped byte: the latch pass meets it, the run is read once up to
    the damage into a clean copy): processed up to the damage, as the serial replay does,
    with the same damage reported and the same findings."""
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(damage(run.read_bytes()))
    s = _short_lead()
    a = replay(bad, settings=s)
    b = replay(bad, settings=s, workers=2, segment_s=SEGMENT_S)
    assert a.damage is not None
    assert b.damage == a.damage
    assert a.summary.distance_m > 400.0
    assert_same_findings(a, b)
    assert a.summary.irregularities == b.summary.irregularities


def test_a_bad_worker_count_or_extra_sinks_are_refused(run: Path) -> None:
    assert main(["replay", str(run), "--workers", "0", "--no-progress"]) == 2
    with pytest.raises(ConfigError, match="no sinks= and no keep_profiles="):
        replay(run, workers=2, keep_profiles=True)
