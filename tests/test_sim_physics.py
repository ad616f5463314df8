"""The simulator's physics tier: discrete-support track and non-linear Hertz wheel.

Each test asserts a number against Esveld's continuous models (Esveld 1997,
eqs. 2.35–2.41, 2.53) or against a physical limit; the whole file runs in well
under a minute (the JIT compiles once, then is cached on disk).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from corrmeas.dynamics.hertz import (
    STANDARD_GRAVITY,
    hertz_constant,
    linearised_stiffness,
    static_compression,
)
from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.transfer import axlebox_transfer
from corrmeas.errors import PhysicsInputError
from firmware_sim.physics import _kernel
from firmware_sim.physics.interaction import (
    rail_contact_frequency_hz,
    rail_contact_mass,
    simulate,
    step_map_spectral_radius,
)
from firmware_sim.physics.track import (
    DiscreteTrack,
    discrete_receptance,
    modal_receptance,
)

SEED = load_track("seed-ballasted")
TRACK = DiscreteTrack.from_track_model(SEED)
M_W = 350.0
Q = 7500.0 * STANDARD_GRAVITY
C_H = hertz_constant(1.0, "new")
K_H = linearised_stiffness(C_H, Q)  # 1.4e9 N/m, Esveld's value
FS = 25600.0
BAND = np.geomspace(80.0, 800.0, 300)


def _db(a, b):
    return 20.0 * np.log10(np.abs(a) / np.abs(b))


def _lockin(t, y, f):
    """Complex amplitude of the f-component of y (integer number of periods in t)."""
    return 2.0 * np.mean(y * np.exp(-2j * np.pi * f * t))


def _sine_response(wavelength, amplitude, speed, *, t_skip=0.15, periods=None, substeps=2):
    """Simulated and predicted acceleration phasors for a sine of rail geometry.

    The same run on a flat rail is subtracted, which removes the sleeper-passing
    response and the start-up transient (superposition holds for small
    amplitudes). Returns (accel phasor, geometry phasor, raw accel phasor, result).
    """
    f = speed / wavelength
    n_per = periods if periods is not None else max(20, round(0.3 * f))
    dur = t_skip + n_per / f + 2.0 / FS
    x = np.linspace(0.0, speed * dur + 1.0, round((speed * dur + 1.0) / 0.002) + 1)
    y = amplitude * np.sin(2 * np.pi * x / wavelength)
    kw = {"duration_s": dur, "substeps": substeps}
    r = simulate(TRACK, x, y, speed, M_W, C_H, Q, FS, **kw)
    r0 = simulate(TRACK, x, np.zeros_like(y), speed, M_W, C_H, Q, FS, **kw)
    m = (r.t_s >= t_skip) & (r.t_s < t_skip + n_per / f - 0.5 / FS)
    t = r.t_s[m]
    a = _lockin(t, r.accel_ms2[m] - r0.accel_ms2[m], f)
    a_raw = _lockin(t, r.accel_ms2[m], f)
    g = _lockin(t, amplitude * np.sin(2 * np.pi * r.x_m[m] / wavelength), f)
    return a, g, a_raw, r


# 1 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("position", "limit_db"), [("midspan", 0.5), ("support", 0.5)])
def test_receptance_matches_continuous_double_beam_80_to_800_hz(position, limit_db):
    """Discrete receptance within 3 dB of eq. 2.35.

    Measured: −0.06…+0.20 dB at midspan, 0.00…+0.09 dB above a support.
    """
    h = discrete_receptance(TRACK, BAND, position)
    diff = _db(h, SEED.double.receptance(BAND))
    assert np.max(np.abs(diff)) < 3.0
    assert np.max(np.abs(diff)) < limit_db  # tighter: what the model actually gives
    assert np.all(h.imag <= 0.0)  # passive, y = Y·exp(iωt)


def test_modal_receptance_equals_direct_solution():
    """The complex modes that drive the time stepping reproduce the direct block solve."""
    f = np.r_[0.0, np.geomspace(10.0, 10000.0, 200)]
    for pos in ("midspan", "support", 0.17):
        np.testing.assert_allclose(
            modal_receptance(TRACK, f, pos), discrete_receptance(TRACK, f, pos), rtol=1e-9
        )


def test_static_receptance_close_to_series_stiffness_beam():
    for pos in ("midspan", "support"):
        h0 = discrete_receptance(TRACK, 0.0, pos).real
        assert h0 == pytest.approx(SEED.double.static_receptance(), rel=0.01)


def test_ring_is_long_enough_receptance_converged():
    """Doubling the ring length changes the 80–2000 Hz receptance by < 0.2 dB."""
    f = np.geomspace(80.0, 2000.0, 200)
    longer = DiscreteTrack.from_track_model(SEED, n_bays=2 * TRACK.n_bays)
    for pos in ("midspan", "support"):
        d = _db(discrete_receptance(longer, f, pos), discrete_receptance(TRACK, f, pos))
        assert np.max(np.abs(d)) < 0.2


def test_rail_truncation_converged():
    """Seven instead of five rail harmonics per bay: < 0.1 dB up to 3 kHz."""
    f = np.geomspace(20.0, 3000.0, 100)
    finer = DiscreteTrack.from_track_model(SEED, modes=7)
    d = _db(discrete_receptance(finer, f), discrete_receptance(TRACK, f))
    assert np.max(np.abs(d)) < 0.1


# 2 ------------------------------------------------------------------------------------------
def test_pinned_pinned_resonance_at_euler_frequency():
    """f_pp = π/(2d²)·√(EI/m1) ≈ 1255 Hz for 0.6 m; midspan peak within 10 % (found 1257 Hz)."""
    f_pp = math.pi / (2 * 0.6**2) * math.sqrt(4.5e6 / 54.43)
    assert TRACK.pinned_pinned_hz() == pytest.approx(f_pp)
    assert f_pp == pytest.approx(1250.0, rel=0.01)
    f = np.linspace(700.0, 2000.0, 2601)
    mid = np.abs(discrete_receptance(TRACK, f, "midspan"))
    sup = np.abs(discrete_receptance(TRACK, f, "support"))
    peak = f[np.argmax(mid)]
    ratio_peak = f[np.argmax(mid / sup)]
    assert peak == pytest.approx(f_pp, rel=0.10)
    assert ratio_peak == pytest.approx(f_pp, rel=0.10)
    assert abs(peak / f_pp - 1.0) < 0.01  # actual: Euler beam, pinned–pinned mode
    # a resonance the continuous model lacks: measured 10.5 dB above eq. 2.35 there
    assert float(_db(np.max(mid), SEED.double.receptance(peak))) > 6.0


# 3 ------------------------------------------------------------------------------------------
def test_static_compression_and_small_signal_stiffness():
    """v = 0, flat rail: δ = (Q/C_H)^(2/3) and dF/dδ = k_H (eq. 2.41) within 1 %."""
    x, y = np.array([0.0, 10.0]), np.zeros(2)
    comp = {}
    for load in (0.995 * Q, Q, 1.005 * Q):
        r = simulate(TRACK, x, y, 0.0, M_W, C_H, load, FS, duration_s=0.05)
        assert np.allclose(r.contact_force_n, load, rtol=1e-9)
        assert np.max(np.abs(r.accel_ms2)) < 1e-6
        assert not r.contact_lost.any()
        comp[load] = float(r.compression_m[-1])
    assert comp[Q] == pytest.approx(static_compression(C_H, Q), rel=0.01)
    k_sim = (0.01 * Q) / (comp[1.005 * Q] - comp[0.995 * Q])
    assert k_sim == pytest.approx(linearised_stiffness(C_H, Q), rel=0.01)
    assert abs(k_sim / K_H - 1.0) < 1e-4  # central difference of the exact law


def test_static_rail_deflection_matches_receptance():
    r = simulate(TRACK, [0.0, 10.0], [0.0, 0.0], 0.0, M_W, C_H, Q, FS,
                 duration_s=0.01, x0_m=0.3)
    assert r.rail_disp_m[-1] == pytest.approx(TRACK.static_rail_deflection(Q, "midspan"), rel=1e-9)
    assert r.rail_disp_m[-1] < 0.0  # pushed down


# 4 ------------------------------------------------------------------------------------------
def test_long_wave_acceleration_is_minus_omega_squared_geometry():
    """5 m, 1 mm at 10 m/s (2 Hz): ÿ_w = −ω²·y_g within 5 % (measured 0.1 %), positive up."""
    a, g, a_raw, _ = _sine_response(5.0, 1e-3, 10.0, t_skip=0.2, periods=4)
    w2 = (2 * np.pi * 2.0) ** 2
    ratio = a / g
    assert ratio.real == pytest.approx(-w2, rel=0.05)
    assert abs(ratio.imag) < 0.05 * w2
    assert abs(ratio / -w2 - 1.0) < 0.01
    # without removing the sleeper-passing response (16.7 Hz) the lock-in agrees too
    assert abs(a_raw / g / -w2 - 1.0) < 0.05


@pytest.mark.parametrize(
    ("wavelength", "amplitude", "speed", "limit_db"),
    [
        (0.05, 20e-6, 20.0, 0.3),  # 400 Hz, the case; measured −0.11 dB
        (0.10, 20e-6, 20.0, 0.3),  # 200 Hz; measured 0.00 dB
        (0.03, 10e-6, 30.0, 0.3),  # 1000 Hz; measured 0.01 dB
        (0.025, 5e-6, 31.25, 2.0),  # 1250 Hz = pinned–pinned; measured −1.42 dB
    ],
)
def test_corrugation_response_matches_continuous_transfer(wavelength, amplitude, speed, limit_db):
    """|Ÿ| = |Y_g|/|H_ÿ| (eq. 2.53, continuous double beam, linearised k_H) within 3 dB."""
    f = speed / wavelength
    a, g, _, r = _sine_response(wavelength, amplitude, speed)
    assert not r.contact_lost.any()
    h = axlebox_transfer([f], SEED.double, M_W, K_H).geometry_per_acceleration[0]
    diff = float(_db(a, g / h))
    assert abs(diff) < 3.0
    assert abs(diff) < limit_db


def test_substeps_converge():
    """2 substeps (default) vs 8 at 1 kHz: < 0.05 dB in acceleration amplitude."""
    a2, g2, _, _ = _sine_response(0.03, 10e-6, 30.0, substeps=2)
    a8, g8, _, _ = _sine_response(0.03, 10e-6, 30.0, substeps=8)
    assert abs(float(_db(a2 / g2, a8 / g8))) < 0.05


def test_sleeper_passing_excitation_present_on_discrete_track_only():
    """Flat rail at 20 m/s: a 33.3 Hz (v/d) line on ballasted track, none on embedded rail."""
    v, dur = 20.0, 0.75
    x = np.array([0.0, 30.0])
    r = simulate(TRACK, x, np.zeros(2), v, M_W, C_H, Q, FS, duration_s=dur)
    m = r.t_s >= 0.15
    f_sp = v / TRACK.spacing_m
    n = math.floor((dur - 0.15) * f_sp)
    m &= r.t_s < 0.15 + n / f_sp
    amp = abs(_lockin(r.t_s[m], r.accel_ms2[m], f_sp))
    assert 0.05 < amp < 5.0  # m/s²: the rail is stiffer over the sleepers (measured 0.23)
    # the ring is exactly bay-periodic: one sleeper period later the response repeats
    n_per = round(FS * TRACK.spacing_m / v)  # 768 samples = 0.6 m
    late = r.t_s[:-n_per] > 0.15
    rep = np.abs(r.accel_ms2[n_per:] - r.accel_ms2[:-n_per])[late]
    assert np.max(rep) < 1e-6 * np.max(np.abs(r.accel_ms2))
    nikex = DiscreteTrack.from_track_model(load_track("nikex"))
    assert nikex.modes == 1
    assert not nikex.discrete_support
    rc = simulate(nikex, x, np.zeros(2), v, M_W, C_H, Q, FS, duration_s=0.6)
    # continuous support: once the start-up transient is gone the ride is smooth
    # (measured 0.27 m/s² peak ripple on ballasted track, 6e-6 m/s² here after 0.5 s)
    assert np.max(np.abs(rc.accel_ms2[rc.t_s > 0.5])) < 1e-4


def test_continuous_track_receptance_matches_double_beam():
    """Nikex lumped at 0.125 m with one harmonic per bay: < 0.5 dB from 20 Hz to 3 kHz."""
    nk = load_track("nikex")
    tr = DiscreteTrack.from_track_model(nk)
    f = np.geomspace(20.0, 3000.0, 120)
    d = _db(discrete_receptance(tr, f), nk.double.receptance(f))
    assert np.max(np.abs(d)) < 0.5


# 5 ------------------------------------------------------------------------------------------
def test_deep_dip_at_speed_loses_contact_without_blow_up():
    """2 mm × 0.2 m cosine dip at 40 m/s: the wheel flies (ÿ = −Q/M_w), lands, settles."""
    x = np.arange(0.0, 25.0, 0.001)
    y = np.zeros_like(x)
    d = (x > 5.0) & (x < 5.2)
    y[d] = -1e-3 * (1 - np.cos(2 * np.pi * (x[d] - 5.0) / 0.2))
    r = simulate(TRACK, x, y, 40.0, M_W, C_H, Q, FS, duration_s=0.4)
    assert np.all(np.isfinite(r.accel_ms2))
    assert np.all(np.isfinite(r.wheel_disp_m))
    lost = r.contact_lost
    assert lost.sum() > 20
    xl = r.x_m[lost]
    assert xl.min() > 5.0
    assert xl.max() < 5.3
    flying = r.contact_force_n == 0.0
    assert flying.sum() > 20
    assert np.all(lost[flying])  # open at the sample ⇒ flagged
    np.testing.assert_allclose(r.accel_ms2[flying], -Q / M_W, rtol=1e-12)  # free flight
    assert np.all(r.compression_m[flying] <= 0.0)  # a gap
    assert np.all(r.contact_force_n >= 0.0)
    assert 1.5 * Q < r.contact_force_n.max() < 10.0 * Q  # landing impact, bounded
    assert r.contact_force_n[r.t_s > 0.35].mean() == pytest.approx(Q, rel=0.01)


# integrator --------------------------------------------------------------------------------
@pytest.mark.parametrize("fs_step", [2400.0, 6400.0, 25600.0, 51200.0, 102400.0])
def test_linearised_step_map_is_stable(fs_step):
    """Implicit contact: spectral radius < 1 well beyond the rail-contact frequency."""
    for pos in ("midspan", "support"):
        assert step_map_spectral_radius(TRACK, M_W, K_H, 1.0 / fs_step, pos) < 1.0


def test_rail_contact_mass_and_frequency():
    """Truncated rail's local mass ≈ m1·λ_min/2; rail-contact frequency a few kHz."""
    m_eff = rail_contact_mass(TRACK, "midspan")
    assert m_eff == pytest.approx(54.43 * TRACK.shortest_wavelength_m() / 2.0, rel=0.02)
    assert rail_contact_mass(TRACK, "support") == pytest.approx(m_eff, rel=1e-6)
    f_c = rail_contact_frequency_hz(TRACK, M_W, K_H)
    assert f_c == pytest.approx(math.sqrt(K_H * (1 / M_W + 1 / m_eff)) / (2 * math.pi))
    assert 2000.0 < f_c < 3000.0  # measured 2356 Hz
    assert 1.0 / (FS * 2) < 2.0 / (2 * math.pi * f_c)  # the default step would even do explicitly


