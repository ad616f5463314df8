"""The simulator's frequency-locked input (``[[rail.<rail>.resonance]]``), the misstated
chainage (``[sim] chainage_error_m``) and the roughness seed, as both tiers see them."""

from __future__ import annotations

import numpy as np
import pytest
from test_sim_common import make

from corrmeas.errors import ConfigError
from firmware_sim.geometry import Resonance
from firmware_sim.truth import Truth
from firmware_sim.world import World

RES = {"start_m": 110.0, "end_m": 130.0, "frequency_hz": 350.0, "ptp_m": 30e-6,
       "taper_m": 1.0, "phase_deg": 0.0}


def _peak_wavelength(x, y):
    n = 1 << 20
    spec = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(y.size), n))
    nu = np.fft.rfftfreq(n, x[1] - x[0])
    k = int(np.argmax(spec[1:])) + 1
    a, b, g = np.log(spec[k - 1 : k + 2])
    return 1.0 / (nu[k] + 0.5 * (a - g) / (a - 2 * b + g) * (nu[1] - nu[0]))


def test_resonance_is_zero_as_geometry_and_a_tone_in_time():
    f = Resonance(200.0, 210.0, 350.0, 40e-6, 40e-6, taper_m=0.5, phase_rad=0.0)
    c = np.linspace(199.0, 211.0, 24001)
    assert np.all(f.evaluate(c) == 0.0)  # not rail geometry
    t = np.linspace(0.0, 0.6, c.size)  # 20 m/s over the patch
    y = f.evaluate_timed(c, t)
    assert np.all(y[(c < 200.0) | (c > 210.0)] == 0.0)
    inner = (c > 201.0) & (c < 209.0)
    assert np.ptp(y[inner]) == pytest.approx(40e-6, rel=1e-3)
    # phase locked to time: cos(2π·350·t) exactly inside the untapered part
    np.testing.assert_allclose(y[inner], 20e-6 * np.cos(2 * np.pi * 350.0 * t[inner]),
                               atol=1e-15)


@pytest.mark.parametrize("kmh", [40.0, 60.0, 80.0])
def test_both_tiers_see_the_resonance_at_wavelength_v_over_f(kmh):
    sc = make({"speed": {"initial_kmh": kmh}, "sim": {"duration_s": None, "length_m": 40.0},
               "rail": {"left": {"resonance": [RES]}}})
    w = World(sc)
    wheel = w.wheels[0]  # left rail
    s = np.arange(12.0, 28.0, 2e-4)  # travelled distance inside the span (110…130 m)
    ind = w.effective_geometry_at_travelled(wheel, s)  # what the independent tier gets
    lin = w.geometry_under(wheel, s + wheel.offset_m, s + wheel.offset_m)  # the linear tier
    np.testing.assert_allclose(lin, ind, atol=1e-15)
    v = kmh / 3.6
    assert _peak_wavelength(s, ind) == pytest.approx(v / 350.0, rel=1e-4)
    assert np.ptp(ind) == pytest.approx(30e-6, rel=1e-3)
    # not in the truth's rail geometry
    truth = Truth(w, "linear")
    assert np.all(truth.geometry("left", 100.0 + s, roughness=False) == 0.0)
    assert [f["kind"] for f in truth.features()] == ["resonance"]
    assert truth.features()[0]["frequency_hz"] == 350.0


def test_resonance_time_follows_a_speed_change():
    """Accelerating through the span: the local wavelength is v(t)/f, the phase 2π·f·t."""
    sc = make({"speed": {"initial_kmh": 36.0, "segment": [
                   {"kind": "accelerate", "speed_kmh": 72.0, "distance_m": 40.0}]},
               "sim": {"duration_s": None, "length_m": 40.0},
               "rail": {"left": {"resonance": [RES]}}})
    w = World(sc)
    s = np.linspace(12.0, 28.0, 20001)
    y = w.effective_geometry_at_travelled(w.wheels[0], s)
    t = np.array([sc.speed.time_at_distance(float(x)) for x in s])
    inner = (s > 12.0 + 1.0) & (s < 28.0 - 1.0)  # inside the tapers
    np.testing.assert_allclose(y[inner], 15e-6 * np.cos(2 * np.pi * 350.0 * t[inner]),
                               atol=1e-12)
    np.testing.assert_allclose(sc.speed.times_at_distance(s), t, rtol=0, atol=1e-12)


