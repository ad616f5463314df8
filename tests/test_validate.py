"""corrmeas validate: a run against a trolley's record of the simulator's true rail.

The run is the shipped log ``logs/mainline-fast.mcap`` (firmware_sim's independent
tier), replayed once per module; the reference is the scenario's true geometry sampled
by :mod:`firmware_sim.trolley` (its own steps, noise, a chainage offset and a scale
error), never the measurement's model run backwards.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from corrmeas.analysis.profile import Profile
from corrmeas.cli import main
from corrmeas.dynamics.discrete import support_table
from corrmeas.errors import ConfigError, LogFormatError
from corrmeas.offline import replay
from corrmeas.reporting.inputs import read_profiles
from corrmeas.runs.refalign import increasing
from corrmeas.runs.trends import TrendSettings, align
from corrmeas.runs.validate import validate
from corrmeas.sinks.profile import read_roughness_label
from corrmeas.sources.files import open_recording
from firmware_sim.scenario import parse_scenario
from firmware_sim.trolley import Trolley, trolley_record, write_trolley_csv
from firmware_sim.truth import Truth
from firmware_sim.world import World

LOGS = Path(__file__).resolve().parent.parent / "logs"
RUN = LOGS / "mainline-fast.mcap"
SHIPPED = LOGS / "mainline-fast.reference.csv.gz"


@pytest.fixture(scope="module")
def truth() -> Truth:
    text = (LOGS / "mainline-fast.toml").read_text(encoding="utf-8")
    return Truth(World(parse_scenario(text, where="mainline-fast.toml")), "independent")


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """The log replayed with its own configuration: (left rail profile, Parquet export)."""
    d = tmp_path_factory.mktemp("validate")
    res = replay(RUN, profile=d / "mf.parquet", keep_profiles=True)
    left = next(c.profile for c in res.profiles() if c.channel == 0)
    return left, d / "mf.parquet"


def _reference(truth: Truth, start_m: float, length_m: float, t: Trolley,
               rail: str = "left") -> tuple[Profile, float]:
    x, h, _ = trolley_record(truth, rail, start_m, length_m, t)
    return Profile.from_height(h, rail=rail, dx_m=t.dx_m, x0_m=float(x[0])), float(x[0])


def _run_error_m(run: Profile, truth: Truth, at_m: float) -> float:
    """The run's own chainage error at ``at_m`` (its odometer's): the untouched truth over
    5 m aligned against it by compare's correlation."""
    c = at_m + np.arange(5000) * 1e-3
    piece = Profile.from_height(truth.geometry("left", c), dx_m=1e-3, x0_m=at_m)
    a = align({0: piece}, {0: increasing(run)}, TrendSettings(max_lag_m=0.5, min_overlap_m=3.0))
    return a.offset_m


@pytest.mark.parametrize("dx_m", [0.001, 0.002])
def test_finds_offset_and_scale_and_passes(replayed, truth, dx_m):
    run, path = replayed
    t = Trolley(dx_m=dx_m, offset_m=4.1, scale_error=0.003, noise_rms_m=0.5e-6, seed=7)
    ref, x0 = _reference(truth, 41050.0, 150.0, t)
    # the run's 1/3-octave levels with the sleeper-passing modulation its label states
    # taken out, as every output of the run shows them
    support = support_table(read_roughness_label(path))
    assert support is not None
    v = validate(run, ref, support=support)
    expected_offset = 41050.0 + _run_error_m(run, truth, 41050.0) - x0
    assert abs(v.alignment.offset_m - expected_offset) < 1e-3
    assert abs(v.alignment.scale * 1.003 - 1.0) < 5e-4
    assert v.alignment.correlation > 0.9
    assert v.common_length_m > 145.0
    assert v.verdict == "pass"
    judged = [b for b in v.bands if b.allowed_m is not None]
    assert [b.band for b in judged] == ["10-30mm", "30-100mm", "100-300mm"]
    assert all(b.ok for b in judged)
    assert all(b.coherence > 0.8 for b in judged)
    mid = [t3 for t3 in v.third_octave if 0.02 <= t3.wavelength_m <= 0.315]
    assert max(abs(t3.diff_db) for t3 in mid) < 1.0


