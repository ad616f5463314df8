"""Exact streaming FIR convolution by overlap-save FFT blocks.

:class:`StreamingFIR` computes ``y = (h * x)[:len(x)]`` — the causal linear
convolution of an unbounded input with a fixed impulse response ``h`` — one piece of
input at a time. Its only state is the last ``len(h) − 1`` input samples, so the
output does not depend on how the input is split into pieces, nor on the FFT block
size: streamed output equals the whole-record ``scipy.signal.fftconvolve(x, h)[:n]``
to rounding (tested for random splits and block sizes).

Each push of n samples is processed in FFT blocks of ``nfft`` points, each block
producing ``nfft − len(h) + 1`` new outputs (overlap-save): large pushes (replay)
run at full FFT efficiency, small pushes (live) return their outputs at once, so the
latency is the push cadence, not the block length.
"""

from __future__ import annotations

import numpy as np
import scipy.fft
from numpy.typing import ArrayLike, NDArray

from corrmeas.errors import ConfigError


class StreamingFIR:
    """Causal FIR filter applied by overlap-save, with state carried between pushes.

    Parameters
    ----------
    h : array_like
        Impulse response (real), length M >= 1.
    nfft : int, optional
        FFT block length, > M; default: a fast length of at least 4·M.
    dtype : {numpy.float64, numpy.float32}, optional
        Precision of the FFTs (the output is float64 either way). float32 halves the
        memory traffic (the geometry filter runs ~1.8× faster) at a relative rounding
        error of ~1e-7 of the output's largest components instead of ~1e-16; see
        ``docs/processing.md`` for what that means for the geometry.

    Examples
    --------
    >>> f = StreamingFIR([1.0, 1.0])
    >>> f.push([1.0, 2.0]).tolist(), f.push([3.0]).tolist()
    ([1.0, 3.0], [5.0])
    """

    def __init__(self, h: ArrayLike, nfft: int | None = None,
                 dtype: type[np.floating] = np.float64) -> None:
        taps = np.asarray(h, dtype=float)
        if taps.ndim != 1 or taps.size == 0 or not np.all(np.isfinite(taps)):
            raise ConfigError("h must be a non-empty 1-D array of finite numbers")
        m = taps.size
        if nfft is None:
            nfft = scipy.fft.next_fast_len(4 * m, real=True)
        if nfft <= m:
            raise ConfigError(f"nfft must exceed the filter length {m}, got {nfft=}")
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise ConfigError(f"dtype must be float64 or float32, got {self.dtype}")
        self.h = taps
        self.nfft = int(nfft)
        self.step = self.nfft - m + 1
        self._H = scipy.fft.rfft(taps.astype(self.dtype), self.nfft)
        self._hist = np.zeros(m - 1, dtype=self.dtype)
        self._short: dict[int, NDArray[np.complexfloating]] = {}
        self.samples_in = 0

    @property
    def taps(self) -> int:
        """Filter length M."""
        return int(self.h.size)

    def reset(self) -> None:
        """Forget the input history (as if the input had been zero so far)."""
        self._hist[:] = 0.0

    def _spectrum(self, nf: int) -> NDArray[np.complexfloating]:
        if nf not in self._short:
            if len(self._short) > 16:
                self._short.clear()
            self._short[nf] = scipy.fft.rfft(self.h.astype(self.dtype), nf)
        return self._short[nf]

    def advance(self, x: ArrayLike) -> None:
        """Take the next ``len(x)`` input samples without computing their output.

        The history stays exact, so a later :meth:`push` returns what it would have
        had every sample been pushed (a track model not in force over a stretch is
        not filtered there, yet is ready when the stretch ends).
        """
        xa = np.asarray(x, dtype=self.dtype)
        m1 = self._hist.size
        if m1:
            if xa.size >= m1:
                self._hist = xa[xa.size - m1 :].copy()
            else:
                self._hist = np.concatenate([self._hist[xa.size :], xa])
        self.samples_in += xa.size

    def push(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter the next ``len(x)`` input samples; returns as many output samples."""
        xa = np.asarray(x)
        n = xa.size
        m1 = self._hist.size
        buf = np.empty(m1 + n, dtype=self.dtype)  # history and input, converted in one pass
        buf[:m1] = self._hist
        buf[m1:] = xa
        out = np.empty(n)
        for start in range(0, n, self.step):
            stop = min(start + self.step, n)
            seg = buf[start : stop + m1]
            if stop - start == self.step:
                y = _convolve(seg, self._H, self.nfft)
            else:  # the last, shorter block: a smaller FFT is cheaper and exact as well
                # (overlap-save needs nf >= len(seg): the circular wrap then reaches only
                # the first m1 outputs, which are dropped)
                nf = scipy.fft.next_fast_len(seg.size, real=True)
                y = _convolve(seg, self._spectrum(nf), nf)
            out[start:stop] = y[m1 : m1 + stop - start]
        if m1:
            self._hist = buf[buf.size - m1 :].copy()
        self.samples_in += n
        return out


def _convolve(seg: NDArray[np.floating], H: NDArray[np.complexfloating], nf: int
              ) -> NDArray[np.floating]:
    """Circular convolution of ``seg`` (zero-padded to ``nf``) with the filter spectrum ``H``,
    in place on the one spectrum array."""
    R = scipy.fft.rfft(seg, nf)
    R *= H
    return scipy.fft.irfft(R, nf, overwrite_x=True)
