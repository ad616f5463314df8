"""The recorded runs (independent physics tier) give exactly their truth's findings.

``logs/mainline-fast`` has roughness near the ISO 3095 limit (−3 dB): the random
roughness there makes spectral peaks that persist over a few sections and closing
"dips" of 50–75 µm. Neither is corrugation or a weld; the envelope-persistence test
(``AnalysisSettings.corrugation.envelope_cv_max``) and the dip reference (2 m window, factor 2.5)
must reject them while every true patch and dip is still found. ``logs/tram-urban``
also has an out-of-round wheel (orders 1 and 3): the weak third harmonic must end up
in the wheel finding, not as rail corrugation.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from corrmeas.analysis import AnalysisSettings, CorrugationSettings, Profile, analyse
from corrmeas.analysis import synthetic as sy
from corrmeas.cli import main

LOGS = Path(__file__).resolve().parents[1] / "logs"


@pytest.fixture(scope="module", params=["mainline-fast", "tram-urban"])
def run(request, tmp_path_factory):
    name = request.param
    out = tmp_path_factory.mktemp(name)
    report = out / "r.json"
    rc = main(["replay", str(LOGS / f"{name}.mcap"), "--no-progress", "--rrd", str(out / "r.rrd"),
               "--report", str(report)])
    assert rc == 0
    truth = json.loads((LOGS / f"{name}.truth.json").read_text())
    return name, json.loads(report.read_text()), truth


def _overlaps(f, t, margin_m):
    lo, hi = sorted((f["start_m"], f["end_m"]))
    return hi >= t["chainage_start_m"] - margin_m and lo <= t["chainage_end_m"] + margin_m


def test_no_corrugation_outside_the_truth(run):
    _, report, truth = run
    true = [t for t in truth["features"] if t["kind"] == "corrugation"]
    for f in (f for f in report["findings"] if f["kind"] == "corrugation"):
        match = [t for t in true if t["rail"] == f["rail"] and _overlaps(f, t, 1.0)]
        assert match, f"spurious corrugation {f['rail']} {f['start_m']:.1f}–{f['end_m']:.1f} m " \
                      f"at {f['dominant_wavelength_m'] * 1e3:.0f} mm, {f['peak_to_peak_um']:.0f} µm"
        assert f["dominant_wavelength_m"] == pytest.approx(match[0]["wavelength_m"], rel=0.02)
    for t in true:  # and each true patch is found on every channel of its rail
        chans = {c["index"] for c in truth["channels"] if c["rail"] == t["rail"]}
        hit = {f["channel"] for f in report["findings"]
               if f["kind"] == "corrugation" and f["rail"] == t["rail"] and _overlaps(f, t, 1.0)}
        assert hit == chans, f"{t['field']} found on channels {sorted(hit)} of {sorted(chans)}"


def test_dips_are_exactly_the_truth(run):
    _, report, truth = run
    kinds = ("weld", "joint", "squat")
    true = [t for t in truth["features"] if t["kind"] in kinds]
    found = [f for f in report["findings"] if f["kind"] in kinds]
    for f in found:
        match = [t for t in true if t["rail"] == f["rail"]
                 and abs(f["chainage_m"] - t["chainage_m"]) < 0.3]
        assert match, f"spurious {f['kind']} {f['rail']} at {f['chainage_m']:.2f} m, " \
                      f"{f['depth_um']:.0f} µm"
        assert f["kind"] == match[0]["kind"]
        assert f["depth_um"] == pytest.approx(match[0]["depth_m"] * 1e6, rel=0.25)
    for t in true:
        assert any(f["rail"] == t["rail"] and abs(f["chainage_m"] - t["chainage_m"]) < 0.3
                   for f in found), f"{t['field']} not found"


def test_wheel_harmonics_are_the_wheels(run):
    name, report, truth = run
    wheel = [f for f in report["findings"] if f["kind"] == "wheel"]
    if truth["wheel"] is None or not truth["wheel"]["harmonics"]:
        assert wheel == []
        return
    orders = {h["order"] for h in truth["wheel"]["harmonics"]}
    assert wheel, f"{name}: no wheel finding"
    for f in wheel:
        assert 1 in f["harmonics"]
        assert set(f["harmonics"]) <= orders


@pytest.mark.parametrize("seed", range(6))
def test_random_roughness_is_not_corrugation(seed):
    """A rough rail (10 µm RMS, k^-2 from 5 mm to 3 m) with no corrugation in it."""
    n = 200_000
    h = sy.roughness(n, 1e-3, 10e-6, np.random.default_rng(100 + seed), longest_m=3.0)
    res = analyse(Profile.from_height(h))
    assert [f for f in res.findings if f.kind == "corrugation"] == []
    assert [f for f in res.findings if f.kind in ("weld", "joint", "squat")] == []


def test_growing_corrugation_on_rough_rail_is_one_patch():
    """Amplitude growing 3× along the patch: the trend is not taken for randomness."""
    n = 200_000
    dx = 1e-3
    x = np.arange(n) * dx
    h = sy.roughness(n, dx, 4e-6, np.random.default_rng(7), longest_m=3.0)
    inside = (x >= 50.0) & (x < 150.0)
    amp = np.where(inside, 10e-6 + 20e-6 * (x - 50.0) / 100.0, 0.0)
    h += amp * np.sin(2 * np.pi * x / 0.12)
    res = analyse(Profile.from_height(h))
    corr = [f for f in res.findings if f.kind == "corrugation"]
    assert len(corr) == 1
    assert corr[0].dominant_wavelength_m == pytest.approx(0.12, rel=0.02)
    assert corr[0].start_m == pytest.approx(50.0, abs=3.0)
    assert corr[0].end_m == pytest.approx(150.0, abs=3.0)


def test_persistence_threshold_is_what_decides():
    """The same rough profile: with the test disabled its roughness peaks come back."""
    n = 200_000
    found_any = False
    for seed in range(6):
        h = sy.roughness(n, 1e-3, 10e-6, np.random.default_rng(100 + seed), longest_m=3.0)
        loose = AnalysisSettings(corrugation=CorrugationSettings(envelope_cv_max=10.0))
        res = analyse(Profile.from_height(h), loose)
        found_any |= any(f.kind == "corrugation" for f in res.findings)
    assert found_any
