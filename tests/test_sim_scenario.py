"""Scenario files: every bad input is one ConfigError naming the field; examples load."""

from __future__ import annotations

import datetime as dt
import tomllib

import numpy as np
import pytest
from test_sim_common import make, scenario_text

from corrmeas.config import parse_config
from corrmeas.errors import ConfigError
from firmware_sim.scenario import (
    CONFIG_TABLES,
    default_physics,
    example,
    list_examples,
    load_scenario,
    parse_scenario,
)

WELD = {"chainage_m": 120.0, "length_m": 0.5, "depth_m": 2e-4}


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"foo": {"a": 1}}, "unknown table or key 'foo'"),
        ({"sim": {"seed": None}}, "sim: missing key 'seed'"),
        ({"sim": {"sed": 1}}, "sim: unknown key 'sed'"),
        ({"sim": {"duration_s": "long"}}, "sim.duration_s must be a number, got str"),
        ({"sim": {"length_m": 10.0}}, "sim: give only one of duration_s, length_m"),
        ({"sim": {"oversample": 3}}, "sim.oversample must be 1, 2 or 4"),
        ({"sim": {"start_time": dt.datetime(2024, 1, 1)}}, "sim.start_time needs a UTC offset"),
        ({"speed": {"initial_kmh": -1.0}}, "speed.initial_kmh must be >= 0, got -1.0"),
        (
            {"speed": {"segment": [{"kind": "accelerate", "speed_kmh": -5.0, "duration_s": 2.0}]}},
            "speed.segment[0].speed_kmh must be >= 0, got -5.0",
        ),
        (
            {"speed": {"segment": [{"kind": "brake", "speed_kmh": 90.0, "duration_s": 2.0}]}},
            "speed.segment[0]: brake to 90 km/h from 72 km/h does not slow down",
        ),
        (
            {"speed": {"segment": [{"kind": "stop", "duration_s": 2.0}]}},
            "speed.segment[0]: stop needs the vehicle at standstill",
        ),
        (
            {"speed": {"segment": [{"kind": "cruise", "duration_s": 1.0, "distance_m": 5.0}]}},
            "speed.segment[0]: give only one of duration_s, distance_m",
        ),
        (
            {"speed": {"segment": [{"kind": "warp", "duration_s": 1.0}]}},
            "speed.segment[0].kind must be one of accelerate, cruise, brake, stop",
        ),
        (
            {"sim": {"duration_s": None, "length_m": 500.0}, "speed": {
                "segment": [{"kind": "brake", "speed_kmh": 0.0, "distance_m": 40.0}]}},
            "sim.length_m = 500 m is never reached",
        ),
        ({"vehicle": {"wheel_diameter_m": None}}, "vehicle: missing key 'wheel_diameter_m'"),
        ({"channel": [{"index": 9, "rail": "left"}]}, "channel[0].index must be 0..7"),
        ({"daq": {"sample_rate_hz": 25600.5}}, "daq.sample_rate_hz must be a whole number"),
        (
            {"rail": {"left": {"weld": [WELD], "squat": [
                {"chainage_m": 120.1, "length_m": 0.04, "depth_m": 1e-4}]}}},
            "rail.left: rail.left.squat[0] [120.08, 120.12] m overlaps rail.left.weld[0]",
        ),
        (
            {"rail": {"left": {"corrugation": [
                {"start_m": 110.0, "end_m": 130.0, "wavelength_m": 0.05, "ptp_m": 3e-5},
                {"start_m": 125.0, "end_m": 140.0, "wavelength_m": 0.07, "ptp_m": 3e-5}]}}},
            "rail.left.corrugation[1] [125, 140] m overlaps rail.left.corrugation[0]",
        ),
        (
            {"rail": {"left": {"corrugation": [
                {"start_m": 130.0, "end_m": 110.0, "wavelength_m": 0.05, "ptp_m": 3e-5}]}}},
            "rail.left.corrugation[0].end_m must be greater than start_m",
        ),
        (
            {"rail": {"left": {"weld": [{**WELD, "depth_m": -1e-4}]}}},
            "rail.left.weld[0].depth_m must be > 0, got -0.0001",
        ),
        ({"rail": {"middle": {}}}, "rail: unknown key 'middle'"),
        (
            {"rail": {"left": {"roughness": {"spectrum": "smooth", "levels_db": [1.0]}}}},
            "rail.left.roughness: give only one of spectrum, levels_db",
        ),
        (
            {"rail": {"left": {"roughness": {"spectrum": "glassy"}}}},
            "rail.left.roughness.spectrum must be one of smooth, iso3095",
        ),
        (  # 4 channels at 51.2 kHz: 150 % of a 500 k / 5 M bus
            {"daq": {"sample_rate_hz": 51200}, "channel": [
                {"index": i, "rail": "left" if i % 2 == 0 else "right", "axle": 1 + i // 2}
                for i in range(4)]},
            "bus: CAN bus load 149.9 % exceeds 80 % (4 ch at 51200 Hz",
        ),
        (
            {"bus": {"data_bitrate": 2e5}},
            "bus: data_bitrate=200000.0 must not be below nominal_bitrate=500000.0",
        ),
        (  # 8 mm at 72 km/h is 2500 Hz, above 0.4·5 kHz
            {"daq": {"sample_rate_hz": 5000}, "rail": {"left": {"corrugation": [
                {"start_m": 110.0, "end_m": 111.0, "wavelength_m": 0.008, "ptp_m": 3e-5}]}}},
            "rail.left.corrugation[0].wavelength_m = 0.008 m: at the top speed 72 km/h it is "
            "passed at 2500 Hz, above 0.4·fs = 2000 Hz",
        ),
        ({"odometer": {"rate_hz": 50.0}}, "odometer.rate_hz must be >= 100, got 50.0"),
        (
            {"gps": {"rate_hz": 20.0, "polyline": [[52.0, 5.0], [52.1, 5.0]]}},
            "gps.rate_hz must be <= 10, got 20.0",
        ),
        ({"gps": {"polyline": [[52.0, 5.0]]}}, "gps.polyline must list at least two"),
        (
            {"sensor": {"sensitivity_error": [0.01, 0.0, 0.02]}},
            "sensor.sensitivity_error lists 3 values for 2 channels",
        ),
        (
            {"sensor": {"antialias_order": 4}},
            "sensor.antialias_order applies to antialias = 'butterworth' only",
        ),
        ({"wheel": {"channels": [5]}}, "wheel.channels must list configured channel indices"),
        (
            {"wheel": {"harmonic": [{"order": 0, "amplitude_m": 1e-5}]}},
            "wheel.harmonic[0].order must be >= 1, got 0",
        ),
    ],
)
def test_bad_scenario_is_one_line_naming_the_field(changes, message):
    with pytest.raises(ConfigError) as err:
        make(changes)
    text = str(err.value)
    assert text.startswith("test.toml: ")
    assert message in text
    assert "\n" not in text
    assert err.value.exit_code == 2


