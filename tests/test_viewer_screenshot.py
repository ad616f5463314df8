"""The demo run's .rrd rendered by the real Rerun viewer, headless, and looked at.

``logs/tram-urban`` is replayed to an .rrd; a headless viewer (``rerun --headless``,
Mesa's software Vulkan, bound to 127.0.0.1 on a free port) opens it and is driven
through ``rerun.experimental.ViewerClient``: the test checks that the recording's
blueprint gives the expected views, that none reports an error, and — per view, from
the viewer's own per-view screenshot — that each data view has drawn its data
(share of saturated "data" pixels: the empty plot frame, grid, labels and time
cursor are grey or white). Plots load lazily on a software renderer, so it polls
until every view has drawn or a deadline passes. The whole-viewer PNG is kept in
``build/test-artifacts/viewer-tram-urban.png`` (or ``$CORRMEAS_TEST_ARTIFACTS``).
"""

import contextlib
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from corrmeas.cli import main

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("CORRMEAS_TEST_ARTIFACTS", ROOT / "build" / "test-artifacts"))

# view-name prefix -> least share of saturated pixels once its data is drawn
EXPECTED = {
    "geometry left rail": 0.02,
    "geometry right rail": 0.02,
    "band peak-to-peak left": 0.005,
    "band peak-to-peak right": 0.005,
    "dominant wavelength": 0.01,
    "speed": 0.003,
    "grind: worst value / limit": 0.002,
    "1/3-octave left": 0.02,
    "1/3-octave right": 0.02,
    "wavelength × chainage left": 0.2,
    "wavelength × chainage right": 0.2,
    "findings and irregularities": 0.0,
    "findings on the map": 0.0,  # tiles need the internet; the points are tiny
}


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _saturated_share(png: bytes) -> float:
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    sat = img.max(axis=2) - img.min(axis=2)
    return float(np.mean(sat > 0.25))


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    # rerun-sdk's console script next to this interpreter (a pyenv shim may not exist
    # yet for a freshly installed package), else on PATH
    beside = Path(sys.executable).with_name("rerun")
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        pytest.fail("the rerun viewer (rerun-sdk's `rerun`) is not installed")
    home = tmp_path_factory.mktemp("rrhome")
    port = _free_port()
    env = dict(os.environ, HOME=str(home), RERUN_ANALYTICS="off",
               MESA_SHADER_CACHE_DIR=str(home / "mesa"))
    proc = subprocess.Popen(
        [exe, "--headless", "--bind", "127.0.0.1", "--port", str(port),
         "--window-size", "1600x1000", "--hide-welcome-screen"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    from rerun.experimental import ViewerClient

    client = None
    try:
        deadline = time.monotonic() + 60
        while True:  # the viewer takes a moment to listen: connecting fails until then
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
                break
            except Exception:
                if proc.poll() is not None or time.monotonic() > deadline:
                    err = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
                    pytest.fail(f"headless viewer did not come up (exit {proc.poll()}): {err}")
                time.sleep(0.3)
        yield client
    finally:
        # the `rerun` wrapper and the viewer binary it starts share the process group;
        # the headless binary outlives a SIGTERM to the group, so it is killed
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(3)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


@pytest.fixture(scope="module")
def demo_rrd(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    rrd = out / "tram-urban.rrd"
    rc = main(["replay", str(ROOT / "logs" / "tram-urban.mcap"), "--no-progress",
               "--rrd", str(rrd), "--report", str(out / "r.json")])
    assert rc == 0
    return rrd


def test_viewer_shows_every_view_with_its_data(viewer, demo_rrd):
    viewer.open(str(demo_rrd))
    deadline = time.monotonic() + 60
    while True:
        st = viewer.get_state()
        if not st.loading and st.recordings and st.recordings[0].timelines:
            break
        assert time.monotonic() < deadline, "the viewer did not finish loading the .rrd"
        time.sleep(0.3)
    # the cursor inside the 45 mm corrugation patch (chainage 1180–1260 m), paused
    viewer.set_time("chainage_mm", sequence=1_225_000, play_state="paused")
    views = {v.name: v for v in st.views}
    for prefix in EXPECTED:
        match = [v for n, v in views.items() if n.startswith(prefix)]
        assert len(match) == 1, f"view {prefix!r} not in the blueprint: {sorted(views)}"
        assert match[0].visible
        assert not [r for r in match[0].reports if r.severity == "error"], match[0].reports
    assert len(views) == len(EXPECTED)

    shares: dict[str, float] = {}
    deadline = time.monotonic() + 90
    while True:
        for prefix, least in EXPECTED.items():
            if shares.get(prefix, -1.0) > least:
                continue
            v = next(v for n, v in views.items() if n.startswith(prefix))
            shares[prefix] = _saturated_share(viewer.take_screenshot(v.view_id))
        missing = {p: s for p, s in shares.items() if s <= EXPECTED[p] and EXPECTED[p] > 0}
        if not missing or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    whole = viewer.take_screenshot()
    (ARTIFACTS / "viewer-tram-urban.png").write_bytes(whole)
    assert not missing, f"views without their data drawn (saturated-pixel share): {missing}"
    assert _saturated_share(whole) > 0.03  # not blank
