"""``corrmeas roughness`` and ``corrmeas report`` through their parsers and entry points."""

import argparse
import csv
import io
import json
import re

import numpy as np
import pytest

from corrmeas.analysis import synthetic as sy
from corrmeas.errors import ConfigError, CorrmeasError, LogFormatError
from corrmeas.reporting.cli import add_report_parser, add_roughness_parser
from corrmeas.reporting.inputs import read_profiles, resolve_run

DX = 1e-3


def _run(argv):
    """Parse like ``corrmeas`` would once wired; return (exit code, stdout)."""
    p = argparse.ArgumentParser(prog="corrmeas")
    sub = p.add_subparsers(dest="command", required=True)
    add_roughness_parser(sub)
    add_report_parser(sub)
    args = p.parse_args(argv)
    out = io.StringIO()
    return args.func(args, out), out.getvalue()


def _write_parquet(path, channels, dx=DX, chainage_start=1000.0, missing=()):
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {k: [] for k in ("channel", "rail", "index", "chainage_m", "height_m", "speed_ms")}
    for ch, (rail, h) in channels.items():
        idx = np.arange(h.size)
        keep = np.ones(h.size, dtype=bool)
        for a, b in missing:
            keep &= ~((idx >= a) & (idx < b))
        k = int(keep.sum())
        cols["channel"].append(np.full(k, ch, np.int8))
        cols["rail"].append(np.full(k, rail))
        cols["index"].append(idx[keep])
        cols["chainage_m"].append(chainage_start + idx[keep] * dx)
        cols["height_m"].append(h[keep])
        cols["speed_ms"].append(np.full(k, 20.0, np.float32))
    schema = pa.schema(
        [("channel", pa.int8()), ("rail", pa.string()), ("index", pa.int64()),
         ("chainage_m", pa.float64()), ("height_m", pa.float64()), ("speed_ms", pa.float32())],
        metadata={"dx_m": repr(dx), "chainage_start_m": repr(chainage_start),
                  "chainage_sign": "1", "height_unit": "m"},
    )
    table = pa.table({k: np.concatenate(v) for k, v in cols.items()}, schema=schema)
    pq.write_table(table, str(path))


# --------------------------------------------------------------------------- roughness


def test_roughness_csv_has_exactly_the_columns(tmp_path):
    x = np.arange(30_000) * DX
    h_um = 10.0 * np.sin(2 * np.pi * x / 0.05)
    src = tmp_path / "p.csv"
    src.write_text("distance_m,height_um\n" + "".join(f"{a:.3f},{b:.6f}\n"
                                                     for a, b in zip(x, h_um, strict=True)))
    out = tmp_path / "levels.csv"
    code, text = _run(["roughness", str(src), "--csv", str(out)])
    assert code == 0
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["wavelength_m", "level_db", "limit_db", "exceedance_db",
                       "support_excess_db"]
    body = {r[0]: r[1:] for r in rows[1:]}
    assert list(body)[:3] == ["0.25", "0.2", "0.16"]
    assert list(body)[-1] == "0.0025"
    assert body["0.05"][0] == "16.99"  # 20·lg(10/√2)
    assert body["0.05"][1:] == ["-1.10", "18.09", "0.00"]  # a CSV states no supports
    assert body["0.0025"][1:] == ["", "", "0.00"]  # no ISO 3095 limit there
    assert "max exceedance +18.1 dB at 50 mm: above the ISO 3095 limit" in text
    assert "0 spike(s) removed" in text


def test_roughness_of_a_two_channel_parquet(tmp_path):
    rng = np.random.default_rng(1)
    n = 20_000
    src = tmp_path / "run.parquet"
    _write_parquet(src, {0: ("left", sy.roughness(n, DX, 2e-6, rng)),
                         1: ("right", sy.sine(n, DX, 0.02, 5e-6))}, missing=[(5000, 5100)])
    code, text = _run(["roughness", str(src), "--segment-m", "2"])
    assert code == 0
    assert "left rail (ch0)" in text
    assert "right rail (ch1)" in text
    assert "19.9 m in 17 segments of 2 m" in text  # ch0: 5 m (4) + 14.9 m (13) runs
    out = tmp_path / "r.csv"
    _run(["roughness", str(src), "--channel", "1", "--csv", str(out), "--segment-m", "2"])
    rows = list(csv.reader(out.open()))
    assert rows[1][0] == "0.5"  # a quarter of 2 m
    one = rows
    # without --channel: one file, one row set per channel, channel and rail first
    code, text = _run(["roughness", str(src), "--csv", str(out), "--overwrite",
                       "--segment-m", "2"])
    assert code == 0
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["channel", "rail", "wavelength_m", "level_db", "limit_db",
                       "exceedance_db", "support_excess_db"]
    assert {(r[0], r[1]) for r in rows[1:]} == {("0", "left"), ("1", "right")}
    ch1 = [r[2:] for r in rows[1:] if r[0] == "1"]
    assert ch1 == one[1:]  # the same levels as with --channel 1
    ch0 = [r[2:] for r in rows[1:] if r[0] == "0"]
    assert len(ch0) == len(ch1)
    assert ch0 != ch1
    # the 20 mm sine of ch1 is its loudest band
    assert max(ch1, key=lambda r: float(r[1] or "-inf"))[0] == "0.02"
    with pytest.raises(ConfigError, match=r"no channel 5 \(channels: 0, 1\)"):
        _run(["roughness", str(src), "--channel", "5"])


