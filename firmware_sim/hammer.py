"""Hammer test on real track, simulated on the independent physics tier.

Esveld (1997) section 3.6: an impact hammer strikes the rail head, an
accelerometer on the rail beside the loading point records the response, and
force and acceleration are recorded for several hits. Here the track is the
simulator's own discretely supported rail (:class:`~firmware_sim.physics.track.DiscreteTrack`,
Fig. 17c, section 3.4.5: Euler rail on pads, sleepers and ballast, a
bay-periodic ring solved by Bloch modes), *not* the measuring side's continuous
double beam of 3.4.4, so that a track-model fit (``corrmeas hammer --model
double-beam``) validated on these records is tested against physics it does
not share. Only the CSV container and I/O of :mod:`corrmeas.dynamics.hammer`
(:class:`HammerTest`) and the track *description* (:class:`TrackModel`) are
borrowed from the measuring side.

Model and integration
---------------------
Each hit is a half-sine force pulse ``F(t) = P·sin(π(t − t₀)/T)`` for
``t₀ ≤ t ≤ t₀ + T`` (pushing the rail down) at ring position x. Every complex
mode of the ring obeys ``dη_m/dt = λ_m·η_m + β_m(x)·F`` and the rail
displacement (positive up) is ``y = Re Σ γ_m(x)·η_m``
(:func:`~firmware_sim.physics.track.mode_coefficients`).

The modes are advanced on an internal grid of ``h = 1/(oversample·fs)``
(default 16·fs = 320 kHz) by the exact exponential integrator for a force that
is piecewise linear between grid points (first-order hold)::

    η_{j+1} = e^{λh}·η_j + β·(h(φ₁ − φ₂)·F_j + h·φ₂·F_{j+1}),
    φ₁ = (e^{λh} − 1)/(λh),   φ₂ = (e^{λh} − 1 − λh)/(λh)²

There is no step-size error for that force, and the force recorded is the same
interpolant, so A/F is exact up to the internal grid's own aliasing: the
interpolant's spectrum near multiples of 1/h, ≈ (f·h)² of its value at f,
folds back with the modal model's high-frequency inertance −D. That error
falls as 1/oversample²: at 16·fs it is ≤ 3e-4 in magnitude and ≤ 0.03° below
2 kHz (8·fs: 7e-4, 0.06°). After the pulse the modes decay freely,
``η(t) = η(t_e)·e^{λ(t − t_e)}``, evaluated in closed form (blocks of a matrix
product), so a 5-hit test of 0.25 s takes about 0.2 s (seed-ballasted).

Acceleration, from the modal states — no numerical differentiation. With
``dη/dt = λη + βF``::

    ẏ = Re Σ γ(λη + βF) = Re Σ γλη                 (Σ γ_m·β_m = 0)
    ÿ = Re Σ γλ(λη + βF) = Re Σ γλ²η + D·F,        D = Re Σ γ_m·λ_m·β_m

``Σ γβ = 0`` exactly: it is the (displacement, velocity) block of V·V⁻¹ of the
first-order eigenproblem, i.e. a point force does not make the displacement
jump, so ``dF/dt`` never enters ÿ (checked at run time). ``D`` (≈ −0.15 1/kg
for the presets) is the instantaneous acceleration per newton, the inverse of
the modal model's high-frequency apparent mass. The recorded acceleration is
**in the direction of the force** (down), ``a = −ÿ``, so that the inertance
``A/F = −ω²·H`` with ``H`` the receptance of
:func:`~firmware_sim.physics.track.discrete_receptance` (deflection in the
direction of the load, static value > 0, ``Im H ≤ 0`` for ``exp(iωt)``): at low
frequency A/F is negative real, at impact ``a = −D·F > 0``.

Anti-aliasing
-------------
The ring's modal truncation lies far above fs/2 (seed-ballasted: up to 31 kHz;
embedded rail: 29 kHz; Nikex: 10.3 kHz), and the direct term D·F is broadband,
so the internal signals are *not* band-limited to fs/2. Both channels — force
and acceleration — go through the same linear-phase (zero-delay) Kaiser FIR at
the internal rate before they are decimated to fs, as a DAQ with matched
anti-alias filters would record them: pass band to 0.4·fs, stop band
(≥ 100 dB) from 0.5·fs, so the records are alias-free to 0.4·fs. Because the
filter is the same on both channels, A/F is unchanged by it.

Record length
-------------
The slowest mode that the position excites (the least-damped mode with
``|γβ|`` above 1e-9 of the largest) must decay by ``MIN_DECAY_DB`` (60 dB)
between the end of the longest pulse and the end of the record, otherwise the
spectra leak and :class:`~corrmeas.errors.PhysicsInputError` is raised naming
the duration needed. Seed-ballasted midspan: the pinned–pinned mode (1255 Hz,
σ = 99 1/s) needs 70 ms after the pulse; above a support it has a node and the slowest is the
heavily damped track mode.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from corrmeas.dynamics.hammer import MIN_HITS, HammerTest
from corrmeas.dynamics.presets import TrackModel
from corrmeas.errors import ConfigError, PhysicsInputError
from firmware_sim import __version__
from firmware_sim.physics.interaction import _phi12
from firmware_sim.physics.track import DiscreteTrack, Position, _position_m, mode_coefficients

__all__ = [
    "AA_PASS_FRACTION",
    "AA_STOP_DB",
    "AA_STOP_FRACTION",
    "MIN_DECAY_DB",
    "OVERSAMPLE",
    "TRUTH_FORMAT",
    "HammerSimulation",
    "anti_alias_fir",
    "hammer_truth",
    "scaled_track",
    "simulate_hammer",
    "simulate_hammer_test",
    "slowest_mode",
    "source_commit",
    "track_parameters",
]

OVERSAMPLE = 16
"""Internal grid: this many steps per output sample (320 kHz for fs = 20 kHz)."""

AA_PASS_FRACTION = 0.4
AA_STOP_FRACTION = 0.5
AA_STOP_DB = 100.0
"""Anti-alias FIR: pass band to 0.4·fs, ≥ 100 dB stop band from 0.5·fs."""

MIN_DECAY_DB = 60.0
"""The slowest excited mode must decay by this much within the record, dB."""

PARTICIPATION_FLOOR = 1e-9
"""A mode with |γβ| below this fraction of the largest is not excited at the position."""

PULSE_SPREAD = 0.15
PEAK_SPREAD = 0.30
"""Per-hit spread (uniform, ±) of the pulse duration and the peak force."""

_CHUNK = 1024
"""Internal samples per block of the closed-form free decay (a matrix product)."""


@dataclass(frozen=True, eq=False)
class HammerSimulation:
    """A simulated hammer test with what made it.

    Attributes
    ----------
    test : HammerTest
        The records as corrmeas reads them (noise included).
    clean_force_n, clean_accel_ms2 : ndarray, (hits, n_samples)
        The same channels without noise (anti-alias filtered).
    pulse_s, peak_n, onset_s : ndarray, (hits,)
        Each hit's half-sine duration, peak force and start time.
    position : "midspan", "support" or float
        As requested; ``position_m`` the ring coordinate (supports at multiples
        of the spacing).
    noise_std_force_n, noise_std_accel_ms2 : ndarray, (hits,)
        Standard deviation of the white noise added to each hit's channels.
    slowest_mode_hz, slowest_decay_per_s : float
        The least-damped excited mode: |λ|/2π and −Re λ.
    decay_db : float
        Its decay from the end of the longest pulse to the end of the record.
    oversample : int
        Internal steps per output sample.
    pretrigger_s, noise_rel : float
        As requested.
    seed : int or None
        As requested.
    """

    test: HammerTest
    clean_force_n: NDArray[np.float64]
    clean_accel_ms2: NDArray[np.float64]
    pulse_s: NDArray[np.float64]
    peak_n: NDArray[np.float64]
    onset_s: NDArray[np.float64]
    position: Position
    position_m: float
    noise_std_force_n: NDArray[np.float64]
    noise_std_accel_ms2: NDArray[np.float64]
    slowest_mode_hz: float
    slowest_decay_per_s: float
    decay_db: float
    oversample: int
    pretrigger_s: float
    noise_rel: float
    seed: int | None

    def hits(self) -> list[dict[str, float]]:
        """Per-hit pulse parameters, for a truth file."""
        return [
            {"pulse_ms": 1e3 * float(t), "peak_n": float(p), "onset_s": float(o)}
            for t, p, o in zip(self.pulse_s, self.peak_n, self.onset_s, strict=True)
        ]


# ---------------------------------------------------------------------------
# track variants


def _scale(name: str, value: float, *, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name} must be a number, got {value!r}") from err
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not zero_ok):
        raise ConfigError(f"{name} must be {'>= 0' if zero_ok else '> 0'}, got {value!r}")
    return v


def scaled_track(
    model: TrackModel,
    pad_scale: float = 1.0,
    foundation_scale: float = 1.0,
    *,
    pad_damping_scale: float | None = None,
    foundation_damping_scale: float | None = None,
) -> TrackModel:
    """A variant of a track with its pad and foundation stiffness scaled.

    ``k1 → pad_scale·k1`` and ``k2 → foundation_scale·k2`` of the double beam.
    The damping follows its stiffness by default (``c1`` scaled by
    ``pad_scale``, ``c2`` by ``foundation_scale``), which keeps each layer's
    loss factor c·ω/k; give ``pad_damping_scale`` / ``foundation_damping_scale``
    to scale it independently. EI, m1, m2 and the sleeper spacing are kept.

    The single beam (which the simulator does not use) is kept consistent
    with it: its stiffness and damping are scaled by the ratio of the double
    beam's static series stiffness k1·k2/(k1 + k2) after and before, which keeps
    its static deflection equal to the double beam's and its loss factor.

    The name gets a suffix such as ``" (pad ×1.3, foundation ×0.7)"`` when a
    scale is not 1.

    Raises
    ------
    ConfigError
        A stiffness scale that is not > 0, or a damping scale that is not >= 0.
    """
    ps = _scale("pad_scale", pad_scale)
    fsc = _scale("foundation_scale", foundation_scale)
    pds = ps if pad_damping_scale is None else _scale(
        "pad_damping_scale", pad_damping_scale, zero_ok=True)
    fds = fsc if foundation_damping_scale is None else _scale(
        "foundation_damping_scale", foundation_damping_scale, zero_ok=True)
    d = model.double
    double = dataclasses.replace(d, k1=d.k1 * ps, c1=d.c1 * pds, k2=d.k2 * fsc, c2=d.c2 * fds)
    ratio = double.static_stiffness() / d.static_stiffness()
    single = dataclasses.replace(model.single, k=model.single.k * ratio,
                                 c=model.single.c * ratio)
    parts = [
        f"{label} ×{value:g}"
        for label, value, default in (
            ("pad", ps, 1.0),
            ("foundation", fsc, 1.0),
            ("pad damping", pds, ps),
            ("foundation damping", fds, fsc),
        )
        if value != default
    ]
    suffix = f" ({', '.join(parts)})" if parts else ""
    return dataclasses.replace(
        model,
        name=model.name + suffix,
        description=model.description + suffix,
        single=single,
        double=double,
    )


# ---------------------------------------------------------------------------
# simulation


def anti_alias_fir(oversample: int) -> NDArray[np.float64]:
    """The anti-alias FIR at the internal rate (taps, odd length, unit DC gain).

    Kaiser design: pass band to ``AA_PASS_FRACTION``·fs, at least ``AA_STOP_DB``
    attenuation from ``AA_STOP_FRACTION``·fs, fs the output rate.
    """
    r = int(oversample)
    nyq = 0.5 * r  # in units of fs
    numtaps, beta = signal.kaiserord(AA_STOP_DB, (AA_STOP_FRACTION - AA_PASS_FRACTION) / nyq)
    numtaps |= 1
    cutoff = 0.5 * (AA_PASS_FRACTION + AA_STOP_FRACTION)
    taps = signal.firwin(numtaps, cutoff, window=("kaiser", beta), fs=float(r))
    return np.asarray(taps, dtype=np.float64)


def slowest_mode(track: DiscreteTrack, position: Position = "midspan") -> tuple[float, float]:
    """(|λ|/2π in Hz, −Re λ in 1/s) of the least-damped mode excited at `position`.

    A mode counts as excited when its point residue |γ_m·β_m| is at least
    ``PARTICIPATION_FLOOR`` of the largest (a mode with a node at the position,
    such as the pinned–pinned mode above a support, does not count).
    """
    gam, bet = mode_coefficients(track, _position_m(track, position))
    res = np.abs(gam * bet)
    lam = track.basis.lam
    live = np.flatnonzero(res >= PARTICIPATION_FLOOR * res.max())
    m = live[np.argmin(-lam.real[live])]
    return float(abs(lam[m]) / (2.0 * math.pi)), float(-lam.real[m])


def _check(
    hits: int,
    fs_hz: float,
    duration_s: float,
    pretrigger_s: float,
    pulse_ms: float,
    peak_n: float,
    noise_rel: float,
    oversample: int,
) -> None:
    if isinstance(hits, bool) or int(hits) != hits or hits < MIN_HITS:
        raise ConfigError(f"hits must be an integer >= {MIN_HITS}, got {hits!r}")
    if isinstance(oversample, bool) or int(oversample) != oversample or oversample < 2:
        raise ConfigError(f"oversample must be an integer >= 2, got {oversample!r}")
    for name, value in (("fs_hz", fs_hz), ("duration_s", duration_s), ("pulse_ms", pulse_ms),
                        ("peak_n", peak_n)):
        _scale(name, value)
    _scale("pretrigger_s", pretrigger_s, zero_ok=True)
    _scale("noise_rel", noise_rel, zero_ok=True)
    longest = 1e-3 * pulse_ms * (1.0 + PULSE_SPREAD)
    if 1e-3 * pulse_ms * (1.0 - PULSE_SPREAD) * fs_hz < 4.0:
        raise ConfigError(
            f"pulse_ms={pulse_ms!r} is too short for fs_hz={fs_hz!r}: the shortest pulse "
            "must span at least 4 samples"
        )
    if pretrigger_s + 1.0 / fs_hz + longest >= duration_s:
        raise ConfigError(
            f"duration_s={duration_s!r} does not hold the pretrigger ({pretrigger_s!r} s) "
            f"and the pulse ({longest * 1e3:.3g} ms)"
        )


def simulate_hammer(
    track: DiscreteTrack,
    *,
    position: Position = "midspan",
    hits: int = 5,
    fs_hz: float = 20_000.0,
    duration_s: float = 0.25,
    pretrigger_s: float = 0.01,
    pulse_ms: float = 0.8,
    peak_n: float = 5e3,
    noise_rel: float = 0.003,
    seed: int | None = 0,
    oversample: int = OVERSAMPLE,
) -> HammerSimulation:
    """Simulate a hammer test (see the module docstring); keep what made it.

    Parameters as :func:`simulate_hammer_test`, plus ``oversample`` (internal
    steps per output sample, ≥ 2).
    """
    _check(hits, fs_hz, duration_s, pretrigger_s, pulse_ms, peak_n, noise_rel, oversample)
    hits, r = int(hits), int(oversample)
    fs = float(fs_hz)
    n_out = round(duration_s * fs)
    h = 1.0 / (r * fs)
    x = _position_m(track, position)

    rng = np.random.default_rng(seed)
    pulse_s = 1e-3 * pulse_ms * (1.0 + PULSE_SPREAD * rng.uniform(-1.0, 1.0, hits))
    peaks = peak_n * (1.0 + PEAK_SPREAD * rng.uniform(-1.0, 1.0, hits))
    onset_s = pretrigger_s + rng.uniform(0.0, 1.0, hits) / fs  # the trigger is not on a sample

    f_hz, sigma = slowest_mode(track, position)
    tail = n_out / fs - float(np.max(onset_s + pulse_s))
    decay_db = 20.0 / math.log(10.0) * sigma * tail
    if decay_db < MIN_DECAY_DB:
        need = float(np.max(onset_s + pulse_s)) + MIN_DECAY_DB * math.log(10.0) / 20.0 / sigma
        raise PhysicsInputError(
            f"duration_s={duration_s!r} is too short for {track.name or 'the track'}: its "
            f"slowest mode ({f_hz:.0f} Hz, decay rate {sigma:.3g} 1/s) decays only "
            f"{decay_db:.0f} dB within the record; need >= {need:.3g} s for "
            f"{MIN_DECAY_DB:.0f} dB"
        )

    force_int, accel_int = _internal_response(track, x, h, n_out * r, pulse_s, peaks, onset_s)
    taps = anti_alias_fir(r)
    force = signal.resample_poly(force_int, 1, r, axis=1, window=taps, padtype="constant")
    accel = signal.resample_poly(accel_int, 1, r, axis=1, window=taps, padtype="constant")

    sd_f = noise_rel * np.max(np.abs(force), axis=1)
    sd_a = noise_rel * np.max(np.abs(accel), axis=1)
    noisy_f = force + sd_f[:, None] * rng.standard_normal(force.shape)
    noisy_a = accel + sd_a[:, None] * rng.standard_normal(accel.shape)
    return HammerSimulation(
        test=HammerTest(fs_hz=fs, force_n=noisy_f, accel_ms2=noisy_a),
        clean_force_n=force,
        clean_accel_ms2=accel,
        pulse_s=pulse_s,
        peak_n=peaks,
        onset_s=onset_s,
        position=position,
        position_m=x,
        noise_std_force_n=sd_f,
        noise_std_accel_ms2=sd_a,
        slowest_mode_hz=f_hz,
        slowest_decay_per_s=sigma,
        decay_db=decay_db,
        oversample=r,
        pretrigger_s=float(pretrigger_s),
        noise_rel=float(noise_rel),
        seed=seed,
    )


def simulate_hammer_test(
    track: DiscreteTrack,
    *,
    position: Position = "midspan",
    hits: int = 5,
    fs_hz: float = 20_000.0,
    duration_s: float = 0.25,
    pretrigger_s: float = 0.01,
    pulse_ms: float = 0.8,
    peak_n: float = 5e3,
    noise_rel: float = 0.003,
    seed: int | None = 0,
) -> HammerTest:
    """Simulated hammer test on `track`: force and rail acceleration, `hits` hits.

    Parameters
    ----------
    track : DiscreteTrack
        The track (e.g. ``DiscreteTrack.from_track_model(load_track("nikex"))``).
    position : "midspan", "support" or float
        Where the hammer strikes and the accelerometer sits: mid-bay, above a
        support, or a ring coordinate in m (supports at multiples of the spacing).
    hits : int
        Number of hits (≥ 2).
    fs_hz : float
        Output sample rate, Hz.
    duration_s : float
        Record length per hit, s (the response must decay by 60 dB in it).
    pretrigger_s : float
        Time before the pulse, s (each hit's onset lies a random fraction of
        a sample later).
    pulse_ms : float
        Half-sine duration, ms; each hit draws ±15 % (uniform). First zero of
        the force spectrum at 1.5/T (1.9 kHz for 0.8 ms).
    peak_n : float
        Peak force, N; each hit draws ±30 % (uniform).
    noise_rel : float
        White noise added to each channel of each hit, standard deviation
        relative to that channel's peak.
    seed : int or None
        Seed of every random draw; the same seed gives the same records.

    Returns
    -------
    HammerTest
        Force (N, down) and acceleration (m/s², in the direction of the force),
        ready for :func:`corrmeas.dynamics.hammer.save_hammer_test`.

    Raises
    ------
    ConfigError
        A parameter out of range (named).
    PhysicsInputError
        The record is too short for the response to decay (the duration
        needed is named).
    """
    return simulate_hammer(
        track, position=position, hits=hits, fs_hz=fs_hz, duration_s=duration_s,
        pretrigger_s=pretrigger_s, pulse_ms=pulse_ms, peak_n=peak_n, noise_rel=noise_rel,
        seed=seed,
    ).test


def _internal_response(
    track: DiscreteTrack,
    x: float,
    h: float,
    n_int: int,
    pulse_s: NDArray[np.float64],
    peaks: NDArray[np.float64],
    onset_s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Force and downward rail acceleration of every hit on the internal grid of step h."""
    lam = track.basis.lam
    gam, bet = mode_coefficients(track, x)
    D = float(np.sum(gam * lam * bet).real)
    jump = abs(complex(np.sum(gam * bet)))
    if jump > 1e-9 * abs(D) * h:  # displacement would jump under a point force
        raise PhysicsInputError(f"modal data inconsistent: |Σγβ| = {jump:.3g}")
    z = lam * h
    phi1, phi2 = _phi12(z)
    E = np.exp(z)
    b0 = h * (phi1 - phi2) * bet
    b1 = h * phi2 * bet
    out2 = gam * lam * lam  # ÿ = Re Σ out2·η + D·F
    t = np.arange(n_int) * h
    hits = pulse_s.size
    force = np.zeros((hits, n_int))
    accel = np.zeros((hits, n_int))
    start = np.empty(hits, dtype=np.int64)
    eta_end = np.empty((hits, lam.size), dtype=np.complex128)
    for i in range(hits):
        tau = (t - onset_s[i]) / pulse_s[i]
        on = (tau > 0.0) & (tau < 1.0)
        force[i, on] = peaks[i] * np.sin(math.pi * tau[on])
        j0 = int(np.flatnonzero(on)[0]) - 1  # last zero sample before the pulse
        j1 = int(np.flatnonzero(on)[-1]) + 1  # first zero sample after it
        if j1 >= n_int:
            raise PhysicsInputError("the pulse does not end within the record")
        eta = np.zeros(lam.size, dtype=np.complex128)
        for j in range(j0, j1):
            eta = E * eta + b0 * force[i, j] + b1 * force[i, j + 1]
            accel[i, j + 1] = float(np.dot(out2, eta).real) + D * force[i, j + 1]
        start[i] = j1
        eta_end[i] = eta
    _free_decay(lam * h, out2, eta_end, start, accel)
    return force, -accel


