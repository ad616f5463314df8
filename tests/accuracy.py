"""Accuracy harness: firmware_sim's independent physics tier → the measurement chain.

Each case builds a short scenario (one rail, one feature on a smooth background),
simulates it with the *independent* tier (discretely supported rail, non-linear Hertz
contact — nothing the measurement's continuous-beam inverse shares), replays the frames
through the full measurement chain in-process and compares the findings with the
simulator's truth. Used by ``tests/test_accuracy.py`` (asserting the issue's tolerances)
and ``benchmarks/accuracy.py`` (printing the full table).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from corrmeas.session import Outputs, Session
from firmware_sim.run import frames as sim_frames
from firmware_sim.scenario import parse_scenario

START = 1000.0

TEMPLATE = """
[vehicle]
name = "accuracy"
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
model = "{track}"
[run]
start_chainage_m = {start}
direction = "increasing"
[sim]
seed = {seed}
length_m = {length}
physics = "independent"
[speed]
initial_kmh = {speed}
[[speed.segment]]
kind = "cruise"
distance_m = {length}
[rail.left.roughness]
spectrum = "smooth"
[sensor]
noise_rms_ms2 = 0.05
{features}
"""


@dataclass(frozen=True)
class Case:
    """One accuracy case: a feature at a speed."""

    kind: str  # "corrugation" | "weld" | "joint" | "squat" | "smooth"
    speed_kmh: float
    wavelength_m: float = 0.0
    ptp_um: float = 0.0
    depth_um: float = 0.0
    length_m: float = 0.0
    step_um: float = 0.0  # joint: the rail end after it stands this much higher
    # a dip inside a corrugation patch (15 m either side of it) of this wavelength and p-p
    corr_wavelength_m: float = 0.0
    corr_ptp_um: float = 0.0
    track: str = "seed-ballasted"
    seed: int = 1
    # the track model the measurement is told (the run's register); "" = ``track``. Only
    # to show what a wrong register costs: the simulation always runs on ``track``
    measured_track: str = ""


@dataclass(frozen=True)
class Outcome:
    """What the measurement found for a case, against the truth."""

    case: Case
    found: bool
    corrugation_findings: int
    wavelength_err: float = float("nan")  # relative
    ptp_err: float = float("nan")  # relative
    start_err_m: float = float("nan")
    end_err_m: float = float("nan")
    chainage_err_m: float = float("nan")
    depth_err: float = float("nan")  # relative


PATCH = (START + 20.0, START + 50.0)  # a 30 m patch
DIP_AT = START + 30.0


def scenario_text(c: Case) -> str:
    if c.kind == "corrugation":
        feat = (f"[[rail.left.corrugation]]\nstart_m = {PATCH[0]}\nend_m = {PATCH[1]}\n"
                f"wavelength_m = {c.wavelength_m}\nptp_m = {c.ptp_um * 1e-6}\n"
                f"taper_m = {min(1.0, 5 * c.wavelength_m)}\n")
        length = 70.0
    elif c.kind in ("weld", "joint", "squat"):
        feat = (f"[[rail.left.{c.kind}]]\nchainage_m = {DIP_AT}\nlength_m = {c.length_m}\n"
                f"depth_m = {c.depth_um * 1e-6}\n")
        if c.kind == "joint":
            feat += f"step_m = {c.step_um * 1e-6}\n"
        if c.corr_ptp_um:
            feat += (f"[[rail.left.corrugation]]\nstart_m = {DIP_AT - 15.0}\n"
                     f"end_m = {DIP_AT + 15.0}\nwavelength_m = {c.corr_wavelength_m}\n"
                     f"ptp_m = {c.corr_ptp_um * 1e-6}\ntaper_m = 0.5\n")
        length = 50.0
    else:
        feat, length = "", 120.0
    return TEMPLATE.format(track=c.track, start=START, seed=c.seed, length=length,
                           speed=c.speed_kmh, features=feat)


def run_case(c: Case) -> Outcome:
    """Simulate the case with the independent tier and measure it."""
    sc = parse_scenario(scenario_text(c), where=f"accuracy case {c}")
    fr = sim_frames(sc, physics="independent")
    config = sc.config
    if c.measured_track and c.measured_track != c.track:
        told = replace(c, track=c.measured_track)
        config = parse_scenario(scenario_text(told), where=f"accuracy case {told}").config
    session = Session(config, Outputs(), source="accuracy")
    for i in range(0, fr.size, 16384):
        session.feed(fr[i : i + 16384])
    session.close()
    findings = [f for _, f in session.findings]
    corr = [f for f in findings if f.kind == "corrugation"]
    if c.kind == "smooth":
        return Outcome(c, found=not corr, corrugation_findings=len(corr))
    if c.kind == "corrugation":
        near = [f for f in corr if f.dominant_wavelength_m is not None
                and abs(f.dominant_wavelength_m / c.wavelength_m - 1) < 0.1
                and f.end_m > PATCH[0] and f.start_m < PATCH[1]]
        if not near:
            return Outcome(c, found=False, corrugation_findings=len(corr))
        f = max(near, key=lambda g: g.end_m - g.start_m)
        assert f.dominant_wavelength_m is not None
        assert f.peak_to_peak_um is not None
        return Outcome(c, True, len(corr),
                       wavelength_err=f.dominant_wavelength_m / c.wavelength_m - 1,
                       ptp_err=f.peak_to_peak_um / c.ptp_um - 1,
                       start_err_m=min(f.start_m - PATCH[0] for f in near),
                       end_err_m=max(f.end_m for f in near) - PATCH[1])
    dips = [f for f in findings if f.kind in ("weld", "joint", "squat")
            and abs(f.chainage_m - DIP_AT) < 1.0]
    if not dips:
        return Outcome(c, found=False, corrugation_findings=len(corr))
    f = max(dips, key=lambda g: g.depth_um or 0.0)
    return Outcome(c, f.kind == c.kind, len(corr), chainage_err_m=f.chainage_m - DIP_AT,
                   depth_err=(f.depth_um or 0.0) / c.depth_um - 1)


CORRUGATION_MATRIX = [
    Case("corrugation", v, lam, ptp, seed=k)
    for k, (v, lam, ptp) in enumerate([
        (30, 0.03, 10), (30, 0.05, 40), (30, 0.10, 80), (30, 0.30, 150),
        (60, 0.03, 30), (60, 0.08, 20), (60, 0.15, 60), (60, 0.30, 100),
        (120, 0.05, 15), (120, 0.10, 50), (120, 0.20, 120), (120, 0.30, 150),
    ])
]
DIP_CASES = [
    Case("weld", 40, depth_um=200, length_m=0.4, seed=21),
    Case("weld", 100, depth_um=300, length_m=0.6, seed=22),
    # long welds at tram speed, joints at speed: judged by the levels beyond the dip (the
    # geometry filter's high-pass tail behind it) the welds read "joints", the joints "welds"
    Case("weld", 30, depth_um=300, length_m=0.6, seed=25),
    Case("weld", 30, depth_um=150, length_m=1.0, seed=26),
    Case("joint", 30, depth_um=500, length_m=0.8, step_um=100, seed=27),
    Case("joint", 100, depth_um=300, length_m=0.5, step_um=200, seed=28),
    # in corrugation (welds every 15–25 m of a corrugated stretch): measured as on plain
    # rail, the corrugation reads as a step between rail ends (every weld a "joint") and
    # adds its p-p to the depth
    Case("weld", 40, depth_um=200, length_m=0.4, corr_wavelength_m=0.03, corr_ptp_um=50,
         seed=31),
    Case("weld", 80, depth_um=200, length_m=0.4, corr_wavelength_m=0.04, corr_ptp_um=80,
         seed=32),
    Case("weld", 60, depth_um=300, length_m=0.6, corr_wavelength_m=0.06, corr_ptp_um=40,
         seed=33),
    Case("joint", 60, depth_um=400, length_m=0.6, step_um=100, corr_wavelength_m=0.04,
         corr_ptp_um=50, seed=34),
    # short welds in corrugation: a rise taken at the corrugation's period reads their own
    # curvature as a step and makes them joints (92 and 73 µm; measured 2026-12-15 on the
    # 2-core x86_64 CI-class machine)
    Case("weld", 60, depth_um=300, length_m=0.2, corr_wavelength_m=0.05, corr_ptp_um=60,
         seed=6),
    Case("weld", 60, depth_um=200, length_m=0.17, corr_wavelength_m=0.04, corr_ptp_um=50,
         seed=7),
    # squats in corrugation: the straight edge on the crests reads them +25 % and +30 %
    # (measured 2026-12-15 on the 2-core x86_64 CI-class machine)
    Case("squat", 60, depth_um=200, length_m=0.06, corr_wavelength_m=0.03, corr_ptp_um=50,
         seed=42),
    Case("squat", 60, depth_um=150, length_m=0.08, corr_wavelength_m=0.04, corr_ptp_um=60,
         seed=44),
    # shallower than 2.5× the corrugation's p-p (the detection threshold there): found only
    # by examining the closing maxima below the threshold with the sine nulled
    Case("squat", 60, depth_um=150, length_m=0.05, corr_wavelength_m=0.06, corr_ptp_um=80,
         seed=46),
    Case("squat", 80, depth_um=120, length_m=0.05, corr_wavelength_m=0.04, corr_ptp_um=80,
         seed=47),
    # 1.25× the corrugation's p-p, on its crests (the wavelength sets the phase at the
    # squat): they stand out of the troughs by less than 1.5× (the stand-out asked is 1.2×)
    Case("squat", 40, depth_um=75, length_m=0.05, corr_wavelength_m=0.05996, corr_ptp_um=60,
         seed=61),
    Case("squat", 80, depth_um=75, length_m=0.05, corr_wavelength_m=0.059801, corr_ptp_um=60,
         seed=65),
    # as deep as the corrugation's p-p, on a crest: no closing maximum marks them (found by
    # notching the corrugation out)
    Case("squat", 40, depth_um=60, length_m=0.05, corr_wavelength_m=0.05988, corr_ptp_um=60,
         seed=63),
    Case("squat", 80, depth_um=80, length_m=0.05, corr_wavelength_m=0.039911, corr_ptp_um=80,
         seed=65),
    # 0.4x the p-p of a deep corrugation, on a crest: with the corrugation alone notched
    # out, the residue (82 % of it waves longer than 2 m; measured 2026-12-15 on the 2-core
    # x86_64 CI-class machine) raises the hidden-dip threshold above the squat, so the
    # waves longer than the closing element are notched out too
    Case("squat", 40, depth_um=60, length_m=0.05, corr_wavelength_m=0.0399467, corr_ptp_um=150,
         seed=63),
    Case("squat", 40, depth_um=300, length_m=0.04, seed=23),
    Case("squat", 80, depth_um=200, length_m=0.05, seed=24),
]
SMOOTH_CASES = [Case("smooth", 60, seed=31), Case("smooth", 100, seed=32)]

# the urban track types of Esveld (1997), section 2 besides ballasted track: paved-in block
# rail (Nikex) and embedded rail, each simulated and measured with its own model. The
# benchmark runs every case on them; the tests a subset across speeds and wavelengths
URBAN_TRACKS = ("nikex", "embedded-rail")
URBAN_SUBSET = [
    *(c for c in CORRUGATION_MATRIX if (c.speed_kmh, c.wavelength_m) in
      ((30, 0.05), (60, 0.08), (120, 0.10), (120, 0.30))),
    *(c for c in DIP_CASES if not c.corr_ptp_um and (c.kind, c.speed_kmh) in
      (("weld", 100), ("squat", 80))),
    SMOOTH_CASES[0],
]
# what a wrong register costs: embedded rail and Nikex measured as ballasted track, and
# ballasted track as embedded rail (benchmark only)
MISMATCH_CASES = [replace(c, track=sim, measured_track=told)
                  for sim, told in (("embedded-rail", "seed-ballasted"),
                                    ("nikex", "seed-ballasted"),
                                    ("seed-ballasted", "embedded-rail"))
                  for c in URBAN_SUBSET if c.kind == "corrugation"]
URBAN_CASES = [replace(c, track=t) for t in URBAN_TRACKS for c in URBAN_SUBSET]


def table(outcomes: list[Outcome]) -> str:
    """The accuracy table as text."""
    rows = ["kind          km/h  λ mm   p-p/depth µm  found  λ err %  p-p/depth err %  "
            "start m  end m  chainage m  corr. findings"]
    for o in outcomes:
        c = o.case
        size = c.ptp_um if c.kind == "corrugation" else c.depth_um
        err = o.ptp_err if c.kind == "corrugation" else o.depth_err
        kind, lam = c.kind, c.wavelength_m
        if c.corr_ptp_um:  # a dip in corrugation: its wavelength in the λ column
            kind, lam = f"{c.kind} in corr", c.corr_wavelength_m
        rows.append(
            f"{kind:<13} {c.speed_kmh:>4.0f}  {lam * 1e3:>5.0f}  {size:>12.0f}  "
            f"{'yes' if o.found else 'NO':>5}  {o.wavelength_err * 100:>7.2f}  {err * 100:>15.1f}  "
            f"{o.start_err_m:>7.2f}  {o.end_err_m:>5.2f}  {o.chainage_err_m:>10.3f}  "
            f"{o.corrugation_findings:>14d}"
        )
    return "\n".join(rows).replace("nan", "  -")


def summary_numbers(outcomes: list[Outcome]) -> dict[str, float]:
    corr = [o for o in outcomes if o.case.kind == "corrugation"]
    found = [o for o in corr if o.found]
    dips = [o for o in outcomes if o.case.kind in ("weld", "joint", "squat")]
    dips_found = [o for o in dips if o.found]
    return {
        "dips": len(dips),
        "dips_found": len(dips_found),
        "max_depth_err": max((abs(o.depth_err) for o in dips_found), default=np.nan),
        "max_chainage_err_m": max((abs(o.chainage_err_m) for o in dips_found),
                                  default=np.nan),
        "patches": len(corr),
        "found_share": len(found) / max(1, len(corr)),
        "max_wavelength_err": max((abs(o.wavelength_err) for o in found), default=np.nan),
        "max_ptp_err": max((abs(o.ptp_err) for o in found), default=np.nan),
        "max_edge_err_m": max((max(abs(o.start_err_m), abs(o.end_err_m)) for o in found),
                              default=np.nan),
    }