def test_chainage_error_moves_the_rail_not_the_stated_chainage():
    weld = {"chainage_m": 120.0, "length_m": 0.5, "depth_m": 2e-4}
    base = make({"rail": {"left": {"weld": [weld], "roughness": {"spectrum": "smooth"}}}})
    moved = make({"sim": {"chainage_error_m": 3.7},
                  "rail": {"left": {"weld": [weld], "roughness": {"spectrum": "smooth"}}}})
    w0, w1 = World(base), World(moved)
    s = np.arange(0.0, 25.0, 1e-3)
    y0 = w0.effective_geometry_at_travelled(w0.wheels[0], s)
    y1 = w1.effective_geometry_at_travelled(w1.wheels[0], s + 3.7)
    # the wheel meets at stated chainage c + 3.7 what it met at c without the error
    np.testing.assert_allclose(y1, y0, atol=1e-12)
    deepest = 100.0 + s[np.argmin(y1)] + 3.7
    assert deepest == pytest.approx(123.7, abs=0.02)  # stated chainage of the weld (± roughness)
    truth = Truth(w1, "linear").to_dict()
    assert truth["chainage_error_m"] == 3.7


def test_roughness_seed_makes_runs_with_other_seeds_share_the_rail():
    rough = {"spectrum": "smooth", "seed": 42}
    a = World(make({"sim": {"seed": 1}, "rail": {"left": {"roughness": rough}}}))
    b = World(make({"sim": {"seed": 2}, "rail": {"left": {"roughness": rough}}}))
    c = World(make({"sim": {"seed": 1}, "rail": {"left": {"roughness": {"spectrum": "smooth"}}}}))
    x = np.arange(100.0, 110.0, 1e-3)
    ya, yb, yc = (w.rails["left"].evaluate(x) for w in (a, b, c))
    np.testing.assert_array_equal(ya, yb)
    # the scenario seed gives another rail (slopes: the short waves, nearly white)
    assert abs(np.corrcoef(np.diff(ya), np.diff(yc))[0, 1]) < 0.05


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rail": {"left": {"resonance": [{**RES, "frequency_hz": 12000.0}]}}},
         "rail.left.resonance[0].frequency_hz = 12000 Hz is above 0.4·fs = 10240 Hz"),
        ({"rail": {"left": {"resonance": [{**RES, "frequency_hz": 0.0}]}}},
         "rail.left.resonance[0].frequency_hz must be > 0"),
        ({"rail": {"left": {"resonance": [{**RES, "wavelength_m": 0.05}]}}},
         "rail.left.resonance[0]: unknown key 'wavelength_m'"),
        ({"rail": {"left": {"resonance": [{k: v for k, v in RES.items() if k != "ptp_m"}]}}},
         "rail.left.resonance[0]: missing key 'ptp_m'"),
        ({"rail": {"left": {"resonance": [{**RES, "end_m": 100.0}]}}},
         "rail.left.resonance[0].end_m must be greater than start_m"),
        ({"rail": {"left": {"resonance": [RES], "weld": [
            {"chainage_m": 120.0, "length_m": 0.5, "depth_m": 2e-4}]}}},
         "overlaps rail.left.resonance[0]"),
        ({"sim": {"chainage_error_m": 2000.0}}, "sim.chainage_error_m must be <= 1000"),
        ({"rail": {"left": {"roughness": {"spectrum": "smooth", "seed": -1}}}},
         "rail.left.roughness.seed must be >= 0"),
    ],
)
def test_bad_resonance_and_error_keys_name_the_field(changes, message):
    with pytest.raises(ConfigError) as err:
        make(changes)
    assert message in str(err.value)
