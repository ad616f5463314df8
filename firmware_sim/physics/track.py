"""Discretely supported track as a bay-periodic ring, solved by Bloch (Floquet) modes.

This is the simulator's own track model (Esveld (1997) Fig. 17c, section 3.4.5, "discrete
support"); the measuring side uses the continuous beams of 3.4.3–3.4.4 and must
not share it.

Model
-----
An Euler rail (EI, mass m1 per metre; eq. 2.18 without foundation terms between
supports) rests on ``n_bays`` equally spaced supports, spacing d. Each support is
a rail pad (stiffness k1·d, damping c1·d), a sleeper mass m2·d and ballast
(stiffness k2·d, damping c2·d) — the double beam's per-metre parameters
(eqs. 2.35–2.39) lumped at the supports. The rail is closed into a **ring** of
length L = n_bays·d: no ends, hence no end reflections, and the structure is
exactly periodic with period d, so a wheel running round the ring sees the same
sleeper-passing (parametric) excitation as on an endless track, and the distance
it can travel is unbounded (its ring position is the chainage modulo L). Waves
that go once round the ring are attenuated by the pad damping; the default ring
is at least 30 m long and is lengthened until the continuous double beam's
least-damped wave loses 40 dB per turn at 1 kHz (``decay_over_ring_db``;
seed-ballasted track: 30 m, 90 dB at 1 kHz and 58 dB at 2 kHz; embedded rail, whose
compound is lightly damped: 87 m), so the ring behaves as an infinite track for
the wheel.

Rail deflection (positive up) ``w(x, t) = Σ_n a_n(t)·exp(i·k_n·x)``, k_n = 2πn/L,
|n| ≤ N_f, a_{−n} = conj(a_n). Sleepers s_j at x_j = j·d. A support at x_j sees
only ``w(x_j) = Σ_p W_p·exp(i2πpj/n_bays)`` with ``W_p = Σ_{n ≡ p} a_n``, so after a
discrete Fourier transform of the sleepers (S_p) the equations split exactly into
independent **Bloch blocks**, one per p = 0 … n_bays//2: the rail harmonics
n = p + n_bays·q (|n| ≤ N_f) plus one sleeper wave S_p, with real symmetric

    M = diag(m1·d, …, m1·d, m2·d)
    K = diag(EI·k_n⁴·d, …, k2·d) + k1·d·v·vᵀ       v = (1, …, 1, −1)
    C = diag(0, …, 0, c2·d)      + c1·d·v·vᵀ

and a contact force F (pushing the rail down, at ring position x_c) entering the
rail rows as ``−F·exp(−i·k_n·x_c)/n_bays``. Block n_bays − p is the mirror image
(n → −n) of block p and carries the complex-conjugate response, so only
p ≤ n_bays//2 is built and its contribution is counted twice (weight 2; weight 1
for p = 0 and p = n_bays/2). Each block is diagonalised in first-order form
(non-proportional damping → complex modes λ_m). A mode's rail shape is
``exp(i2πp·x/L)`` times a d-periodic function ``Σ_q c_q·exp(i2πq·x/d)`` (Bloch's
theorem), so evaluating all modes at the moving contact point costs only a few
complex products per mode — this is what makes the time stepping cheap.

Truncation: N_f = ⌊n_bays·modes/2⌋ with ``modes`` (odd) the number of rail
harmonics per Bloch class, i.e. shortest rail wavelength ≈ 2d/modes. For d = 0.6 m
the default modes = 5 keeps wavelengths down to 0.24 m (free-rail bending at
about 31 kHz, far above the 12.8 kHz Nyquist limit of a 25.6 kHz channel).

Continuously supported track (``TrackModel.sleeper_spacing_m is None``): the
support is lumped at a fine spacing (``CONTINUOUS_SPACING_M`` = 0.125 m) with
modes = 1. Then every rail harmonic (|k| ≤ π/d) couples to exactly one sleeper
wave, no harmonics alias through the support grid, and the model *is* the
continuous double beam (2.35–2.39) truncated at wavelength 2d = 0.25 m: no
parametric excitation, as for embedded or slab track.

Assumptions: Euler rail (no shear or rotary inertia, so the pinned–pinned
frequency is the Euler one, ≈ 1250 Hz for 0.6 m — measured tracks show
800–1100 Hz, Timoshenko's shear and rotary inertia); linear viscous pads and ballast; one rail, no
cross-coupling to the other rail or to neighbouring wheels; sleepers move
vertically only (no bending or rotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.dynamics._validate import frequencies
from corrmeas.dynamics.beam import DoubleBeam
from corrmeas.dynamics.presets import TrackModel
from corrmeas.errors import PhysicsInputError

CONTINUOUS_SPACING_M = 0.125
"""Support spacing used to represent continuously supported track, m."""

DEFAULT_RING_LENGTH_M = 30.0
"""Shortest default ring length when ``n_bays`` is not given, m."""

RING_DECAY_DB = 40.0
RING_DECAY_REF_HZ = 1000.0
MAX_DEFAULT_RING_LENGTH_M = 150.0
"""The default ring is lengthened (up to this, m) until the continuous double beam's
least-damped wave loses ``RING_DECAY_DB`` over one turn at ``RING_DECAY_REF_HZ``."""

SHORTEST_WAVELENGTH_M = 0.25
"""Default rail truncation: keep rail harmonics down to about this wavelength, m."""

RAIL_LOSS_FACTOR = 0.02
"""Default rail loss factor η_r at ``RAIL_DAMPING_REF_HZ`` (stiffness-proportional)."""

RAIL_DAMPING_REF_HZ = 1000.0
"""Frequency at which the rail's viscous bending damping equals the loss factor, Hz."""