def test_wrong_track_model_fails_with_the_band_figures(replayed, truth, tmp_path):
    cfg = open_recording(RUN).config_toml
    assert cfg
    assert 'model = "seed-ballasted"' in cfg
    wrong = tmp_path / "nikex.toml"
    wrong.write_text(cfg.replace('model = "seed-ballasted"', 'model = "nikex"'))
    res = replay(RUN, wrong, keep_profiles=True)
    run = next(c.profile for c in res.profiles() if c.channel == 0)
    ref, _ = _reference(truth, 41050.0, 150.0, Trolley())
    v = validate(run, ref)
    assert v.verdict == "fail"
    by = {b.band: b for b in v.bands}
    assert by["100-300mm"].ok is False
    assert by["100-300mm"].rms_run_m > 3.0 * by["100-300mm"].rms_ref_m
    assert by["100-300mm"].diff_m > 2e-6
    assert by["30-100mm"].ok is False
    # the shapes still agree (coherence), the amplitudes do not: the transfer function
    assert by["100-300mm"].coherence > 0.9
    # and the right model passes the same reference
    assert validate(replayed[0], ref).verdict == "pass"


def test_reference_from_another_stretch_is_refused(replayed, truth):
    run, _ = replayed
    # the true rail of 41300 m onwards, stated as if it were 41003 m onwards
    ref, _ = _reference(truth, 41300.0, 100.0, Trolley(offset_m=-297.0))
    with pytest.raises(ConfigError, match="no clear correlation peak"):
        validate(run, ref)


def test_coarse_spacing_and_short_stretch_are_refused(replayed, truth):
    run, _ = replayed
    coarse, _ = _reference(truth, 41050.0, 50.0, Trolley(dx_m=0.005))
    with pytest.raises(ConfigError, match="5 mm is too coarse for the 10-30mm band"):
        validate(run, coarse)
    short, _ = _reference(truth, 41050.0, 8.0, Trolley())
    with pytest.raises(ConfigError, match="too short for the 300-1000mm band"):
        validate(run, short)
    ref, _ = _reference(truth, 41050.0, 60.0, Trolley())
    with pytest.raises(ConfigError, match=r"common stretch is 5\.0 m, too short"):
        validate(run, ref, from_m=41060.0, to_m=41065.0)


