"""Speed of the streaming wavelength analysis (``corrmeas.analysis.Analyzer``) on one core.

Budget: a 10-minute, 4-channel run replayed at ≥ 60× real time at 60 km/h is
4 × 16.7 m/s × 1000 samples/m ≈ 67 k samples per second of run, i.e. the analysis
must process ≥ 4 M samples/s (target ≥ 5 M/s) while the rest of the chain also runs.

The profile is realistic: ``--km`` km at 1 mm with k⁻² background roughness (2 µm RMS),
corrugation patches in all four bands, welds, squats, a joint and a 2 m data gap
(``--polygon`` adds an 8th-order wheel polygon along the whole run, which puts a spectral
candidate, hence a narrow-band envelope, into every section); it is pushed through
:class:`Analyzer` in ``--chunk``-sample chunks, with the wheel circumference (so the wheel
lines are analysed too) unless ``--no-wheel``.

Run: ``python3 benchmarks/analysis_speed.py [--km 10] [--chunk 1000000] [--polygon] [--no-wheel]``
(pin to one core with ``taskset -c 0``; on a shared machine wall time and even CPU time
vary by ±15 % from run to run, so use ``--repeat`` and compare versions in alternation).
The script uses only the public API: to time another version of the package, put it
first on ``PYTHONPATH``. ``--zero-padding`` times a non-default section FFT length.
"""

from __future__ import annotations

import argparse
import os
import pickle
import time
from pathlib import Path

import numpy as np

from corrmeas.analysis import AnalysisSettings, Analyzer, Profile, SpectraSettings
from corrmeas.analysis import synthetic as sy

BUDGET_SAMPLES_PER_S = 4.0e6
TARGET_SAMPLES_PER_S = 5.0e6
DX = 1e-3
C = 2.89  # wheel circumference, m


def _add(h: np.ndarray, start_m: float, part_len_m: float, make) -> None:
    """Add a feature generated on a local grid of ``part_len_m`` starting at ``start_m``."""
    i0 = max(round(start_m / DX), 0)
    i1 = min(round((start_m + part_len_m) / DX), h.size)
    if i1 > i0:
        h[i0:i1] += make(i1 - i0)