Position = Literal["midspan", "support"] | float


@dataclass(frozen=True, eq=False)
class BlochModes:
    """Complex modes of the ring, flattened over all Bloch blocks.

    Attributes
    ----------
    lam : ndarray of complex, (n_modes,)
        Eigenvalues λ_m in 1/s (Re λ < 0).
    block : ndarray of int, (n_modes,)
        Bloch index p of each mode's block (0 … n_bays//2).
    q_values : ndarray of int, (n_q,)
        Global grid of the within-bay harmonic index q (rail harmonic
        n = p + n_bays·q).
    out_coef : ndarray of complex, (n_modes, n_q)
        Rail displacement at ring position x is
        ``Re Σ_m exp(i2πp_m·x/L)·Σ_q out_coef[m, q]·exp(i2πq·x/d)·η_m``
        (block weights 1 or 2 already included).
    in_coef : ndarray of complex, (n_modes, n_q)
        A downward contact force F at x drives mode m with
        ``exp(−i2πp_m·x/L)·Σ_q in_coef[m, q]·exp(−i2πq·x/d)·F``.
    blocks : tuple of _Block
        The block matrices, for the direct frequency-domain solution.
    """

    lam: NDArray[np.complex128]
    block: NDArray[np.int64]
    q_values: NDArray[np.int64]
    out_coef: NDArray[np.complex128]
    in_coef: NDArray[np.complex128]
    blocks: tuple[_Block, ...] = field(repr=False)

    @property
    def n_modes(self) -> int:
        """Number of complex modes retained."""
        return int(self.lam.size)

    def max_frequency_hz(self) -> float:
        """Largest |λ|/2π among the retained modes, Hz."""
        return float(np.max(np.abs(self.lam)) / (2.0 * math.pi))


