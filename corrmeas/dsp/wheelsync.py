"""The wheel apart from the rail: revolution-synchronous averaging on the distance grid.

The axle box follows the *effective* geometry at the contact: the rail's geometry under
the wheel plus the wheel's own radius deviation at the contact point (out-of-roundness
orders, flats, tread roughness; both positive up, docs/dynamics.md). Inverting H_ÿ
(Esveld 1997, eq. 2.53) reconstructs that sum. The two are told apart by their period:

* the wheel's part repeats with every revolution. The grid's distance is counted by the
  tacho, ``x = revolutions × C`` (C the configured circumference), so the revolution
  phase of grid point ``i`` of a channel is exact, ``φ_i = (i·dx + s)/C mod 1``, s the
  channel's distance behind the odometer's origin (its axle offset), whatever the true
  diameter and any wheel slip;
* the rail's part does not repeat with the wheel's revolution.

Model and estimate (per channel, i.e. per wheel)::

    h_i = r_i + w(φ_i),      w(φ) = Σ_{n=1..n_max} 2·Re(W_n·e^{i2πnφ})

    c_n^(j) = (1/K_j)·Σ_{i ∈ rev j} h_i·e^{−i2πnφ_i} = W_n + ρ_n^(j)

where revolution j holds the K_j ≈ C/dx grid points with phase in [j, j+1) and ρ^(j) is
the rail's leak into the order-n coefficient of that revolution (zero mean, independent
from one revolution to the next). The sum is taken on the revolution's points
interpolated (Catmull–Rom) at M equally spaced phases, M the power of two at or above K_j,
by one FFT: right for a non-integer number of grid points per revolution, and for points
whose phase the finer odometer moves (below). From the N valid revolutions *before*
revolution j (``revolutions``; the current one is not among them, so a rail feature is
never subtracted from itself)::

    Ŵ_n = median_j c_n^(j)  (real and imaginary parts),   V_n = median_j |c_n^(j) − Ŵ_n|² / (N·ln 2)
    G_n = 1 − V_n/|Ŵ_n|²  where |Ŵ_n|² ≥ min_snr·V_n (16, 12 dB),  else 0

and the rail estimate is ``r̂_i = h_i − Σ 2·Re(G_n·Ŵ_n·e^{i2πnφ_i})``. The medians keep a
weld or a corrugation patch within a minority of the window out of the wheel; the gate is
such that a round wheel leaves the rail as measured (the rail's random roughness alone
passes it with a probability of about 4·10⁻⁵ per order and window), while an order where
the wheel stands out of the rail's leak is subtracted whole.

What N trades: the wheel estimate's rail leak falls as 1/N (V_n ∝ 1/N), and a rail
feature that happens to repeat with the wheel is averaged in only over the part of the
window it fills; but a wheel that changes (a new flat) is followed only after N
revolutions. A rail corrugation at exactly a harmonic ``C/n`` that lasts longer than the
window is taken for the wheel and removed (docs/analysis.md gives the figures).

The first N revolutions of a run wait for their estimate (they are evaluated with the
first N valid revolutions, themselves included); after that no sample waits: each is
corrected as it arrives with the estimate of the revolutions before its own. Revolutions
with a gap (missing grid points) are not averaged; the estimate carries on over gaps,
since the wheel does not change there.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from corrmeas.dsp.distance import DistanceGrid
from corrmeas.errors import ConfigError

C128 = NDArray[np.complex128]
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class WheelSeparationSettings:
    """Revolution-synchronous wheel removal (see the module docstring).

    Attributes
    ----------
    enabled : bool
        Subtract the wheel's estimate from every channel's geometry (True).
    revolutions : int
        N, the window of valid revolutions the wheel is averaged over (64).
    min_revolutions : int
        Fewest valid revolutions for any estimate; a run with fewer is left as measured
        and says so (4).
    shortest_m : float
        Shortest wheel wavelength estimated, m: the highest order is ``floor(C/shortest)``
        (8 mm, below the shortest analysis band).
    min_snr : float
        An order is subtracted only where ``|Ŵ_n|² ≥ min_snr·V_n`` (16, 12 dB): on a
        round wheel the rail's own leak passes it with a probability of about
        e^(−32/π) ≈ 4·10⁻⁵ per order and window (the ratio is about (π/2)·Exp(1) for the
        median estimates), so a round wheel leaves the rail as measured; a wheel order
        weaker than that (below about a quarter of the rail's own per-revolution power
        at that order, with N = 64) is left in the rail.
    phase_smoothing_s : float
        Savitzky–Golay window of the odometer that gives the wheels' phase, s (1.0). The
        rail is placed with the pipeline's ``odometer_smoothing_s`` (0.2 s: it follows
        speed changes to a millimetre). That placement jitters by about ±0.5 mm with
        the tacho's pulse (2.8 mm at 1024 pulses on a 0.92 m wheel) — nothing for the
        rail, but it leaves −10 dB of a wheel's 12 mm waves in the rail after the
        subtraction. The same latches smoothed over 1 s place the grid to about 0.1 mm
        at steady speed (measured); each grid point's phase is counted on that. Set it
        equal to ``odometer_smoothing_s`` to use one odometer (no extra wait for the
        longer window).
    table_points : int
        Points round the circumference at which the estimate is tabulated and linearly
        interpolated (8192: 0.35 mm on a 2.9 m wheel, 0.2 % error at 8 mm).
    update_every : int
        The estimate is made anew once in every block of this many revolutions (4,
        counted from the odometer's origin, so the same whichever revolution processing
        started at: it then lags the window by at most 3 of its 64 revolutions, more
        over a gap; each update is a median over the window and an inverse FFT, the
        stage's largest cost).
    """

    enabled: bool = True
    revolutions: int = 64
    min_revolutions: int = 4
    shortest_m: float = 0.008
    table_points: int = 8192
    update_every: int = 4
    min_snr: float = 16.0
    phase_smoothing_s: float = 1.0

    def __post_init__(self) -> None:
        if not 2 <= self.revolutions <= 10_000:
            raise ConfigError(f"wheel separation revolutions must be in [2, 10000], "
                              f"got {self.revolutions!r}")
        if not 2 <= self.min_revolutions <= self.revolutions:
            raise ConfigError(f"wheel separation min_revolutions must be in [2, revolutions"
                              f"={self.revolutions}], got {self.min_revolutions!r}")
        if not (math.isfinite(self.shortest_m) and 0.001 <= self.shortest_m <= 1.0):
            raise ConfigError(f"wheel separation shortest_m must be in [0.001, 1] m, "
                              f"got {self.shortest_m!r}")
        if not (math.isfinite(self.min_snr) and 0.0 <= self.min_snr <= 1e6):
            raise ConfigError(f"wheel separation min_snr must be in [0, 1e6], got {self.min_snr!r}")
        if not (math.isfinite(self.phase_smoothing_s) and 0.0 <= self.phase_smoothing_s <= 10.0):
            raise ConfigError(f"wheel separation phase_smoothing_s must be in [0, 10] s, "
                              f"got {self.phase_smoothing_s!r}")
        if not 1 <= self.update_every <= self.revolutions:
            raise ConfigError(f"wheel separation update_every must be in [1, revolutions="
                              f"{self.revolutions}], got {self.update_every!r}")
        if not 1024 <= self.table_points <= 1 << 22:
            raise ConfigError(f"wheel separation table_points must be in [1024, 4194304], "
                              f"got {self.table_points!r}")


@dataclass(frozen=True)
class WheelEstimate:
    """One wheel's profile as estimated over the whole run.

    Attributes
    ----------
    circumference_m : float
    orders : ndarray of int, (n_max,)
        1..n_max.
    coefficients : ndarray of complex, (n_max,)
        Mean over all valid revolutions of ``c_n``: ``w(φ) = Σ 2·Re(W_n·e^{i2πnφ})``, m.
    variance_m2 : ndarray, (n_max,)
        Variance of that mean (the rail's leak into it), m².
    revolutions : int
        Valid revolutions averaged.
    path_start_m, path_end_m : float
        Path distance of the first and last averaged grid point, m (NaN if none).
    phase_origin_m : float
        Odometer distance at which φ = 0, m (the odometer's origin: 0).
    """

    circumference_m: float
    orders: NDArray[np.int64]
    coefficients: C128
    variance_m2: F64
    revolutions: int
    path_start_m: float = math.nan
    path_end_m: float = math.nan
    phase_origin_m: float = 0.0

    @property
    def amplitude_m(self) -> F64:
        """Radius-deviation amplitude of each order, m (``2·|W_n|``)."""
        return np.asarray(2.0 * np.abs(self.coefficients), float)

    @property
    def phase_deg(self) -> F64:
        """Phase of each order at the phase origin, degrees (cos convention)."""
        return np.asarray(np.degrees(np.angle(self.coefficients)), float)

    @property
    def power_m2(self) -> F64:
        """Mean-square of each order with the rail's leak taken off, m² (≥ 0)."""
        return np.asarray(np.maximum(2.0 * (np.abs(self.coefficients) ** 2 - self.variance_m2),
                                     0.0), float)

    @property
    def snr(self) -> F64:
        """``|W_n|² / V_n`` (inf where V is 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.asarray(np.abs(self.coefficients) ** 2 / self.variance_m2, float)

    def profile(self, points: int = 4096, gain: bool = True) -> F64:
        """The wheel's radius deviation at ``points`` phases round the circumference, m."""
        w = self.coefficients
        if gain:
            w = w * _gain(self.coefficients, self.variance_m2)
        return _table(w, points)[:-1]


def robust_mean(c: C128) -> tuple[C128, F64]:
    """The wheel's coefficients from revolutions ``c`` (rows) and their variance: the
    median of the real and of the imaginary parts, and the variance of a mean taken
    from the median of ``|c − W|²`` (for the rail's complex-Gaussian leak, median =
    ln 2 × mean). A rail feature within a few of the revolutions — a weld, a
    corrugation patch — moves neither: it would otherwise be taken for the wheel
    (a mean spreads a weld's dip over every later revolution) or make the wheel's
    own orders there look uncertain and left in the rail."""
    n = c.shape[0]
    ct = np.ascontiguousarray(c.T)  # (orders, revolutions): each order's values contiguous
    w = _median_rows(ct.real) + 1j * _median_rows(ct.imag)
    v = _median_rows(np.abs(ct - w[:, None]) ** 2) / math.log(2.0) / n
    return np.asarray(w, np.complex128), np.asarray(v, float)


def _median_rows(x: F64) -> F64:
    """The median of each row (a sort: for rows of tens of values ten times faster than
    ``np.median``'s partition)."""
    s = np.sort(x, axis=1)
    n = s.shape[1]
    return np.asarray(0.5 * (s[:, (n - 1) // 2] + s[:, n // 2]), float)


def _gain(w: C128, v: F64, min_snr: float = 0.0) -> F64:
    """``1 − V/|W|²`` where ``|W|² ≥ min_snr·V``, else 0."""
    p = np.abs(w) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where((p > 0) & (p >= min_snr * v), 1.0 - v / p, 0.0)
    return np.asarray(np.clip(g, 0.0, 1.0), float)


def _table(coef: C128, points: int) -> F64:
    """``Σ_{n≥1} 2·Re(coef_n·e^{i2πn·m/points})`` for m = 0..points (last = first)."""
    spec = np.zeros(points // 2 + 1, np.complex128)
    n = min(coef.size, spec.size - 2)
    spec[1 : n + 1] = coef[:n] * points
    out = np.fft.irfft(spec, points)
    return np.append(out, out[0])


def _part(e: F64 | None, i0: int, n: int) -> F64 | None:
    return None if e is None else e[i0 : i0 + n]


def _at(h: F64, q: F64) -> F64:
    """``h`` at the fractional indices ``q`` (Catmull–Rom, ends held)."""
    n = h.size
    q = np.clip(q, 0.0, n - 1.0)
    i = np.minimum(q.astype(np.int64), n - 1)
    t = q - i
    p0 = h[np.maximum(i - 1, 0)]
    p1 = h[i]
    p2 = h[np.minimum(i + 1, n - 1)]
    p3 = h[np.minimum(i + 2, n - 1)]
    cubic = 3.0 * (p1 - p2) + p3 - p0
    quad = 2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3
    return np.asarray(p1 + 0.5 * t * ((p2 - p0) + t * (quad + t * cubic)), float)


@dataclass
class _Pending:
    """An input piece whose output is being built (segments subtracted as they may)."""

    grid: DistanceGrid
    out: F64
    waiting: int = 0  # segments not yet corrected


@dataclass
class _Stats:
    total: C128
    total_sq: F64
    count: int = 0
    first: int | None = None  # grid index of the first averaged point
    last: int | None = None  # and of the last
    hist: deque[C128] = field(default_factory=deque)


class WheelSeparator:
    """Streaming wheel removal for one channel (see the module docstring).

    ``push`` takes the channel's geometry pieces in order and returns rail-estimate
    pieces (the same grid points, in order); ``finish`` returns what still waits.
    """

    def __init__(self, circumference_m: float, dx_m: float, phase_offset_m: float = 0.0,
                 settings: WheelSeparationSettings | None = None) -> None:
        self.settings = s = settings or WheelSeparationSettings()
        self.c = float(circumference_m)
        self.dx = float(dx_m)
        self.off = float(phase_offset_m)
        self.n_max = max(1, math.floor(self.c / s.shortest_m + 1e-9))
        self.stats = _Stats(np.zeros(self.n_max, np.complex128), np.zeros(self.n_max))
        self._points: dict[int, int] = {}  # points per revolution → phases interpolated
        self._table: F64 | None = None  # the estimate from the revolutions before ``_rev``
        self._released = False
        self._queue: deque[_Pending] = deque()
        self._held: list[tuple[_Pending, int, int]] = []  # (piece, a, b) waiting for the start
        self._rev: int | None = None  # revolution being accumulated
        self._rev_next = 0  # next grid index expected in it
        self._rev_buf: list[F64] = []
        self._rev_e: list[F64] = []  # the finer odometer's placement of those points
        self._rev_ok = False
        self._update_block: int | None = None  # the block of revolutions last updated in
        #: grid indices [from, to) whose revolutions count in :meth:`estimate` (a segment
        #: of a run processed apart counts only its own, whose sums are added to the
        #: run's: :meth:`add_sums`; the history takes every one)
        self.count_range: tuple[int, int] | None = None
        #: valid revolutions begun at or after :attr:`settle_from` (where the geometry is
        #: the run's) and ended before grid index :attr:`settle_mark` (with a mark): a
        #: stretch processed apart has the run's own history and estimate from there on if
        #: they are at least ``revolutions`` + 2·``update_every``
        self.settle_mark: int | None = None
        self.settle_from = -(1 << 62)  # (and begun at or after this grid index)
        self.settled_revolutions = 0

    # ---- the revolution grid --------------------------------------------------------
    def _start(self, j: int) -> int:
        """First grid index of revolution j."""
        return math.ceil((j * self.c - self.off) / self.dx - 1e-9)

    def _rev_of(self, i: int) -> int:
        j = math.floor((i * self.dx + self.off) / self.c)
        while self._start(j) > i:
            j -= 1
        while self._start(j + 1) <= i:
            j += 1
        return j

    def _phase(self, first: int, n: int, e: F64 | None = None) -> F64:
        """Revolution phase in [0, 1) of grid indices first..first+n−1 (placed ``e`` further
        by the finer odometer, if given)."""
        x = (first + np.arange(n)) * self.dx + self.off
        if e is not None:
            x = x + e
        return np.asarray(np.mod(x / self.c, 1.0), float)

    # ---- the estimate ---------------------------------------------------------------
    def _coefficients(self, first: int, h: F64, e: F64 | None) -> C128:
        """The revolution's coefficients: its points interpolated (Catmull–Rom) at M
        equally spaced phases, M the power of two at or above its point count, then an
        FFT. Where the finer odometer places the points (``e``) their phases are
        counted on it."""
        k = h.size
        x = (first + np.arange(k)) * self.dx + self.off
        turns = (x if e is None else x + e) / self.c  # the revolution count, increasing
        m = self._points.get(k)
        if m is None:
            m = self._points[k] = 1 << max(10, math.ceil(math.log2(k)))
        j = math.floor(turns[0] + 0.5)  # this revolution's number (its phase origin)
        q = np.interp(j + np.arange(m) / m, turns, np.arange(k, dtype=float))
        u = _at(h, q)
        c = np.fft.rfft(u) / m
        return np.asarray(c[1 : self.n_max + 1], np.complex128)

    def _estimate(self) -> None:
        hist = self.stats.hist
        if len(hist) < self.settings.min_revolutions:
            self._table = None
            return
        m = np.array(hist)
        w, v = robust_mean(m)
        self._table = _table(w * _gain(w, v, self.settings.min_snr), self.settings.table_points)

    def _close_rev(self) -> None:
        """The revolution being accumulated is complete (or broken): average it in."""
        if self._rev is None:
            return
        if self._rev_ok and self._rev_next == self._start(self._rev + 1):
            h = np.concatenate(self._rev_buf)
            e = np.concatenate(self._rev_e) if self._rev_e else None
            c = self._coefficients(self._start(self._rev), h, e)
            st = self.stats
            st.hist.append(c)
            while len(st.hist) > self.settings.revolutions:
                st.hist.popleft()
            a = self._start(self._rev)
            if (self.settle_mark is not None and self._rev_next <= self.settle_mark
                    and a >= self.settle_from):
                self.settled_revolutions += 1
            if self.count_range is None or self.count_range[0] <= a < self.count_range[1]:
                st.total += c
                st.total_sq += np.abs(c) ** 2
                st.count += 1
                st.first = a if st.first is None else st.first
                st.last = self._rev_next - 1
            # the estimate is made anew at the first valid revolution of every block of
            # ``update_every`` revolutions, counted from the odometer's origin: the same
            # revolutions whichever revolution processing started at
            block = self._rev // self.settings.update_every
            due = block != self._update_block
            self._update_block = block
            if self._released and (due or self._table is None):
                self._estimate()
            if not self._released and len(st.hist) >= self.settings.revolutions:
                self._release()
        self._rev = None
        self._rev_buf = []
        self._rev_e = []

    def _accumulate(self, j: int, a: int, v: F64, e: F64 | None) -> None:
        if self._rev != j:
            self._close_rev()
            self._rev, self._rev_next, self._rev_buf, self._rev_e = j, self._start(j), [], []
            self._rev_ok = True
        if a != self._rev_next:
            self._rev_ok = False  # a gap inside the revolution
        self._rev_buf.append(v)
        if e is not None:
            self._rev_e.append(e)
        self._rev_next = a + v.size
        if self._rev_next == self._start(j + 1):
            self._close_rev()

    # ---- correcting -----------------------------------------------------------------
    def _correct(self, p: _Pending, a: int, b: int) -> None:
        """Subtract the current estimate from grid indices [a, b) of piece ``p``."""
        if self._table is not None:
            pts = self.settings.table_points
            u = self._phase(a, b - a, _part(p.grid.phase_m, a - p.grid.first_index, b - a)) * pts
            i0 = a - p.grid.first_index
            p.out[i0 : i0 + b - a] -= np.interp(u, np.arange(pts + 1), self._table)
        p.waiting -= 1

    def _release(self) -> None:
        self._released = True
        self._estimate()
        for p, a, b in self._held:
            self._correct(p, a, b)
        self._held = []

    def _ready(self) -> list[DistanceGrid]:
        out = []
        while self._queue and self._queue[0].waiting == 0:
            p = self._queue.popleft()
            out.append(DistanceGrid(p.grid.dx_m, p.grid.first_index, p.out, p.grid.speed_ms))
        return out

    def push(self, grid: DistanceGrid) -> list[DistanceGrid]:
        """One geometry piece in; the rail-estimate pieces that are final out."""
        if not self.settings.enabled:
            return [grid]
        p = _Pending(grid, np.array(grid.values, dtype=np.float64, copy=True))
        self._queue.append(p)
        a, end = grid.first_index, grid.first_index + grid.values.size
        while a < end:
            j = self._rev_of(a)
            b = min(end, self._start(j + 1))
            p.waiting += 1
            if self._released:
                self._correct(p, a, b)
            else:
                self._held.append((p, a, b))
            i0 = a - grid.first_index
            self._accumulate(j, a, p.grid.values[i0 : i0 + b - a],
                             _part(grid.phase_m, i0, b - a))
            a = b
        return self._ready()

    def finish(self) -> list[DistanceGrid]:
        """End of the run: what waits is corrected with what there is."""
        if not self.settings.enabled:
            return []
        self._close_rev()
        if not self._released:
            self._release()
        return self._ready()

    def sums(self) -> tuple[C128, F64, int, int | None, int | None]:
        """What :meth:`estimate` reads of the revolutions counted (those in
        :attr:`count_range`): their coefficients' sum and squared magnitudes' sum, their
        number, the first and last grid index."""
        st = self.stats
        return st.total.copy(), st.total_sq.copy(), st.count, st.first, st.last

    def add_sums(self, total: C128, total_sq: F64, count: int, first: int | None,
                 last: int | None) -> None:
        """Count the revolutions of a stretch of the run processed apart (its
        :meth:`sums`, the stretches in the run's order) in :meth:`estimate`, as if they
        had been averaged here (the sums taken in another order: equal to ~1e-16)."""
        if not count:
            return
        st = self.stats
        st.total += total
        st.total_sq += total_sq
        st.count += count
        st.first = first if st.first is None else st.first
        st.last = last

    @property
    def separated(self) -> bool:
        """Whether an estimate was subtracted (enough valid revolutions)."""
        return self.settings.enabled and self.stats.count >= self.settings.min_revolutions

    def estimate(self) -> WheelEstimate:
        """The wheel over every valid revolution of the run."""
        st = self.stats
        n = max(st.count, 1)
        w = st.total / n
        var = (np.maximum(st.total_sq / n - np.abs(w) ** 2, 0.0) * n / max(n - 1, 1) / n
               if st.count > 1 else np.full(self.n_max, np.inf))
        return WheelEstimate(self.c, np.arange(1, self.n_max + 1, dtype=np.int64), w,
                             np.asarray(var, float), st.count,
                             math.nan if st.first is None else st.first * self.dx,
                             math.nan if st.last is None else st.last * self.dx)
