"""Isolated defects (welds, joints): dip geometry, total dip angle 2α, P1 and P2 forces.

Geometry (straight-edge measurement, from the profile around a dip finding)
    Within a window around the dip, the straight edge resting on the profile
    across the dip is the segment of the profile's **upper convex hull** that
    spans the deepest point (exactly the edge of a rule laid on the rail); the
    depth d is the greatest deviation ``D`` below it, at q. On a rough rail the
    edge's contacts can sit anywhere on the flats beside the dip, so the sides
    of the dip are taken to end at a and b, the nearest samples either side of q
    where ``D`` is back within 5 % of d. The slopes either side, relative to the
    edge, are the secants ``α_a = (d − D_a)/(x_q − x_a)`` and
    ``α_b = (d − D_b)/(x_b − x_q)``, and ``2α = α_a + α_b`` — the total angle of
    the V the dip is reduced to (Jenkins et al. 1974's dipped joint of total
    angle 2α); exact for a V-shaped dip. The steepest slope either side over a
    short base (``slope_base_m``, 20 mm) is reported too (``two_alpha_max_rad``);
    for a raised-cosine dip the secant sum is 2.2·d/L and the steepest π·d/L
    (L the dip's length).

Forces (``corrmeas.dynamics.impact``, Esveld 1997 eqs. 2.15–2.16)
    ``P1 = Q + 2α·v·√(k_H·m_e/(1 + m_e/m_u))`` and
    ``P2 = Q + 2α·v·√(m_u/(m_u+m_t))·[1 − c_t·π/(4√(k_t(m_u+m_t)))]·√(k_t·m_u)``.
    Defaults (:class:`ImpactTrack`): effective track mass m_t 245 kg, track
    stiffness k_t 150 MN/m and damping c_t 55 kN·s/m under one wheel — the values
    the field notes quote as "often quoted for concrete-sleeper track" (to be
    checked against a second source) — and the effective rail mass of the P1
    impact m_e 30 kg (the value given in the issue; not in the field notes).
    The vehicle (:class:`ImpactVehicle`) gives m_u, the static wheel load Q and
    k_H (linearised Hertz stiffness, :func:`corrmeas.dynamics.hertz.k_hertz`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.profile import Profile
from corrmeas.dynamics.hertz import SEED_K_HERTZ, STANDARD_GRAVITY
from corrmeas.dynamics.impact import p1_force, p2_force
from corrmeas.errors import ConfigError, CorrmeasError

if TYPE_CHECKING:
    from corrmeas.config import Vehicle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ImpactTrack:
    """Effective track parameters under one wheel for P1/P2.

    Attributes
    ----------
    m_t_kg : float
        Effective track mass (P2), kg (245).
    k_t_n_per_m : float
        Effective track stiffness, N/m (150e6).
    c_t_ns_per_m : float
        Effective track damping, N·s/m (55e3).
    m_e_kg : float
        Effective rail mass taking part in the P1 impact, kg (30).
    """

    m_t_kg: float = 245.0
    k_t_n_per_m: float = 150e6
    c_t_ns_per_m: float = 55e3
    m_e_kg: float = 30.0


@dataclass(frozen=True)
class ImpactVehicle:
    """The vehicle whose impact forces are wanted (usually the line's traffic).

    Attributes
    ----------
    unsprung_mass_kg : float
        m_u per wheel, kg (default 350, the wheel of Esveld (1997), Fig. 16).
    static_load_n : float
        Q_st, N (default 7.5 t × g).
    k_hertz_n_per_m : float
        k_H, N/m (default 1.4e9: Esveld's value for a new 1 m wheel at 7.5 t).
    speed_ms : float or None
        v, m/s; None: the speed measured at each dip.
    """

    unsprung_mass_kg: float = 350.0
    static_load_n: float = 7500.0 * STANDARD_GRAVITY
    k_hertz_n_per_m: float = SEED_K_HERTZ["new"]
    speed_ms: float | None = None

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, speed_ms: float | None = None) -> ImpactVehicle:
        """From a run configuration's vehicle: m_u, Q_st and k_H (Hertz law, eq. 2.41)."""
        return cls(vehicle.unsprung_mass_kg, vehicle.static_wheel_load_n, vehicle.k_hertz,
                   speed_ms)


@dataclass(frozen=True)
class DipGeometry:
    """A dip measured with a straight edge.

    Attributes
    ----------
    rail : str
    chainage_m : float
        Deepest point, m.
    start_m, end_m : float
        Ends of the dip's sides (chainage, ``start_m <= end_m``), m: where it is
        back within 5 % of its depth (from a finding: the finding's shoulders).
    depth_m : float
        Greatest deviation below the straight edge, m.
    slope_a_rad, slope_b_rad : float
        Secant slopes from the lower-chainage and higher-chainage shoulder to the
        deepest point, relative to the edge, rad.
    max_slope_a_rad, max_slope_b_rad : float
        Steepest slopes either side over ``slope_base_m`` (NaN when measured from a
        finding only), rad.
    """

    rail: str
    chainage_m: float
    start_m: float
    end_m: float
    depth_m: float
    slope_a_rad: float
    slope_b_rad: float
    max_slope_a_rad: float = math.nan
    max_slope_b_rad: float = math.nan

    @property
    def length_m(self) -> float:
        """``end_m − start_m``, m."""
        return self.end_m - self.start_m

    @property
    def two_alpha_rad(self) -> float:
        """Total dip angle 2α = sum of the secant slopes either side, rad."""
        return self.slope_a_rad + self.slope_b_rad

    @property
    def two_alpha_max_rad(self) -> float:
        """Sum of the steepest slopes either side, rad (NaN if not measured)."""
        return self.max_slope_a_rad + self.max_slope_b_rad

    @classmethod
    def from_finding(
        cls, rail: str, chainage_m: float, start_m: float, end_m: float, depth_m: float
    ) -> DipGeometry:
        """Secant geometry from a finding's shoulders, deepest point and depth alone.

        The shoulders of a straight edge on a rough rail can lie out on the flats
        beside the dip, so this 2α is a lower bound of the profile measurement
        (tests: 1.74 against 2.5 mrad for a V of 1.5 + 1 mrad).
        """
        la, lb = chainage_m - start_m, end_m - chainage_m
        if not (la > 0 and lb > 0 and depth_m >= 0):
            raise ConfigError(
                f"dip at {chainage_m:.3f} m: deepest point must lie between the shoulders "
                f"({start_m:.3f}, {end_m:.3f}) and depth be >= 0"
            )
        return cls(rail, chainage_m, start_m, end_m, depth_m, depth_m / la, depth_m / lb)


def _upper_hull(x: FloatArray, y: FloatArray) -> list[int]:
    """Indices of the upper convex hull of points sorted by x (monotone chain)."""
    hull: list[int] = []
    for i in range(x.size):
        while len(hull) >= 2:
            o, a = hull[-2], hull[-1]
            cross = (x[a] - x[o]) * (y[i] - y[o]) - (y[a] - y[o]) * (x[i] - x[o])
            # pop a if below the line o → i; keep collinear points, so that the
            # shoulders are the contacts nearest the dip
            if cross > 0:
                hull.pop()
            else:
                break
        hull.append(i)
    return hull


def measure_dip(
    profile: Profile,
    chainage_m: float,
    *,
    start_m: float | None = None,
    end_m: float | None = None,
    search_m: float = 1.0,
    slope_base_m: float = 0.02,
    edge_fraction: float = 0.05,
) -> DipGeometry:
    """Measure a dip on the profile with a straight edge (upper convex hull).

    Parameters
    ----------
    profile : Profile
    chainage_m : float
        Approximate deepest point, m.
    start_m, end_m : float, optional
        Approximate shoulders (e.g. a finding's extent). The window examined is
        the extent plus a quarter of its length either side; without them
        ``chainage_m ± search_m``. The deepest point is sought within the extent
        (or within ``search_m/2`` of ``chainage_m``).
    search_m : float
        Half-width of the window without an extent, m (1).
    slope_base_m : float
        Base of the steepest-slope measurement, m (20 mm).
    edge_fraction : float
        The sides of the dip end, either side of the deepest point, at the first
        sample back within this fraction of the depth below the edge (0.05).

    Returns
    -------
    DipGeometry

    Raises
    ------
    ConfigError
        If the window leaves the profile or holds unusable samples, or no dip is
        below the edge.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(4000) * 1e-3
    >>> h = -np.interp(x, [0, 1.8, 2.0, 2.3, 4], [0, 0, 3e-4, 0, 0])  # V: 1.5 + 1 mrad
    >>> g = measure_dip(Profile.from_height(h), 2.0)
    >>> round(g.depth_m * 1e6), round(g.two_alpha_rad * 1e3, 2), round(g.length_m, 3)
    (300, 2.5, 0.476)
    """
    dx = profile.dx_m
    i0, i1, core_c = _dip_window(profile, chainage_m, start_m, end_m, search_m)
    y = profile.height_m[i0 : i1 + 1]
    x = np.arange(y.size, dtype=np.float64) * dx
    hull = _upper_hull(x, y)
    edge = np.interp(x, x[hull], y[hull])
    dev = edge - y
    ca, cb = sorted((_to_index(profile, core_c[0]) - i0, _to_index(profile, core_c[1]) - i0))
    core = np.arange(max(math.ceil(ca), 0), min(math.floor(cb), y.size - 1) + 1)
    if core.size == 0 or float(dev[core].max()) <= 0.0:
        raise ConfigError(f"dip at {chainage_m:.3f} m: no dip below a straight edge there")
    q = int(core[np.argmax(dev[core])])
    depth = float(dev[q])
    a, b = _dip_sides(dev, q, depth, edge_fraction, chainage_m)
    sa = (depth - float(dev[a])) / ((q - a) * dx)
    sb = (depth - float(dev[b])) / ((b - q) * dx)
    nb = max(1, round(slope_base_m / dx))
    # dev rises from a to q and falls from q to b: steepest rise / fall over the base
    ma = _steepest(dev[a : q + 1], nb, dx)
    mb = _steepest(dev[q : b + 1][::-1], nb, dx)

    def chain(i: float) -> float:
        return float(profile.chainage_at(profile.x0_m + (i0 + i) * dx))

    c_a, c_b = chain(a), chain(b)
    if profile.chainage_sign < 0:  # "a" side is the higher chainage
        c_a, c_b, sa, sb, ma, mb = c_b, c_a, sb, sa, mb, ma
    return DipGeometry(profile.rail, chain(q), c_a, c_b, depth, sa, sb, ma, mb)


def _to_index(profile: Profile, c: float) -> float:
    """Fractional sample index of chainage c on the profile."""
    return (profile.chainage_sign * (c - profile.chainage_start_m) - profile.x0_m) / profile.dx_m


def _dip_window(
    profile: Profile,
    chainage_m: float,
    start_m: float | None,
    end_m: float | None,
    search_m: float,
) -> tuple[int, int, tuple[float, float]]:
    """The samples [i0, i1] a dip is measured on, and the chainages to seek its bottom in.

    Raises ConfigError if the window leaves the profile or holds unusable samples.
    """
    dx = profile.dx_m
    if start_m is not None and end_m is not None:
        lo_c, hi_c = min(start_m, end_m), max(start_m, end_m)
        pad = 0.25 * (hi_c - lo_c) + 5 * dx
        core_c = (lo_c, hi_c)
        win_c = (lo_c - pad, hi_c + pad)
    else:
        core_c = (chainage_m - 0.5 * search_m, chainage_m + 0.5 * search_m)
        win_c = (chainage_m - search_m, chainage_m + search_m)
    ia, ib = sorted((_to_index(profile, win_c[0]), _to_index(profile, win_c[1])))
    i0, i1 = math.floor(ia), math.ceil(ib)
    if i0 < 0 or i1 >= profile.n_samples:
        raise ConfigError(f"dip at {chainage_m:.3f} m: the measuring window "
                          f"{win_c[0]:.3f}–{win_c[1]:.3f} m leaves the profile")
    if not profile.usable[i0 : i1 + 1].all():
        raise ConfigError(f"dip at {chainage_m:.3f} m: the profile has a gap within "
                          f"{win_c[0]:.3f}–{win_c[1]:.3f} m")
    return i0, i1, core_c


def _dip_sides(
    dev: FloatArray, q: int, depth: float, edge_fraction: float, chainage_m: float
) -> tuple[int, int]:
    """Samples a < q < b where the deviation below the edge is back within the fraction.

    On a rough rail the straight edge's own contacts can lie anywhere on the flats,
    so the dip's sides end where it is back within ``edge_fraction`` of its depth.
    """
    floor = edge_fraction * depth
    left = np.flatnonzero(dev[:q] <= floor)
    right = np.flatnonzero(dev[q + 1 :] <= floor)
    a = int(left[-1]) if left.size else 0
    b = q + 1 + int(right[0]) if right.size else dev.size - 1
    if a == q or b == q:
        raise ConfigError(f"dip at {chainage_m:.3f} m: no side of the dip inside the window")
    return a, b


def _steepest(d: FloatArray, base: int, dx: float) -> float:
    if d.size < 2:
        return math.nan
    base = min(base, d.size - 1)
    return float(np.max(d[base:] - d[:-base]) / (base * dx))


@dataclass(frozen=True)
class ImpactForces:
    """P1 and P2 at one dip.

    Attributes
    ----------
    two_alpha_rad : float
        The dip angle used, rad.
    speed_ms : float
        The speed used, m/s.
    p1_n, p2_n : float
        Forces, N (each including the static load).
    """

    two_alpha_rad: float
    speed_ms: float
    p1_n: float
    p2_n: float


def impact_forces(
    two_alpha_rad: float,
    speed_ms: float,
    vehicle: ImpactVehicle | None = None,
    track: ImpactTrack | None = None,
) -> ImpactForces:
    """P1 (eq. 2.15) and P2 (eq. 2.16, Jenkins form) for a dip angle and speed.

    Examples
    --------
    >>> f = impact_forces(2.5e-3, 30.0)
    >>> round(f.p1_n / 1e3, 1), round(f.p2_n / 1e3, 1)
    (88.3, 84.8)
    """
    v = vehicle or ImpactVehicle()
    t = track or ImpactTrack()
    try:
        p1 = p1_force(two_alpha_rad, speed_ms, v.static_load_n, v.unsprung_mass_kg, t.m_e_kg,
                      v.k_hertz_n_per_m)
        p2 = p2_force(two_alpha_rad, speed_ms, v.static_load_n, v.unsprung_mass_kg, t.m_t_kg,
                      t.k_t_n_per_m, t.c_t_ns_per_m)
    except CorrmeasError as err:
        raise ConfigError(f"impact forces: {err}") from err
    return ImpactForces(two_alpha_rad, speed_ms, p1, p2)


@dataclass(frozen=True)
class DipAssessment:
    """A weld or joint with its geometry and forces.

    Attributes
    ----------
    kind : str
        "weld", "joint" (or "squat") as found.
    channel : int or None
    geometry : DipGeometry
    forces : ImpactForces or None
        None when no speed is known.
    source : str
        "profile" (measured on the profile) or "finding" (from the finding's
        depth and shoulders).
    """

    kind: str
    channel: int | None
    geometry: DipGeometry
    forces: ImpactForces | None
    source: str


@dataclass(frozen=True)
class DipInput:
    """What :func:`assess_dips` needs of a finding (a report entry or a Finding)."""

    rail: str
    kind: str
    chainage_m: float
    start_m: float
    end_m: float
    depth_m: float
    channel: int | None = None
    speed_ms: float | None = None


def assess_dips(
    dips: Iterable[DipInput],
    profiles: dict[int | None, Profile] | None = None,
    vehicle: ImpactVehicle | None = None,
    track: ImpactTrack | None = None,
    *,
    two_alpha: str = "secant",
) -> list[DipAssessment]:
    """Geometry and P1/P2 of each dip.

    Measured on ``profiles[channel]`` when there is one (falling back to the
    finding's own depth and shoulders if the measurement fails, e.g. at a gap);
    the speed is ``vehicle.speed_ms`` or, if None, the finding's measured speed.
    ``two_alpha`` selects the angle for the forces: "secant" (default) or "max"
    (steepest slopes; only for profile measurements).
    """
    if two_alpha not in ("secant", "max"):
        raise ConfigError(f"two_alpha must be 'secant' or 'max', got {two_alpha!r}")
    veh = vehicle or ImpactVehicle()
    out: list[DipAssessment] = []
    for d in dips:
        geom: DipGeometry | None = None
        source = "finding"
        prof = (profiles or {}).get(d.channel)
        if prof is not None:
            try:
                geom = measure_dip(prof, d.chainage_m, start_m=d.start_m, end_m=d.end_m)
                source = "profile"
            except ConfigError:
                geom = None
        if geom is None:
            geom = DipGeometry.from_finding(d.rail, d.chainage_m, d.start_m, d.end_m, d.depth_m)
        angle = geom.two_alpha_rad
        if two_alpha == "max" and math.isfinite(geom.two_alpha_max_rad):
            angle = geom.two_alpha_max_rad
        v = veh.speed_ms if veh.speed_ms is not None else d.speed_ms
        forces = impact_forces(angle, v, veh, track) if v is not None else None
        out.append(DipAssessment(d.kind, d.channel, geom, forces, source))
    return out
