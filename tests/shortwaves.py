"""Short-wave harness: broadband rail roughness through the independent tier and back.

A rail with the ISO 3095 limit spectrum (bands 400 mm … 3.15 mm, about 14 µm RMS) is
run over by firmware_sim's independent tier (discretely supported rail, non-linear
Hertz contact) at a constant speed; the measurement chain reconstructs the rail and
its 1/3-octave levels (EN 15610 Method A, 1 m segments) are compared band by band with
those of the simulated rail over the same chainages, and so are the grinding-band RMS
values (10–30, 30–100, 100–300 mm). Used by ``tests/test_shortwaves.py`` (asserting
the tolerances) and ``benchmarks/accuracy.py --shortwaves`` (printing the table).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from corrmeas.analysis.spectrum import SectionSpectrum, third_octave_levels
from corrmeas.dynamics.discrete import BayMeanTable
from corrmeas.pipeline import Pipeline, PipelineSettings
from firmware_sim.physics.contact_patch import average_under_patch
from firmware_sim.run import Simulation
from firmware_sim.scenario import parse_scenario

START = 1000.0
SKIP_M = 6.0  # the filters' and the simulator's start-up, m
SHORTEST_M = 0.0079  # the 7.9 mm band
LONGEST_M = 0.32  # the 315 mm band
GRINDING_BANDS_M = ((0.01, 0.03), (0.03, 0.1), (0.1, 0.3))

TEMPLATE = """
[vehicle]
name = "shortwaves"
wheel_diameter_m = 0.92
tacho_pulses_per_rev = 1024
unsprung_mass_kg = 350.0
static_wheel_load_n = 73550.0
[daq]
sample_rate_hz = 25600
[[channel]]
index = 0
rail = "left"
axle = 1
[track]
model = "seed-ballasted"
[run]
start_chainage_m = {start}
direction = "increasing"
[sim]
seed = {seed}
length_m = {length}
physics = "{physics}"
{contact}
[speed]
initial_kmh = {speed}
[[speed.segment]]
kind = "cruise"
distance_m = {length}
[rail.left.roughness]
spectrum = "iso3095"
offset_db = {offset}
[sensor]
noise_rms_ms2 = 0.05
"""


@dataclass(frozen=True)
class Run:
    """The reconstructed and the simulated rail of one run, on the same 1 mm grid."""

    speed_kmh: float
    patch: str  # "point" or the simulator's contact model
    chainage_m: NDArray[np.float64]
    measured_m: NDArray[np.float64]
    rail_m: NDArray[np.float64]
    effective_m: NDArray[np.float64]  # the rail as the simulator's patch averaged it
    sections: list[SectionSpectrum]
    roughness: dict[str, object]


def scenario_text(speed_kmh: float, length_m: float, seed: int = 5, contact: str = "",
                  physics: str = "independent", extra: str = "",
                  roughness_db: float = 0.0) -> str:
    """The scenario; ``extra`` is appended (e.g. a ``[[rail.left.corrugation]]``), the
    ISO 3095 roughness moved by ``roughness_db``."""
    return TEMPLATE.format(start=START, seed=seed, length=length_m, speed=speed_kmh,
                           contact=contact, physics=physics, offset=roughness_db) + extra


def line_text(wavelength_m: float, ptp_m: float = 20e-6) -> str:
    """A corrugation line over 1000–1060 m."""
    return (f"[[rail.left.corrugation]]\nstart_m = {START}\n"
            f"end_m = {START + 60.0}\nwavelength_m = {wavelength_m:.7f}\nptp_m = {ptp_m}\n"
            "taper_m = 0.1\n")


def line_amplitude_db(run: Run, wavelength_m: float) -> float:
    """The line's amplitude in the reconstruction against the rail's (lock-in over
    1008–1052 m: the part coherent with the rail), dB."""
    ok = np.isfinite(run.measured_m)
    x = run.chainage_m[ok]
    sel = (x > START + 8.0) & (x < START + 52.0)
    a = np.column_stack([np.sin(2 * np.pi * x[sel] / wavelength_m),
                         np.cos(2 * np.pi * x[sel] / wavelength_m)])
    cm = np.linalg.lstsq(a, run.measured_m[ok][sel], rcond=None)[0]
    cr = np.linalg.lstsq(a, run.rail_m[ok][sel], rcond=None)[0]
    return float(20 * np.log10(np.hypot(*cm) / np.hypot(*cr)))


def simulate_and_measure(speed_kmh: float, length_m: float = 40.0, seed: int = 5,
                         contact: str = "", settings: PipelineSettings | None = None,
                         block: int = 16384, physics: str = "independent",
                         extra: str = "", roughness_db: float = 0.0) -> Run:
    """Simulate the run (the independent tier unless told) and reconstruct channel 0.

    ``physics="linear"`` (the simulator's linear tier, continuous beam) only serves to
    separate the chain's own losses from the track-model error (discrete supports)."""
    sc = parse_scenario(scenario_text(speed_kmh, length_m, seed, contact, physics, extra,
                                      roughness_db),
                        where=f"short-wave run {speed_kmh} km/h")
    sim = Simulation(sc, physics=physics)  # type: ignore[arg-type]
    pl = Pipeline(sc.config, settings)
    pieces, sections = [], []
    fr = np.concatenate([b.frames for b in sim.blocks()])
    outs = [pl.push(fr[i : i + block]) for i in range(0, fr.size, block)]
    outs.append(pl.finish())
    for out in outs:
        pieces += [p for p in out.geometry if p.channel == 0]
        sections += [s for ch, s in out.sections if ch == 0 and s.valid]
    c = np.concatenate([p.chainage_m for p in pieces])
    h = np.concatenate([p.grid.values for p in pieces])
    keep = c >= START + SKIP_M
    c, h = c[keep], h[keep]
    rail = sim.world.rails["left"].evaluate(c)
    a = getattr(sim.source, "patch_a", 0.0)
    fine = np.arange(c[0] - 0.05, c[-1] + 0.05, 0.5e-3)
    eff = np.interp(c, fine, average_under_patch(sim.world.rails["left"].evaluate(fine),
                                                 0.5e-3, a))
    return Run(speed_kmh, "point" if not contact else "patch", c, h, rail, eff, sections,
               pl.roughness_label())


def levels(run: Run, truth: str = "rail", corrected: bool = True
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Band centres (m), measured and true levels (dB re 1 µm), EN 15610 Method A, 1 m
    segments; ``truth`` "rail" or "effective" (the rail averaged under the patch). The
    measured levels have the sleeper-passing modulation excess that the run's roughness
    label states taken out (as ``corrmeas roughness`` does) unless ``corrected`` is False."""
    dx = float(np.median(np.diff(run.chainage_m)))
    ok = np.isfinite(run.measured_m)
    ref = run.rail_m if truth == "rail" else run.effective_m
    lam, meas = third_octave_levels(run.measured_m, dx, valid=ok, segment_m=1.0,
                                    shortest_m=SHORTEST_M, longest_m=LONGEST_M)
    _, true = third_octave_levels(ref, dx, valid=ok, segment_m=1.0,
                                  shortest_m=SHORTEST_M, longest_m=LONGEST_M)
    label = run.roughness.get("support_modulation")
    table = BayMeanTable.from_label(label) if isinstance(label, dict) else None
    if corrected and table is not None:
        meas = meas - table.band_excess_db(lam, run.speed_kmh / 3.6)
    return lam, meas, true


def excess(run: Run, wavelength_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """The modulation excess per band that the run's label states, dB (0: none)."""
    label = run.roughness.get("support_modulation")
    table = BayMeanTable.from_label(label) if isinstance(label, dict) else None
    if table is None:
        return np.zeros(np.shape(wavelength_m))
    return table.band_excess_db(wavelength_m, run.speed_kmh / 3.6)


def judged(wavelength_m: NDArray[np.float64], shortest_m: float = 0.0099
           ) -> NDArray[np.bool_]:
    """Bands judged: from ``shortest_m`` up."""
    return np.asarray(wavelength_m >= shortest_m)


def band_rms(h: NDArray[np.float64], dx: float, lo_m: float, hi_m: float) -> float:
    """RMS of ``h`` band-passed to wavelengths ``lo_m … hi_m`` (zero-phase Butterworth)."""
    sos = scipy.signal.butter(4, [2 * dx / hi_m, 2 * dx / lo_m], btype="band", output="sos")
    y = scipy.signal.sosfiltfilt(sos, h)
    edge = round(0.5 / dx)
    return float(np.sqrt(np.mean(y[edge:-edge] ** 2)))


def rms_errors(run: Run) -> list[float]:
    """Relative band-RMS error of the reconstruction per grinding band."""
    dx = float(np.median(np.diff(run.chainage_m)))
    ok = np.isfinite(run.measured_m)
    m, r = run.measured_m[ok], run.rail_m[ok]
    return [band_rms(m, dx, a, b) / band_rms(r, dx, a, b) - 1 for a, b in GRINDING_BANDS_M]


PATCHES = (("point", "", None), ("10 mm", 'contact_patch = "hertz"\ncontact_patch_length_m = 0.010',
                                  0.005),
           ("Hertz 12.1 mm", 'contact_patch = "hertz"', None),
           ("15 mm", 'contact_patch = "hertz"\ncontact_patch_length_m = 0.015', 0.0075))
"""(name, simulator contact, patch half-length told to the measurement (None: Hertz))."""


def table(speeds: tuple[float, ...] = (30.0, 80.0, 120.0), length_m: float = 60.0) -> str:
    """Per-band level error (corrected rail − rail, dB) and band-RMS error by speed and patch;
    "n.r." where the report calls the band not resolvable at the patch; bands marked * had
    more than 0.3 dB of sleeper-passing modulation taken out (the label's excess)."""
    rows: list[str] = []
    for name, contact, half in PATCHES:
        settings = (PipelineSettings() if not contact else
                    PipelineSettings(roughness="rail", contact_half_length_m=half))
        for kmh in speeds:
            run = simulate_and_measure(kmh, length_m, contact=contact, settings=settings)
            lam, meas, rail = levels(run)
            limit = run.roughness["not_resolvable_below_m"] or 0.0
            assert isinstance(limit, float)
            if not rows:
                rows.append(f"{'patch':14s} {'km/h':>4s} " + "".join(
                    f"{x * 1e3:>7.1f}" for x in lam) + "   band RMS err % 10–30 30–100 100–300 mm")
            flag = excess(run, lam) > 0.3
            cells = ["   n.r." if c / 10**0.05 < limit else
                     f"{d:+6.2f}{'*' if f else ' '}" for c, d, f in
                     zip(lam, meas - rail, flag, strict=True)]
            rms = ["   n.r." if lo < limit else f"{e * 100:+7.1f}" for (lo, _), e in
                   zip(GRINDING_BANDS_M, rms_errors(run), strict=True)]
            rows.append(f"{name:14s} {kmh:4.0f} " + "".join(cells) + "  " + " ".join(rms))
    return "\n".join(rows)