def test_parquet_profile_grid_and_gaps(tmp_path):
    src = tmp_path / "run.parquet"
    h = np.arange(1000) * 1e-6
    _write_parquet(src, {3: ("right", h)}, missing=[(100, 110)])
    (c,) = read_profiles(src)
    assert c.channel == 3
    assert c.rail == "right"
    assert c.profile.n_samples == 1000
    assert not c.profile.usable[100:110].any()
    assert c.profile.usable.sum() == 990
    assert float(c.profile.chainage_at(c.profile.x_m()[500])) == pytest.approx(1000.5)


@pytest.mark.parametrize(
    ("text", "error", "message"),
    [
        ("0.000,1\n0.001,2\n0.002,3\n0.0033,4\n0.004,5\n", LogFormatError, "off the"),
        ("0.000,1\n0.002,2\n0.001,3\n", LogFormatError, "does not increase"),
        ("distance_m,height_um\n0,1\nx,2\n", LogFormatError, "expected numbers in columns"),
        ("d,h\n0,1\n0.001,2\n0.002,3\n", LogFormatError, "names no position column"),
        ("0,1\n", LogFormatError, "fewer than 3"),
        # no numpy repr in the message, and the likely slip named
        ("0.005,0.000\n0.004,0.001\n0.003,0.002\n0.006,0.003\n", LogFormatError,
         r"does not increase after 0\.005 m \(data row 2\); without a header column 1 "
         "must be the distance in m and column 2 the height in µm — are they swapped\\?"),
        # four columns and no header: which is which? refused, not read as the first two
        ("0.000,1,2,3\n0.001,2,3,4\n0.002,3,4,5\n", LogFormatError,
         r"p\.csv:1: 4 columns and no header: name them in a header row"),
    ],
)
def test_bad_csv_profiles_name_the_problem(tmp_path, text, error, message):
    src = tmp_path / "p.csv"
    src.write_text(text)
    with pytest.raises(error, match=message):
        _run(["roughness", str(src)])


def test_roughness_argument_errors(tmp_path):
    src = tmp_path / "p.csv"
    src.write_text("".join(f"{i * 1e-3:.3f},0\n" for i in range(3000)))
    with pytest.raises(ConfigError, match="applies to a Parquet profile"):
        _run(["roughness", str(src), "--channel", "0"])
    with pytest.raises(ConfigError, match="segment"):
        _run(["roughness", str(src), "--segment-m", "0.5"])
    with pytest.raises(SystemExit) as exc:
        _run(["roughness", str(src), "--segment-m", "0"])
    assert exc.value.code == 2
    with pytest.raises(ConfigError, match="does not exist"):
        _run(["roughness", str(tmp_path / "nope.parquet")])


# --------------------------------------------------------------------------- report


@pytest.fixture(scope="module")
def replay_outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    n = 300_000
    rng = np.random.default_rng(6)
    left = sy.roughness(n, DX, 1e-6, rng) + sy.corrugation_patch(n, DX, 120, 160, 0.05, 40e-6)
    x = np.arange(n) * DX
    left -= np.interp(x, [249.8, 250.0, 250.3], [0, 3e-4, 0])
    right = sy.roughness(n, DX, 1e-6, rng)
    _write_parquet(d / "t9.parquet", {0: ("left", left), 1: ("right", right)})
    findings = [
        {"rail": "left", "kind": "corrugation", "start_m": 1120.0, "end_m": 1160.0,
         "chainage_m": 1140.0, "dominant_wavelength_m": 0.05, "band": "30-100mm",
         "peak_to_peak_um": 40.0, "rms_um": 14.1, "depth_um": None, "length_m": 40.0,
         "severity": "high", "speed_ms": 20.0, "channel": 0},
        {"rail": "left", "kind": "weld", "start_m": 1249.75, "end_m": 1250.35,
         "chainage_m": 1250.0, "dominant_wavelength_m": None, "band": None,
         "peak_to_peak_um": None, "rms_um": None, "depth_um": 300.0, "length_m": 0.6,
         "severity": "high", "speed_ms": 20.0, "channel": 0},
        {"rail": "right", "kind": "corrugation", "start_m": 1300.0, "end_m": 1330.0,
         "chainage_m": 1315.0, "dominant_wavelength_m": 0.02, "band": "10-30mm",
         "peak_to_peak_um": 12.0, "rms_um": 4.2, "depth_um": None, "length_m": 30.0,
         "severity": "medium", "speed_ms": 20.0, "channel": 3},
    ]
    (d / "t9.report.json").write_text(json.dumps(
        {"findings": findings, "summary": {"source": "t9.mcap", "distance_m": 300.0}}))
    return d


