"""The rail on discrete supports (corrmeas.dynamics.discrete): closed forms, limits, and
the simulator's own ring model of the same track (firmware_sim.physics.track)."""

import math

import numpy as np
import pytest

from corrmeas.dynamics.beam import point_receptance
from corrmeas.dynamics.discrete import (
    BayMeanTable,
    DiscreteRail,
    bay_mean_table,
    bay_mean_transfer,
    support_table,
)
from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.transfer import axlebox_transfer
from corrmeas.errors import ConfigError, PhysicsInputError
from corrmeas.pipeline import Pipeline, PipelineSettings, supports
from firmware_sim.physics.track import DiscreteTrack, discrete_receptance
from firmware_sim.scenario import parse_scenario
from tests.shortwaves import scenario_text

BEAM = load_track("seed-ballasted").double
M_W, K_H = 350.0, 1.4e9


def _series(rail: DiscreteRail, f: float, x0: float, nk: int = 256, n: int = 60) -> complex:
    """α(x0) from the Floquet sums summed term by term (no closed form)."""
    b, d = rail.beam, rail.spacing_m
    w = 2 * math.pi * f
    ei = b.EI * (1 + 1j * rail.rail_loss_factor)
    a, bb = b.k1 + 1j * b.c1 * w, b.k2 - b.m2 * w**2 + 1j * b.c2 * w
    kt = a * bb / (a + bb)
    kappa = (np.arange(nk) + 0.5) / nk * 2 * math.pi / d - math.pi / d
    k = kappa[:, None] + 2 * math.pi * np.arange(-n, n + 1)[None, :] / d
    inv = 1 / (ei * k**4 - b.m1 * w**2)
    s0 = inv.sum(1)
    s1 = (inv * np.exp(-1j * k * x0)).sum(1)
    s1p = (inv * np.exp(1j * k * x0)).sum(1)
    return complex(np.mean(s0 - kt * s1 * s1p / (1 + kt * s0)) / d)


@pytest.mark.parametrize("f", [150.0, 1000.0, 1250.0, 3000.0])
def test_closed_form_sums_equal_the_series(f):
    rail = DiscreteRail(BEAM, 0.6)
    x = np.array([0.07, 0.3, 0.41])
    got = rail.point_receptance([f], x)[0]
    want = np.array([_series(rail, f, xx) for xx in x])
    assert np.abs(got / want - 1).max() < 2e-3


@pytest.mark.parametrize("f", [300.0, 1000.0, 1250.0, 1400.0, 3000.0])
def test_point_receptance_agrees_with_the_simulators_ring_model(f):
    """Two models of one track: Floquet sums on an infinite rail here, Bloch blocks of a
    30 m ring truncated at 0.24 m wavelengths there, with the same rail damping at f (the
    simulator's is stiffness-proportional, 0.02 at 1 kHz)."""
    rail = DiscreteRail(BEAM, 0.6, rail_loss_factor=0.02 * f / 1000.0)
    ring = DiscreteTrack.from_double_beam(BEAM, 0.6)
    for x in (0.05, 0.2, 0.3):
        got = complex(rail.point_receptance([f], [x])[0, 0])
        sim = complex(discrete_receptance(ring, [f], x)[0])
        assert abs(got - sim) / abs(sim) < 0.03, (f, x, got, sim)


def test_mid_span_resonates_at_the_pinned_pinned_frequency_the_support_does_not():
    rail = DiscreteRail(BEAM, 0.6)
    fpp = rail.pinned_pinned_hz()
    assert fpp == pytest.approx((math.pi / 0.6) ** 2 * math.sqrt(4.5e6 / 54.43) / (2 * math.pi))
    f = np.arange(800.0, 2000.0, 2.0)
    a = rail.point_receptance(f, [0.3, 0.0])
    peak = f[np.argmax(np.abs(a[:, 0]))]
    assert peak == pytest.approx(fpp, rel=0.03)
    i = np.argmin(np.abs(f - peak))
    assert abs(a[i, 1]) < 0.4 * abs(a[i, 0])  # a node above the sleeper