@dataclass(frozen=True, eq=False)
class _Block:
    p: int
    weight: float
    n: NDArray[np.int64]  # rail harmonics of this block
    M: NDArray[np.float64]
    K: NDArray[np.float64]
    C: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DiscreteTrack:
    """A rail on discrete supports, closed into a bay-periodic ring.

    Build it with :meth:`from_track_model` (or :meth:`from_double_beam`); the
    complex modes are computed on construction (a few ms).

    Parameters
    ----------
    beam : DoubleBeam
        Per-metre parameters (EI, m1, m2, k1, c1, k2, c2) lumped at the supports.
    spacing_m : float
        Support (sleeper) spacing d, m.
    n_bays : int
        Number of bays in the ring (≥ 4); ring length n_bays·d.
    modes : int
        Rail harmonics per Bloch class, odd ≥ 1; shortest rail wavelength kept
        ≈ 2d/modes.
    discrete_support : bool
        False when the spacing is an artificial lumping of continuous support.
    name : str
        Label (the track preset's name).
    rail_loss_factor : float
        Rail bending loss factor η_r (> 0) at 1 kHz, applied as
        stiffness-proportional viscous damping ``c = η_r·EI·k⁴/(2π·1 kHz)`` on
        each rail harmonic (damping ratio η_r/2·f/1 kHz).
    """

    beam: DoubleBeam
    spacing_m: float
    n_bays: int
    modes: int
    discrete_support: bool = True
    name: str = ""
    rail_loss_factor: float = RAIL_LOSS_FACTOR
    basis: BlochModes = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0.0):
            raise PhysicsInputError(f"spacing_m must be > 0, got {self.spacing_m!r}")
        if int(self.n_bays) != self.n_bays or self.n_bays < 4:
            raise PhysicsInputError(f"n_bays must be an integer >= 4, got {self.n_bays!r}")
        if int(self.modes) != self.modes or self.modes < 1 or self.modes % 2 == 0:
            raise PhysicsInputError(f"modes must be an odd integer >= 1, got {self.modes!r}")
        eta = self.rail_loss_factor
        if not (math.isfinite(eta) and eta > 0.0):
            raise PhysicsInputError(f"rail_loss_factor must be > 0, got {eta!r}")
        object.__setattr__(self, "basis", _build_basis(self))

    @classmethod
    def from_double_beam(
        cls,
        beam: DoubleBeam,
        spacing_m: float,
        *,
        n_bays: int | None = None,
        modes: int | None = None,
        discrete_support: bool = True,
        name: str = "",
        rail_loss_factor: float = RAIL_LOSS_FACTOR,
    ) -> DiscreteTrack:
        """Discrete track from a double beam's per-metre parameters and a spacing.

        ``n_bays`` defaults to a ring of about ``DEFAULT_RING_LENGTH_M``;
        ``modes`` to the smallest odd number keeping rail wavelengths down to
        ``SHORTEST_WAVELENGTH_M``.
        """
        d = float(spacing_m)
        if not (math.isfinite(d) and d > 0.0):
            raise PhysicsInputError(f"spacing_m must be > 0, got {spacing_m!r}")
        if n_bays is None:
            rate = _least_decay_np_per_m(beam, RING_DECAY_REF_HZ)
            need = RING_DECAY_DB / (20.0 / math.log(10.0) * rate) if rate > 0 else math.inf
            length = min(max(DEFAULT_RING_LENGTH_M, need), MAX_DEFAULT_RING_LENGTH_M)
            n_bays = max(4, math.ceil(length / d - 1e-9))
        if modes is None:
            q = max(0, math.ceil(d / SHORTEST_WAVELENGTH_M - 0.5))
            modes = 2 * q + 1
        return cls(
            beam=beam,
            spacing_m=d,
            n_bays=int(n_bays),
            modes=int(modes),
            discrete_support=discrete_support,
            name=name,
            rail_loss_factor=rail_loss_factor,
        )

    @classmethod
    def from_track_model(
        cls,
        track: TrackModel,
        n_bays: int | None = None,
        modes: int | None = None,
        *,
        continuous_spacing_m: float = CONTINUOUS_SPACING_M,
        rail_loss_factor: float = RAIL_LOSS_FACTOR,
    ) -> DiscreteTrack:
        """Discrete model of a track preset (its double beam and sleeper spacing).

        Parameters
        ----------
        track : TrackModel
            From :func:`corrmeas.dynamics.presets.load_track`.
        n_bays : int, optional
            Bays in the ring; default about 30 m of track.
        modes : int, optional
            Rail harmonics per Bloch class (odd); default from the spacing
            (5 for 0.6 m, 1 for continuous support).
        continuous_spacing_m : float
            Lumping spacing used when ``track.sleeper_spacing_m`` is None.

        Examples
        --------
        >>> from corrmeas.dynamics.presets import load_track
        >>> t = DiscreteTrack.from_track_model(load_track("seed-ballasted"))
        >>> (t.spacing_m, t.n_bays, t.modes, t.ring_length_m)
        (0.6, 50, 5, 30.0)
        """
        spacing = track.sleeper_spacing_m
        discrete = spacing is not None
        d = float(spacing) if spacing is not None else float(continuous_spacing_m)
        return cls.from_double_beam(
            track.double,
            d,
            n_bays=n_bays,
            modes=modes,
            discrete_support=discrete,
            name=track.name,
            rail_loss_factor=rail_loss_factor,
        )

    @property
    def ring_length_m(self) -> float:
        """Ring length L = n_bays·d, m."""
        return self.n_bays * self.spacing_m

    @property
    def max_harmonic(self) -> int:
        """N_f: the largest |n| of the rail harmonics exp(i2πn·x/L)."""
        return (self.n_bays * self.modes) // 2

    def shortest_wavelength_m(self) -> float:
        """Shortest rail wavelength retained, L/N_f, m."""
        return self.ring_length_m / self.max_harmonic

    def pinned_pinned_hz(self) -> float:
        """Euler pinned–pinned frequency (π/(2d²))·√(EI/m1) of one bay, Hz."""
        d = self.spacing_m
        return math.pi / (2.0 * d * d) * math.sqrt(self.beam.EI / self.beam.m1)

    def decay_over_ring_db(self, f_hz: ArrayLike) -> NDArray[np.float64]:
        """Attenuation of the double beam's least-damped wave over one ring length, dB.

        Uses the continuous double beam (eq. 2.35–2.39): waves exp(−β(1 ± i)x).
        """
        rate = _least_decay_np_per_m(self.beam, f_hz)
        return np.asarray(20.0 / math.log(10.0) * rate * self.ring_length_m, dtype=float)

    def ring_position(self, x_m: ArrayLike, support_offset_m: float = 0.0) -> NDArray[np.float64]:
        """Ring coordinate (x + offset) mod L in [0, L), m; supports at multiples of d."""
        x = np.asarray(x_m, dtype=float) + float(support_offset_m)
        return np.mod(x, self.ring_length_m)

    def static_rail_deflection(self, load_n: float, position: Position = "midspan") -> float:
        """Rail displacement (positive up, so negative) under a static load, m."""
        return -float(load_n) * float(discrete_receptance(self, 0.0, position).real)


