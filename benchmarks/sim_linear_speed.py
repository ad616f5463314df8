"""Speed of the simulator's linear tier: 4 channels at 25.6 kHz, the whole DAQ chain.

Target: at least 50× real time for 4 channels at 25.6 kHz — geometry
(features and roughness), the linear tier's streaming FIR, anti-alias filter, noise,
ADC and the encoding of every CAN FD frame, on one process. The MCAP writing is
timed separately (``--mcap``).

Run: ``python3 benchmarks/sim_linear_speed.py [--scenario NAME|FILE] [--seconds 60]
[--oversample 1] [--mcap]``; default scenario ``tram-urban`` (4 channels, ballasted
track with paved-in and embedded-rail sections: three track models, the slowest
case) and ``mainline-fast`` with four channels.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tomllib
from pathlib import Path

from firmware_sim import _toml
from firmware_sim.run import Simulation, record
from firmware_sim.scenario import example, list_examples, parse_scenario

TARGET = 50.0

def _scenario_text(name: str, seconds: float, oversample: int) -> str:
    path = Path(name)
    text = path.read_text() if path.is_file() else example(name).read_text()
    data = tomllib.loads(text)
    sim = data["sim"]
    sim.pop("length_m", None)
    sim["duration_s"] = seconds  # the final speed is held after the segments
    sim["oversample"] = oversample
    channels = data["channel"]
    if len(channels) == 2:  # two axles: four channels
        channels += [{**c, "index": c["index"] + 2, "axle": c.get("axle", 1) + 1}
                     for c in channels]
        sens = data.get("sensor", {}).get("sensitivity_error")
        if isinstance(sens, list):
            data["sensor"]["sensitivity_error"] = sens * 2
    return _toml.dumps(data)


def bench(name: str, seconds: float, oversample: int, mcap: bool) -> float:
    text = _scenario_text(name, seconds, oversample)
    sc = parse_scenario(text, where=name)
    n_ch = len(sc.config.channels)
    t0, c0 = time.perf_counter(), time.process_time()
    sim = Simulation(sc, "linear")
    t_setup = time.perf_counter() - t0
    frames = 0
    for block in sim.blocks():
        frames += block.frames.size
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    simulated = sc.n_samples / sc.fs_hz
    ratio = simulated / wall
    print(f"{name}: {n_ch} ch at {sc.fs_hz:g} Hz, oversample {oversample}, "
          f"{len(sim.world.models)} track models, {simulated:.1f} s simulated, {frames} frames")
    print(f"  {wall:.2f} s wall (setup {t_setup:.2f} s): {ratio:.1f}x real time "
          f"(target {TARGET:g}x) {'OK' if ratio >= TARGET else 'SLOW'}; "
          f"CPU {cpu:.2f} s = {simulated / cpu:.1f}x (machine load excluded)")
    if mcap:
        with tempfile.TemporaryDirectory() as tmp:
            res = record(sc, Path(tmp) / "run.mcap", physics="linear")
            print(f"  with MCAP writing: {res.realtime_ratio:.1f}x real time")
    return ratio


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append",
                    help=f"example ({', '.join(list_examples())}) or file; repeatable")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated duration (60)")
    ap.add_argument("--oversample", type=int, default=1, choices=(1, 2, 4))
    ap.add_argument("--mcap", action="store_true", help="also time writing the MCAP file")
    args = ap.parse_args()
    for name in args.scenario or ["tram-urban", "mainline-fast"]:
        bench(name, args.seconds, args.oversample, args.mcap)


if __name__ == "__main__":
    main()
