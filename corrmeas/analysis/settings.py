"""All thresholds and lengths of the analysis, with their defaults and reasons, grouped
by concern: the band filters, the section spectra, corrugation, dips and the wheel. Each
group checks its own fields; :class:`AnalysisSettings` checks how they fit together.

See docs/analysis.md for the reasoning behind every default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from corrmeas.analysis.model import DEFAULT_BANDS, SQRT8, Band
from corrmeas.errors import ConfigError

#: Grassie et al. (JSV 1999) RMS criteria per default band, m: 10–30, 30–100,
#: 100–300, 300–1000 mm.
GRASSIE_RMS_M: tuple[float, ...] = (3e-6, 7e-6, 7e-6, 45e-6)

def _grassie_severity() -> tuple[tuple[float, float], ...]:
    # "medium" from the p-p of a sine whose RMS equals the criterion, "high" twice that.
    return tuple((SQRT8 * r, 2.0 * SQRT8 * r) for r in GRASSIE_RMS_M)


@dataclass(frozen=True)
class FilterSettings:
    """The band filters and their moving peak-to-peak/RMS output.

    Attributes
    ----------
    transition_rel : float
        Full transition width of each band edge relative to its wavenumber (0.45).
    attenuation_db : float
        Kaiser stop-band attenuation of the band filters, dB (40: 1 % leakage).
    output_step_m : float
        Spacing of the band peak-to-peak/RMS output grid (0.1 m).
    """

    transition_rel: float = 0.45
    attenuation_db: float = 40.0
    output_step_m: float = 0.1

    def __post_init__(self) -> None:
        _positive(self, "filters", "transition_rel", "attenuation_db", "output_step_m")


@dataclass(frozen=True)
class SpectraSettings:
    """The section spectra and their 1/3-octave levels.

    Attributes
    ----------
    section_m : float
        Length of a spectral analysis section (10 m); sections overlap by 50 %.
    min_valid_fraction : float
        A section is analysed only if at least this fraction of it is valid (1.0:
        every sample; below 1 the gaps are zero-filled and the power corrected).
    zero_padding : int
        FFT length = this × next power of two of the section length (4).
    third_octave_shortest_m, third_octave_longest_m : float
        Range of the 1/3-octave levels per section (10 mm – 1 m).
    """

    section_m: float = 10.0
    min_valid_fraction: float = 1.0
    zero_padding: int = 4
    third_octave_shortest_m: float = 0.01
    third_octave_longest_m: float = 1.0

    def __post_init__(self) -> None:
        _positive(self, "spectra", "section_m", "third_octave_shortest_m",
                  "third_octave_longest_m")
        _fraction(self, "spectra", "min_valid_fraction")
        _count(self, "spectra", "zero_padding")
        if self.third_octave_shortest_m >= self.third_octave_longest_m:
            raise ConfigError("AnalysisSettings.spectra: third_octave_shortest_m must be < "
                              "third_octave_longest_m")


@dataclass(frozen=True)
class CorrugationSettings:
    """Corrugation: spectral peak candidates, patches, their narrow-band measurement
    and severity.

    Attributes
    ----------
    min_ptp_m : float
        Least peak-to-peak (equivalent sine, from the peak's power) of a corrugation
        candidate (6 µm: above 2√2 × 2 µm, the most a 2 µm RMS background can reach).
    concentration_min : float
        Least share of the band's power within the peak window (0.5).
    concentration_halfwidth_rel : float
        Half-width of the peak window relative to the peak wavenumber (0.10); it is
        never narrower than ±2 resolution lines (the Hann main lobe).
    peak_max_width_rel : float
        Greatest half-power width of a corrugation peak relative to its wavenumber
        (0.10, or 2.5 resolution lines if wider): rejects broad lumps such as the
        side lobes of a weld dip.
    wavelength_tolerance_rel : float
        Sections whose peaks agree within this (±5 %) join one patch.
    min_sections : int
        Least number of consecutive sections of a patch (2).
    envelope_threshold_rel : float
        Patch ends are where the narrow-band moving RMS falls below this fraction
        of the patch median (0.5).
    min_patch_length_m : float
        Shorter patches are dropped (1 m).
    envelope_cv_max : float
        Persistence test of a patch: the coefficient of variation of its
        narrow-band amplitude over the patch interior, after removing a linear
        trend (so a corrugation that grows along the patch passes), must not exceed
        this (0.2). A sine in noise gives 0.03–0.13; a narrow band of random
        roughness has a Rayleigh-distributed amplitude (CV 0.52 before the 2 λ
        averaging; 0.25–0.5 measured on ISO 3095-level roughness), so a spectral
        peak of roughness that happens to persist over a few sections is not
        reported as corrugation.
    narrow_halfwidth_rel, narrow_transition_rel : float
        The narrow (analytic) band-pass used to measure a patch at its own
        wavelength has −6 dB edges at ``k·(1 ± 0.3)`` and transitions ``0.2·k``
        wide: flat (±3 %) within ±20 %, so a ±5 % wavelength drift passes.
    narrow_attenuation_db : float
        Its stop-band attenuation (30 dB); this sets its length, about 7.7 λ.
    envelope_decimate : bool
        Form the narrow-band signal on a grid decimated to 40 samples per wavelength
        (True; p-p within 0.3 % of the full-rate one, 3–10× fewer samples for the
        long wavelengths) instead of at every sample.
    severity_ptp_m : tuple of (float, float)
        Per band, the peak-to-peak at which a corrugation becomes "medium" and
        "high". Default: the p-p of a sine at the Grassie RMS criterion, and twice
        that: (8.5, 17), (19.8, 39.6), (19.8, 39.6), (127, 255) µm.
    """

    min_ptp_m: float = 6e-6
    concentration_min: float = 0.5
    concentration_halfwidth_rel: float = 0.10
    peak_max_width_rel: float = 0.10
    wavelength_tolerance_rel: float = 0.05
    min_sections: int = 2
    envelope_threshold_rel: float = 0.5
    min_patch_length_m: float = 1.0
    envelope_cv_max: float = 0.2
    narrow_halfwidth_rel: float = 0.3
    narrow_transition_rel: float = 0.2
    narrow_attenuation_db: float = 30.0
    envelope_decimate: bool = True
    severity_ptp_m: tuple[tuple[float, float], ...] = _grassie_severity()

    def __post_init__(self) -> None:
        _positive(self, "corrugation", "min_ptp_m", "concentration_halfwidth_rel",
                  "peak_max_width_rel", "wavelength_tolerance_rel", "envelope_threshold_rel",
                  "min_patch_length_m", "envelope_cv_max", "narrow_halfwidth_rel",
                  "narrow_transition_rel", "narrow_attenuation_db")
        _fraction(self, "corrugation", "concentration_min")
        _count(self, "corrugation", "min_sections")
        if any(not 0 < m <= h for m, h in self.severity_ptp_m):
            raise ConfigError(
                "AnalysisSettings.corrugation.severity_ptp_m needs (medium, high) pairs "
                f"with 0 < medium <= high, got {self.severity_ptp_m!r}"
            )
        flat = self.narrow_halfwidth_rel - 0.5 * self.narrow_transition_rel
        if not self.concentration_halfwidth_rel < flat < 1.0 or self.narrow_halfwidth_rel >= 1.0:
            raise ConfigError(
                f"AnalysisSettings.corrugation: the flat part of the narrow band (±{flat:g}) "
                "must be wider than concentration_halfwidth_rel="
                f"{self.concentration_halfwidth_rel} and < 1"
            )


@dataclass(frozen=True)
class DipSettings:
    """Isolated dips (welds, joints, squats): detection, measurement and severity.

    Attributes
    ----------
    min_depth_m : float
        Least depth of an isolated dip (50 µm).
    relative_factor : float
        A dip must also be deeper than this × the local equivalent peak-to-peak
        ``2√2·RMS`` of the surrounding profile (2.5), so neither corrugation nor
        the random roughness of a rough rail triggers it (on ISO 3095 −3 dB
        roughness the closing finds 50–75 µm "dips" that are only roughness; the
        factor 2.5 with a 2 m window rejects all of them in logs/mainline-fast
        and keeps its 140–320 µm welds).
    closing_m : float
        Length of the flat structuring element that bridges dips for detection
        (2 m, longer than the longest weld).
    reference_window_m, reference_span_m : float
        The local RMS is the median, over ``span`` (10 m), of the moving RMS in
        ``window`` (2 m, the closing length: the RMS sees the wavelengths the
        closing does) windows; the median ignores the dip itself.
    squat_max_length_m : float
        Dips shorter between their shoulders are squats (0.15 m); longer ones are
        welds or joints.
    max_length_m : float
        Longer "dips" are not isolated defects (2 m).
    joint_min_step_m, joint_step_rel : float
        A weld-length dip is a "joint" if near its deepest point (within 0.1 × its
        length, at least 40 mm) the rail rises or falls within 20 mm by at least both
        0.05 mm and 0.15 × depth: the step between the rail ends. The smooth bottom of
        a weld dip changes by a few µm there.
    severity_m : (float, float)
        Depths at which a dip becomes "medium" and "high" (0.1, 0.3 mm; operator
        settings — no standard value was available to us).
    """

    min_depth_m: float = 50e-6
    relative_factor: float = 2.5
    closing_m: float = 2.0
    reference_window_m: float = 2.0
    reference_span_m: float = 10.0
    squat_max_length_m: float = 0.15
    max_length_m: float = 2.0
    joint_min_step_m: float = 0.05e-3
    joint_step_rel: float = 0.15
    severity_m: tuple[float, float] = (0.1e-3, 0.3e-3)

    def __post_init__(self) -> None:
        _positive(self, "dips", "min_depth_m", "relative_factor", "closing_m",
                  "reference_window_m", "reference_span_m", "squat_max_length_m",
                  "max_length_m", "joint_min_step_m", "joint_step_rel")
        m, h = self.severity_m
        if not 0 < m <= h:
            raise ConfigError(
                "AnalysisSettings.dips.severity_m needs 0 < medium <= high, "
                f"got {self.severity_m!r}"
            )
        if self.max_length_m > self.closing_m:
            raise ConfigError("AnalysisSettings.dips: max_length_m must not exceed closing_m")


@dataclass(frozen=True)
class WheelSettings:
    """Wheel-related lines and dips (out-of-roundness, flats).

    Attributes
    ----------
    shortest_m : float
        Wheel harmonics are examined down to this wavelength (50 mm).
    snr_min : float
        A harmonic is present in a section if its power exceeds this × the
        inter-harmonic background (10, i.e. 10 dB).
    presence_min : float
        A harmonic is wheel-related if present in at least this fraction of the
        valid sections (0.6: "most of the run").
    excess : float
        A corrugation candidate on a wheel line is kept only if its power exceeds
        this × the line's run median (4, i.e. 6 dB).
    min_sections : int
        Wheel lines need at least this many valid sections (10, i.e. 55 m).
    period_tol_rel : float
        Dips one or two circumferences apart within this relative tolerance (2 %)
        are periodic.
    min_dips : int
        Least number of periodic dips that make a wheel flat (5).
    patch_max_order : int
        When the run has a wheel finding, a corrugation patch at ``C/n`` (within
        ``period_tol_rel``) for ``n`` up to this (6) is a weaker harmonic of
        the same out-of-round wheel that stood out of the roughness only there: it
        is added to the wheel finding's harmonics, not reported as corrugation.
        Higher orders are not attributed: their tolerance bands would cover most
        wavelengths (2·tol·n of the log-wavelength axis).
    """

    shortest_m: float = 0.05
    snr_min: float = 10.0
    presence_min: float = 0.6
    excess: float = 4.0
    min_sections: int = 10
    period_tol_rel: float = 0.02
    min_dips: int = 5
    patch_max_order: int = 6

    def __post_init__(self) -> None:
        _positive(self, "wheel", "shortest_m", "snr_min", "excess", "period_tol_rel")
        _fraction(self, "wheel", "presence_min")
        _count(self, "wheel", "min_sections", "min_dips", "patch_max_order")


@dataclass(frozen=True)
class AnalysisSettings:
    """Thresholds and lengths of the wavelength analysis and the classification.

    Lengths are in m, wavenumbers in 1/m (cycles per metre), amplitudes in m.

    Attributes
    ----------
    bands : tuple of Band
        The wavelength bands and their moving-window lengths (EN 13231-3 bands,
        windows 1, 1, 1, 3 m).
    filters : FilterSettings
    spectra : SpectraSettings
    corrugation : CorrugationSettings
    dips : DipSettings
    wheel : WheelSettings
    fft_float32 : bool
        Run the band filters', the section spectra's and the envelopes' FFTs in single
        precision (True: ~1.8× faster FFTs; each result's rounding is ~1e-7 of the
        largest component it holds, tested against double precision).
    block_m : float
        Internal processing block (100 m); every computation is done on these
        fixed blocks, so chunked and one-shot results are identical.

    Examples
    --------
    >>> s = AnalysisSettings(dips=DipSettings(min_depth_m=80e-6))
    >>> s.dips.min_depth_m, s.spectra.section_m
    (8e-05, 10.0)
    """

    bands: tuple[Band, ...] = DEFAULT_BANDS
    filters: FilterSettings = field(default_factory=FilterSettings)
    spectra: SpectraSettings = field(default_factory=SpectraSettings)
    corrugation: CorrugationSettings = field(default_factory=CorrugationSettings)
    dips: DipSettings = field(default_factory=DipSettings)
    wheel: WheelSettings = field(default_factory=WheelSettings)
    fft_float32: bool = True
    block_m: float = 100.0

    def __post_init__(self) -> None:
        for name, kind in (("filters", FilterSettings), ("spectra", SpectraSettings),
                           ("corrugation", CorrugationSettings), ("dips", DipSettings),
                           ("wheel", WheelSettings)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"AnalysisSettings.{name} must be a {kind.__name__}, "
                                  f"got {getattr(self, name)!r}")
        _positive(self, "", "block_m")
        if not self.bands:
            raise ConfigError("AnalysisSettings.bands must not be empty")
        for b in self.bands:
            if not 0 < b.shortest_m < b.longest_m or b.window_m < b.longest_m:
                raise ConfigError(
                    f"band {b.name!r}: need 0 < shortest_m < longest_m <= window_m, got {b}"
                )
        for a, b in zip(self.bands, self.bands[1:], strict=False):
            if b.shortest_m < a.longest_m:
                raise ConfigError(f"bands {a.name!r} and {b.name!r} overlap or are out of order")
        if len(self.corrugation.severity_ptp_m) != len(self.bands):
            raise ConfigError(
                "AnalysisSettings.corrugation.severity_ptp_m needs one (medium, high) pair "
                f"per band ({len(self.bands)}), got {self.corrugation.severity_ptp_m!r}"
            )
        quarter = self.spectra.section_m / 4.0
        step = self.filters.output_step_m
        if not _is_multiple(quarter, step):
            raise ConfigError(
                f"spectra.section_m/4 = {quarter} must be a multiple of filters.output_step_m="
                f"{step}"
            )
        if not _is_multiple(self.block_m, self.spectra.section_m / 2.0):
            raise ConfigError(
                f"block_m={self.block_m} must be a multiple of spectra.section_m/2="
                f"{self.spectra.section_m / 2}"
            )

    def describe(self) -> dict[str, object]:
        """The settings as a flat mapping, ``group.name`` keys (for reports)."""
        out: dict[str, object] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _GROUPS:
                out.update({f"{f.name}.{g.name}": getattr(v, g.name) for g in fields(v)})
            else:
                out[f.name] = v
        return out


_GROUPS = ("filters", "spectra", "corrugation", "dips", "wheel")


def _where(group: str, name: str) -> str:
    return f"AnalysisSettings.{group}.{name}" if group else f"AnalysisSettings.{name}"


def _positive(obj: object, group: str, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or v <= 0:
            raise ConfigError(f"{_where(group, name)} must be a finite number > 0, got {v!r}")


def _fraction(obj: object, group: str, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 < v <= 1.0:
            raise ConfigError(f"{_where(group, name)} must be in (0, 1], got {v!r}")


def _count(obj: object, group: str, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"{_where(group, name)} must be an integer >= 1, got {v!r}")


def _is_multiple(a: float, b: float) -> bool:
    r = a / b
    return abs(r - round(r)) < 1e-9 * max(1.0, abs(r)) and round(r) >= 1