def _least_decay_np_per_m(beam: DoubleBeam, f_hz: ArrayLike) -> NDArray[np.float64]:
    beta = beam.beta(f_hz)
    rate = np.minimum(np.abs((beta * (1 + 1j)).real), np.abs((beta * (1 - 1j)).real))
    return np.asarray(rate, dtype=float)


def _position_m(track: DiscreteTrack, position: Position) -> float:
    if position == "midspan":
        return 0.5 * track.spacing_m
    if position == "support":
        return 0.0
    if isinstance(position, str):
        raise PhysicsInputError(
            f"position must be 'midspan', 'support' or a number, got {position!r}"
        )
    x = float(position)
    if not math.isfinite(x):
        raise PhysicsInputError(f"position must be finite, got {position!r}")
    return x % track.ring_length_m


def _build_basis(track: DiscreteTrack) -> BlochModes:
    b = track.beam
    nb = track.n_bays
    d = track.spacing_m
    L = nb * d
    n_f = (nb * track.modes) // 2
    q_hi = track.modes // 2
    q_lo = -q_hi - 1
    q_values = np.arange(q_lo, q_hi + 1, dtype=np.int64)
    kp, cp = b.k1 * d, b.c1 * d
    kb, cb = b.k2 * d, b.c2 * d
    mr, ms = b.m1 * d, b.m2 * d

    blocks: list[_Block] = []
    lam_all: list[NDArray[np.complex128]] = []
    blk_all: list[NDArray[np.int64]] = []
    out_all: list[NDArray[np.complex128]] = []
    in_all: list[NDArray[np.complex128]] = []
    for p in range(nb // 2 + 1):
        qs = np.array([q for q in q_values if abs(p + nb * q) <= n_f], dtype=np.int64)
        n = p + nb * qs
        kn = 2.0 * math.pi * n / L
        nr = qs.size
        nd = nr + 1
        v = np.ones(nd)
        v[-1] = -1.0
        M = np.diag(np.r_[np.full(nr, mr), ms])
        K = np.diag(np.r_[b.EI * kn**4 * d, kb]) + kp * np.outer(v, v)
        c_rail = track.rail_loss_factor / (2.0 * math.pi * RAIL_DAMPING_REF_HZ)
        C = np.diag(np.r_[c_rail * b.EI * kn**4 * d, cb]) + cp * np.outer(v, v)
        weight = 1.0 if (p == 0 or 2 * p == nb) else 2.0
        blocks.append(_Block(p=p, weight=weight, n=n, M=M, K=K, C=C))

        minv = 1.0 / np.diag(M)
        A = np.zeros((2 * nd, 2 * nd))
        A[:nd, nd:] = np.eye(nd)
        A[nd:, :nd] = -minv[:, None] * K
        A[nd:, nd:] = -minv[:, None] * C
        lam, V = np.linalg.eig(A)
        W = np.linalg.inv(V)
        cols = np.searchsorted(q_values, qs)
        out_c = np.zeros((2 * nd, q_values.size), dtype=np.complex128)
        in_c = np.zeros((2 * nd, q_values.size), dtype=np.complex128)
        out_c[:, cols] = weight * V[:nr, :].T
        in_c[:, cols] = W[:, nd : nd + nr] * (-1.0 / (nb * mr))
        lam_all.append(lam.astype(np.complex128))
        blk_all.append(np.full(2 * nd, p, dtype=np.int64))
        out_all.append(out_c)
        in_all.append(in_c)

    lam_v = np.concatenate(lam_all)
    if np.any(lam_v.real >= 0.0):
        raise PhysicsInputError("track model has an undamped or unstable mode")
    return BlochModes(
        lam=lam_v,
        block=np.concatenate(blk_all),
        q_values=q_values,
        out_coef=np.concatenate(out_all),
        in_coef=np.concatenate(in_all),
        blocks=tuple(blocks),
    )


def discrete_receptance(
    track: DiscreteTrack, f_hz: ArrayLike, position: Position = "midspan"
) -> NDArray[np.complex128]:
    """Point receptance of the discretely supported rail, m/N.

    Same convention as :meth:`corrmeas.dynamics.beam.DoubleBeam.receptance`:
    deflection in the direction of the load per unit load, harmonic
    ``y = Y·exp(iωt)`` (so Im H ≤ 0), static value > 0. Solved directly,
    block by block, ``Σ_p w_p·eᵀ(K − ω²M + iωC)⁻¹ē / n_bays`` — independent of
    the modal decomposition that the time stepping uses.

    Parameters
    ----------
    track : DiscreteTrack
    f_hz : array_like
        Frequencies, Hz (≥ 0).
    position : "midspan", "support" or float
        Load and response point: mid-bay, above a support, or a ring
        coordinate in m (supports at multiples of the spacing).
    """
    f = frequencies(f_hz)
    x = _position_m(track, position)
    L = track.ring_length_m
    w = 2.0 * math.pi * f.ravel()
    out = np.zeros(w.shape, dtype=np.complex128)
    for blk in track.basis.blocks:
        nr = blk.n.size
        e = np.exp(1j * 2.0 * math.pi * blk.n * x / L)
        z = (
            blk.K[None, :, :]
            - (w**2)[:, None, None] * blk.M[None, :, :]
            + 1j * w[:, None, None] * blk.C[None, :, :]
        )
        rhs = np.zeros((w.size, nr + 1), dtype=np.complex128)
        rhs[:, :nr] = np.conj(e)
        sol = np.linalg.solve(z, rhs[:, :, None])[:, :, 0]
        out += blk.weight * (sol[:, :nr] @ e) / track.n_bays
    return out.reshape(f.shape)


def modal_receptance(
    track: DiscreteTrack, f_hz: ArrayLike, position: Position = "midspan"
) -> NDArray[np.complex128]:
    """The receptance of :func:`discrete_receptance` from the complex modes, m/N.

    ``H = −Σ_m γ_m(x)·β_m(x)/(iω − λ_m)``; agreement with the direct solution
    checks the modal data that the time integration runs on.
    """
    f = frequencies(f_hz)
    x = _position_m(track, position)
    gam, bet = mode_coefficients(track, x)
    s = 1j * 2.0 * math.pi * f.ravel()
    h = -(gam * bet)[None, :] / (s[:, None] - track.basis.lam[None, :])
    return np.asarray(h.sum(axis=1), dtype=np.complex128).reshape(f.shape)


def mode_coefficients(
    track: DiscreteTrack, x_ring_m: float
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Output (γ) and input (β) coefficients of every mode at ring position x, m.

    Rail displacement ``y_r = Re Σ γ_m·η_m``; a downward contact force F adds
    ``β_m·F`` to dη_m/dt.
    """
    bm = track.basis
    L, d = track.ring_length_m, track.spacing_m
    x = float(x_ring_m)
    ph = np.exp(1j * 2.0 * math.pi * bm.block * x / L)
    u = np.exp(1j * 2.0 * math.pi * bm.q_values * x / d)
    gam = ph * (bm.out_coef @ u)
    bet = np.conj(ph) * (bm.in_coef @ np.conj(u))
    return gam, bet
