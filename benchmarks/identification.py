"""Prints the identification matrix: ``corrmeas identify`` on runs simulated by the
independent tier over ballasted track whose pad and foundation differ from the preset.

For each case, runs over 200 m (ISO 3095 roughness, constant speed) are simulated with
firmware_sim's independent physics over the scaled track, recorded to MCAP and identified
with ``corrmeas identify`` (configured track: seed-ballasted); printed: each parameter's
error against the truth, the spectra's disagreement before/after. Then, for the headline
case (40/80 km/h, pad ×1.3, foundation ×0.7), corrugation patches of 30–300 mm measured
with the preset, the identified and the true track model: the peak-to-peak errors.
Usage: ``python benchmarks/identification.py [--quick]`` (``--quick``: the headline case,
the degradations and the p-p table only).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corrmeas.dynamics.presets import load_track
from corrmeas.errors import FitError
from corrmeas.runs.identify import identify_runs
from tests.accuracy import Case, run_case
from tests.identification import START, simulate_runs, true_track, vehicle_toml

NAMES = ("k1", "c1", "k2", "c2")


def one(label: str, pad: float, fdn: float, speeds: list[float], length: float = 200.0,
        noise: float = 0.05, ratio: float = 1.3, out: Path | None = None,
        track: str = "seed-ballasted") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        runs = simulate_runs(folder, pad, fdn, speeds, length_m=length, noise_ms2=noise,
                             base=track)
        base = load_track(track).double
        head = f"{label:<34} pad {pad:<4} fdn {fdn:<4} {'/'.join(f'{v:g}' for v in speeds):>7}"
        try:
            ident, _ = identify_runs([str(r) for r in runs], str(vehicle_toml(folder, track)),
                                     START + 20.0, START + length, min_speed_ratio=ratio)
        except FitError as err:
            print(f"{head}  refused: {err}")
            return
        truth = {"k1": pad, "c1": pad, "k2": fdn, "c2": fdn}
        errs = "  ".join(
            f"{n} {ident.value(n) / (truth[n] * getattr(base, n)) - 1:+6.1%}"
            if n in ident.fitted else f"{n}   n.i." for n in NAMES)
        print(f"{head}  {errs}  disagreement {ident.disagreement_before_db:.2f} -> "
              f"{ident.disagreement_after_db:.2f} dB  [{time.perf_counter() - t0:.0f} s]")
        if out is not None:
            from corrmeas.dynamics.trackfit import DoubleBeamFit, track_toml

            fit = DoubleBeamFit(ident.beam, ident.base, ident.fitted, ident.not_identified,
                                ident.uncertainty_rel, 0.0, (0.0, 0.0), ident.bins)
            out.write_text(track_toml(fit, name="identified", provenance=label,
                                      how="identified (benchmark)"))


def ptp_table(folder: Path) -> None:
    """Corrugation p-p measured with the preset, the identified and the true model."""
    cwd = os.getcwd()
    os.chdir(folder)  # track TOML paths are relative to the scenario's folder
    try:
        print(f"\n{'λ mm':>6} {'km/h':>5} {'p-p µm':>7}  {'preset':>8} {'identified':>10} "
              f"{'true':>8}")
        worst = {"preset": 0.0, "identified": 0.0}
        for lam in (0.03, 0.045, 0.07, 0.12, 0.18, 0.3):
            for v in (40.0, 80.0):
                c = Case("corrugation", v, wavelength_m=lam, ptp_um=40.0,
                         track="truth-track.toml")
                row = []
                for told in ("seed-ballasted", "identified.toml", "truth-track.toml"):
                    o = run_case(replace(c, measured_track=told))
                    row.append(o.ptp_err if o.found else float("nan"))
                worst["preset"] = max(worst["preset"], abs(row[0]))
                worst["identified"] = max(worst["identified"], abs(row[1]))
                print(f"{lam * 1e3:6.0f} {v:5.0f} {40.0:7.0f}  {row[0]:+8.1%} {row[1]:+10.1%} "
                      f"{row[2]:+8.1%}")
        print(f"largest |p-p error|: preset {worst['preset']:.1%}, identified "
              f"{worst['identified']:.1%}")
    finally:
        os.chdir(cwd)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--urban-only", action="store_true",
                    help="only the Nikex and embedded-rail cases")
    args = ap.parse_args()
    urban = [(t, p, f) for t in ("nikex", "embedded-rail")
             for p, f in ((1.3, 0.7), (0.5, 2.0), (2.0, 0.5))]
    if args.urban_only:
        for t, p, f in urban:
            one(f"{t} 40/80", p, f, [40.0, 80.0], track=t)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        one("headline", 1.3, 0.7, [40.0, 80.0], out=folder / "identified.toml")
        true_track(folder, 1.3, 0.7)
        one("speeds 20 % apart", 1.3, 0.7, [40.0, 48.0], ratio=1.1)
        one("sensor noise x3", 1.3, 0.7, [40.0, 80.0], noise=0.15)
        one("120 m of track", 1.3, 0.7, [40.0, 80.0], length=140.0)
        if not args.quick:
            for speeds in ([30.0, 60.0], [60.0, 120.0]):
                one("speeds", 1.3, 0.7, speeds)
            for pad in (0.5, 1.0, 2.0):
                for fdn in (0.5, 1.0, 2.0):
                    one("matrix 40/80", pad, fdn, [40.0, 80.0])
            for t, p, f in urban:
                one(f"{t} 40/80", p, f, [40.0, 80.0], track=t)
        ptp_table(folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
