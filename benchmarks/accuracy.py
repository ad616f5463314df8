"""Prints the accuracy table: the measurement chain against the independent physics tier.

Every case of ``tests/accuracy.py`` (corrugation over speeds, wavelengths and amplitudes;
welds; squats; smooth track) is simulated by firmware_sim's independent tier and measured
by the full chain, on ballasted track; then the cases without corrugation around a dip on
the urban track types (Nikex, embedded rail), and what a wrong track model costs.
With ``--shortwaves``, only the short-wave table instead: an ISO 3095 rail at 30, 80 and
120 km/h with point contact and with 10, 12.1 (Hertz) and 15 mm patches, the 1/3-octave
level error of the (corrected) rail per band and the band-RMS errors
(``tests/shortwaves.py``). With ``--wheels``, only the wheel table: rough wheels on smooth
and corrugated rails, one and two axles per rail, with the wheels taken out and measured
as before (``tests/wheels.py``, docs/wheels.md).
Usage: ``python benchmarks/accuracy.py [--ballasted-only | --shortwaves | --wheels]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.accuracy import (
    CORRUGATION_MATRIX,
    DIP_CASES,
    MISMATCH_CASES,
    SMOOTH_CASES,
    URBAN_TRACKS,
    Outcome,
    run_case,
    summary_numbers,
    table,
)


def summary(outcomes: list[Outcome]) -> str:
    s = summary_numbers(outcomes)
    line = (f"corrugation patches found: {s['found_share'] * 100:.0f} % of {s['patches']:.0f} "
            f"(target >= 95 %); worst wavelength error {s['max_wavelength_err'] * 100:.2f} % "
            f"(target 2 %); worst p-p error {s['max_ptp_err'] * 100:.1f} % (target 15 %); "
            f"worst start/end error {s['max_edge_err_m']:.2f} m (target 1 m)")
    if s["dips"]:
        line += (f"\nwelds, joints, squats: {s['dips_found']:.0f} of {s['dips']:.0f} found as the "
                 f"right kind; worst depth error {s['max_depth_err'] * 100:.1f} % (target 25 %); "
                 f"worst chainage error {s['max_chainage_err_m']:.3f} m (target 0.3 m)")
    return line


def wheel_tables() -> None:
    """The wheel table, with the wheels taken out and measured as before."""
    from tests import wheels

    rows = [r for c in wheels.CASES for r in wheels.rows(wheels.run_case(c))]
    print("wheels taken out (per wheel = channel; grinding m: the list on its rail)")
    print(wheels.table(rows))
    before = [r for c in wheels.CASES if c.tread_db is not None and c.axles == 1
              for r in wheels.rows(wheels.run_case(c, separate=False))]
    print("measured as before (no separation)")
    print(wheels.table(before))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ballasted-only", action="store_true",
                    help="only the ballasted-track table (the tests' full matrix)")
    ap.add_argument("--shortwaves", action="store_true",
                    help="only the short-wave table (line speed, contact patch)")
    ap.add_argument("--wheels", action="store_true",
                    help="only the wheel table (rough wheels, the wheel taken out)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.wheels:
        wheel_tables()
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    if args.shortwaves:
        from tests.shortwaves import table as shortwave_table

        print("corrected rail − simulated rail, dB, by 1/3-octave band (mm); n.r. = not "
              "resolvable at the patch; * = more than 0.3 dB of sleeper-passing modulation taken "
              "out (the pinned–pinned region)")
        print(shortwave_table())
        print(f"({time.perf_counter() - t0:.0f} s)")
        return
    every = [*CORRUGATION_MATRIX, *DIP_CASES, *SMOOTH_CASES]
    outcomes = [run_case(c) for c in every]
    print("seed-ballasted (the test matrix)")
    print(table(outcomes))
    print(summary(outcomes))
    if not args.ballasted_only:
        # the urban track types: every case without corrugation around a dip (their
        # corrugation-and-dip cases probe the dip rules, which the track does not change)
        for track in URBAN_TRACKS:
            outs = [run_case(replace(c, track=track)) for c in every if not c.corr_ptp_um]
            print(f"\n{track} (simulated and measured with its own model)")
            print(table(outs))
            print(summary(outs))
        print("\nthe wrong track model told to the measurement (simulated -> measured as):")
        for o in (run_case(c) for c in MISMATCH_CASES):
            c = o.case
            got = f"p-p error {o.ptp_err * 100:+.1f} %" if o.found else "not found"
            print(f"  {c.track:>14} -> {c.measured_track:<14} {c.speed_kmh:>4.0f} km/h "
                  f"{c.wavelength_m * 1e3:>4.0f} mm {c.ptp_um:>4.0f} µm: {got}")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
