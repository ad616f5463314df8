"""Linear physics tier: axle-box acceleration = the inverse of the measurement's filter.

The measurement turns acceleration into geometry with Y_g = G·Ÿ_w, G = −H_ÿ
(Esveld 1997, eq. 2.53 with the signs of :mod:`corrmeas.dynamics.transfer`). This
tier does exactly the opposite: with y_g(t) = geometry under the moving wheel,

    Ÿ_w(f) = A(f)·Y_g(f),     A = 1/G = −1/H_ÿ                          (2.52 inverted)

for the track model in force at the wheel's chainage. A(f) → −ω² at low frequency
(the wheel rides the geometry: Ÿ_w = −ω²·Y_g) and → k_H/M_w at high frequency
(the Hertz spring against the wheel mass).

Realisation as a streaming FIR
------------------------------
A direct FIR of A would have to cancel its taps to many digits to give −ω² at low
frequency. We factor A = T·D₂, where D₂ is the exact second difference
``fs²·(x[n] − 2x[n−1] + x[n−2])`` (response −4·fs²·sin²(ωΔ/2)·e^{−iωΔ}) and
T = A/D₂ → 1 at low frequency: T is a smooth, low-pass-like transfer (the wheel
displacement per geometry, corrected for the difference operator) whose FIR has no
cancellation problem. T is designed by frequency sampling on a long grid,
multiplied by a raised-cosine taper above 0.8·Nyquist (so that its impulse response
decays fast on both sides), shifted by ``LEAD`` samples to take in the small
non-causal part, cut where the tail has decayed below 10⁻⁵ of the peak, and the
cut end tapered. The wheel/track resonance (60–80 Hz, lightly damped on slab
track) sets the length: 0.1 s on Esveld's (1997) ballasted track, about 0.4 s on Nikex
and embedded rail. The whole product reproduces A(f) within about 0.2 % from 1 Hz
to 0.4·fs (:attr:`LinearDesign.max_rel_error`, tested).

The FIR runs in overlap-save blocks (:class:`corrmeas.dsp.fir.StreamingFIR`); the
geometry stream must run ``LEAD`` samples ahead of the acceleration it produces
(the geometry is known in advance, so the simulator simply evaluates it there).
When the wheel passes into another track section, the filter of the new model is
warmed up on the geometry history (kept for the longest filter) and takes over at
the section boundary: the acceleration is the steady-state response of the new
track, as a linear, time-invariant model per section would give.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from corrmeas.dsp.fir import StreamingFIR
from corrmeas.dynamics.presets import TrackModel
from corrmeas.dynamics.transfer import axlebox_transfer
from corrmeas.errors import ConfigError

F64 = NDArray[np.float64]

LEAD = 48
"""Samples by which the geometry stream leads the acceleration it produces."""

TAIL_REL = 1e-5
"""The FIR is cut where |h| stays below this fraction of its peak."""

MAX_FIR_S = 2.0
"""Longest FIR, s (a longer tail is cut and tapered)."""


def acceleration_per_geometry(
    f_hz: ArrayLike, track: TrackModel, M_w: float, k_H: float, rail: str = "double"
) -> NDArray[np.complex128]:
    """A(f) = 1/G(f) = −1/H_ÿ(f): axle-box acceleration per rail geometry, (m/s²)/m.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, Hz (0 gives A = 0).
    track : TrackModel
    M_w : float
        Unsprung mass per wheel, kg.
    k_H : float
        Linearised Hertz stiffness, N/m.
    rail : {"double", "single"}
        Rail model of the track.

    Examples
    --------
    >>> from corrmeas.dynamics.presets import load_track
    >>> a = acceleration_per_geometry([1.0], load_track("seed-ballasted"), 350.0, 1.4e9)
    >>> bool(abs(a[0] / -(2 * np.pi) ** 2 - 1) < 0.01)          # −ω² at low frequency
    True
    """
    f = np.asarray(f_hz, dtype=float)
    out = np.zeros(f.shape, dtype=np.complex128)
    pos = f > 0
    g = axlebox_transfer(f[pos], track.rail(rail), M_w, k_H).geometry_per_acceleration
    out[pos] = 1.0 / g
    return out


def _d2(f: F64, fs: float) -> NDArray[np.complex128]:
    w = 2.0 * np.pi * f / fs
    return np.asarray(-4.0 * np.sin(0.5 * w) ** 2 * fs**2 * np.exp(-1j * w))


def _nyquist_taper(f: F64, fs: float, start: float = 0.8) -> F64:
    r = f / (0.5 * fs)
    out = np.ones(f.shape)
    m = r > start
    out[m] = 0.5 * (1.0 + np.cos(np.pi * (r[m] - start) / (1.0 - start)))
    return out


@dataclass(frozen=True, eq=False)
class LinearDesign:
    """The streaming realisation of A(f) for one track model and sample rate.

    Attributes
    ----------
    fs_hz : float
        Rate the filter runs at, Hz.
    taps : ndarray
        FIR of T = A/D₂, shifted by :data:`LEAD` (tap k is T's response at k − LEAD).
    track_name : str
    max_rel_error : float
        Largest |response − A|/|A| between 1 Hz and 0.4·fs.
    lead : int
        Samples by which the geometry stream must lead the output (:data:`LEAD`,
        plus a folded-in filter's delay, see :meth:`with_prefilter`).
    """

    fs_hz: float
    taps: F64
    track_name: str
    max_rel_error: float
    lead: int = LEAD

    def response(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Frequency response of the whole realisation (FIR, D₂, lead removed)."""
        f = np.asarray(f_hz, dtype=float)
        _, h = scipy.signal.freqz(self.taps, 1, worN=f, fs=self.fs_hz)
        return np.asarray(
            h * np.exp(2j * np.pi * f * self.lead / self.fs_hz) * _d2(f, self.fs_hz)
        )

    def with_prefilter(self, taps: ArrayLike, lead: int) -> LinearDesign:
        """Fold another FIR (e.g. the DAQ's linear-phase anti-alias filter, delay ``lead``
        compensated) into this one: one convolution instead of two."""
        t = np.asarray(taps, dtype=float)
        return dataclasses.replace(
            self, taps=np.convolve(self.taps, t), lead=self.lead + int(lead)
        )


@functools.lru_cache(maxsize=32)
def design_linear(
    track: TrackModel, M_w: float, k_H: float, fs_hz: float, rail: str = "double"
) -> LinearDesign:
    """Design the streaming FIR of A(f) = −1/H_ÿ for ``track`` at ``fs_hz`` (cached).

    Raises
    ------
    corrmeas.errors.ConfigError
        The response cannot be matched within 1 % (a track model so lightly damped
        that its response outlasts :data:`MAX_FIR_S`).
    """
    nfft = 1 << math.ceil(math.log2(4.0 * MAX_FIR_S * fs_hz))
    f = scipy.fft.rfftfreq(nfft, 1.0 / fs_hz)
    t = np.ones(f.size, dtype=np.complex128)
    t[1:] = acceleration_per_geometry(f[1:], track, M_w, k_H, rail) / _d2(f[1:], fs_hz)
    h = scipy.fft.irfft(t * _nyquist_taper(f, fs_hz), nfft)
    shifted = np.concatenate([h[nfft - LEAD :], h[: nfft // 2]])
    peak = float(np.abs(shifted).max())
    above = np.nonzero(np.abs(shifted) > TAIL_REL * peak)[0]
    m = int(min(above[-1] + 1 + LEAD, round(MAX_FIR_S * fs_hz)))
    m = max(m, 4 * LEAD)
    taps = shifted[:m].copy()
    n_taper = max(1, (m - LEAD) // 10)
    taps[m - n_taper :] *= scipy.signal.windows.hann(2 * n_taper)[n_taper:]
    design = LinearDesign(float(fs_hz), taps, track.name, 0.0)
    fe = np.geomspace(1.0, 0.4 * fs_hz, 600)
    ref = acceleration_per_geometry(fe, track, M_w, k_H, rail)
    err = float(np.max(np.abs(design.response(fe) - ref) / np.abs(ref)))
    if err > 0.01:
        raise ConfigError(
            f"track {track.name!r}: the linear tier cannot realise A(f) within 1 % "
            f"(error {100 * err:.2g} %)"
        )
    return LinearDesign(float(fs_hz), taps, track.name, err)


class _Lane:
    __slots__ = ("carry", "fir", "key")

    def __init__(self, key: int, fir: StreamingFIR, carry: F64) -> None:
        self.key, self.fir, self.carry = key, fir, carry


class LinearTier:
    """Streaming axle-box acceleration of one wheel from the geometry under it.

    Parameters
    ----------
    designs : sequence of LinearDesign
        One per track model, indexed by the model ids passed to :meth:`push`;
        all at the same rate.
    block : int, optional
        Usual push length: the FFT length is chosen to take it in one block.

    Notes
    -----
    :meth:`push` takes the geometry stream x[j] (m) and returns the acceleration
    a[j] (m/s²) at the instant of x[j − lead]: feed geometry evaluated ``lead``
    samples ahead (:attr:`lead`, the same for all designs). ``model`` gives, per
    output sample, which design is in force.
    The first ``len(taps)`` outputs after construction see a zero geometry history
    (discard them, or start the stream early).
    """

    def __init__(
        self, designs: list[LinearDesign] | tuple[LinearDesign, ...], block: int = 0
    ) -> None:
        if not designs:
            raise ConfigError("LinearTier needs at least one design")
        rates = {d.fs_hz for d in designs}
        if len(rates) != 1:
            raise ConfigError(f"designs at different rates: {sorted(rates)}")
        leads = {d.lead for d in designs}
        if len(leads) != 1:
            raise ConfigError(f"designs with different leads: {sorted(leads)}")
        self.lead = designs[0].lead
        self.designs = tuple(designs)
        self.fs_hz = designs[0].fs_hz
        self._keep = max(d.taps.size for d in designs) + 2
        self._hist = np.zeros(self._keep)
        self._lane: _Lane | None = None
        self._block = block

    def _start_lane(self, key: int, past: F64) -> _Lane:
        taps = self.designs[key].taps
        # one FFT pair per push of ``block`` samples (no short remainder block)
        nfft = None
        if self._block:
            nfft = scipy.fft.next_fast_len(self._block + taps.size - 1, real=True)
        fir = StreamingFIR(taps, nfft)
        warm = fir.push(past[past.size - (taps.size + 2) :])
        return _Lane(key, fir, warm[-2:].copy())

    def push(self, geometry_m: ArrayLike, model: ArrayLike | int = 0) -> F64:
        """Filter the next block of geometry; returns as many acceleration samples."""
        x = np.asarray(geometry_m, dtype=float)
        n = x.size
        mid = np.broadcast_to(np.asarray(model, dtype=np.int64), (n,))
        full = np.concatenate([self._hist, x])
        base = self._hist.size
        out = np.empty(n)
        fs2 = self.fs_hz**2
        if n:
            cuts = np.flatnonzero(np.diff(mid)) + 1
            bounds = [0, *cuts.tolist(), n]
            for a, b in itertools.pairwise(bounds):
                key = int(mid[a])
                if self._lane is None or self._lane.key != key:
                    self._lane = self._start_lane(key, full[: base + a])
                lane = self._lane
                u = np.concatenate([lane.carry, lane.fir.push(x[a:b])])
                out[a:b] = fs2 * (u[2:] - 2.0 * u[1:-1] + u[:-2])
                lane.carry = u[-2:].copy()
        self._hist = full[full.size - self._keep :].copy()
        return out