def _free_decay(
    z: NDArray[np.complex128],
    out2: NDArray[np.complex128],
    eta_end: NDArray[np.complex128],
    start: NDArray[np.int64],
    accel: NDArray[np.float64],
) -> None:
    """Fill ``accel[i, start[i]+1:]`` with ``Re Σ out2·η_end·e^{z·k}``, k = 1, 2, …

    Blocks of ``_CHUNK`` samples share the matrix ``e^{z·k'}``, k' < _CHUNK; each
    block's start value is the closed-form ``η_end·e^{z·k₀}`` (no accumulated
    rounding).
    """
    n_int = accel.shape[1]
    k = np.arange(1, _CHUNK + 1)
    P = np.exp(z[:, None] * k[None, :])  # (modes, chunk)
    rows: list[NDArray[np.complex128]] = []
    where: list[tuple[int, int, int]] = []
    for i in range(eta_end.shape[0]):
        c = out2 * eta_end[i]
        for k0 in range(0, n_int - 1 - int(start[i]), _CHUNK):
            rows.append(c * np.exp(z * k0))
            where.append((i, int(start[i]) + k0 + 1, len(rows) - 1))
    if not rows:
        return
    blocks = (np.stack(rows) @ P).real
    for i, a, row in where:
        b = min(n_int, a + _CHUNK)
        accel[i, a:b] = blocks[row, : b - a]


