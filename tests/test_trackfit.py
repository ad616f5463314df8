"""The double beam fitted to a hammer test (corrmeas.dynamics.trackfit) and the contract
that a fit which does not describe the data gives no parameters (exit 3, one line)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from corrmeas.dynamics.hammer import (
    InertanceEstimate,
    check_sdof_fit,
    embedded_rail_csv,
    fit_sdof,
    has_resonance,
    inertance_h1,
    synthesize_hammer_test,
)
from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.trackfit import (
    DoubleBeamFit,
    default_band,
    double_beam_inertance,
    pinned_pinned_hz,
    track_toml,
)
from corrmeas.errors import FitError


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "corrmeas.cli", *args],
                          capture_output=True, text=True, timeout=120)


def test_inertance_is_minus_omega_squared_times_the_receptance():
    beam = load_track("seed-ballasted").double
    f = np.linspace(1.0, 2000.0, 300)
    np.testing.assert_allclose(double_beam_inertance(beam, f),
                               -(2 * np.pi * f) ** 2 * beam.receptance(f), rtol=1e-12)


def test_pinned_pinned_and_default_band():
    base = load_track("seed-ballasted")
    # (π/0.6)²·√(4.5e6/54.43)/2π
    assert pinned_pinned_hz(base.double, 0.6) == pytest.approx(1254.3, abs=0.5)
    assert default_band(base) == pytest.approx((20.0, 752.6), abs=0.5)
    assert default_band(load_track("embedded-rail")) == (20.0, 2000.0)  # continuous support


def test_resonance_is_quadrature():
    f = np.linspace(10.0, 1000.0, 200)
    s = 2j * np.pi * f
    assert has_resonance(s**2 / (40.0 * s**2 + 1e4 * s + 5e7))  # SDOF at 178 Hz
    assert not has_resonance(s**2 / 5e7 + 0j)  # a spring: in phase
    assert not has_resonance(np.full(f.size, 1.0 / 40.0) + 0j)  # a mass: in antiphase


def test_sdof_check_refuses_a_double_beam_inertance():
    """The SDOF fit of a ballasted track's inertance (no single resonance) is refused."""
    beam = load_track("seed-ballasted").double
    f = np.arange(0.0, 2000.0, 2.5)
    h = double_beam_inertance(beam, f, 25.0)
    est = InertanceEstimate(f, h, np.ones(f.size), np.ones(f.size), np.ones(f.size), 0.04, 5)
    fit = fit_sdof(f, h, est.coherence, exp_window=0.04)
    with pytest.raises(FitError):
        check_sdof_fit(fit, est)


def test_sdof_check_accepts_the_shipped_test():
    est = inertance_h1(synthesize_hammer_test(n_hits=3, seed=2))
    fit = fit_sdof(est.freq_hz, est.h1, est.coherence, exp_window=est.exp_window_s)
    check_sdof_fit(fit, est)  # raises if refused


def test_track_toml_is_a_track_model_with_the_fitted_values(tmp_path):
    base = load_track("seed-ballasted")
    beam = dataclasses.replace(base.double, k1=3.1e8, c1=1.1e5, k2=2.9e7, c2=9.5e4)
    fit = DoubleBeamFit(beam, base, ("k1", "c1", "k2", "c2"), {}, dict.fromkeys(
        ("k1", "c1", "k2", "c2"), 0.01), 0.012, (20.0, 750.0), 300)
    p = tmp_path / "fitted.toml"
    p.write_text(track_toml(fit, name="fitted", provenance='hammer "x.csv"'))
    t = load_track(p)
    assert t.double == beam
    assert t.sleeper_spacing_m == 0.6
    assert t.single.k == pytest.approx(base.single.k * 2.9e7 / base.double.k2, rel=1e-15)
    assert 'hammer "x.csv"' in t.source


def test_double_beam_on_a_single_mass_test_exits_3_one_line(tmp_path):
    """The shipped test is a 0.5 m piece of embedded rail: one mass on a spring, which no
    continuous beam describes. No parameters, no track file."""
    out = tmp_path / "t.toml"
    r = _run("hammer", str(embedded_rail_csv()), "--model", "double-beam", "--base",
             "embedded-rail", "--track-out", str(out))
    assert r.returncode == 3, r.stderr
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    assert "residual" in r.stderr
    assert "exceeds 5%" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize(("args", "named"), [
    (["--model", "double-beam"], "--base"),
    (["--track-out", "x.toml"], "--model double-beam"),
    (["--model", "double-beam", "--base", "seed-ballasted", "--fit", "k1,EI"], "EI"),
    (["--model", "double-beam", "--base", "no-such-track"], "no-such-track"),
])
def test_hammer_bad_arguments_one_line_exit_2(args, named):
    r = _run("hammer", str(embedded_rail_csv()), *args)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert named in r.stderr
