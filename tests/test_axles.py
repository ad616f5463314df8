"""Cross-check between the axles of a rail: which channels found a finding."""

import json

import numpy as np
import pytest

from corrmeas.analysis.axles import seen_by
from corrmeas.analysis.model import Finding
from corrmeas.pipeline import Pipeline
from corrmeas.session import Outputs, Session
from firmware_sim.run import frames as sim_frames
from firmware_sim.scenario import parse_scenario


def _f(kind, a, b, lam=None, rail="left"):
    return Finding(rail, kind, a, b, (a + b) / 2, lam, None, None, None, 200.0, b - a, "low",
                   a, b)


def test_matching_rules():
    found = [
        (0, _f("corrugation", 100.0, 130.0, 0.060)),
        (2, _f("corrugation", 129.0, 160.0, 0.0628)),  # 4.7 % off, overlapping: same
        (2, _f("corrugation", 100.0, 130.0, 0.0640)),  # 6.7 % off: another component
        (0, _f("corrugation", 300.0, 310.0, 0.2)),
        (2, _f("corrugation", 310.5, 320.0, 0.2)),  # no overlap
        (0, _f("weld", 500.0, 500.6)),
        (2, _f("squat", 500.4, 500.5)),  # 0.15 m apart, kinds of one family
        (0, _f("joint", 700.0, 700.5)),
        (2, _f("weld", 700.9, 701.4)),  # 0.9 m apart
        (0, _f("wheel", 0.0, 900.0, 0.36)),
        (2, _f("wheel", 0.0, 900.0, 0.36)),  # each wheel its own
        (1, _f("corrugation", 100.0, 130.0, 0.060, rail="right")),  # other rail
    ]
    got = seen_by(found, {"left": (0, 2), "right": (1, 3)})
    assert got == [(0, 2), (0, 2), (2,), (0,), (2,), (0, 2), (0, 2), (0,), (2,), (0,), (2,),
                   (1,)]
    assert seen_by(found[:1], {"left": (0,)}) == [(0,)]


SCENARIO = """
[vehicle]
name = "two axles"
wheel_diameter_m = 0.92
tacho_pulses_per_rev = 1024
unsprung_mass_kg = 350.0
static_wheel_load_n = 73550.0
axle_spacing_m = 2.5
[daq]
sample_rate_hz = 25600
[[channel]]
index = 0
rail = "left"
axle = 1
[[channel]]
index = 2
rail = "left"
axle = 2
[track]
model = "seed-ballasted"
[run]
start_chainage_m = 1000.0
[sim]
seed = 3
length_m = 120.0
[speed]
initial_kmh = 60
[[speed.segment]]
kind = "cruise"
distance_m = 120.0
[rail.left.roughness]
spectrum = "smooth"
[sensor]
noise_rms_ms2 = 0.05
[[rail.left.corrugation]]
start_m = 1020.0
end_m = 1050.0
wavelength_m = 0.05
ptp_m = 40e-6
taper_m = 0.25
[[rail.left.weld]]
chainage_m = 1070.0
length_m = 0.6
depth_m = 300e-6
"""


def test_both_axles_of_a_rail_find_its_corrugation_and_weld(tmp_path):
    """Two axles 2.5 m apart on one rail, simulated: each channel finds the patch and
    the weld at the same chainage, the report lists both channels for each, and the
    summary counts them as found by another axle of their rail."""
    sc = parse_scenario(SCENARIO, where="two-axle test")
    fr = sim_frames(sc)
    report = tmp_path / "r.json"
    s = Session(sc.config, Outputs(report=report), source="two axles")
    for i in range(0, fr.size, 16384):
        s.feed(fr[i : i + 16384])
    summary = s.close()
    doc = json.loads(report.read_text())
    rail = [f for f in doc["findings"] if f["kind"] != "wheel"]
    # the weld (0.6 m, 300 µm) is a dip of the weld/joint family on this tier
    family = {"corrugation": "corrugation", "weld": "dip", "joint": "dip", "squat": "dip"}
    assert sorted((family[f["kind"]], f["channel"]) for f in rail) == [
        ("corrugation", 0), ("corrugation", 2), ("dip", 0), ("dip", 2)]
    for f in rail:
        assert f["seen_by_channels"] == [0, 2]
    corr = [f for f in rail if f["kind"] == "corrugation"]
    assert corr[0]["start_m"] == pytest.approx(corr[1]["start_m"], abs=0.2)
    dip = next(f["kind"] for f in rail if family[f["kind"]] == "dip")
    assert summary.findings_confirmed == {"corrugation": 2, dip: 2}
    assert doc["summary"]["findings_confirmed"] == {"corrugation": 2, dip: 2}
    assert f"also found by another axle of their rail: corrugation 2, {dip} 2" in (
        summary.paragraph())


def test_the_axles_of_a_rail_share_the_section_grid():
    """Each channel's sections start at multiples of the 5 m hop of its path (the place
    on the rail), whatever its first sample: the two axles (2.5 m apart, i.e. half a
    hop) analyse the same stretches of rail. Counted from each channel's own first
    sample, they would be 2.5 m apart."""
    sc = parse_scenario(SCENARIO, where="two-axle test")
    fr = sim_frames(sc)
    p = Pipeline(sc.config)
    starts: dict[int, list[float]] = {0: [], 2: []}
    results = [p.push(fr[i : i + 16384]) for i in range(0, fr.size, 16384)] + [p.finish()]
    for r in results:
        for ch, sec in r.sections:
            if sec.valid:
                starts[ch].append(sec.path_start_m)
    assert len(starts[0]) >= 15
    assert starts[0] == pytest.approx(starts[2], abs=1e-9)
    hops = np.asarray(starts[0]) / 5.0
    assert np.abs(hops - np.round(hops)).max() < 1e-9