TRUTH_FORMAT = "firmware_sim.hammer-truth/1"
"""``format`` of the truth JSON written by ``firmware-sim hammer --truth``."""

_UNITS = {
    "EI": "N·m²", "m1": "kg/m", "m2": "kg/m", "k1": "N/m²", "c1": "N·s/m²",
    "k2": "N/m²", "c2": "N·s/m²", "spacing_m": "m",
}


def track_parameters(track: DiscreteTrack) -> dict[str, Any]:
    """The simulated track: per-metre double beam (EI, m1, m2, k1, c1, k2, c2), spacing, ring."""
    b = track.beam
    return {
        "name": track.name,
        "EI": b.EI,
        "m1": b.m1,
        "m2": b.m2,
        "k1": b.k1,
        "c1": b.c1,
        "k2": b.k2,
        "c2": b.c2,
        "spacing_m": track.spacing_m,
        "discrete_support": track.discrete_support,
        "n_bays": track.n_bays,
        "modes": track.modes,
        "ring_length_m": track.ring_length_m,
        "rail_loss_factor": track.rail_loss_factor,
        "pinned_pinned_hz": track.pinned_pinned_hz() if track.discrete_support else None,
    }


def source_commit() -> str | None:
    """The git commit of the simulator's source (``…-dirty`` if modified), or None."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10, check=True)
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    sha = head.stdout.strip()
    if not sha:
        return None
    return sha + ("-dirty" if status.stdout.strip() else "")


def hammer_truth(
    sim: HammerSimulation,
    track: DiscreteTrack,
    *,
    source: str,
    scales: dict[str, float],
    base: TrackModel | None = None,
) -> dict[str, Any]:
    """The truth document of a simulated test (what ``--truth`` writes as JSON).

    Parameters
    ----------
    sim : HammerSimulation
    track : DiscreteTrack
        The track simulated (after scaling).
    source : str
        The preset name or TOML path it came from.
    scales : dict
        ``pad``, ``foundation``, ``pad_damping``, ``foundation_damping``.
    base : TrackModel, optional
        The unscaled track, recorded as ``base_track``.
    """
    taps = anti_alias_fir(sim.oversample)
    doc: dict[str, Any] = {
        "format": TRUTH_FORMAT,
        "creator": f"firmware_sim {__version__}",
        "commit": source_commit(),
        "model": "discrete support (firmware_sim.physics.track.DiscreteTrack), Euler rail",
        "source": source,
        "track": track_parameters(track),
        "units": _UNITS,
        "scales": dict(scales),
        "position": sim.position,
        "position_m": sim.position_m,
        "acquisition": {
            "fs_hz": sim.test.fs_hz,
            "samples_per_hit": sim.test.n_samples,
            "duration_s": sim.test.n_samples / sim.test.fs_hz,
            "pretrigger_s": sim.pretrigger_s,
            "hits": sim.test.n_hits,
            "noise_rel": sim.noise_rel,
            "seed": sim.seed,
            "internal_rate_hz": sim.oversample * sim.test.fs_hz,
            "anti_alias": {"pass_hz": AA_PASS_FRACTION * sim.test.fs_hz,
                           "stop_hz": AA_STOP_FRACTION * sim.test.fs_hz,
                           "stop_db": AA_STOP_DB, "taps": int(taps.size),
                           "linear_phase": True, "same_on_both_channels": True},
        },
        "hits": sim.hits(),
        "noise_std_force_n": [float(v) for v in sim.noise_std_force_n],
        "noise_std_accel_ms2": [float(v) for v in sim.noise_std_accel_ms2],
        "slowest_mode": {"frequency_hz": sim.slowest_mode_hz,
                         "decay_rate_per_s": sim.slowest_decay_per_s,
                         "decay_in_record_db": sim.decay_db},
        "conventions": {
            "force": "hammer force pushing the rail down, N",
            "accel": "rail acceleration beside the hammer, in the direction of the force, m/s²",
            "inertance": "A/F = -ω²·H, H the point receptance (deflection along the load, "
                         "static H > 0, exp(iωt)): negative real at low frequency",
        },
    }
    if base is not None:
        d = base.double
        doc["base_track"] = {"name": base.name, "EI": d.EI, "m1": d.m1, "m2": d.m2,
                             "k1": d.k1, "c1": d.c1, "k2": d.k2, "c2": d.c2,
                             "sleeper_spacing_m": base.sleeper_spacing_m}
    return doc
