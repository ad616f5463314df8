"""Live ingest on python-can's virtual bus: every frame recorded, processed, summarised."""

import json
import threading
import time

import can
import numpy as np
import pytest

from corrmeas.cli import main
from corrmeas.protocol.logformat import load_run, messages_from_frames
from tests import framegen
from tests.test_pipeline import CFG, CFG_TEXT
from tests.virtualbus import wait_for_receiver


def _send(channel, frames, rate_hz=None):
    with can.Bus(interface="virtual", channel=channel, fd=True) as bus:
        t0 = time.monotonic()
        for i, msg in enumerate(messages_from_frames(frames)):
            bus.send(msg)
            if rate_hz and i % 200 == 0:
                lag = i / rate_hz - (time.monotonic() - t0)
                if lag > 0:
                    time.sleep(lag)


@pytest.fixture
def vehicle(tmp_path):
    p = tmp_path / "vehicle.toml"
    p.write_text(CFG_TEXT)
    return p


def _live(args, channel, frames, extra=()):
    rc = {}
    t = threading.Thread(target=lambda: rc.setdefault("rc", main(
        ["live", "--interface", "virtual", "--channel", channel, *map(str, args), *extra])))
    t.start()
    wait_for_receiver(channel, t)
    _send(channel, frames)
    t.join(60)
    assert not t.is_alive()
    return rc["rc"]


def test_live_records_every_frame_and_reports(tmp_path, vehicle):
    fs = CFG.daq.sample_rate_hz
    n = int(3 * fs)
    rng = np.random.default_rng(11)
    frames = framegen.frames({0: rng.standard_normal(n), 3: rng.standard_normal(n)}, fs, 10.0,
                             CFG.vehicle.metres_per_pulse)
    run, report = tmp_path / "live.mcap", tmp_path / "live.json"
    rc = _live(["--vehicle", vehicle, "--record", run, "--rrd", tmp_path / "l.rrd", "--report",
                report, "--idle-timeout", "1.5"], "live-t1", frames)
    assert rc == 0
    loaded = load_run(run)
    assert loaded.damage is None
    assert loaded.frames.size == frames.size
    np.testing.assert_array_equal(loaded.frames["data"], frames["data"])
    s = json.loads(report.read_text())["summary"]
    assert s["frames"]["in"] == frames.size
    assert s["frames"]["not_analysed_overload"] == 0
    assert s["irregularities"]["frames_lost"] == 0
    assert s["distance_m"] > 20.0
    # the shift's .rrd has no footer (its chunk manifest would grow in memory all shift)
    # and reads back whole: the geometry of both channels is in it
    import rerun_bindings
    from rerun.chunk import RrdReader

    rrd = tmp_path / "l.rrd"
    assert not rerun_bindings.check_for_rrd_footer(str(rrd))
    paths = {str(c.entity_path) for c in RrdReader(str(rrd)).stream().to_chunks()}
    assert {p for p in paths if p.endswith("/geometry_um")} >= {
        "/rail/left/ch0/geometry_um", "/rail/right/ch3/geometry_um"}


def test_live_filter_drops_foreign_ids_no_filter_counts_them(tmp_path, vehicle):
    fs = CFG.daq.sample_rate_hz
    n = int(1 * fs)
    frames = framegen.frames({0: np.zeros(n), 3: np.zeros(n)}, fs, 10.0,
                             CFG.vehicle.metres_per_pulse)
    foreign = frames[:5].copy()
    foreign["arbitration_id"] = 0x555
    mixed = np.concatenate([frames, foreign])
    report = tmp_path / "r.json"
    rc = _live(["--vehicle", vehicle, "--report", report, "--rrd", tmp_path / "x.rrd",
                "--idle-timeout", "1.0"], "live-t2", mixed, extra=["--no-filter"])
    assert rc == 0
    s = json.loads(report.read_text())["summary"]
    assert s["irregularities"]["unknown_id"] == 5


def test_live_freezes_its_start_up_before_the_data_and_thaws_at_the_end(tmp_path, vehicle,
                                                                        monkeypatch):
    """The collector's full passes must not walk the start-up's objects during the run
    (corrmeas.gcpause): frozen before the capture starts, released when the command ends;
    the capture hands on batches of ``LIVE_BATCH_S``."""
    import gc

    from corrmeas import gcpause
    from corrmeas.cli import LIVE_BATCH_S
    from corrmeas.sources import live as live_mod

    events = []
    settle, start = gcpause.settle, live_mod.LiveCapture.start

    def settle_spy():
        n = settle()
        events.append(("settle", n))
        return n

    def start_spy(self):
        events.append(("start", self.batch_s, gc.get_freeze_count()))
        return start(self)

    monkeypatch.setattr(gcpause, "settle", settle_spy)
    monkeypatch.setattr(live_mod.LiveCapture, "start", start_spy)
    fs = CFG.daq.sample_rate_hz
    frames = framegen.frames({0: np.zeros(int(fs)), 3: np.zeros(int(fs))}, fs, 10.0,
                             CFG.vehicle.metres_per_pulse)
    rc = _live(["--vehicle", vehicle, "--rrd", tmp_path / "x.rrd", "--idle-timeout", "1.0"],
               "live-t3", frames)
    assert rc == 0
    assert [e[0] for e in events] == ["settle", "start"]
    assert events[0][1] > 1000  # the imports' objects at least
    assert events[1] == ("start", LIVE_BATCH_S, events[0][1])  # frozen while capturing
    assert gc.get_freeze_count() == 0  # released: the test process' collector as it was
