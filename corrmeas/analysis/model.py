"""The analysis' ground floor: the types and constants every analysis stage shares.

Bands, findings and their kinds and severities, the narrow-band envelope a corrugation
patch is measured on, a measured dip, and the two conversion constants. This module
imports no analysis stage (nor does :mod:`corrmeas.analysis.profile`, the distance grid,
or :mod:`corrmeas.analysis.errors`); every stage may import it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

Kind = Literal["corrugation", "weld", "joint", "squat", "wheel"]
Severity = Literal["low", "medium", "high"]

SQRT8 = 2.0 * math.sqrt(2.0)
"""Peak-to-peak of a sine per unit RMS (2√2)."""
M_TO_UM = 1e6
"""Metres to micrometres (reports only; every interface is in m)."""


@dataclass(frozen=True)
class Band:
    """A corrugation wavelength band.

    Attributes
    ----------
    name : str
        Label used in reports, e.g. ``"30-100mm"``.
    shortest_m, longest_m : float
        Band edges as wavelengths, m.
    window_m : float
        Length of the moving window for peak-to-peak and RMS, m.
    """

    name: str
    shortest_m: float
    longest_m: float
    window_m: float

    @property
    def k_lo(self) -> float:
        """Lower edge wavenumber, 1/m (cycles per metre)."""
        return 1.0 / self.longest_m

    @property
    def k_hi(self) -> float:
        """Upper edge wavenumber, 1/m."""
        return 1.0 / self.shortest_m


#: EN 13231-3 bands. Windows: 1 m holds ≥ 3.3 wavelengths of the longest wave of
#: each of the three short bands (10 of the 30–100 mm band's); the 300–1000 mm band
#: needs 3 m for 3 wavelengths of 1 m.
DEFAULT_BANDS: tuple[Band, ...] = (
    Band("10-30mm", 0.010, 0.030, 1.0),
    Band("30-100mm", 0.030, 0.100, 1.0),
    Band("100-300mm", 0.100, 0.300, 1.0),
    Band("300-1000mm", 0.300, 1.000, 3.0),
)


def band_of(wavelength_m: float, bands: Sequence[Band]) -> int | None:
    """Index of the band holding ``wavelength_m`` (lower edge inclusive), or None."""
    for i, b in enumerate(bands):
        if b.shortest_m <= wavelength_m < b.longest_m:
            return i
    if bands and wavelength_m == bands[-1].longest_m:
        return len(bands) - 1
    return None


@dataclass(frozen=True)
class Finding:
    """One finding along a rail.

    Attributes
    ----------
    rail : str
    kind : {"corrugation", "weld", "joint", "squat", "wheel"}
    start_m, end_m : float
        Chainage extent, m (``start_m <= end_m``).
    chainage_m : float
        Chainage of the deepest point (dips) or of the centre (patches, wheel), m.
    dominant_wavelength_m : float or None
        Corrugation wavelength; for a wheel the strongest line ``C/n`` (or ``C``).
    band : str or None
        Name of the band holding the dominant wavelength.
    peak_to_peak_um, rms_um : float or None
        Corrugation: median moving peak-to-peak and RMS of the narrow-band signal
        at the dominant wavelength, µm. Wheel: equivalent values of the
        wheel-related lines.
    depth_um : float or None
        Dips: straight-edge depth, µm. Wheel: median depth of the flat's impacts.
    length_m : float
        Dips: distance between the shoulders; patches and wheel: extent, m.
    severity : {"low", "medium", "high"}
    path_start_m, path_end_m : float
        The extent as path distance, m.
    speed_ms : float or None
        Mean speed over the finding, m/s.
    harmonics : tuple of int
        Wheel: the wheel-related orders n (wavelength C/n).
    count : int
        Wheel: number of periodic impacts; corrugation: number of sections.
    """

    rail: str
    kind: Kind
    start_m: float
    end_m: float
    chainage_m: float
    dominant_wavelength_m: float | None
    band: str | None
    peak_to_peak_um: float | None
    rms_um: float | None
    depth_um: float | None
    length_m: float
    severity: Severity
    path_start_m: float
    path_end_m: float
    speed_ms: float | None = None
    harmonics: tuple[int, ...] = ()
    count: int = 1


def severity_of(value: float, medium: float, high: float) -> Severity:
    """``"high"`` at or above ``high``, ``"medium"`` at or above ``medium``, else ``"low"``."""
    if value >= high:
        return "high"
    if value >= medium:
        return "medium"
    return "low"


@dataclass(frozen=True, eq=False)
class Envelope:
    """Narrow-band moving RMS, peak-to-peak and amplitude on the output grid.

    Point ``j`` is centred on run sample ``first + j·step``.

    Attributes
    ----------
    first, step : int
    rms_m, ptp_m : ndarray
        Moving RMS and p-p (band window) of the narrow-band signal, m.
    amplitude_m : ndarray
        Instantaneous amplitude averaged over 2 λ, m.
    ok, ok_amplitude : ndarray of bool
        Validity of the windowed values and of the amplitude.
    """

    first: int
    step: int
    rms_m: FloatArray
    ptp_m: FloatArray
    amplitude_m: FloatArray
    ok: BoolArray
    ok_amplitude: BoolArray


@dataclass(frozen=True, slots=True)
class DipCandidate:
    """A measured local dip.

    Attributes
    ----------
    index : int
        Run sample of the deepest point below the straight edge.
    depth_m : float
        Greatest deviation below the straight edge, m.
    shoulder_a, shoulder_b : int
        Run samples where the straight edge rests, a < b.
    reference_rms_m : float
        Local RMS the depth was compared with, m.
    speed_ms : float or None
    rise_m : float
        Sharpest rise or fall over 20 mm within 0.1 × the length (at least 40 mm) of
        the deepest point, less what the changes over 20 mm beside it predict
        (``dips._step_profile``: the smooth shape of the dip cancels), m: the step between
        the rail ends of a joint; NaN if not measurable. In corrugation on the rail with
        the sine fitted beside the dip taken away (``dips._sine_nulled``), or where none
        fits over the corrugation's period (``dips._corrugation_period``) instead of 20 mm.
    """

    index: int
    depth_m: float
    shoulder_a: int
    shoulder_b: int
    reference_rms_m: float
    speed_ms: float | None = None
    rise_m: float = math.nan

    def length_m(self, dx_m: float) -> float:
        """Distance between the shoulders, m."""
        return (self.shoulder_b - self.shoulder_a) * dx_m
