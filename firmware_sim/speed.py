"""Speed profile → travelled distance: v(t) piecewise linear, x(t) integrated exactly.

A run is a sequence of segments (``[[speed.segment]]`` in a scenario, see
``docs/scenarios.md``): ``accelerate`` or ``brake`` ramp the speed linearly to a
target over a duration or a distance, ``cruise`` holds it, ``stop`` stands still.
Between breakpoints the speed is linear in time, so the travelled distance is an
exact quadratic: no numerical integration, and any instant can be evaluated on its
own (chunked evaluation of a long run gives exactly the whole-run values).

Before t = 0 the vehicle is taken to have run at its initial speed (x = v₀·t < 0),
after the last segment it keeps its final speed: filters can be warmed up on
geometry the wheel met before the record starts.

The *rolled* distance is what the wheel's circumference covered: less than the
travelled distance while braking with wheel slip (``[odometer] slip_braking``),
which is what the tacho counts and what the wheel's own out-of-roundness repeats
with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from corrmeas.errors import ConfigError

SegmentKind = Literal["accelerate", "cruise", "brake", "stop"]
SEGMENT_KINDS: tuple[SegmentKind, ...] = ("accelerate", "cruise", "brake", "stop")


@dataclass(frozen=True)
class Segment:
    """One ``[[speed.segment]]`` as given.

    Attributes
    ----------
    kind : {"accelerate", "cruise", "brake", "stop"}
    speed_ms : float or None
        Target speed at the segment's end, m/s (accelerate, brake only).
    duration_s, distance_m : float or None
        Exactly one for accelerate/brake/cruise; ``stop`` takes ``duration_s``.
    """

    kind: SegmentKind
    speed_ms: float | None = None
    duration_s: float | None = None
    distance_m: float | None = None


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Piecewise-linear speed over the run.

    Attributes
    ----------
    t_s : ndarray, (K+1,)
        Breakpoint times, s; ``t_s[0] = 0`` and ``t_s[-1]`` the end of the run.
    v_ms : ndarray, (K+1,)
        Speed at the breakpoints, m/s (≥ 0).
    kinds : tuple of str, (K,)
        Segment kind of each piece (``"hold"`` for the time after the last segment).
    slip : ndarray, (K,)
        Wheel slip of each piece (fraction; 0 except while braking).
    x_m : ndarray, (K+1,)
        Travelled distance at the breakpoints, m.
    rolled_m : ndarray, (K+1,)
        Rolled (tacho) distance at the breakpoints, m.
    """

    t_s: NDArray[np.float64]
    v_ms: NDArray[np.float64]
    kinds: tuple[str, ...]
    slip: NDArray[np.float64]
    x_m: NDArray[np.float64]
    rolled_m: NDArray[np.float64]

    @classmethod
    def from_segments(
        cls,
        segments: tuple[Segment, ...] | list[Segment],
        *,
        initial_speed_ms: float = 0.0,
        duration_s: float | None = None,
        length_m: float | None = None,
        slip_braking: float = 0.0,
        where: str = "speed",
    ) -> SpeedProfile:
        """Build the profile; the run lasts ``duration_s``, or until ``length_m`` is
        travelled, or (neither given) until the last segment ends.

        Raises
        ------
        corrmeas.errors.ConfigError
            A segment that cannot be driven (accelerating to a lower speed, a stop
            while moving, zero duration) or a length that is never reached; the
            message names the segment.
        """
        if duration_s is not None and length_m is not None:
            raise ConfigError("sim: give duration_s or length_m, not both")
        t = [0.0]
        v = [float(initial_speed_ms)]
        kinds: list[str] = []
        slips: list[float] = []
        for i, seg in enumerate(segments):
            w = f"{where}.segment[{i}]"
            v0 = v[-1]
            if seg.kind == "stop":
                if v0 > 0.0:
                    raise ConfigError(
                        f"{w}: stop needs the vehicle at standstill, it runs at "
                        f"{v0 * 3.6:.6g} km/h; brake to 0 first"
                    )
                if seg.duration_s is None:
                    raise ConfigError(f"{w}: stop needs duration_s")
                t.append(t[-1] + seg.duration_s)
                v.append(0.0)
            elif seg.kind == "cruise":
                if seg.duration_s is not None:
                    dt = seg.duration_s
                else:
                    assert seg.distance_m is not None
                    if v0 <= 0.0:
                        raise ConfigError(f"{w}: cruise over a distance at standstill never ends")
                    dt = seg.distance_m / v0
                t.append(t[-1] + dt)
                v.append(v0)
            else:
                assert seg.speed_ms is not None
                v1 = seg.speed_ms
                if seg.kind == "accelerate" and not v1 > v0:
                    raise ConfigError(
                        f"{w}: accelerate to {v1 * 3.6:.6g} km/h from {v0 * 3.6:.6g} km/h "
                        "does not speed up"
                    )
                if seg.kind == "brake" and not v1 < v0:
                    raise ConfigError(
                        f"{w}: brake to {v1 * 3.6:.6g} km/h from {v0 * 3.6:.6g} km/h "
                        "does not slow down"
                    )
                if seg.duration_s is not None:
                    dt = seg.duration_s
                else:
                    assert seg.distance_m is not None
                    dt = 2.0 * seg.distance_m / (v0 + v1)
                t.append(t[-1] + dt)
                v.append(v1)
            kinds.append(seg.kind)
            slips.append(slip_braking if seg.kind == "brake" else 0.0)
        # the time after the last segment: hold the final speed
        end_segments = t[-1]
        if length_m is not None:
            prof = cls._make(t, v, kinds, slips)
            reached = prof.x_m[-1]
            if reached >= length_m:
                end = prof.time_at_distance(length_m)
            elif v[-1] > 0.0:
                end = end_segments + (length_m - reached) / v[-1]
            else:
                raise ConfigError(
                    f"sim.length_m = {length_m:g} m is never reached: the speed profile "
                    f"stops after {reached:.6g} m"
                )
        elif duration_s is not None:
            end = duration_s
        else:
            end = end_segments
        if not end > 0.0:
            raise ConfigError("sim: the run has zero duration (give duration_s or segments)")
        if end > end_segments:
            t.append(end)
            v.append(v[-1])
            kinds.append("hold")
            slips.append(0.0)
        prof = cls._make(t, v, kinds, slips)
        if end < end_segments:
            prof = prof._truncated(end)
        return prof

    @classmethod
    def _make(
        cls, t: list[float], v: list[float], kinds: list[str], slips: list[float]
    ) -> SpeedProfile:
        ta = np.asarray(t, dtype=float)
        va = np.asarray(v, dtype=float)
        sl = np.asarray(slips, dtype=float)
        dx = 0.5 * (va[1:] + va[:-1]) * np.diff(ta)
        x = np.concatenate([[0.0], np.cumsum(dx)])
        rolled = np.concatenate([[0.0], np.cumsum(dx * (1.0 - sl))])
        return cls(ta, va, tuple(kinds), sl, x, rolled)

    def _truncated(self, end: float) -> SpeedProfile:
        k = int(np.searchsorted(self.t_s, end, side="left"))  # t_s[k-1] < end <= t_s[k]
        t = [*self.t_s[:k].tolist(), end]
        v = [*self.v_ms[:k].tolist(), float(self.speed(np.array([end]))[0])]
        return self._make(t, v, list(self.kinds[: k]), self.slip[:k].tolist())

    # ------------------------------------------------------------------ evaluation

    @property
    def duration_s(self) -> float:
        """End of the run, s."""
        return float(self.t_s[-1])

    @property
    def distance_m(self) -> float:
        """Distance travelled in the run, m."""
        return float(self.x_m[-1])

    @property
    def top_speed_ms(self) -> float:
        """Highest speed of the run, m/s."""
        return float(self.v_ms.max())

    def _piece(self, t: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.kinds) - 1)
        return k, t - self.t_s[k]

    def _accel(self) -> NDArray[np.float64]:
        got = self.__dict__.get("_accel_cache")
        if got is None:
            dt = np.diff(self.t_s)
            got = np.where(dt > 0, np.diff(self.v_ms) / np.where(dt > 0, dt, 1.0), 0.0)
            object.__setattr__(self, "_accel_cache", got)
        return got

    def speed(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """v(t) in m/s (v₀ before 0, the final speed after the end)."""
        t = np.asarray(t_s, dtype=float)
        k, dt = self._piece(t)
        a = self._accel()
        v = self.v_ms[k] + a[k] * dt
        v = np.where(t < 0.0, self.v_ms[0], v)
        return np.where(t > self.t_s[-1], self.v_ms[-1], np.maximum(v, 0.0))

    def distance(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Travelled distance x(t) in m (x = v₀·t before 0; final speed after the end)."""
        t = np.asarray(t_s, dtype=float)
        if t.ndim == 1 and t.size:
            lo, hi = float(t[0]), float(t[-1])
            k = int(np.searchsorted(self.t_s, lo, side="right")) - 1
            if 0 <= k < len(self.kinds) and lo >= 0.0 and hi <= self.t_s[k + 1] and hi >= lo:
                # the whole block inside one piece (the usual case): no gathers
                a = float(self._accel()[k])
                dt = t - self.t_s[k]
                return self.x_m[k] + dt * (self.v_ms[k] + 0.5 * a * dt)
        k_arr, dt = self._piece(t)
        acc = self._accel()
        x = self.x_m[k_arr] + dt * (self.v_ms[k_arr] + 0.5 * acc[k_arr] * dt)
        x = np.where(t < 0.0, self.v_ms[0] * t, x)
        return np.where(
            t > self.t_s[-1], self.x_m[-1] + self.v_ms[-1] * (t - self.t_s[-1]), x
        )

    def rolled(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Rolled (tacho) distance in m: travelled distance less the slip while braking."""
        t = np.asarray(t_s, dtype=float)
        x = self.distance(t)
        if not self.slip.any():
            return x
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.kinds) - 1)
        r = self.rolled_m[k] + (1.0 - self.slip[k]) * (x - self.x_m[k])
        r = np.where(t < 0.0, x, r)
        return np.where(t > self.t_s[-1], self.rolled_m[-1] + (x - self.x_m[-1]), r)

    def rolled_at_distance(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """Rolled distance as a function of travelled distance, m (x is monotonic in t)."""
        x = np.asarray(x_m, dtype=float)
        if not self.slip.any():
            return x
        k = np.clip(np.searchsorted(self.x_m, x, side="right") - 1, 0, len(self.kinds) - 1)
        r = self.rolled_m[k] + (1.0 - self.slip[k]) * (x - self.x_m[k])
        r = np.where(x < 0.0, x, r)
        return np.where(x > self.x_m[-1], self.rolled_m[-1] + (x - self.x_m[-1]), r)

    def time_at_distance(self, x_m: float) -> float:
        """First time at which the travelled distance reaches ``x_m``, s (x_m ≥ 0).

        Returns ``inf`` if the run (continued at its final speed) never gets there.
        """
        if x_m <= 0.0:
            return 0.0 if self.v_ms[0] <= 0.0 or x_m == 0.0 else x_m / float(self.v_ms[0])
        if x_m > self.x_m[-1]:
            vend = float(self.v_ms[-1])
            return math.inf if vend <= 0.0 else float(self.t_s[-1]) + (x_m - self.x_m[-1]) / vend
        k = int(np.searchsorted(self.x_m, x_m, side="left")) - 1
        k = min(max(k, 0), len(self.kinds) - 1)
        v0 = float(self.v_ms[k])
        a = float(self._accel()[k])
        d = x_m - float(self.x_m[k])
        # d = v0·dt + a·dt²/2, solved in the form that is stable for a → 0 and a < 0
        root = v0 + math.sqrt(max(v0 * v0 + 2.0 * a * d, 0.0))
        dt = 2.0 * d / root if root > 0 else 0.0
        return float(self.t_s[k]) + dt

    def times_at_distance(self, x_m: ArrayLike) -> NDArray[np.float64]:
        """:meth:`time_at_distance` of every element of ``x_m`` (vectorised), s.

        Before 0 the initial speed is assumed (negative times), beyond the end the
        final speed; ``inf`` where the run never gets there (NaN before 0 at v₀ = 0).
        """
        x = np.asarray(x_m, dtype=float)
        k = np.clip(np.searchsorted(self.x_m, x, side="left") - 1, 0, len(self.kinds) - 1)
        v0 = self.v_ms[k]
        a = self._accel()[k]
        d = x - self.x_m[k]
        root = v0 + np.sqrt(np.maximum(v0 * v0 + 2.0 * a * d, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(root > 0, 2.0 * d / np.where(root > 0, root, 1.0), 0.0)
            t = self.t_s[k] + dt
            vend = float(self.v_ms[-1])
            after = (float(self.t_s[-1]) + (x - self.x_m[-1]) / vend if vend > 0
                     else np.full(x.shape, np.inf))
            v_start = float(self.v_ms[0])
            before = x / v_start if v_start > 0 else np.full(x.shape, np.nan)
        t = np.where(x > self.x_m[-1], after, t)
        t = np.where(x < 0.0, before, t)
        return np.asarray(np.where(x == 0.0, 0.0, t), dtype=np.float64)

    def summary(self) -> dict[str, object]:
        """A JSON-able summary: duration, distance, top speed and the pieces."""
        pieces = [
            {
                "kind": self.kinds[i],
                "t_start_s": float(self.t_s[i]),
                "t_end_s": float(self.t_s[i + 1]),
                "v_start_ms": float(self.v_ms[i]),
                "v_end_ms": float(self.v_ms[i + 1]),
                "x_start_m": float(self.x_m[i]),
                "x_end_m": float(self.x_m[i + 1]),
                "slip": float(self.slip[i]),
            }
            for i in range(len(self.kinds))
        ]
        return {
            "duration_s": self.duration_s,
            "distance_m": self.distance_m,
            "rolled_distance_m": float(self.rolled_m[-1]),
            "top_speed_ms": self.top_speed_ms,
            "top_speed_kmh": self.top_speed_ms * 3.6,
            "pieces": pieces,
        }
