"""The simulated hammer test on real track (``firmware_sim.hammer``, ``firmware-sim hammer``).

The truth is the direct frequency-domain solution of the discrete track,
:func:`firmware_sim.physics.track.discrete_receptance` (a linear solve per Bloch
block, independent of the modal time stepping); the estimator is corrmeas's
H1 (:func:`corrmeas.dynamics.hammer.inertance_h1`, without the exponential
window, which would shift the poles). A few seconds in all.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from corrmeas.dynamics.hammer import (
    HammerTest,
    format_hammer_csv,
    inertance_h1,
    load_hammer_test,
)
from corrmeas.dynamics.presets import load_track
from corrmeas.errors import ConfigError, PhysicsInputError
from firmware_sim import cli
from firmware_sim.hammer import (
    TRUTH_FORMAT,
    HammerSimulation,
    scaled_track,
    simulate_hammer,
    simulate_hammer_test,
    slowest_mode,
)
from firmware_sim.physics.track import DiscreteTrack, discrete_receptance, mode_coefficients

SEED = load_track("seed-ballasted")
TRACK = DiscreteTrack.from_track_model(SEED)
ERC = DiscreteTrack.from_track_model(load_track("embedded-rail"))
BAND = (50.0, 2000.0)
CASES = [(TRACK, "midspan"), (TRACK, "support"), (ERC, "midspan")]
IDS = ["seed-ballasted-midspan", "seed-ballasted-support", "embedded-rail"]


def _truth(track: DiscreteTrack, f: np.ndarray, position: str) -> np.ndarray:
    """−ω²·H: the inertance in the direction of the force."""
    return -((2.0 * math.pi * f) ** 2) * discrete_receptance(track, f, position)


def _ratio(test: HammerTest, track: DiscreteTrack, position: str, **kw):
    est = inertance_h1(test, exp_window=None, **kw)
    f = est.freq_hz
    band = (f >= BAND[0]) & (f <= BAND[1])
    return est, band, est.h1 / np.where(band, _truth(track, f, position), 1.0)


def _clean(sim: HammerSimulation) -> HammerTest:
    return HammerTest(fs_hz=sim.test.fs_hz, force_n=sim.clean_force_n,
                      accel_ms2=sim.clean_accel_ms2)


@pytest.fixture(scope="module", params=range(len(CASES)), ids=IDS)
def case(request):
    track, position = CASES[request.param]
    return track, position, simulate_hammer(track, position=position)


# (a) ------------------------------------------------------------------------------------------
def test_noise_free_inertance_is_the_direct_solution(case):
    """Time domain (modal, exact FOH integration, AA filter, decimation) = frequency domain.

    Without noise the coherence is 1 everywhere; the brief's 2 % / 2° holds with
    a margin of 100: the error left is the 320 kHz grid's aliasing, ~(f·h)².
    """
    track, position, sim = case
    est, band, r = _ratio(_clean(sim), track, position, force_window=None)
    assert np.all(est.coherence[band] > 0.999999)
    assert np.max(np.abs(np.abs(r[band]) - 1.0)) < 5e-4
    assert np.max(np.abs(np.angle(r[band], deg=True))) < 0.05


def test_noisy_inertance_is_unbiased_and_within_its_random_error(case):
    """With 0.3 % noise, where γ² > 0.99 in 50–2000 Hz: no bias, scatter as H1 statistics.

    H1's normalised random error for n hits is ε = √(1 − γ²)/(|γ|·√(2n))
    (Bendat & Piersol): 3.2 % at γ² = 0.99 for 5 hits, so a per-bin 2 % bound
    is not a property of any estimator at that coherence; the band-average
    (bias) is, and the scatter must be of the size ε predicts.
    """
    track, position, sim = case
    est, band, r = _ratio(sim.test, track, position)
    g2 = est.coherence
    ok = band & (g2 > 0.99)
    assert ok.sum() > 0.6 * band.sum()  # most of the band is coherent
    f_ok = est.freq_hz[ok]
    assert f_ok.min() < 200.0
    assert f_ok.max() > 1600.0
    mag, ph = np.abs(r[ok]), np.angle(r[ok])
    assert abs(np.mean(mag) - 1.0) < 5e-3
    assert abs(np.degrees(np.mean(ph))) < 0.3
    eps = np.sqrt((1.0 - g2[ok]) / (2.0 * sim.test.n_hits * g2[ok]))
    assert 0.8 < np.sqrt(np.mean((np.log(mag) / eps) ** 2)) < 2.0
    assert 0.8 < np.sqrt(np.mean((ph / eps) ** 2)) < 2.0
    # where the coherence is excellent the per-bin error is small
    best = ok & (g2 > 0.9995)
    assert np.median(np.abs(np.abs(r[best]) - 1.0)) < 0.01


def test_inertance_sign_convention():
    """Acceleration along the force: A/F → −ω²·H_static (negative real) at low frequency."""
    sim = simulate_hammer(TRACK, noise_rel=0.0, hits=2)
    est = inertance_h1(_clean(sim), exp_window=None, force_window=None)
    k = np.argmin(np.abs(est.freq_hz - 8.0))
    w2 = (2.0 * math.pi * est.freq_hz[k]) ** 2
    static = float(discrete_receptance(TRACK, 0.0, "midspan").real)
    assert static > 0.0
    assert est.h1[k].real == pytest.approx(-w2 * static, rel=0.02)
    onset = int(np.ceil(sim.onset_s[0] * sim.test.fs_hz))
    assert sim.clean_accel_ms2[0, onset + 1] > 0.0  # the rail starts moving with the hammer


def test_point_force_does_not_make_the_displacement_jump():
    """Σ γβ = 0 (so dF/dt does not enter ÿ) and D = Re Σ γλβ < 0 (accel follows force)."""
    for x in (0.0, 0.17, 0.3):
        gam, bet = mode_coefficients(TRACK, x)
        lam = TRACK.basis.lam
        D = float(np.sum(gam * lam * bet).real)
        assert abs(np.sum(gam * bet)) < 1e-12 * abs(D) / np.max(np.abs(lam))
        assert D < 0.0


# (b) ------------------------------------------------------------------------------------------
def test_same_seed_same_bytes():
    a = format_hammer_csv(simulate_hammer_test(TRACK, hits=2, duration_s=0.1, seed=7))
    b = format_hammer_csv(simulate_hammer_test(TRACK, hits=2, duration_s=0.1, seed=7))
    c = format_hammer_csv(simulate_hammer_test(TRACK, hits=2, duration_s=0.1, seed=8))
    assert a == b
    assert a != c


# (c) ------------------------------------------------------------------------------------------
def test_pulse_spectrum_covers_the_band():
    """Each hit is the half-sine it claims; together they cover 0–2 kHz without a zero.

    Half-sine of T: |F(f)| = (2PT/π)·|cos(πfT)/(1 − 4f²T²)|, first zero at 1.5/T
    (1.9 kHz for 0.8 ms; 1.6–2.2 kHz for the ±15 % of the hits). Usable band:
    the mean force spectrum is within 15 dB of its DC value to 1.5 kHz.
    """
    sim = simulate_hammer(TRACK)
    fs, n = sim.test.fs_hz, sim.test.n_samples
    f = np.fft.rfftfreq(n, 1.0 / fs)
    w = 2.0 * math.pi * f
    upto = f <= 0.4 * fs
    for i in range(sim.test.n_hits):
        T, P, t0 = sim.pulse_s[i], sim.peak_n[i], sim.onset_s[i]
        exact = (P * (math.pi / T) * (1.0 + np.exp(-1j * w * T))
                 / ((math.pi / T) ** 2 - w**2) * np.exp(-1j * w * t0))
        got = np.fft.rfft(sim.clean_force_n[i]) / fs
        assert np.max(np.abs(got[upto] - exact[upto])) < 1e-4 * abs(exact[0])
        assert 0.68e-3 <= T <= 0.92e-3
        k = np.argmin(np.abs(f - 1.5 / T))
        assert abs(got[k]) < 0.02 * abs(exact[0])  # the first zero of this hit
    esd = inertance_h1(sim.test, exp_window=None).force_esd
    db = 10.0 * np.log10(esd / esd[1])
    assert np.all(db[(f > 0) & (f <= 1500.0)] > -15.0)
    assert np.all(db[(f > 0) & (f <= 2000.0)] > -30.0)


# (d) ------------------------------------------------------------------------------------------
def test_ten_times_the_noise_lowers_coherence_away_from_resonance():
    """Output noise: 1 − γ² ≈ N/S grows ≈ 100× for 10× the noise; at the 180 Hz
    rail-on-compound resonance of the embedded rail the response still dominates."""
    lo = inertance_h1(simulate_hammer(ERC).test, exp_window=None)
    hi = inertance_h1(simulate_hammer(ERC, noise_rel=0.03).test, exp_window=None)
    f = lo.freq_hz
    band = (f >= BAND[0]) & (f <= BAND[1])
    lin = band & (lo.coherence > 0.99) & (lo.coherence < 0.9999)
    ratio = (1.0 - hi.coherence[lin]) / (1.0 - lo.coherence[lin])
    assert 50.0 < np.median(ratio) < 150.0
    near = (f >= 160.0) & (f <= 200.0)
    assert np.min(lo.coherence[near]) > 0.999
    assert np.median(hi.coherence[near]) > 0.95
    for a, b in ((40.0, 80.0), (1500.0, 2000.0)):
        away = (f >= a) & (f <= b)
        assert np.median(lo.coherence[away]) > 0.95
        assert np.median(hi.coherence[away]) < 0.85


# record length, options, variants -------------------------------------------------------------
def test_short_record_is_refused_naming_the_duration():
    f_hz, sigma = slowest_mode(TRACK, "midspan")
    assert f_hz == pytest.approx(TRACK.pinned_pinned_hz(), rel=0.01)  # 1255 Hz, σ ≈ 99 1/s
    with pytest.raises(PhysicsInputError, match=r"duration_s=0\.05 .*need >= 0\.0[78]"):
        simulate_hammer(TRACK, duration_s=0.05)
    # above a support the pinned-pinned mode has a node: the slowest is the track mode
    f_sup, sigma_sup = slowest_mode(TRACK, "support")
    assert f_sup < 200.0
    assert sigma_sup > sigma
    assert simulate_hammer(TRACK, position="support", duration_s=0.05, hits=2).decay_db > 60


@pytest.mark.parametrize(("kw", "name"), [
    ({"hits": 1}, "hits"), ({"fs_hz": 0.0}, "fs_hz"), ({"pulse_ms": -1.0}, "pulse_ms"),
    ({"noise_rel": -0.1}, "noise_rel"), ({"peak_n": math.nan}, "peak_n"),
    ({"pulse_ms": 0.1}, "pulse_ms"), ({"position": "rail"}, "position"),
])
def test_bad_option_is_named(kw, name):
    with pytest.raises((ConfigError, PhysicsInputError), match=name):
        simulate_hammer_test(TRACK, **kw)


def test_scaled_track_keeps_loss_factors_unless_told():
    t = scaled_track(SEED, 1.3, 0.7)
    d0, d = SEED.double, t.double
    assert (d.k1, d.c1) == pytest.approx((1.3 * d0.k1, 1.3 * d0.c1))
    assert (d.k2, d.c2) == pytest.approx((0.7 * d0.k2, 0.7 * d0.c2))
    assert (d.EI, d.m1, d.m2) == (d0.EI, d0.m1, d0.m2)
    assert t.sleeper_spacing_m == SEED.sleeper_spacing_m
    assert t.name == "seed-ballasted (pad ×1.3, foundation ×0.7)"
    assert t.single.k / SEED.single.k == pytest.approx(d.static_stiffness() / d0.static_stiffness())
    u = scaled_track(SEED, 2.0, pad_damping_scale=0.5, foundation_damping_scale=0.0)
    assert (u.double.k1, u.double.c1, u.double.c2) == pytest.approx((2 * d0.k1, 0.5 * d0.c1, 0.0))
    assert scaled_track(SEED).name == SEED.name
    with pytest.raises(ConfigError, match="foundation_scale"):
        scaled_track(SEED, 1.0, 0.0)
    # static deflection of a beam on an elastic foundation ∝ k^(−3/4) (Q/(8EIβ³), β⁴ = k/4EI)
    soft = DiscreteTrack.from_track_model(t)
    ratio = soft.static_rail_deflection(1.0) / TRACK.static_rail_deflection(1.0)
    assert ratio == pytest.approx((d0.static_stiffness() / d.static_stiffness()) ** 0.75, rel=0.01)


# CLI ------------------------------------------------------------------------------------------
def _run(argv: list[str]) -> int:
    """Exit code of ``firmware-sim ARGV`` (argparse's errors exit, the rest return)."""
    try:
        return cli.main(argv)
    except SystemExit as done:
        return int(done.code or 0)


def test_cli_writes_csv_corrmeas_reads_and_truth(tmp_path: Path, capsys):
    out, truth = tmp_path / "h.csv", tmp_path / "h.json"
    code = cli.main(["hammer", "--track", "seed-ballasted", "--pad-scale", "1.3",
                     "--foundation-scale", "0.7", "--position", "support", "--hits", "3",
                     "--seed", "4", "--out", str(out), "--truth", str(truth)])
    assert code == 0
    assert "3 hits" in capsys.readouterr().err
    test = load_hammer_test(out)
    assert (test.n_hits, test.fs_hz, test.n_samples) == (3, pytest.approx(20000.0), 5000)
    doc = json.loads(truth.read_text())
    assert doc["format"] == TRUTH_FORMAT
    d0 = SEED.double
    tr = doc["track"]
    assert (tr["k1"], tr["c1"], tr["k2"], tr["c2"]) == pytest.approx(
        (1.3 * d0.k1, 1.3 * d0.c1, 0.7 * d0.k2, 0.7 * d0.c2))
    assert (tr["EI"], tr["m1"], tr["m2"], tr["spacing_m"]) == (d0.EI, d0.m1, d0.m2, 0.6)
    assert doc["scales"] == {"pad": 1.3, "foundation": 0.7, "pad_damping": 1.3,
                             "foundation_damping": 0.7}
    assert (doc["position"], doc["position_m"]) == ("support", 0.0)
    assert doc["acquisition"]["seed"] == 4
    assert len(doc["hits"]) == 3
    assert doc["creator"].startswith("firmware_sim ")
    assert "commit" in doc
    # the same simulation in-process gives the same file
    same = simulate_hammer_test(DiscreteTrack.from_track_model(scaled_track(SEED, 1.3, 0.7)),
                                position="support", hits=3, seed=4)
    assert format_hammer_csv(same) == out.read_text()


@pytest.mark.parametrize(("args", "needle"), [
    (["--pad-scale", "-1"], "--pad-scale"),
    (["--track", "no-such-track"], "no-such-track"),
    (["--position", "rail"], "--position"),
    (["--hits", "1"], "--hits"),
    (["--noise-rel", "x"], "--noise-rel"),
    (["--duration", "0.02"], "duration_s=0.02"),
])
def test_cli_error_is_one_line_exit_2(tmp_path: Path, capsys, args, needle):
    out = tmp_path / "h.csv"
    argv = ["hammer", "--track", "seed-ballasted", "--out", str(out)]
    if "--track" in args:
        argv = ["hammer", "--out", str(out)]
    code = _run([*argv, *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert err.startswith("firmware-sim")
    assert needle in err
    assert not out.exists()


def test_cli_refuses_to_overwrite(tmp_path: Path, capsys):
    out = tmp_path / "h.csv"
    out.write_text("keep")
    assert _run(["hammer", "--track", "nikex", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_text() == "keep"