def test_bay_mean_tends_to_the_double_beam():
    """Below the pinned–pinned region the sleepers are as good as continuous (0.15 dB), and
    a close spacing (f_pp 20 kHz) is the continuous double beam (2.35) with the same rail
    damping to 0.01 dB far up."""
    f = np.array([20.0, 60.0, 150.0, 300.0])
    mean = DiscreteRail(BEAM, 0.6).receptance(f)
    assert np.abs(20 * np.log10(np.abs(mean / BEAM.receptance(f)))).max() < 0.15
    f = np.array([200.0, 600.0, 1500.0, 3000.0])
    for eta in (0.0, 0.02):
        close = DiscreteRail(BEAM, 0.15, rail_loss_factor=eta).receptance(f)
        beam = point_receptance(BEAM.EI * (1 + 1j * eta), BEAM.dynamic_stiffness(f))
        assert np.abs(20 * np.log10(np.abs(close / beam))).max() < 0.01


def test_wheel_mean_transfer_and_its_modulation_excess():
    rail = DiscreteRail(BEAM, 0.6)
    fpp = rail.pinned_pinned_hz()
    f = np.array([5.0, 50.0, 0.4 * fpp, fpp, 2.5 * fpp, 3.0 * fpp])
    t = bay_mean_transfer(f, rail, M_W, K_H)
    cont = axlebox_transfer(f, BEAM, M_W, K_H)
    # the wheel's own inertia dominates at low frequency: the continuous H_ÿ (→ 1/ω²)
    assert abs(t.total[0] / cont.total[0] - 1) < 1e-3
    # the equivalent rail term fits eq. 2.53 term for term
    assert np.allclose(cont.wheel - t.rail - cont.hertz, t.total)
    assert (t.excess_db >= 0).all()
    assert t.excess_db[[0, 1, 2, 4, 5]].max() < 0.1
    assert t.excess_db[3] > 1.0


def test_table_interpolates_the_direct_mean():
    rail = DiscreteRail(BEAM, 0.6)
    table = bay_mean_table(rail, M_W, K_H, 12800.0)
    assert bay_mean_table(rail, M_W, K_H, 12800.0) is table  # computed once
    f = np.arange(400.0, 3200.0, 0.5)
    direct = bay_mean_transfer(f, rail, M_W, K_H)
    ratio = direct.total / axlebox_transfer(f, BEAM, M_W, K_H).total
    err = 20 * np.log10(np.abs(table.ratio_at(f) / ratio))
    assert np.abs(err).max() < 0.05
    assert np.abs(table.excess_at(f) - direct.excess_db).max() < 0.05
    lo, hi = table.modulated_hz(0.3) or (0.0, 0.0)
    assert lo < rail.pinned_pinned_hz() < hi
    # a label round trip keeps the excess (what an output's metadata carries)
    back = BayMeanTable.from_label(table.label(0.3))
    assert back is not None
    lam = np.array([0.05, 0.025, 0.02])
    assert np.allclose(back.band_excess_db(lam, 30.0), table.band_excess_db(lam, 30.0),
                       atol=0.01)
    assert support_table({"support_modulation": None}) is None
    assert support_table({}) is None


def test_pipeline_inverts_the_discrete_rail_where_the_track_has_sleepers():
    cfg = parse_scenario(scenario_text(80.0, 10.0), where="x").config
    p = Pipeline(cfg)
    assert p.supports["seed-ballasted"] == DiscreteRail(BEAM, 0.6)
    label = p.roughness_label()["support_modulation"]
    assert isinstance(label, dict)
    assert label["spacing_m"] == 0.6
    embedded = load_track("embedded-rail")
    assert embedded.sleeper_spacing_m is None
    assert supports(embedded, PipelineSettings()) is None
    assert supports(load_track("seed-ballasted"), PipelineSettings(supports="continuous")) is None
    assert Pipeline(cfg, PipelineSettings(supports="continuous")).roughness_label()[
        "support_modulation"] is None
    with pytest.raises(ConfigError, match="supports must be 'discrete' or 'continuous'"):
        Pipeline(cfg, PipelineSettings(supports="sleepers"))
    with pytest.raises(PhysicsInputError):
        DiscreteRail(BEAM, 0.0)
