"""The double beam fitted to a hammer test (corrmeas.dynamics.trackfit) and the contract
that a fit which does not describe the data gives no parameters (exit 3, one line)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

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

REPO = Path(__file__).resolve().parents[1]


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


# --- against the simulator's independent hammer test (firmware_sim.hammer) ----------------

hm = pytest.importorskip("firmware_sim.hammer")


def _tests(preset: str, pad: float, foundation: float):
    """Simulated hammer tests of the scaled track (mid-span and above a sleeper on
    discrete support) and the true track model."""
    from firmware_sim.physics.track import DiscreteTrack

    base = load_track(preset)
    true = hm.scaled_track(base, pad, foundation)
    track = DiscreteTrack.from_track_model(true)
    where = ["midspan", "support"] if base.sleeper_spacing_m else ["midspan"]
    ests = [inertance_h1(hm.simulate_hammer_test(track, position=p, seed=1 + i))
            for i, p in enumerate(where)]
    return base, true, ests


@pytest.mark.parametrize(("preset", "pad", "foundation"), [
    ("seed-ballasted", 1.3, 0.7),
    ("seed-ballasted", 0.5, 0.5),
    ("seed-ballasted", 1.0, 2.0),
    ("nikex", 1.3, 0.7),
    ("nikex", 2.0, 1.0),
    ("embedded-rail", 1.3, 0.7),
    ("embedded-rail", 1.0, 0.5),
])
def test_fit_recovers_the_independent_tracks_pad_and_foundation(preset, pad, foundation):
    """Simulated by the discretely supported (Bloch-mode) rail of firmware_sim, fitted with
    the continuous double beam on the unscaled preset: every parameter the data identify
    within 5 %."""
    from corrmeas.dynamics.trackfit import fit_double_beam

    base, true, ests = _tests(preset, pad, foundation)
    fit = fit_double_beam(ests, base)
    assert set(fit.fitted) >= {"k1", "c1", "k2"}
    for name in fit.fitted:
        assert fit.value(name) == pytest.approx(getattr(true.double, name), rel=0.05), name
    assert fit.residual < 0.03


def test_what_the_data_do_not_identify_is_said_and_kept_at_the_base():
    """Embedded rail with a foundation twice the preset's: the channel's resonance leaves
    the band, so neither k2 nor c2 is identified; they stay at the base, k1 is still right."""
    from corrmeas.dynamics.trackfit import fit_double_beam

    base, true, ests = _tests("embedded-rail", 1.0, 2.0)
    fit = fit_double_beam(ests, base)
    assert set(fit.not_identified) == {"k2", "c2"}
    assert fit.beam.k2 == base.double.k2
    assert fit.value("k1") == pytest.approx(true.double.k1, rel=0.05)


def test_one_test_on_sleepers_is_refused_with_the_remedy():
    """A single mid-span hit on ballasted track: the continuous beam misses it by 8 %
    (the discrete support) — refused, naming what to add."""
    from corrmeas.dynamics.trackfit import fit_double_beam

    base, _, ests = _tests("seed-ballasted", 1.3, 0.7)
    with pytest.raises(FitError, match="mid-span and one above a sleeper"):
        fit_double_beam(ests[0], base)


def test_hammer_csv_to_track_toml_to_configuration(tmp_path):
    """firmware-sim hammer → corrmeas hammer --model double-beam --track-out → a track
    model that `corrmeas transfer --track` and a run configuration's [track] accept; the
    SDOF fit of the same ballasted test is refused with one line (exit 3)."""
    import tomllib

    from corrmeas.config import load_config

    for pos, seed in (("midspan", "1"), ("support", "2")):
        r = subprocess.run([sys.executable, "-m", "firmware_sim.cli", "hammer", "--track",
                            "seed-ballasted", "--pad-scale", "1.3", "--foundation-scale", "0.7",
                            "--position", pos, "--seed", seed, "--out",
                            str(tmp_path / f"{pos}.csv")], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
    out = tmp_path / "fitted.toml"
    r = _run("hammer", str(tmp_path / "midspan.csv"), str(tmp_path / "support.csv"),
             "--model", "double-beam", "--base", "seed-ballasted", "--track-out", str(out))
    assert r.returncode == 0, r.stderr
    assert "pad stiffness" in r.stdout
    fitted = load_track(out)
    assert fitted.double.k1 == pytest.approx(1.3 * 2.5e8, rel=0.05)
    assert fitted.double.k2 == pytest.approx(0.7 * 4.0e7, rel=0.05)
    assert "midspan.csv (sha256 " in fitted.source
    assert _run("transfer", "--track", str(out), "--points", "5").returncode == 0
    example = (REPO / "examples" / "vehicle-tram.toml").read_text()
    assert tomllib.loads(example)["track"]["model"] == "seed-ballasted"
    cfg_text = example.replace('model = "seed-ballasted"', 'model = "fitted.toml"', 1)
    (tmp_path / "vehicle.toml").write_text(cfg_text)
    cfg = load_config(tmp_path / "vehicle.toml")
    assert cfg.track.default.double == fitted.double
    # and a recorded run replayed with it (the ballasted stretches of logs/tram-urban)
    import corrmeas
    from corrmeas.sources.files import open_recording

    run_cfg = open_recording(REPO / "logs" / "tram-urban.mcap").config_toml
    (tmp_path / "tram.toml").write_text(
        run_cfg.replace('model = "seed-ballasted"', 'model = "fitted.toml"', 1))
    result = corrmeas.replay(REPO / "logs" / "tram-urban.mcap", tmp_path / "tram.toml")
    assert result.config.track.default.double == fitted.double
    assert result.damage is None
    assert result.summary.distance_m > 100.0
    r = _run("hammer", str(tmp_path / "midspan.csv"))
    assert r.returncode == 3
    assert len(r.stderr.strip().splitlines()) == 1
    assert "single degree of freedom does not describe" in r.stderr
