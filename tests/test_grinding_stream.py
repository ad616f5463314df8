"""Grinding stretches judged while the run streams = the grinding list of `corrmeas report`."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from corrmeas.analysis import Profile
from corrmeas.analysis.bands import band_traces
from corrmeas.cli import main
from corrmeas.standards.acceptance import StreamingAcceptance, _take, evaluate

ROOT = Path(__file__).resolve().parents[1]


def _fr(stretch):
    return tuple(None if np.isnan(v.over_fraction) else round(v.over_fraction, 12)
                 for v in stretch.verdicts)


@pytest.mark.parametrize("piece_m", [3.0, 37.0, 100.0, 251.0])
@pytest.mark.parametrize("sign", [1, -1])
def test_streamed_verdicts_equal_whole_trace(piece_m, sign):
    x = np.arange(400_000) * 1e-3
    h = np.where((x > 120) & (x < 135), 10e-6 * np.sin(2 * np.pi * x / 0.02), 0.0)
    h += np.where((x > 290) & (x < 330), 15e-6 * np.sin(2 * np.pi * x / 0.06), 0.0)
    whole = band_traces(Profile.from_height(h, chainage_start_m=5000.0, chainage_sign=sign))
    ref = evaluate(whole)
    acc = StreamingAcceptance(rail=whole.rail, channel=None)
    out = []
    for a in np.arange(0.0, 400.0, piece_m):
        out += acc.push(_take(whole, (whole.x_m >= a) & (whole.x_m < a + piece_m)))
    out += acc.finish()
    got = sorted((s.start_m, s.status, _fr(s))
                 for r in out for s in r.stretches)
    want = sorted((s.start_m, s.status, _fr(s))
                  for s in ref.stretches)
    assert got == want
    assert [s for s in got if s[1] == "fail"]  # the test has failing stretches to compare


def test_replay_report_grinding_matches_report_command(tmp_path):
    report = tmp_path / "t.json"
    profile = tmp_path / "t.parquet"
    rc = main(["replay", str(ROOT / "logs" / "tram-urban.mcap"), "--no-progress",
               "--rrd", str(tmp_path / "t.rrd"), "--report", str(report),
               "--profile", str(profile)])
    assert rc == 0
    streamed = json.loads(report.read_text())["grinding"]
    assert streamed, "tram-urban has corrugation over the Grassie limits: stretches expected"
    out = tmp_path / "g.csv"
    assert main(["report", str(report), "--profile", str(profile), "--grinding", str(out)]) == 0
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(streamed)
    for r, s in zip(rows, streamed, strict=True):
        assert (r["rail"], int(r["channel"]), r["worst_band"]) == (s["rail"], s["channel"],
                                                                    s["worst_band"])
        assert float(r["start_m"]) == pytest.approx(s["start_m"], abs=0.051)
        assert float(r["end_m"]) == pytest.approx(s["end_m"], abs=0.051)
        assert float(r["worst_value_um"]) == pytest.approx(s["worst_value_um"], rel=1e-3)
