"""Speed of the simulator's physics tier: 4 wheels × 10 s at 25.6 kHz on one core.

Target: at least 10 s of 4-channel 25.6 kHz data per minute of one core,
i.e. 4 × 256 000 output samples in ≤ 60 s. Each wheel is simulated independently
(one per channel), sequentially in this process.

Run: ``python3 benchmarks/sim_speed.py [--seconds 10] [--substeps 2] [--track seed-ballasted]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from corrmeas.dynamics.hertz import STANDARD_GRAVITY, hertz_constant
from corrmeas.dynamics.presets import load_track
from firmware_sim.physics import _kernel
from firmware_sim.physics.interaction import simulate
from firmware_sim.physics.track import DiscreteTrack

TARGET_SIM_S_PER_MIN = 10.0  # simulated seconds of 4-channel data per minute of CPU


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated duration per wheel")
    ap.add_argument("--substeps", type=int, default=2)
    ap.add_argument("--track", default="seed-ballasted")
    ap.add_argument("--fs", type=float, default=25600.0)
    ap.add_argument("--wheels", type=int, default=4)
    ap.add_argument("--no-jit", action="store_true", help="time the numpy fallback kernel")
    args = ap.parse_args()
    jit = _kernel.HAVE_NUMBA and not args.no_jit
    if not jit:
        _kernel.get_run = lambda: _kernel._run_np

    tm = load_track(args.track)
    t0 = time.perf_counter()
    track = DiscreteTrack.from_track_model(tm)
    t_build = time.perf_counter() - t0
    C_H = hertz_constant(1.0, "new")
    Q = 7500.0 * STANDARD_GRAVITY
    M_w = 350.0

    rng = np.random.default_rng(1)

    def speed(t: np.ndarray) -> np.ndarray:
        return 20.0 + 5.0 * np.sin(2.0 * np.pi * t / 7.0)

    length = 25.0 * args.seconds + 10.0
    x = np.arange(0.0, length, 0.001)
    geoms = []
    for _ in range(args.wheels):
        # corrugation 30–80 mm plus a weld dip every 25 m, tens of µm
        y = 20e-6 * np.sin(2 * np.pi * x / 0.05 + rng.uniform(0, 6.3))
        y += 10e-6 * np.sin(2 * np.pi * x / 0.08 + rng.uniform(0, 6.3))
        y -= 0.2e-3 * np.exp(-(((x % 25.0) - 12.5) / 0.05) ** 2)
        geoms.append(y)

    t0 = time.perf_counter()  # JIT compilation (cached on disk after the first run)
    simulate(track, x, geoms[0], 20.0, M_w, C_H, Q, args.fs, duration_s=0.001)
    t_warm = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_samples = 0
    for i, y in enumerate(geoms):
        r = simulate(
            track, x, y, speed, M_w, C_H, Q, args.fs,
            duration_s=args.seconds, substeps=args.substeps, support_offset_m=0.17 * i,
        )
        n_samples += r.n_samples
        assert np.all(np.isfinite(r.accel_ms2))
    wall = time.perf_counter() - t0

    per_channel_rt = args.seconds * args.wheels / wall  # channel-seconds per second
    data_s_per_min = 60.0 * args.seconds / wall * args.wheels / 4.0  # 4-channel seconds per min
    print(f"track {track.name}: {track.n_bays} bays, {track.basis.n_modes} complex modes, "
          f"built in {t_build * 1e3:.1f} ms; JIT warm-up {t_warm:.2f} s; "
          f"numba {'on' if jit else 'OFF (numpy fallback)'}")
    print(f"{args.wheels} wheels x {args.seconds:g} s at {args.fs:g} Hz, {args.substeps} substeps: "
          f"{n_samples} samples in {wall:.2f} s")
    print(f"real-time ratio per channel: {per_channel_rt:.2f}x "
          f"({n_samples / wall / 1e3:.0f} k samples/s)")
    print(f"4-channel data per CPU minute: {data_s_per_min:.1f} s "
          f"= {data_s_per_min / TARGET_SIM_S_PER_MIN:.2f}x the 10 s/min target")


if __name__ == "__main__":
    main()