def test_report_from_a_run_name_writes_grinding_csv_and_html(replay_outputs, monkeypatch):
    monkeypatch.chdir(replay_outputs)
    code, text = _run(["report", "t9.mcap", "--grinding", "g.csv", "--html", "r.html",
                       "--impact-speed", "30"])
    assert code == 0
    assert "report t9.report.json, profile t9.parquet" in text
    rows = list(csv.DictReader((replay_outputs / "g.csv").open(newline="")))
    assert [(r["rail"], r["channel"], r["worst_band"], r["source"]) for r in rows] == [
        ("left", "0", "30-100mm", "profile"),
        ("right", "3", "10-30mm", "findings"),  # channel 3 has no profile
    ]
    assert float(rows[0]["start_m"]) == pytest.approx(1119.3, abs=0.6)
    assert float(rows[0]["end_m"]) == pytest.approx(1160.7, abs=0.6)
    assert rows[0]["wavelength_m"] == "0.0500"
    page = (replay_outputs / "r.html").read_text(encoding="utf-8")
    assert "http://" not in page
    assert "https://" not in page
    assert page.count('src="data:image/png;base64,') == 2 * 2 + 1  # p-p + RMS per rail
    assert "<td>108" in page  # v 30 m/s = 108 km/h in the defects table


def test_report_prints_the_list_without_outputs(replay_outputs):
    code, text = _run(["report", str(replay_outputs / "t9.report.json"), "--criteria",
                       "grassie-ptp", "--stretch-m", "50"])
    assert code == 0
    assert "grassie-ptp" in text
    assert "of 50 m" in text
    # no --profile: findings only
    assert "left rail 1 stretch(es), 40.0 m; right rail 1 stretch(es), 30.0 m" in text
    assert "from findings, no profile" in text


def test_report_run_resolution_and_errors(replay_outputs, tmp_path, monkeypatch):
    assert resolve_run(str(replay_outputs / "t9.blf"), None) == (
        replay_outputs / "t9.report.json", replay_outputs / "t9.parquet")
    assert resolve_run(str(replay_outputs / "t9.parquet"), None) == (
        None, replay_outputs / "t9.parquet")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"no replay outputs for t1\.mcap"):
        _run(["report", "t1.mcap"])
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(LogFormatError, match="not a JSON report"):
        _run(["report", str(bad)])
    bad.write_text(json.dumps({"findings": [{"rail": "left"}]}))
    with pytest.raises(LogFormatError, match=r"findings\[0\]: missing '"):
        _run(["report", str(bad)])
    with pytest.raises(CorrmeasError):
        _run(["report", str(replay_outputs / "t9.report.json"), "--criteria", "nope"])


def test_roughness_over_a_chainage_range_and_per_section(replay_outputs):
    """--from-m/--to-m limit the spectrum to a stretch; --section-m gives one per section:
    the 50 mm corrugation at 1120-1160 m stands out from its neighbours."""
    src = str(replay_outputs / "t9.parquet")
    code, text = _run(["roughness", src, "--channel", "0", "--from-m", "1100", "--to-m",
                       "1180", "--section-m", "20"])
    assert code == 0
    assert "left rail (ch0), chainage 1100.0–1180.0 m" in text
    rows = [line.split() for line in text.splitlines()
            if re.match(r"^\s+1[01]\d0\.0\s", line)]
    assert [r[0] for r in rows] == ["1100.0", "1120.0", "1140.0", "1160.0"]
    exceed = {r[0]: float(r[3]) for r in rows}
    assert exceed["1120.0"] > exceed["1100.0"] + 10.0
    assert exceed["1140.0"] > exceed["1160.0"] + 10.0
    with pytest.raises(ConfigError, match="has no geometry between chainage 5000"):
        _run(["roughness", src, "--channel", "0", "--from-m", "5000", "--to-m", "5100"])
    with pytest.raises(ConfigError, match=r"--to-m \(1000\) must be greater"):
        _run(["roughness", src, "--from-m", "1100", "--to-m", "1000"])