def test_cli_on_the_shipped_log_and_reference(replayed, tmp_path, capsys):
    _, parquet = replayed
    js, cs, png = tmp_path / "v.json", tmp_path / "v.csv", tmp_path / "v.png"
    code = main(["validate", str(parquet), "--reference", str(SHIPPED), "--json", str(js),
                 "--csv", str(cs), "--plot", str(png), "--tolerance-um", "300-1000mm=5"])
    text = capsys.readouterr().out
    assert code == 0
    assert "verdict: PASS" in text
    doc = json.loads(js.read_text())
    for key in ("offset_m", "scale", "correlation", "common_length_m", "bands",
                "third_octave", "verdict"):
        assert key in doc
    assert doc["verdict"] == "pass"
    # made with a 3.216 m offset (the trolley's start on its 2 mm grid), 0.3 % long
    assert doc["offset_m"] == pytest.approx(-3.216, abs=0.003)
    assert doc["scale"] == pytest.approx(1 / 1.003, rel=5e-4)
    assert [b["band"] for b in doc["bands"]] == ["10-30mm", "30-100mm", "100-300mm",
                                                "300-1000mm"]
    assert [b["allowed_um"] for b in doc["bands"]] == [1.0, 1.0, 2.0, 5.0]
    for b in doc["bands"]:
        assert set(b) >= {"band", "rms_run_um", "rms_ref_um", "diff_um", "allowed_um", "ok"}
        assert b["ok"] is True
    assert {"wavelength_m", "level_run_db", "level_ref_db", "diff_db",
            "support_excess_db"} <= set(doc["third_octave"][0])
    # at 114 km/h the pinned–pinned region (1.25 kHz) is the 25 mm band: its excess is out
    by_band = {round(t["wavelength_m"] * 1e3, 1): t for t in doc["third_octave"]}
    assert by_band[25.0]["support_excess_db"] == pytest.approx(1.2, abs=0.15)
    assert abs(by_band[25.0]["diff_db"]) < 0.5
    marked = [line.split()[0] for line in text.splitlines() if "support-modulated" in line]
    assert "25.0" in marked
    assert "50.0" not in marked
    rows = cs.read_text().splitlines()
    assert rows[0].startswith("table,band,wavelength_m,rms_run_um")
    assert sum(r.startswith("band,") for r in rows) == 4
    assert sum(r.startswith("third_octave,") for r in rows) == len(doc["third_octave"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_refusal_is_one_line_exit_2(replayed, truth, tmp_path, capsys):
    _, parquet = replayed
    x, h, _ = trolley_record(truth, "left", 41300.0, 60.0, Trolley(offset_m=-297.0))
    other = tmp_path / "other.csv"
    write_trolley_csv(other, x, h, "another stretch")
    code = main(["validate", str(parquet), "--reference", str(other)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1
    assert "no clear correlation peak" in err[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("pos,z\n0,1\n0.001,2\n0.002,3\n")
    assert main(["validate", str(parquet), "--reference", str(bad)]) == 2
    assert "names no position column" in capsys.readouterr().err


# --------------------------------------------------------------------------- CSV reader


@pytest.mark.parametrize(("header", "x_scale", "h_scale"), [
    ("distance_m,height_um", 1.0, 1e-6),
    ("Chainage [m];Height (µm)", 1.0, 1e-6),
    ("chainage_mm\theight_m", 1e-3, 1.0),
    ("index,distance_mm,displacement_um", 1e-3, 1e-6),
])
def test_csv_reader_takes_units_from_the_header(tmp_path, header, x_scale, h_scale):
    sep = ";" if ";" in header else ("\t" if "\t" in header else ",")
    lead = ["7"] if header.startswith("index") else []
    rows = [sep.join([*lead, repr(1000.0 + i * 0.002 / x_scale), repr(3e-6 * i / h_scale)])
            for i in range(100)]
    p = tmp_path / "r.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    (c,) = read_profiles(p)
    assert c.profile.dx_m == pytest.approx(0.002)
    assert c.profile.height_m[10] == pytest.approx(30e-6)


def test_csv_reader_gzip_reversed_and_refusals(tmp_path):
    p = tmp_path / "r.csv.gz"
    rows = [f"{10.0 - i * 0.001:.3f},{i}" for i in range(50)]  # against the chainage
    with gzip.open(p, "wt") as f:
        f.write("chainage_m,height_um\n" + "\n".join(rows) + "\n")
    (c,) = read_profiles(p)
    assert c.profile.x0_m == pytest.approx(9.951)
    assert c.profile.height_m[0] == pytest.approx(49e-6)
    assert c.profile.height_m[-1] == 0.0
    bad = tmp_path / "b.csv"
    bad.write_text("distance_m,z_um\n0,1\n0.001,2\n0.002,3\n")
    with pytest.raises(LogFormatError, match=r"'distance_m', 'z_um' names no height column"):
        read_profiles(bad)
    bad.write_text("distance_m,height_um,height_mm\n0,1,1\n0.001,2,2\n0.002,3,3\n")
    with pytest.raises(LogFormatError, match="more than one"):
        read_profiles(bad)


def test_cli_distance_from_the_trolley_start(replayed, truth, tmp_path, capsys):
    _, parquet = replayed
    t = Trolley(offset_m=0.0, scale_error=-0.002)
    x, h, _ = trolley_record(truth, "left", 41080.0, 40.0, t)
    p = tmp_path / "trolley.csv"
    rows = "".join(f"{(xv - x[0]) * 1e3:.1f}\t{hv * 1e6:.3f}\n"
                   for xv, hv in zip(x, h, strict=True))
    p.write_text("distance [mm]\theight [µm]\n" + rows)
    js = tmp_path / "v.json"
    # its distance from 0: outside the run's chainage unless the start is given
    assert main(["validate", str(parquet), "--reference", str(p)]) == 2
    assert "give --ref-start-m" in capsys.readouterr().err
    assert main(["validate", str(parquet), "--reference", str(p), "--ref-start-m", "41078",
                 "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert doc["anchor_m"] == pytest.approx(41078.0)
    assert doc["offset_m"] == pytest.approx(2.0, abs=0.005)  # 41080 true vs 41078 stated
    assert doc["scale"] == pytest.approx(1 / 0.998, rel=5e-4)
    assert doc["verdict"] == "pass"
    assert main(["validate", str(parquet), "--reference", str(p), "--vehicle", "v.toml"]) == 2
    assert "--vehicle replays a recorded run" in capsys.readouterr().err


def test_roughness_takes_the_support_modulation_out_and_says_so(replayed, capsys):
    """`corrmeas roughness` on the run's profile: the levels with the modulation excess its
    label states taken out (at the stretch's median speed), marked per band."""
    _, parquet = replayed
    label = read_roughness_label(parquet)["support_modulation"]
    assert label["spacing_m"] == 0.6
    assert label["pinned_pinned_hz"] == pytest.approx(1254.6, abs=0.1)
    assert main(["roughness", str(parquet), "--channel", "0"]) == 0
    text = capsys.readouterr().out
    row = next(line for line in text.splitlines() if line.strip().startswith("25 "))
    assert "support-modulated" in row
    excess = float(row.split("support-modulated:")[1].split()[0])
    assert 0.9 < excess < 1.5
    assert "the sleepers' passing (pinned–pinned 1254.6 Hz)" in text
    assert "support-modulated" not in next(line for line in text.splitlines()
                                          if line.strip().startswith("50 "))
