"""The analysis plan: the settings turned into lengths in samples, kernels and grids for
one grid step (made once per run, from its first chunk)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from corrmeas.analysis.bands import ENVELOPE_DECIMATIONS, FilterBank, analytic_kernel, band_kernels
from corrmeas.analysis.dips import dip_margin
from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.spectrum import SectionGrid, fft_length, third_octave_bands
from corrmeas.analysis.wheel import LINE_HALFWIDTH_RES, max_order

FloatArray = NDArray[np.float64]


def samples_of(length_m: float, dx_m: float, name: str) -> int:
    n = length_m / dx_m
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise AnalysisInputError(
            f"{name}={length_m} m is not a whole number of dx_m={dx_m} m steps"
        )
    return round(n)


def highest_wavenumber(
    s: AnalysisSettings, section_m: float, padded_m: float, circumference_m: float | None
) -> float:
    """Highest wavenumber (1/m) any per-section computation reads from a section spectrum.

    Band peaks (their windows, extended bands and half-power width searches), the
    dominant wavelength, the 1/3-octave levels and the wheel harmonics; the section
    spectra are kept up to a little beyond it.
    """
    res = 1.0 / section_m
    dk = 1.0 / padded_m
    k_band = max(b.k_hi for b in s.bands) + dk
    ks = [
        k_band * (1.0 + s.corrugation.concentration_halfwidth_rel) + 2.0 * res,
        k_band + 2.0 * max(s.corrugation.peak_max_width_rel * k_band, 2.5 * res),
        float(third_octave_bands(s.spectra.third_octave_shortest_m,
                                 s.spectra.third_octave_longest_m).hi_per_m[-1]),
    ]
    if circumference_m is not None:
        n_max = max_order(circumference_m, s)
        ks.append((n_max + 0.5) / circumference_m + (LINE_HALFWIDTH_RES + 0.5) * res)
    return 1.05 * max(ks) + 16.0 * dk


@dataclass(frozen=True, eq=False)
class Plan:
    """The analysis' lengths in samples, kernels and section grid for one grid step.

    Attributes
    ----------
    dx : float
        Grid step, m.
    step, sec, hop, quarter, block : int
        Output step, section, section hop (half a section), quarter section and block.
    kernels, half_windows : tuple
        The band filters and their p-p/RMS half-windows.
    band_margin, env_before, env_after, env_kernel_half, dip_margin : int
        The context each computation reads either side of what it owns.
    before, after : int
        The context a block keeps either side (the largest of the above, + 1).
    nfft : int
        Section FFT length (zero-padded).
    spectra : SectionGrid
    bank : FilterBank
    band_k_lo, band_k_hi : ndarray
        Band edges, 1/m.
    k_dom_lo, k_dom_hi : float
        Range of the dominant wavenumber, 1/m.
    """

    dx: float
    step: int
    sec: int
    hop: int
    quarter: int
    block: int
    kernels: tuple[FloatArray, ...]
    half_windows: tuple[int, ...]
    band_margin: int
    env_before: int
    env_after: int
    env_kernel_half: int
    dip_margin: int
    before: int
    after: int
    nfft: int
    spectra: SectionGrid
    bank: FilterBank
    band_k_lo: FloatArray
    band_k_hi: FloatArray
    k_dom_lo: float
    k_dom_hi: float

    @classmethod
    def make(cls, s: AnalysisSettings, dx: float, circumference_m: float | None = None) -> Plan:
        step = samples_of(s.filters.output_step_m, dx, "filters.output_step_m")
        sec = samples_of(s.spectra.section_m, dx, "spectra.section_m")
        quarter = samples_of(s.spectra.section_m / 4, dx, "spectra.section_m/4")
        block = samples_of(s.block_m, dx, "block_m")
        kernels = band_kernels(s, dx)
        half_windows = tuple(round(0.5 * b.window_m / dx) for b in s.bands)
        band_margin = max(k.size // 2 + w for k, w in zip(kernels, half_windows, strict=True))
        # an interpolated peak may sit a fraction of a line beyond the longest band edge
        longest = 1.1 * max(b.longest_m for b in s.bands)
        k_env = (
            analytic_kernel(
                longest,
                dx,
                s.corrugation.narrow_halfwidth_rel,
                s.corrugation.narrow_transition_rel,
                s.corrugation.narrow_attenuation_db,
            ).size
            // 2
        )
        # (+ the most the first envelope centre moves to land on a decimated grid)
        env_ctx = k_env + max(max(half_windows), round(longest / dx)) + 1 + max(
            ENVELOPE_DECIMATIONS)
        # a candidate's envelope reaches half a section before its section, and is
        # computed once the next two sections are known (``_resolve``): up to one
        # section after its block, so the block keeps one section more before it
        env_before = 6 * quarter + env_ctx
        env_after = 6 * quarter + env_ctx
        dm = dip_margin(s, dx)
        nfft = fft_length(sec, s.spectra.zero_padding)
        fdt = np.float32 if s.fft_float32 else np.float64
        return cls(
            dx=dx,
            step=step,
            sec=sec,
            hop=sec // 2,
            quarter=quarter,
            block=block,
            kernels=kernels,
            half_windows=half_windows,
            band_margin=band_margin,
            env_before=env_before,
            env_after=env_after,
            env_kernel_half=k_env,
            dip_margin=dm,
            before=max(band_margin, env_before, dm) + 1,
            after=max(band_margin, env_after, sec, dm) + 1,
            nfft=nfft,
            spectra=SectionGrid.make(
                sec, dx, nfft, highest_wavenumber(s, sec * dx, nfft * dx, circumference_m),
                fdt,
            ),
            bank=FilterBank(
                kernels, block + 2 * band_margin, block - step + 2 * max(half_windows) + 1,
                fdt,
            ),
            band_k_lo=np.array([b.k_lo for b in s.bands]),
            band_k_hi=np.array([b.k_hi for b in s.bands]),
            k_dom_lo=min(b.k_lo for b in s.bands),
            k_dom_hi=max(b.k_hi for b in s.bands),
        )
