"""Where the short waves go: each stage's response at 2–6 kHz, then the chain end to end.

Prints
- per stage, the gain (dB) at 2, 3, 4, 5 and 6 kHz: the simulated acquisition's
  anti-alias filter (linear-phase FIR, not corrected by the measurement), the geometry
  FIR realised against the −H_ÿ·B it is designed for, the time → distance resampling
  (linear interpolation: sinc²(v/(fs·λ)); windowed sinc: measured on a sine) at 30, 80
  and 120 km/h, and what a 10 % error of the linearised Hertz stiffness k_H (wheel
  diameter, load) does to |H_ÿ| there (the run's dynamic load moves the contact
  stiffness by F^(1/3): a ±30 % load swing is ±9 % of k_H);
- end to end: 1/3-octave level error (measured − simulated rail, EN 15610 Method A,
  1 m segments) per band and speed, with the simulator's linear tier (continuous beam,
  inverted as continuous: the chain's own losses) and its independent tier (discrete
  supports, non-linear Hertz), with linear and band-limited resampling and with the
  continuous and the discrete-support inverse.
Usage: ``python benchmarks/shortwaves.py [--no-runs]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import scipy.signal

from corrmeas.config import RunConfig
from corrmeas.dsp.distance import resample_to_distance
from corrmeas.dsp.geometry import GeometryFilterDesign, design_geometry_fir, geometry_transfer
from corrmeas.dsp.resample import resample_bandlimited
from corrmeas.pipeline import PipelineSettings
from firmware_sim.daq import AntiAlias
from firmware_sim.scenario import parse_scenario
from tests.shortwaves import levels, rms_errors, scenario_text, simulate_and_measure

FREQS = np.array([2000.0, 3000.0, 4000.0, 5000.0, 6000.0])
SPEEDS = (30.0, 80.0, 120.0)


def _row(name: str, gains_db: np.ndarray) -> str:
    return f"  {name:44s}" + "".join(f"{g:+8.2f}" for g in gains_db)


def _sine_gain_db(kmh: float, f: float, bandlimited: bool, fs: float) -> float:
    v = kmh / 3.6
    lam = v / f
    t = np.arange(round(0.5 * fs)) / fs
    d = 0.1234 + v * t
    y = np.sin(2 * np.pi * d / lam)
    sp = np.full(d.size, v)
    if bandlimited:
        (g,) = resample_bandlimited(d, sp, y, fs_hz=fs)
    else:
        (g,) = resample_to_distance(d, sp, y)
    x = g.x_m
    a = np.column_stack([np.sin(2 * np.pi * x / lam), np.cos(2 * np.pi * x / lam)])
    coef, *_ = np.linalg.lstsq(a, g.values, rcond=None)
    return float(20 * np.log10(np.hypot(*coef)))


def stages(cfg: RunConfig) -> None:
    fs = cfg.daq.sample_rate_hz
    print("per-stage gain, dB" + " " * 30 + "".join(f"{f / 1e3:6.0f} kHz" for f in FREQS))
    sc = parse_scenario(scenario_text(120.0, 10.0), where="stages")
    aa = AntiAlias(sc.sensor, fs, 1, 1)
    print(_row("simulated DAQ anti-alias FIR (uncorrected)",
               20 * np.log10(np.abs(aa.response(FREQS)))))
    design = GeometryFilterDesign(fs, 1.5, 3, 2.0)
    v = cfg.vehicle
    g = geometry_transfer(cfg.track.default.double, v.unsprung_mass_kg, v.k_hertz)
    taps = design_geometry_fir(g, design)
    _, h = scipy.signal.freqz(taps, 1, worN=FREQS, fs=fs)
    target = g(FREQS) * design.highpass(FREQS)
    print(_row("geometry FIR realised / target", 20 * np.log10(np.abs(h / target))))
    # linear interpolation between samples v/fs apart: sinc²(Δ/λ) = sinc²(f/fs), any speed
    print(_row("resampling, linear interpolation (any speed)",
               20 * np.log10(np.sinc(FREQS / fs) ** 2)))
    for kmh in SPEEDS:
        sinc = [_sine_gain_db(kmh, f, True, fs) for f in FREQS]
        print(_row(f"resampling, windowed sinc, {kmh:.0f} km/h", np.array(sinc)))
    for scale in (0.9, 1.1):
        g2 = geometry_transfer(cfg.track.default.double, v.unsprung_mass_kg, v.k_hertz * scale)
        print(_row(f"|H_ydd| with k_H x {scale} against k_H",
                   20 * np.log10(np.abs(g2(FREQS) / g(FREQS)))))
    lam = [f"{kmh:.0f} km/h: {kmh / 3.6 / FREQS[0] * 1e3:.1f}–{kmh / 3.6 / FREQS[-1] * 1e3:.1f} mm"
           for kmh in SPEEDS]
    print("  (2–6 kHz is " + "; ".join(lam) + ")")


def end_to_end(length_m: float) -> None:
    """The linear tier (continuous beam) with the matching continuous inverse: the chain's
    own losses; the independent tier (discrete supports) with both inverses."""
    cases = (
        ("linear", "linear interp.", PipelineSettings(resampling="linear", supports="continuous")),
        ("linear", "windowed sinc", PipelineSettings(supports="continuous")),
        ("independent", "linear interp.", PipelineSettings(resampling="linear")),
        ("independent", "windowed sinc", PipelineSettings(supports="continuous")),
        ("independent", "windowed sinc", PipelineSettings()),
    )
    header = None
    for kmh in (30.0, 60.0, 80.0, 120.0):
        for physics, name, s in cases:
            run = simulate_and_measure(kmh, length_m, settings=s, physics=physics)
            lam, meas, rail = levels(run)
            if header is None:
                header = "".join(f"{x * 1e3:7.1f}" for x in lam)
                print(f"\nlevel error, dB (measured − rail; the support modulation excess "
                      f"taken out with discrete supports), band centre mm:\n"
                      f"  {'tier':12s} {'km/h':>4s} {'resampling':15s}{'supports':11s}{header}"
                      "   RMS err % 10–30/30–100/100–300 mm")
            rms = "/".join(f"{e * 100:+.1f}" for e in rms_errors(run))
            print(f"  {physics:12s} {kmh:4.0f} {name:15s}{s.supports:11s}"
                  + "".join(f"{d:+7.2f}" for d in meas - rail) + f"   {rms}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-runs", action="store_true", help="only the per-stage table")
    ap.add_argument("--length", type=float, default=40.0, help="run length, m")
    args = ap.parse_args()
    t0 = time.perf_counter()
    cfg = parse_scenario(scenario_text(120.0, 10.0), where="stages").config
    stages(replace(cfg))
    if not args.no_runs:
        end_to_end(args.length)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
