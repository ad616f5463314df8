"""Wheel–rail interaction in the time domain: a non-linear Hertz wheel on discrete supports.

The simulator's independent physics tier. The measuring side inverts the linear,
continuous-support transfer function H_ÿ (eq. 2.53); this module generates
axle-box acceleration from a model that shares none of its simplifications, so
that the inversion can be validated without circularity.

Model (signs positive up, as in ``corrmeas.dynamics.transfer``)
---------------------------------------------------------------
* Wheel: a rigid unsprung mass M_w under a constant downward force Q (its share
  of gravity plus the primary-suspension preload), so ``M_w·ÿ_w = F − Q``
  (eq. 2.42 with the static load made explicit). The axle-box acceleration is
  ÿ_w = (F − Q)/M_w, exact at every sample.
* Contact: non-linear Hertz spring (eq. 2.40) ``F = C_H·max(δ, 0)^(3/2)`` with
  compression ``δ = y_g + y_r − y_w`` (eq. 2.45 with the signs of
  ``transfer.py``): y_g the rail geometry under the wheel (bump > 0),
  y_r the rail displacement at the contact point. δ ≤ 0 means loss of contact
  (F = 0). Point contact: the contact patch's geometric filtering of very short
  wavelengths is not modelled.
* Track: :class:`~firmware_sim.physics.track.DiscreteTrack` — an Euler rail on
  discrete pads, sleepers and ballast (Fig. 17c), closed into a bay-periodic
  ring and represented by its complex Bloch modes. The wheel runs round the ring
  (ring position = (chainage + offset) mod L): the track stays finite, the
  distance is unbounded, and the position within the sleeper bay cycles, so the
  sleeper-passing (parametric) excitation is kept. The geometry y_g(x) is a
  sampled profile on a distance grid, interpolated with a C² cubic spline (a
  piecewise-linear profile would put curvature impulses into ÿ_w at each
  sample).
* Speed v(t) ≥ 0 is prescribed (no traction dynamics); x(t) = x0 + ∫v dt.

Integrator
----------
Per mode, ``dη_m/dt = λ_m·η_m + β_m(x_c)·F`` and ``y_r = Re Σ γ_m(x_c)·η_m``
(``track.mode_coefficients``). Over a step h the linear track is integrated
*exactly* (exponential integrator) with the input β·F taken linear in time
(first-order hold):

    η⁺ = e^{λh}·η + h(φ₁ − φ₂)(λh)·β(x_n)·F_n + h·φ₂(λh)·β(x_{n+1})·F_{n+1}
    φ₁(z) = (e^z − 1)/z,   φ₂(z) = (e^z − 1 − z)/z²

and the wheel exactly for a force linear in time. The unknown F_{n+1} enters
y_r, y_w and so δ_{n+1} affinely, ``δ = D − s·F`` with s > 0 (the track's and
the wheel's short-time compliance), and the Hertz law makes that one scalar
equation ``δ + s·C_H·δ^(3/2) = D``, solved by Newton (monotone, 2–4 iterations)
or F = 0 when D ≤ 0. The contact is therefore implicit, the track modes are exact
at any step, and the cost per step is linear in the number of modes.

Step size: the retained modes reach ≈ 31 kHz (free-rail bending at the 0.24 m
cut-off), but they are integrated exactly and impose no limit. The contact
resonances are: the wheel on the Hertz spring, √(k_H/M_w)/2π ≈ 320 Hz for the
values of Esveld (1997) (lower with the track compliance in series), and the Hertz spring
between the wheel and the rail's local mass (``rail_contact_mass``, 6.5 kg for
the seed-ballasted track with the default truncation), √(k_H·(1/M_w + 1/m_eff))/2π ≈
2.4 kHz (``rail_contact_frequency_hz``). An explicit contact would need
h < 2/ω ≈ 135 µs there; the implicit contact is stable well beyond: the
spectral radius of the step map linearised about static equilibrium
(``step_map_spectral_radius``) is < 1 for steps up to 1/2400 s (≈ 420 µs) on
all three presets, midspan and support (Nikex goes unstable at 1/1600 s);
the tests check 1/2400 … 1/102 400 s. Accuracy, not stability, sets the step:
with the default 2 substeps at 25.6 kHz (h = 19.5 µs, ω·h ≈ 0.3 at the
rail-contact frequency) the acceleration amplitude at 1 kHz is within 0.03 dB
of the 8-substep result.

Initial state: static equilibrium under Q at the start position (exact for
the truncated model), the wheel on the geometry with the geometry's slope times
the initial speed as vertical velocity. Starting at speed from the static
(not the moving-load) deflection leaves a transient of a few hundredths of a
m/s² that dies out in a few tenths of a second (seed-ballasted track at
20 m/s: the response on a flat rail is periodic with the sleeper period to
1e-6 m/s² after 0.1 s; Nikex: 0.02 m/s² in the first 0.2 s, below 1e-5 m/s²
after 0.5 s): discard the start, or subtract a flat-rail run of the same speed
profile.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from corrmeas.dynamics._validate import positive
from corrmeas.errors import PhysicsInputError
from firmware_sim.physics import _kernel
from firmware_sim.physics.track import DiscreteTrack, Position, _position_m, mode_coefficients

SpeedProfile = float | ArrayLike | Callable[[NDArray[np.float64]], ArrayLike]
"""Speed in m/s: a constant, an array sampled at the output instants i/fs, or v(t)."""

MAX_DURATION_S = 3600.0
"""Longest run that ``distance_m`` may imply, s."""


@dataclass(frozen=True, eq=False)
class InteractionResult:
    """One simulated wheel, sampled at ``fs_hz``.

    Attributes
    ----------
    t_s : ndarray, (n,)
        Sample times i/fs, s.
    x_m : ndarray, (n,)
        Wheel chainage at each sample, m.
    accel_ms2 : ndarray, (n,)
        Axle-box (wheel) vertical acceleration, m/s², positive up; zero in
        static equilibrium (gravity is not included).
    wheel_disp_m : ndarray, (n,)
        Wheel vertical displacement, m, positive up (0 = unloaded wheel on an
        undeflected, ungeometried rail).
    contact_force_n : ndarray, (n,)
        Hertz contact force, N (≥ 0).
    contact_lost : ndarray of bool, (n,)
        True when the contact was open at any integration substep since the
        previous sample.
    compression_m : ndarray, (n,)
        Hertz compression δ = y_g + y_r − y_w, m; negative = gap width.
    rail_disp_m : ndarray, (n,)
        Rail displacement under the wheel, m, positive up.
    fs_hz : float
        Sampling rate, Hz.
    substeps : int
        Integration steps per sample.
    """

    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    accel_ms2: NDArray[np.float64]
    wheel_disp_m: NDArray[np.float64]
    contact_force_n: NDArray[np.float64]
    contact_lost: NDArray[np.bool_]
    compression_m: NDArray[np.float64]
    rail_disp_m: NDArray[np.float64]
    fs_hz: float
    substeps: int

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.t_s.size)


def _phi12(z: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """φ₁(z) = (e^z − 1)/z and φ₂(z) = (e^z − 1 − z)/z², with series for small |z|."""
    z = np.asarray(z, dtype=np.complex128)
    small = np.abs(z) < 0.05
    zs = np.where(small, 1.0, z)
    ez = np.exp(zs)
    phi1 = (ez - 1.0) / zs
    phi2 = (ez - 1.0 - zs) / zs**2
    # Taylor: φ₁ = Σ z^k/(k+1)!, φ₂ = Σ z^k/(k+2)!
    s1 = np.zeros_like(z)
    s2 = np.zeros_like(z)
    term = np.ones_like(z)
    for k in range(12):
        s1 += term / math.factorial(k + 1)
        s2 += term / math.factorial(k + 2)
        term = term * z
    return np.where(small, s1, phi1), np.where(small, s2, phi2)


@dataclass(frozen=True, eq=False)
class _Stepper:
    """Discrete-time modal coefficients for one track and step h."""

    h: float
    E: NDArray[np.complex128]
    G0: NDArray[np.complex128]
    G1: NDArray[np.complex128]
    iq0: NDArray[np.int64]
    iq1: NDArray[np.int64]


def _stepper(track: DiscreteTrack, h: float) -> _Stepper:
    lam = track.basis.lam
    z = lam * h
    phi1, phi2 = _phi12(z)
    nz = np.abs(track.basis.out_coef) + np.abs(track.basis.in_coef) > 0.0
    cols = np.arange(nz.shape[1])
    iq0 = np.where(nz, cols, nz.shape[1]).min(axis=1).astype(np.int64)
    iq1 = (np.where(nz, cols, -1).max(axis=1) + 1).astype(np.int64)
    iq1 = np.maximum(iq1, iq0)
    return _Stepper(
        h=h,
        E=np.exp(z),
        G0=h * (phi1 - phi2),
        G1=h * phi2,
        iq0=iq0,
        iq1=iq1,
    )


def _speed_on_grid(
    speed: SpeedProfile, t: NDArray[np.float64], fs_hz: float
) -> NDArray[np.float64]:
    if callable(speed):
        v = np.asarray(speed(t), dtype=float)
        if v.shape != t.shape:
            if v.ndim == 0:
                v = np.full(t.shape, float(v))
            else:
                raise PhysicsInputError(
                    f"speed(t) must return an array shaped like t {t.shape}, got {v.shape}"
                )
    else:
        arr = np.asarray(speed, dtype=float)
        if arr.ndim == 0:
            v = np.full(t.shape, float(arr))
        elif arr.ndim == 1 and arr.size >= 1:
            t_arr = np.arange(arr.size) / fs_hz
            if t.size and t[-1] > t_arr[-1] + 0.5 / fs_hz:
                raise PhysicsInputError(
                    f"speed array covers {t_arr[-1]:.6g} s, the run needs {t[-1]:.6g} s"
                )
            v = np.interp(t, t_arr, arr)
        else:
            raise PhysicsInputError("speed must be a number, a 1-D array or a callable")
    if not np.all(np.isfinite(v)) or np.any(v < 0.0):
        raise PhysicsInputError("speed must be finite and >= 0 m/s")
    return v


def _n_samples(
    speed: SpeedProfile, fs_hz: float, duration_s: float | None, distance_m: float | None
) -> int:
    if (duration_s is None) == (distance_m is None):
        raise PhysicsInputError("give exactly one of duration_s and distance_m")
    if duration_s is not None:
        n = round(positive("duration_s", duration_s) * fs_hz)
        return max(n, 2)
    assert distance_m is not None
    dist = positive("distance_m", distance_m)
    if not callable(speed) and np.ndim(speed) == 0:
        v0 = float(np.asarray(speed, dtype=float))
        if not (math.isfinite(v0) and v0 > 0.0):
            raise PhysicsInputError(f"distance_m needs a speed > 0, got {v0!r}")
        return max(math.ceil(dist / v0 * fs_hz - 1e-9) + 1, 2)
    if not callable(speed) and np.ndim(speed) == 1:
        n_max = int(np.size(speed))
    else:
        n_max = int(MAX_DURATION_S * fs_hz) + 1
    chunk = int(fs_hz) + 1
    travelled = 0.0
    start = 0
    while start < n_max:
        stop = min(start + chunk, n_max)
        t = np.arange(max(start - 1, 0), stop, dtype=np.float64) / fs_hz
        v = _speed_on_grid(speed, t, fs_hz)
        seg = np.cumsum(0.5 * (v[1:] + v[:-1]) / fs_hz) + travelled
        hit = np.nonzero(seg >= dist)[0]
        if hit.size:
            return max(int(t[hit[0] + 1] * fs_hz + 0.5) + 1, 2)
        if seg.size:
            travelled = float(seg[-1])
        start = stop
    raise PhysicsInputError(
        f"distance_m={dist} is not reached: the speed profile covers {travelled:.6g} m"
    )


def simulate(
    track: DiscreteTrack,
    geometry_x_m: ArrayLike,
    geometry_m: ArrayLike,
    speed: SpeedProfile,
    M_w: float,
    C_H: float,
    static_load_n: float,
    fs_hz: float,
    *,
    duration_s: float | None = None,
    distance_m: float | None = None,
    substeps: int = 2,
    x0_m: float | None = None,
    support_offset_m: float = 0.0,
) -> InteractionResult:
    """Simulate one wheel rolling over a rail geometry on discretely supported track.

    Parameters
    ----------
    track : DiscreteTrack
        The track (:meth:`DiscreteTrack.from_track_model`).
    geometry_x_m, geometry_m : array_like
        Rail geometry y_g (m, positive up: a bump > 0, a dip < 0) sampled at
        strictly increasing chainages (m). Interpolated with a cubic spline; it
        must cover the whole run.
    speed : float, array_like or callable
        Speed ≥ 0 in m/s: a constant, an array of speeds at the output
        instants i/fs (linearly interpolated in between), or a function of the
        time array (s) returning speeds.
    M_w : float
        Unsprung mass of the wheel (half a wheelset), kg.
    C_H : float
        Hertz constant, N/m^(3/2) (``corrmeas.dynamics.hertz.hertz_constant``).
    static_load_n : float
        Static wheel load Q, N (gravity on the unsprung mass plus the
        suspension preload).
    fs_hz : float
        Output sampling rate, Hz (e.g. 25 600).
    duration_s, distance_m : float
        Exactly one: run length in time (round(duration·fs) samples) or in
        distance (until the wheel has travelled ``distance_m``).
    substeps : int
        Integration steps per output sample (≥ 1); h = 1/(fs·substeps).
    x0_m : float, optional
        Start chainage, default ``geometry_x_m[0]``.
    support_offset_m : float
        Ring coordinate of chainage 0: supports are at chainages where
        (x + offset) is a multiple of the spacing.

    Returns
    -------
    InteractionResult
        Samples at t = i/fs, i = 0 … n−1; sample 0 is the initial static state.

    Raises
    ------
    PhysicsInputError
        Bad parameters, a geometry that does not cover the run, or a speed
        profile that does not reach ``distance_m``.

    Examples
    --------
    >>> from corrmeas.dynamics.presets import load_track
    >>> tr = DiscreteTrack.from_track_model(load_track("seed-ballasted"))
    >>> r = simulate(tr, [0.0, 10.0], [0.0, 0.0], 0.0, 350.0, 1e11, 7.0e4, 25600.0,
    ...              duration_s=0.01)
    >>> bool(abs(r.contact_force_n[-1] - 7.0e4) < 1e-3)
    True
    """
    M_w, C_H, Q, fs_hz, n_sub = _check_parameters(M_w, C_H, static_load_n, fs_hz, substeps)
    gx, gy = _check_geometry(geometry_x_m, geometry_m)
    x0 = float(gx[0]) if x0_m is None else float(x0_m)

    n_out = _n_samples(speed, fs_hz, duration_s, distance_m)
    h = 1.0 / (fs_hz * n_sub)
    v, x = _wheel_path(speed, fs_hz, h, (n_out - 1) * n_sub, x0, gx)
    yg, slope0 = _geometry_on_path(gx, gy, x, x0)
    s_ring = track.ring_position(x, support_offset_m)

    eta, bet0, yr0, dl0, yw0 = _static_equilibrium(track, float(s_ring[0]), float(yg[0]), Q, C_H)
    state = np.array([yw0, float(v[0]) * slope0, Q, dl0])
    out = _Outputs.start(n_out, yw0, Q, dl0, yr0)
    _integrate(track, s_ring, yg, n_sub, h, eta, bet0, state, M_w, C_H, Q, out)
    return InteractionResult(
        t_s=np.arange(n_out) / fs_hz,
        x_m=x[::n_sub].copy(),
        accel_ms2=out.acc,
        wheel_disp_m=out.yw,
        contact_force_n=out.f,
        contact_lost=out.lost,
        compression_m=out.dl,
        rail_disp_m=out.yr,
        fs_hz=fs_hz,
        substeps=n_sub,
    )


def _check_parameters(
    M_w: float, C_H: float, static_load_n: float, fs_hz: float, substeps: int
) -> tuple[float, float, float, float, int]:
    """Validate the scalar parameters of :func:`simulate`; return M_w, C_H, Q, fs, n_sub."""
    M_w = positive("M_w", M_w)
    C_H = positive("C_H", C_H)
    Q = positive("static_load_n", static_load_n)
    fs_hz = positive("fs_hz", fs_hz)
    if int(substeps) != substeps or substeps < 1:
        raise PhysicsInputError(f"substeps must be an integer >= 1, got {substeps!r}")
    return M_w, C_H, Q, fs_hz, int(substeps)


def _check_geometry(
    geometry_x_m: ArrayLike, geometry_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate the sampled rail geometry; return it as float arrays (x, y)."""
    gx = np.asarray(geometry_x_m, dtype=float)
    gy = np.asarray(geometry_m, dtype=float)
    if gx.ndim != 1 or gx.shape != gy.shape or gx.size < 2:
        raise PhysicsInputError("geometry_x_m and geometry_m must be 1-D, same length >= 2")
    if not (np.all(np.isfinite(gx)) and np.all(np.isfinite(gy))):
        raise PhysicsInputError("geometry must be finite")
    if np.any(np.diff(gx) <= 0.0):
        raise PhysicsInputError("geometry_x_m must be strictly increasing")
    return gx, gy


