"""Wavelength analysis of rail geometry and its classification into findings.

Layers: :mod:`profile` (input), :mod:`bands` (band filters, moving p-p/RMS),
:mod:`spectrum` (PSD, 1/3-octave levels, sections), :mod:`wheel` (wheel lines),
:mod:`findings` (classification), :mod:`analyzer` (streaming driver), :mod:`axles`
(which axles of a rail found a finding). See docs/analysis.md.
"""

from corrmeas.analysis.analyzer import AnalysisResult, Analyzer, AnalyzerOutput, analyse
from corrmeas.analysis.bands import BandTrace, band_signals
from corrmeas.analysis.errors import AnalysisInputError
from corrmeas.analysis.model import DEFAULT_BANDS, Band, Finding
from corrmeas.analysis.profile import Grid, Profile
from corrmeas.analysis.settings import (
    GRASSIE_RMS_M,
    AnalysisSettings,
    CorrugationSettings,
    DipSettings,
    FilterSettings,
    SpectraSettings,
    WheelSettings,
)
from corrmeas.analysis.spectrum import (
    Psd,
    RoughnessSpectrum,
    SectionSpectrum,
    Spectrogram,
    dominant_wavelength,
    periodogram,
    third_octave_levels,
    welch,
)
from corrmeas.analysis.wheel import WheelLines, wheel_lines, wheel_lines_from_profile

__all__ = [
    "DEFAULT_BANDS",
    "GRASSIE_RMS_M",
    "AnalysisInputError",
    "AnalysisResult",
    "AnalysisSettings",
    "Analyzer",
    "AnalyzerOutput",
    "Band",
    "BandTrace",
    "CorrugationSettings",
    "DipSettings",
    "FilterSettings",
    "Finding",
    "Grid",
    "Profile",
    "Psd",
    "RoughnessSpectrum",
    "SectionSpectrum",
    "SpectraSettings",
    "Spectrogram",
    "WheelLines",
    "WheelSettings",
    "analyse",
    "band_signals",
    "dominant_wavelength",
    "periodogram",
    "third_octave_levels",
    "welch",
    "wheel_lines",
    "wheel_lines_from_profile",
]