def build_profile(km: float, seed: int = 1, polygon: bool = False) -> Profile:
    """A realistic run: background, patches, welds, squats, a joint, a gap (and a wheel polygon)."""
    n = round(km * 1000.0 / DX)
    rng = np.random.default_rng(seed)
    h = sy.roughness(n, DX, 2e-6, rng, longest_m=3.0)
    if polygon:  # wheel out-of-roundness (8th order) along the run: a candidate per section
        h += sy.sine(n, DX, C / 8, 3e-6)
    length = n * DX
    wavelengths = (0.023, 0.05, 0.08, 0.21, 0.45)
    n_patches = max(1, int(length // 1000.0))  # one per km
    for i in range(n_patches):
        lam = wavelengths[i % len(wavelengths)]
        a = 150.0 + i * 1000.0 + 37.0 * (i % 3)
        _add(
            h, a - 5.0, 70.0,
            lambda m, lam=lam, i=i: sy.corrugation_patch(
                m, DX, 5.0, 65.0, lam, (15 + 5 * (i % 4)) * 1e-6
            ),
        )
    n_welds = max(1, int(length // 500.0))  # two per km
    for i in range(n_welds):
        c = 400.0 + i * 500.0 + 11.0 * (i % 5)
        depth = (0.2 + 0.1 * (i % 4)) * 1e-3
        _add(h, c - 2.0, 4.0, lambda m, d=depth: sy.cosine_dip(m, DX, 2.0, 0.6, d))
    for i in range(max(1, int(length // 2000.0))):  # squats
        c = 720.0 + i * 2000.0
        _add(h, c - 1.0, 2.0, lambda m: sy.cosine_dip(m, DX, 1.0, 0.04, 0.2e-3))
    if length > 900.0:  # a battered joint
        _add(
            h, 880.0, 4.0,
            lambda m: sy.cosine_dip(m, DX, 2.0, 0.5, 0.2e-3) + sy.step(m, DX, 2.0, 0.2e-3),
        )
    valid = np.ones(n, dtype=bool)
    g0 = int(0.55 * n)
    valid[g0 : g0 + int(2.0 / DX)] = False  # a 2 m data gap
    h[g0 : g0 + int(2.0 / DX)] = np.nan
    speed = 16.7 + 2.0 * np.sin(np.arange(n) * (DX / 700.0))
    return Profile("left", DX, 0.0, 1000.0, 1, h, valid, speed)


def run(profile: Profile, chunk: int, wheel: bool, settings: AnalysisSettings | None = None):
    """Push the profile through an Analyzer; return (wall s, CPU s, pushes, result)."""
    an = Analyzer(settings, wheel_circumference_m=C if wheel else None)
    pushes = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    for i in range(0, profile.n_samples, chunk):
        pushes.append(an.push(profile.slice(i, i + chunk)))
    res = an.finish()
    return time.perf_counter() - t0, time.process_time() - c0, pushes, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--km", type=float, default=10.0, help="run length, km (1 mm grid)")
    ap.add_argument("--chunk", type=int, default=1_000_000, help="samples per push")
    ap.add_argument("--repeat", type=int, default=1, help="time this many runs, report best")
    ap.add_argument("--polygon", action="store_true", help="add an 8th-order wheel polygon")
    ap.add_argument("--no-wheel", action="store_true", help="without the wheel circumference")
    ap.add_argument("--zero-padding", type=int,
                    help="AnalysisSettings.spectra.zero_padding (default 4)")
    ap.add_argument("--dump", type=Path, help="pickle the outputs here (for comparisons)")
    args = ap.parse_args()
    settings = None
    if args.zero_padding is not None:
        settings = AnalysisSettings(spectra=SpectraSettings(zero_padding=args.zero_padding))

    t0 = time.perf_counter()
    p = build_profile(args.km, polygon=args.polygon)
    print(f"profile: {p.n_samples:,} samples ({p.length_m / 1000:g} km at {DX * 1e3:g} mm), "
          f"built in {time.perf_counter() - t0:.1f} s")
    if hasattr(os, "sched_getaffinity"):
        print(f"cores available to this process: {len(os.sched_getaffinity(0))}")
    best = best_cpu = float("inf")
    out = None
    for _ in range(max(1, args.repeat)):
        dt, cpu, pushes, res = run(p, args.chunk, not args.no_wheel, settings)
        best = min(best, dt)
        best_cpu = min(best_cpu, cpu)
        out = (pushes, res)
    assert out is not None
    pushes, res = out
    n_sec = sum(len(x.sections) for x in pushes) + len(res.sections)
    kinds: dict[str, int] = {}
    for f in res.findings:
        kinds[f.kind] = kinds.get(f.kind, 0) + 1
    print(f"analysis: {best:.2f} s wall, {best_cpu:.2f} s CPU (best of {max(1, args.repeat)}), "
          f"{n_sec} sections; findings {kinds}")
    for label, seconds in (("wall", best), ("CPU ", best_cpu)):
        rate = p.n_samples / seconds
        print(f"throughput ({label}): {rate / 1e6:.2f} M samples/s = "
              f"{rate / BUDGET_SAMPLES_PER_S:.2f} × the 4 M samples/s budget "
              f"({rate / TARGET_SAMPLES_PER_S:.2f} × the 5 M/s target)")
    if args.dump is not None:
        with args.dump.open("wb") as fh:
            pickle.dump(
                {
                    "bands": [x.bands for x in pushes] + [res.bands],
                    "sections": [s for x in pushes for s in x.sections] + list(res.sections),
                    "findings": res.findings,
                    "wheel": res.wheel,
                },
                fh,
            )


if __name__ == "__main__":
    main()
