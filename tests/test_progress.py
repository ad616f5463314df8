"""Progress bars: shown on a terminal only, following the work (replays on the way of
compare/diagnose/identify/report, the simulator's seconds)."""

from __future__ import annotations

import numpy as np

from corrmeas.progress import ReplayBar, segment_progress, wanted
from corrmeas.protocol.logformat import FRAME_DTYPE


def _batch(t0_s: float, t1_s: float) -> np.ndarray:
    b = np.zeros(2, FRAME_DTYPE)
    b["timestamp_ns"] = [round(t0_s * 1e9), round(t1_s * 1e9)]
    return b


def test_not_shown_off_a_terminal(monkeypatch, capsys):
    assert not wanted()  # pytest captures stderr: not a terminal
    bar = ReplayBar("replay t1", 10.0)
    bar.on_batch(None, _batch(0.0, 5.0))
    bar.close()
    assert capsys.readouterr().err == ""


def test_the_replay_bar_follows_the_recorded_seconds(capsys):
    bar = ReplayBar("replay t1.mcap", 10.0, show=True)
    bar.on_batch(None, _batch(100.0, 104.0))
    bar.on_batch(None, _batch(104.0, 107.5))
    assert bar._bar is not None
    assert bar._bar.n == 7.5  # seconds since the first frame
    bar.close()
    assert "replay t1.mcap" in capsys.readouterr().err


def test_the_simulator_bar_counts_simulated_seconds(monkeypatch, capsys):
    import sys

    from firmware_sim.cli import _Progress
    from firmware_sim.daq import DaqBlock

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.delenv("CORRMEAS_NO_PROGRESS", raising=False)
    p = _Progress(50_000, 1000.0)
    assert p.bar is not None
    z = np.zeros((2, 1000))
    p.on_block(DaqBlock(9000, z, z, np.zeros((2, 35), np.uint16), np.zeros(0, FRAME_DTYPE)))
    assert p.bar.n == 10.0
    p.close()
    assert "simulate" in capsys.readouterr().err


def test_the_segment_bar_counts_merged_segments_and_hours():
    """``corrmeas replay --workers N``: the bar follows the merged segments' seconds of
    run, with the segments done and the hours of data."""
    import io

    from tqdm import tqdm

    out = io.StringIO()
    bar = tqdm(total=1800.0, file=out, bar_format="{n:.0f}/{total:.0f} s {postfix}")
    f = segment_progress(bar, 2)
    f(0, 8, 0.0)
    f(1, 8, 225.0)
    f(2, 8, 450.0)
    assert bar.n == 450.0
    bar.close()
    text = out.getvalue()
    assert "segments 2/8 on 2 workers, 0.12 h of data" in text
    assert "450/1800 s" in text