@pytest.mark.skipif(not _kernel.HAVE_NUMBA, reason="numba not installed")
def test_numpy_fallback_matches_jit(monkeypatch):
    x = np.arange(0.0, 10.0, 0.001)
    y = 20e-6 * np.sin(2 * np.pi * x / 0.05)
    y[(x > 1.0) & (x < 1.1)] -= 1e-3
    r1 = simulate(TRACK, x, y, 40.0, M_W, C_H, Q, FS, duration_s=0.04)
    monkeypatch.setattr(_kernel, "get_run", lambda: _kernel._run_np)
    r2 = simulate(TRACK, x, y, 40.0, M_W, C_H, Q, FS, duration_s=0.04)
    assert r1.contact_lost.any()
    np.testing.assert_allclose(r2.accel_ms2, r1.accel_ms2, atol=1e-8 * np.abs(r1.accel_ms2).max())
    np.testing.assert_array_equal(r2.contact_lost, r1.contact_lost)


# API ---------------------------------------------------------------------------------------
def test_speed_profiles_and_distance():
    x, y = np.array([0.0, 100.0]), np.zeros(2)
    r = simulate(TRACK, x, y, 20.0, M_W, C_H, Q, 2560.0, distance_m=10.0)
    assert r.x_m[-1] >= 10.0
    assert r.x_m[-2] < 10.0
    assert r.t_s[1] == pytest.approx(1 / 2560.0)
    r2 = simulate(TRACK, x, y, lambda t: 10.0 + 20.0 * t, M_W, C_H, Q, 2560.0, duration_s=1.0)
    t_end = r2.t_s[-1]
    assert r2.x_m[-1] == pytest.approx(10.0 * t_end + 10.0 * t_end**2, rel=1e-9)
    v_arr = np.linspace(0.0, 30.0, 2561)
    r3 = simulate(TRACK, x, y, v_arr, M_W, C_H, Q, 2560.0, distance_m=5.0)
    assert r3.x_m[-1] >= 5.0
    assert r3.n_samples == r3.accel_ms2.size == r3.contact_lost.size


