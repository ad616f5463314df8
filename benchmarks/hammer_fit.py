"""Prints the hammer-fit matrix: the double beam fitted by ``corrmeas hammer --model
double-beam`` to the simulator's independent hammer tests.

For each track type (ballasted: a hit at mid-span and one above a sleeper; Nikex and
embedded rail: one hit) and each pad × foundation scale of 0.5, 1 and 2 (damping scaled
with its stiffness), ``firmware_sim.hammer`` simulates 5 hits on the discretely supported
(Bloch-mode) rail with 0.3 % sensor noise; the fit starts from the unscaled preset. Prints
each fitted parameter's error against the simulated truth, what the data do not identify,
the residual and the fit time, then the largest error over the identified parameters.
Usage: ``python benchmarks/hammer_fit.py [--noise-rel 0.003]``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corrmeas.dynamics.hammer import inertance_h1
from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.trackfit import DEFAULT_FIT, FITTABLE, fit_double_beam
from corrmeas.errors import FitError
from firmware_sim.hammer import scaled_track, simulate_hammer_test
from firmware_sim.physics.track import DiscreteTrack

SCALES = (0.5, 1.0, 2.0)
TRACKS = ("seed-ballasted", "nikex", "embedded-rail")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise-rel", type=float, default=0.003)
    args = ap.parse_args()
    worst = 0.0
    refused = 0
    print(f"{'track':<15} {'pad':>4} {'fdn':>4}  " + "  ".join(f"{n:>7}" for n in DEFAULT_FIT)
          + "   residual  not identified / refused")
    for preset, (pad, fdn) in itertools.product(TRACKS, itertools.product(SCALES, SCALES)):
        base = load_track(preset)
        true = scaled_track(base, pad, fdn)
        track = DiscreteTrack.from_track_model(true)
        where = ["midspan", "support"] if base.sleeper_spacing_m else ["midspan"]
        ests = [inertance_h1(simulate_hammer_test(track, position=p, seed=1 + i,
                                                  noise_rel=args.noise_rel))
                for i, p in enumerate(where)]
        t0 = time.perf_counter()
        head = f"{preset:<15} {pad:>4} {fdn:>4}  "
        try:
            fit = fit_double_beam(ests, base)
        except FitError as err:
            refused += 1
            print(head + "  ".join(f"{'-':>7}" for _ in DEFAULT_FIT) + f"   {'-':>8}  {err}")
            continue
        errs = []
        for n in DEFAULT_FIT:
            if n in fit.fitted:
                e = fit.value(n) / getattr(true.double, n) - 1.0
                worst = max(worst, abs(e))
                errs.append(f"{e:+7.1%}")
            else:
                errs.append(f"{'n.i.':>7}")
        ni = ", ".join(f"{n} (± {r:.0%})" for n, r in fit.not_identified.items())
        print(head + "  ".join(errs) + f"   {fit.residual:8.2%}  {ni}"
              f"  [{time.perf_counter() - t0:.2f} s]")
    print(f"largest error of an identified parameter: {worst:.1%}; cases refused: {refused} of "
          f"{len(TRACKS) * len(SCALES) ** 2} (parameters: {', '.join(FITTABLE[:4])})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
