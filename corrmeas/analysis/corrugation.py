"""Corrugation candidates of a streaming run: from section peaks to candidates with
their narrow-band envelopes.

A section's spectral peaks wait until the sections two either side are known; then a
peak that can belong to a patch (:meth:`CandidateTracker.chainable`) gets its envelope —
the costly part, computed from the run samples while they are still held — and becomes a
:class:`~corrmeas.analysis.findings.CorrugationCandidate`; the others stand alone without
one. :func:`~corrmeas.analysis.findings.classify_corrugation` joins them into patches at
the end of the run.
"""

from __future__ import annotations

import numpy as np

from corrmeas.analysis.bands import (
    NarrowKernel,
    envelope_decimation,
    narrow_envelope,
    narrow_kernel,
    quantise_wavelength,
)
from corrmeas.analysis.buffer import Getter, bad_counts
from corrmeas.analysis.findings import CorrugationCandidate, SpectralPeak
from corrmeas.analysis.model import Envelope
from corrmeas.analysis.plan import Plan
from corrmeas.analysis.settings import AnalysisSettings
from corrmeas.analysis.stores import EnvelopeStore, StoredEnvelope

#: A candidate waiting for its neighbours: (section, start, peak, speed, wheel row,
#: the wheel lines present in its section, 1/m)
_Waiting = tuple[int, int, SpectralPeak, float | None, int, tuple[float, ...]]


