"""Live sessions analyse in a worker thread: the results equal the inline analysis."""

import json
from pathlib import Path

import numpy as np

from corrmeas.config import parse_config
from corrmeas.protocol.logformat import load_run
from corrmeas.session import Outputs, Session

ROOT = Path(__file__).resolve().parents[1]


def _run(tmp_path, threaded, name):
    run = load_run(ROOT / "logs" / "tram-urban.mcap")
    cfg = parse_config(run.info.config_toml)
    report = tmp_path / f"{name}.json"
    s = Session(cfg, Outputs(report=report, analysis_thread=threaded), source=name)
    frames = run.frames
    for i in range(0, frames.size, 777):  # small batches, as from a bus
        s.feed(frames[i : i + 777])
    s.close()
    return json.loads(report.read_text())


def test_threaded_analysis_gives_the_inline_results(tmp_path):
    inline = _run(tmp_path, False, "inline")
    threaded = _run(tmp_path, True, "threaded")
    assert inline["findings"], "the demo run has findings to compare"
    assert threaded["findings"] == inline["findings"]
    assert threaded["grinding"] == inline["grinding"]
    for key in ("frames", "channels", "distance_m", "irregularities"):
        assert threaded["summary"][key] == inline["summary"][key]
    assert np.isfinite(threaded["summary"]["distance_m"])
