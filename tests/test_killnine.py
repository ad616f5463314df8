"""Power cut: ``kill -9`` of ``corrmeas live --record`` mid-run.

A real process (``tests/killnine_child.py``: the real ``corrmeas live``, fed in real time
from a thread of its own, see there why) is killed with SIGKILL about 3 s into a run.
The MCAP it leaves has no footer; ``corrmeas replay`` reads it, exits 1 naming the byte
offset of the damage, and processes exactly the frames recorded: a prefix of what was
sent that lacks at most the last second (the recorder flushes at least every second).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from corrmeas.protocol.logformat import load_run
from tests import faults
from tests.test_pipeline import CFG_TEXT

CHILD = Path(__file__).with_name("killnine_child.py")
FLUSH_S = 1.0  # RunWriter's flush interval
MARGIN_S = 0.35  # the receiver's batching (20 ms), scheduling on a loaded 2-core machine


def _env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "RERUN_ANALYTICS": "off", "HOME": str(tmp_path),
            "MESA_SHADER_CACHE_DIR": str(tmp_path)}


def _progress(path: Path) -> list[tuple[int, float]]:
    if not path.exists():
        return []
    rows = [line.split() for line in path.read_text().splitlines()]
    return [(int(n), float(t)) for n, t in rows if n and t]


def _start_live(tmp_path: Path, channel: str, seconds: float, progress: Path,
                live_args: list[str]) -> subprocess.Popen[bytes]:
    """The child ``corrmeas live`` process, returned once it has sent 3 s of frames."""
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_text(CFG_TEXT)
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), str(seconds), str(progress), "--", "live",
         "--interface", "virtual", "--channel", channel, "--vehicle", str(vehicle),
         "--rrd", str(tmp_path / "live.rrd"), *live_args],
        cwd=tmp_path, env=_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        t0 = time.monotonic()
        while not _progress(progress) or _progress(progress)[-1][1] - _progress(progress)[0][1] \
                < 3.0:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() - t0 < 90, "the child did not get going"
            time.sleep(0.05)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    return proc


def test_kill_9_leaves_a_replayable_recording_missing_at_most_the_last_second(tmp_path):
    run, progress = tmp_path / "run.mcap", tmp_path / "progress"
    seconds = 8.0
    proc = _start_live(tmp_path, "kill9", seconds, progress,
                       ["--record", str(run), "--no-filter"])
    try:
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    sent = _progress(progress)
    sent_by_kill = sent[-1][0] + 20  # at most one progress step more was sent
    sent_a_second_before = max((n for n, t in sent if t <= t_kill - FLUSH_S - MARGIN_S),
                               default=0)
    assert sent_a_second_before > 500

    loaded = load_run(run)  # what a reader recovers: a prefix of what was sent
    frames = faults.clean(seconds)
    got = loaded.frames
    assert loaded.damage is not None
    assert "no footer" in loaded.damage.reason or "truncated" in loaded.damage.reason
    assert sent_a_second_before <= got.size <= sent_by_kill
    for col in ("arbitration_id", "length", "data"):
        np.testing.assert_array_equal(got[col], frames[col][: got.size])

    replay = subprocess.run(
        [sys.executable, "-m", "corrmeas.cli", "replay", str(run), "--no-progress",
         "--rrd", str(tmp_path / "replay.rrd"), "--report", str(tmp_path / "replay.json")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path, env=_env(tmp_path))
    assert replay.returncode == 1, replay.stderr
    assert "Traceback" not in replay.stderr
    err = replay.stderr.strip().splitlines()
    assert len(err) == 1
    assert f"damaged at byte {loaded.damage.offset}" in err[0]
    assert f"({got.size} frames) before it were read" in err[0]
    s = json.loads((tmp_path / "replay.json").read_text())["summary"]
    assert s["frames"]["in"] == got.size
    assert s["damage"]
    assert s["distance_m"] > 0.8 * faults.SPEED_MS * seconds * got.size / frames.size


def test_sigterm_mid_run_finishes_the_batch_in_hand_and_closes_cleanly(tmp_path):
    """SIGTERM (and Ctrl-C) ask for a stop: the batch being processed is finished, what is
    queued is processed, the files are closed — every recorded frame is also decoded (a
    signal raised inside the processing could leave a batch half decoded)."""
    run, progress, report = tmp_path / "run.mcap", tmp_path / "progress", tmp_path / "r.json"
    proc = _start_live(tmp_path, "term", 8.0, progress,
                       ["--record", str(run), "--report", str(report)])
    try:
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert b"Traceback" not in err
    loaded = load_run(run)
    assert loaded.damage is None  # closed properly
    s = json.loads(report.read_text())["summary"]
    assert s["frames"]["in"] == loaded.frames.size > 1000
    assert s["frames"]["decoded"] == s["frames"]["in"]
    assert s["frames"]["not_analysed_overload"] == 0