def test_invalid_toml_is_a_config_error():
    with pytest.raises(ConfigError, match=r"^x.toml: invalid TOML"):
        parse_scenario("[sim\nseed = 1\n", where="x.toml")


def test_examples_load_and_carry_their_config_verbatim():
    names = list_examples()
    assert {"tram-urban", "mainline-fast", "smooth"} <= set(names)
    for name in names:
        sc = load_scenario(example(name))
        full = tomllib.loads(sc.text)
        # the stored configuration is the scenario's config tables, comments included
        assert tomllib.loads(sc.config_toml) == {k: full[k] for k in CONFIG_TABLES if k in full}
        assert "#" in sc.config_toml
        cfg = parse_config(sc.config_toml)
        assert cfg.vehicle == sc.config.vehicle
        assert cfg.channels == sc.config.channels
        assert sc.budget is not None
        assert sc.budget.total_load <= 0.8
        assert sc.n_samples % 28 == 0


def test_tram_example_has_the_requested_content():
    sc = load_scenario(example("tram-urban"))
    assert 30 / 3.6 - 1e-9 <= sc.speed.v_ms.min()
    assert sc.speed.top_speed_ms <= 50 / 3.6 + 1e-9
    kinds = {lf.feature.kind for lf in sc.features()}
    assert {"corrugation", "weld", "squat"} <= kinds
    waves = [lf.feature.wavelength_m for lf in sc.features() if lf.feature.kind == "corrugation"]
    assert all(0.03 <= w <= 0.08 for w in waves)
    assert {s.model_name for s in sc.config.track.sections} == {"nikex", "embedded-rail"}
    main = load_scenario(example("mainline-fast"))
    assert 80 / 3.6 - 1e-9 <= main.speed.v_ms.min()
    assert main.speed.top_speed_ms <= 120 / 3.6 + 1e-9
    waves = [lf.feature.wavelength_m for lf in main.features() if lf.feature.kind == "corrugation"]
    assert waves
    assert all(0.1 <= w <= 0.3 for w in waves)