class CandidateTracker:
    """The corrugation candidates of one rail's run.

    Attributes
    ----------
    candidates : list of CorrugationCandidate
        Decided so far, in the order decided.
    envelopes_computed : int
        Narrow-band envelopes computed so far (only for candidates that can chain).
    """

    def __init__(self, plan: Plan, settings: AnalysisSettings, get: Getter) -> None:
        self.plan = plan
        self.settings = settings
        self._get = get
        self.candidates: list[CorrugationCandidate] = []
        self.envelopes_computed = 0
        # candidates whose neighbours (two sections either side) are not all known yet;
        # and the peak wavelengths per section
        self._waiting: list[_Waiting] = []
        self._wavelengths: dict[int, list[float]] = {}
        self._envelopes = EnvelopeStore()  # on disk: memory does not grow with the run

    def add(
        self,
        index: int,
        start: int,
        peaks: list[SpectralPeak],
        speed: float | None,
        wheel_row: int,
        wheel_k: tuple[float, ...],
    ) -> None:
        """Keep the peaks of section ``index`` (starting at run sample ``start``) as
        candidates waiting for their neighbours."""
        for pk in peaks:
            self._waiting.append((index, start, pk, speed, wheel_row, wheel_k))
            self._wavelengths.setdefault(index, []).append(1.0 / pk.wavenumber_per_m)

    def chainable(self, index: int, wavelength_m: float) -> bool:
        """Whether a candidate can belong to a patch of ``corrugation.min_sections`` > 1 sections.

        :func:`~corrmeas.analysis.findings.classify_corrugation` joins a candidate to a
        chain whose last member lies at most two sections before it and whose median
        wavelength is within ``corrugation.wavelength_tolerance_rel`` (tol) of its own. Adding a
        member moves the median towards it, never past it, so consecutive members
        differ by less than 2·tol/(1 − tol) in wavelength. A candidate with no other
        peak within two sections and 4·tol of its wavelength can only stand alone,
        and its envelope (the costly part of a candidate) is never read.
        """
        if self.settings.corrugation.min_sections <= 1:
            return True
        r = 1.0 + 4.0 * self.settings.corrugation.wavelength_tolerance_rel
        for j in (index - 2, index - 1, index + 1, index + 2):
            for lam in self._wavelengths.get(j, ()):
                if wavelength_m <= r * lam and lam <= r * wavelength_m:
                    return True
        return False

    def resolve(self, known: int, final: bool = False) -> None:
        """Give the waiting candidates whose neighbours are known their envelopes.

        Run after each block (before its samples are dropped) with ``known``, the
        sections started so far: a candidate two sections before them is decided. The
        result does not depend on the chunking: blocks are fixed.
        """
        keep: list[_Waiting] = []
        for item in self._waiting:
            index, start, pk, speed, wheel_row, wheel_k = item
            if not final and index + 2 >= known:
                keep.append(item)
                continue
            lam = 1.0 / pk.wavenumber_per_m
            env: Envelope | StoredEnvelope | None = None
            if self.chainable(index, lam):
                env = self._envelopes.put(self._envelope(start, lam, pk.band, wheel_k))
                self.envelopes_computed += 1
            self.candidates.append(CorrugationCandidate(index, start, pk, env, speed, wheel_row))
        self._waiting = keep
        first = min((w[0] for w in keep), default=known) - 2
        for j in [j for j in self._wavelengths if j < first]:
            del self._wavelengths[j]

    def _envelope(self, start: int, wavelength_m: float, band: int,
                  wheel_k: tuple[float, ...]) -> Envelope:
        """The candidate's narrow-band envelope, from half a section before it to half
        a section after it, at the output step.

        The kernel is designed for the wavelength rounded to a 0.5 % grid
        (:func:`~corrmeas.analysis.bands.quantise_wavelength`; shared by the sections
        of a corrugation), and the narrow-band signal is formed on a grid decimated as
        far as 40 samples per wavelength allow
        (:func:`~corrmeas.analysis.bands.envelope_decimation`). A wheel line present
        in the section (``wheel_k``) inside the default band is kept out of it by a
        narrower band (:meth:`_narrow_kernel`): else the two components beat, and the
        patch fails the persistence test.
        """
        plan = self.plan
        s = self.settings
        nk = self._narrow_kernel(wavelength_m, wheel_k)
        w = plan.half_windows[band]
        smooth = max(round(wavelength_m / plan.dx), 1)  # amplitude averaged over 2 λ
        d = (envelope_decimation(wavelength_m, plan.dx, plan.step, w)
             if s.corrugation.envelope_decimate else 1)
        first = start - 2 * plan.quarter
        centres = np.arange(first, start + 6 * plan.quarter, plan.step, dtype=np.intp)
        margin = nk.size // 2 + max(w, smooth) + 1
        margin += -margin % d  # the first centre on the decimated grid
        lo = first - margin
        hi = int(centres[-1]) + margin + 1
        h, v, _ = self._get(lo, hi)
        ptp, rms, amp, ok_w, ok_a = narrow_envelope(
            h, bad_counts(v), nk, w, smooth, margin, plan.step, centres.size, d,
            plan.spectra.fft_dtype,
        )
        return Envelope(first, plan.step, rms, ptp, amp, ok_w, ok_a)

    def _narrow_kernel(self, wavelength_m: float, wheel_k: tuple[float, ...]) -> NarrowKernel:
        """A candidate's narrow-band kernel, for its wavelength rounded to the 0.5 % grid.

        The default band (±30 %, transitions 0.2·k: the stop band from ±40 %) unless a
        wheel line lies between 10 % and 40 % of ``k`` away. Then the transitions halve
        (0.1·k) and the half-width shrinks to keep the stop band (30 dB) 2 % short of
        the nearest line: flat to within ``half-width − 5 %`` either side, at least ±5 %
        (the patch tolerance). Not narrower than ±10 %, and only if the longer kernel
        fits the analysis context; otherwise the default.
        """
        s = self.settings
        plan = self.plan
        lam = quantise_wavelength(wavelength_m)
        hw, tr = s.corrugation.narrow_halfwidth_rel, s.corrugation.narrow_transition_rel
        k = 1.0 / wavelength_m
        near = [g for g in (abs(kw / k - 1.0) for kw in wheel_k) if 0.1 < g < hw + 0.5 * tr]
        if near:
            tr2 = 0.5 * tr
            hw2 = min(near) - 0.5 * tr2 - 0.02
            if hw2 >= 0.1:
                nk = narrow_kernel(lam, plan.dx, hw2, tr2, s.corrugation.narrow_attenuation_db)
                if nk.size // 2 <= plan.env_kernel_half:
                    return nk
        return narrow_kernel(lam, plan.dx, hw, tr, s.corrugation.narrow_attenuation_db)