def _wheel_path(
    speed: SpeedProfile,
    fs_hz: float,
    h: float,
    n_steps: int,
    x0: float,
    gx: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Speed and chainage at every integration step (trapezoidal ∫v dt from x0).

    Raises PhysicsInputError if the run leaves the geometry ``gx``.
    """
    t_steps = np.arange(n_steps + 1, dtype=np.float64) * h
    v = _speed_on_grid(speed, t_steps, fs_hz)
    x = np.empty(n_steps + 1)
    x[0] = x0
    np.cumsum(0.5 * h * (v[1:] + v[:-1]), out=x[1:])
    x[1:] += x0
    lo, hi = float(x.min()), float(x.max())
    if lo < gx[0] - 1e-9 or hi > gx[-1] + 1e-9:
        raise PhysicsInputError(
            f"geometry covers {gx[0]:.6g}…{gx[-1]:.6g} m, the run needs {lo:.6g}…{hi:.6g} m"
        )
    return v, x


def _geometry_on_path(
    gx: NDArray[np.float64], gy: NDArray[np.float64], x: NDArray[np.float64], x0: float
) -> tuple[NDArray[np.float64], float]:
    """Spline-interpolated geometry y_g at the chainages x, and its slope at x0."""
    spline = CubicSpline(gx, gy)
    yg = np.asarray(spline(np.clip(x, gx[0], gx[-1])), dtype=float)
    slope0 = float(spline(min(max(x0, gx[0]), gx[-1]), 1))
    return yg, slope0


def _static_equilibrium(
    track: DiscreteTrack, s0: float, yg0: float, Q: float, C_H: float
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], float, float, float]:
    """Static state under Q with the contact at ring position s0.

    Returns the modal amplitudes η, the input coefficients β there, and the rail
    displacement, Hertz compression and wheel displacement.
    """
    gam0, bet0 = mode_coefficients(track, s0)
    eta = np.ascontiguousarray(-bet0 * Q / track.basis.lam)
    yr0 = float(np.dot(gam0, eta).real)
    dl0 = (Q / C_H) ** (2.0 / 3.0)
    yw0 = yg0 + yr0 - dl0
    return eta, bet0, yr0, dl0, yw0


@dataclass(frozen=True, eq=False)
class _Outputs:
    """The kernel's per-sample output arrays (filled in place)."""

    acc: NDArray[np.float64]
    yw: NDArray[np.float64]
    f: NDArray[np.float64]
    dl: NDArray[np.float64]
    yr: NDArray[np.float64]
    lost: NDArray[np.bool_]

    @classmethod
    def start(cls, n_out: int, yw0: float, f0: float, dl0: float, yr0: float) -> _Outputs:
        """Arrays for n_out samples, sample 0 set to the initial state."""
        out = cls(
            acc=np.zeros(n_out),
            yw=np.empty(n_out),
            f=np.empty(n_out),
            dl=np.empty(n_out),
            yr=np.empty(n_out),
            lost=np.zeros(n_out, dtype=np.bool_),
        )
        out.yw[0], out.f[0], out.dl[0], out.yr[0] = yw0, f0, dl0, yr0
        return out


def _integrate(
    track: DiscreteTrack,
    s_ring: NDArray[np.float64],
    yg: NDArray[np.float64],
    n_sub: int,
    h: float,
    eta: NDArray[np.complex128],
    bet0: NDArray[np.complex128],
    state: NDArray[np.float64],
    M_w: float,
    C_H: float,
    Q: float,
    out: _Outputs,
) -> None:
    """Run the time-stepping kernel from ``state`` over the path, filling ``out``."""
    st = _stepper(track, h)
    bm = track.basis
    _kernel.get_run()(
        s_ring,
        yg,
        n_sub,
        track.ring_length_m,
        track.spacing_m,
        len(bm.blocks),
        int(bm.q_values[0]),
        np.ascontiguousarray(bm.block),
        st.iq0,
        st.iq1,
        st.E,
        st.G0,
        st.G1,
        np.ascontiguousarray(bm.out_coef),
        np.ascontiguousarray(bm.in_coef),
        eta,
        np.ascontiguousarray(bet0.copy()),
        state,
        M_w,
        C_H,
        Q,
        h,
        out.acc,
        out.yw,
        out.f,
        out.dl,
        out.yr,
        out.lost,
    )


def _linear_step_matrix(
    track: DiscreteTrack, M_w: float, k_H: float, h: float, x_ring: float
) -> NDArray[np.float64]:
    """One step of the scheme with a linear contact spring, as a real matrix.

    State: (Re η, Im η, y_w, ẏ_w) about static equilibrium, contact fixed at
    ``x_ring``, no geometry. F_n = k_H·(y_r − y_w) at the start of the step.
    """
    st = _stepper(track, h)
    gam, bet = mode_coefficients(track, x_ring)
    nm = gam.size
    n = 2 * nm + 2
    c_w = h * h / (6.0 * M_w)
    gb = st.G1 * bet
    S = float(np.dot(gam, gb).real)
    cols = np.eye(n)
    eta = cols[:nm] + 1j * cols[nm : 2 * nm]
    yw = cols[2 * nm]
    vw = cols[2 * nm + 1]
    F = k_H * ((gam[:, None] * eta).sum(axis=0).real - yw)
    ep = st.E[:, None] * eta + (st.G0 * bet)[:, None] * F[None, :]
    R = (gam[:, None] * ep).sum(axis=0).real
    yw_pred = yw + h * vw + 2.0 * c_w * F
    # linear contact: F⁺ = k_H·(R + S·F⁺ − yw_pred − c_w·F⁺)
    Fn = k_H * (R - yw_pred) / (1.0 - k_H * (S - c_w))
    eta_n = ep + gb[:, None] * Fn[None, :]
    yw_n = yw_pred + c_w * Fn
    vw_n = vw + 0.5 * h * (F + Fn) / M_w
    return np.vstack([eta_n.real, eta_n.imag, yw_n[None, :], vw_n[None, :]])


def step_map_spectral_radius(
    track: DiscreteTrack, M_w: float, k_H: float, h: float, position: Position = "midspan"
) -> float:
    """Spectral radius of the integrator's step map with the linearised contact.

    ≤ 1 means the scheme is stable for the wheel–track system linearised about
    static equilibrium (k_H from eq. 2.41) at that contact position.
    """
    A = _linear_step_matrix(
        track, positive("M_w", M_w), positive("k_H", k_H), positive("h", h),
        _position_m(track, position),
    )
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def rail_contact_mass(track: DiscreteTrack, position: Position = "midspan") -> float:
    """Effective rail mass seen by an impulse at the contact point, kg.

    ``m_eff = −1/Re Σ γ_m·λ_m·β_m`` (the rail point's velocity just after a unit
    impulse is −1/m_eff). For an Euler rail it tends to zero as more harmonics are
    kept; the truncated model gives about m1·λ_min/2 (6.5 kg for the seed-ballasted track).
    """
    gam, bet = mode_coefficients(track, _position_m(track, position))
    return -1.0 / float(np.sum(gam * track.basis.lam * bet).real)


def rail_contact_frequency_hz(
    track: DiscreteTrack, M_w: float, k_H: float, position: Position = "midspan"
) -> float:
    """Hertz spring between wheel and local rail mass, √(k_H·(1/M_w + 1/m_eff))/2π, Hz.

    The fastest contact dynamics of the truncated model (≈ 2.4 kHz for the seed-ballasted
    track, M_w 350 kg, k_H 1.4e9 N/m); an explicit contact scheme would need
    h < 2/(2π·f) for stability. This module's implicit contact does not.
    """
    m_eff = rail_contact_mass(track, position)
    k = positive("k_H", k_H)
    return math.sqrt(k * (1.0 / positive("M_w", M_w) + 1.0 / m_eff)) / (2.0 * math.pi)
