"""The analysis input: one rail's vertical geometry on a uniform distance grid."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.chainage import chainage_at

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Profile:
    """One rail's reconstructed vertical geometry on a uniform path-distance grid.

    Sample ``i`` lies at path distance ``x0_m + i·dx_m``; its chainage is
    ``chainage_start_m + chainage_sign·(x0_m + i·dx_m)``.

    Attributes
    ----------
    rail : str
        Rail name, e.g. ``"left"``.
    dx_m : float
        Grid step, m (1 mm by default upstream).
    x0_m : float
        Path distance of sample 0, m.
    chainage_start_m : float
        Chainage at path distance 0, m.
    chainage_sign : int
        +1 if chainage increases with path distance, −1 if it decreases.
    height_m : ndarray of float, shape (n,)
        Vertical geometry, m, positive up (a dip is negative). NaN where missing.
    valid : ndarray of bool, shape (n,)
        False where the geometry is missing or untrustworthy (gap, standstill,
        speed too low). Samples whose height is not finite count as invalid
        whatever ``valid`` says; invalid samples are never interpolated over.
    speed_ms : ndarray of float, shape (n,), optional
        Vehicle speed at each sample, m/s.

    Notes
    -----
    The arrays are not copied and never written to.
    """

    rail: str
    dx_m: float
    x0_m: float
    chainage_start_m: float
    chainage_sign: int
    height_m: FloatArray
    valid: BoolArray
    speed_ms: FloatArray | None = None

    def __post_init__(self) -> None:
        dx = float(self.dx_m)
        if not math.isfinite(dx) or dx <= 0.0:
            raise AnalysisInputError(f"dx_m must be finite and > 0, got {self.dx_m!r}")
        for name in ("x0_m", "chainage_start_m"):
            if not math.isfinite(float(getattr(self, name))):
                raise AnalysisInputError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.chainage_sign not in (1, -1):
            raise AnalysisInputError(f"chainage_sign must be +1 or -1, got {self.chainage_sign!r}")
        h = np.asarray(self.height_m, dtype=np.float64)
        v = np.asarray(self.valid)
        if h.ndim != 1:
            raise AnalysisInputError(f"height_m must be one-dimensional, got shape {h.shape}")
        if v.dtype != np.bool_:
            raise AnalysisInputError(f"valid must be a boolean array, got dtype {v.dtype}")
        if v.shape != h.shape:
            raise AnalysisInputError(f"valid has shape {v.shape}, height_m has {h.shape}")
        object.__setattr__(self, "dx_m", dx)
        object.__setattr__(self, "height_m", h)
        object.__setattr__(self, "valid", v)
        if self.speed_ms is not None:
            s = np.asarray(self.speed_ms, dtype=np.float64)
            if s.shape != h.shape:
                raise AnalysisInputError(f"speed_ms has shape {s.shape}, height_m has {h.shape}")
            object.__setattr__(self, "speed_ms", s)

    @classmethod
    def from_height(
        cls,
        height_m: ArrayLike,
        *,
        rail: str = "left",
        dx_m: float = 1e-3,
        x0_m: float = 0.0,
        chainage_start_m: float = 0.0,
        chainage_sign: int = 1,
        valid: ArrayLike | None = None,
        speed_ms: ArrayLike | None = None,
    ) -> Profile:
        """Build a profile; ``valid`` defaults to "height is finite".

        Examples
        --------
        >>> import numpy as np
        >>> p = Profile.from_height(np.zeros(1000), chainage_start_m=100.0, chainage_sign=-1)
        >>> float(p.chainage_at(0.5))
        99.5
        """
        h = np.asarray(height_m, dtype=np.float64)
        v = np.isfinite(h) if valid is None else np.asarray(valid, dtype=bool)
        s = None if speed_ms is None else np.asarray(speed_ms, dtype=np.float64)
        return cls(rail, dx_m, x0_m, chainage_start_m, chainage_sign, h, v, s)

    @property
    def n_samples(self) -> int:
        """Number of grid points."""
        return int(self.height_m.size)

    @property
    def length_m(self) -> float:
        """``n_samples · dx_m``, m."""
        return self.n_samples * self.dx_m

    @property
    def usable(self) -> BoolArray:
        """``valid`` and finite height."""
        return self.valid & np.isfinite(self.height_m)

    def x_m(self) -> FloatArray:
        """Path distance of every sample, m."""
        return self.x0_m + self.dx_m * np.arange(self.n_samples, dtype=np.float64)

    def chainage_at(self, x_m: ArrayLike) -> FloatArray:
        """Chainage (m) of path distance ``x_m`` (m)."""
        return chainage_at(x_m, self.chainage_start_m, self.chainage_sign)

    def slice(self, start: int, stop: int) -> Profile:
        """Samples ``start:stop`` as a profile of their own (views, no copy)."""
        start, stop, _ = slice(start, stop).indices(self.n_samples)
        stop = max(stop, start)
        return Profile(
            self.rail,
            self.dx_m,
            self.x0_m + start * self.dx_m,
            self.chainage_start_m,
            self.chainage_sign,
            self.height_m[start:stop],
            self.valid[start:stop],
            None if self.speed_ms is None else self.speed_ms[start:stop],
        )


@dataclass(frozen=True)
class Grid:
    """The sample grid of a run: where sample ``i`` (counted from the run start) lies.

    Attributes
    ----------
    rail : str
    dx_m : float
    x0_m : float
        Path distance of the run's first sample, m.
    chainage_start_m : float
    chainage_sign : int
    """

    rail: str
    dx_m: float
    x0_m: float
    chainage_start_m: float
    chainage_sign: int

    @classmethod
    def of(cls, profile: Profile) -> Grid:
        """The grid of ``profile`` (its sample 0 is the run's sample 0)."""
        return cls(
            profile.rail,
            profile.dx_m,
            profile.x0_m,
            profile.chainage_start_m,
            profile.chainage_sign,
        )

    def x(self, i: float) -> float:
        """Path distance of (fractional) sample ``i``, m."""
        return self.x0_m + i * self.dx_m

    def chainage(self, i: float) -> float:
        """Chainage of (fractional) sample ``i``, m."""
        return self.chainage_start_m + self.chainage_sign * self.x(i)

    def x_array(self, i: NDArray[np.intp]) -> FloatArray:
        """Path distance of samples ``i``, m."""
        return self.x0_m + self.dx_m * i.astype(np.float64)

    def chainage_array(self, i: NDArray[np.intp]) -> FloatArray:
        """Chainage of samples ``i``, m."""
        return self.chainage_start_m + self.chainage_sign * self.x_array(i)