def test_defaults_and_physics_choice():
    sc = make()
    assert sc.sim.start_time_ns == 1_704_067_200_000_000_000  # 2024-01-01T00:00:00Z
    assert sc.n_samples == 25600 - 25600 % 28
    assert default_physics(sc, to_bus=False) == "independent"
    assert default_physics(sc, to_bus=True) == "linear"
    assert default_physics(make({"sim": {"physics": "linear"}}), to_bus=False) == "linear"


def test_speed_profile_segments():
    sc = make({
        "sim": {"duration_s": None},
        "speed": {"initial_kmh": 36.0, "segment": [
            {"kind": "accelerate", "speed_ms": 20.0, "distance_m": 150.0},
            {"kind": "cruise", "duration_s": 5.0},
            {"kind": "brake", "speed_kmh": 0.0, "duration_s": 10.0},
            {"kind": "stop", "duration_s": 2.0},
        ]},
    })
    sp = sc.speed
    # accelerate 10 → 20 m/s over 150 m takes 2·150/30 = 10 s
    assert sp.t_s.tolist() == pytest.approx([0.0, 10.0, 15.0, 25.0, 27.0])
    assert sp.distance_m == pytest.approx(150 + 100 + 100)
    assert sp.distance([10.0])[0] == pytest.approx(150.0)
    assert sp.speed([20.0])[0] == pytest.approx(10.0)
    assert sp.time_at_distance(300.0) == pytest.approx(15.0 + 10.0 * (1 - (0.5) ** 0.5))
    # chunked evaluation equals whole-run evaluation
    t = sp.t_s[-1] * (0.5 + np.arange(10001)) / 10001
    whole = sp.distance(t)
    parts = np.concatenate([sp.distance(t[a : a + 997]) for a in range(0, t.size, 997)])
    assert np.array_equal(whole, parts)


def test_scenario_text_roundtrip_helper():
    # the helper that the other sim tests use produces a valid scenario
    assert "[sim]" in scenario_text()


def test_a_dip_may_lie_in_a_corrugation_patch_and_the_heights_add():
    from firmware_sim.geometry import RailGeometry

    patch = {"start_m": 110.0, "end_m": 130.0, "wavelength_m": 0.05, "ptp_m": 4e-5}
    sc = make({"rail": {"left": {"corrugation": [patch], "weld": [WELD], "squat": [
        {"chainage_m": 125.0, "length_m": 0.04, "depth_m": 1e-4}]}}})
    feats = {lf.label: lf.feature for lf in sc.rails["left"].features}
    assert set(feats) == {"rail.left.corrugation[0]", "rail.left.weld[0]",
                          "rail.left.squat[0]"}
    c = np.linspace(119.0, 126.0, 7001)
    both = RailGeometry(list(feats.values())).evaluate(c, roughness=False)
    alone = sum(RailGeometry([f]).evaluate(c, roughness=False) for f in feats.values())
    np.testing.assert_allclose(both, alone, rtol=0, atol=1e-15)
    assert both.min() < -WELD["depth_m"]  # the weld's bottom lies in a trough
    # dips still may not overlap one another, nor patches one another (the table above)