@pytest.mark.parametrize(
    "kwargs",
    [
        {"duration_s": 1.0, "distance_m": 1.0},
        {},
        {"duration_s": 10.0},  # runs off the 10 m geometry at 20 m/s
        {"duration_s": 0.1, "substeps": 0},
        {"duration_s": 0.1, "M_w": 0.0},
        {"duration_s": 0.1, "speed": -1.0},
        {"distance_m": 1.0, "speed": 0.0},
        {"duration_s": 0.1, "speed": np.ones(10)},  # array too short
    ],
)
def test_bad_inputs_raise(kwargs):
    args = {"speed": 20.0, "M_w": M_W}
    args.update({k: kwargs.pop(k) for k in list(kwargs) if k in args})
    with pytest.raises(PhysicsInputError):
        simulate(TRACK, [0.0, 10.0], [0.0, 0.0], args["speed"], args["M_w"], C_H, Q, FS, **kwargs)


@pytest.mark.parametrize(
    "kwargs", [{"n_bays": 3}, {"modes": 4}, {"modes": 0}, {"rail_loss_factor": 0.0}]
)
def test_bad_track_raises(kwargs):
    with pytest.raises(PhysicsInputError):
        DiscreteTrack.from_double_beam(SEED.double, 0.6, **kwargs)
