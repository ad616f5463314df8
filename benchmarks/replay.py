"""Replay speed, DSP-stage cost against a numpy FFT floor, and memory vs run length.

Prints:
- the end-to-end replay speed of a simulated N-minute, 4-channel, 25.6 kHz run
  (read, decode, geometry, analysis, .rrd and report written) as a ratio to real time
  (target >= 60x on one core: the replay process is pinned to one CPU);
- the DSP stage alone (the geometry filter over the same samples) against one
  whole-record ``numpy.fft.rfft`` of the same data (target <= 3x);
- with ``--stages``, where the time goes: the replay once more in this process with the
  stages timed (reading + decoding, geometry filter, odometry, resampling, analysis,
  Rerun sink), and what the chain takes without the analysis (the speed a faster
  analysis alone could reach);
- with ``--memory``, the peak resident memory of replaying a 10- and a 60-minute run
  (target: within 10 %, and under 1 GB);
- with ``--wheels-ab``, what taking each wheel's profile out costs (as ``--resampling-ab``,
  with the wheel stage on and off; target <= 1.10);
- with ``--supports-ab``, what inverting the discrete supports' bay mean costs against the
  continuous double beam (as ``--resampling-ab``; target <= 1.10);
- with ``--resampling-ab``, what the band-limited time → distance resampling costs: the
  whole replay (reading, decoding, geometry, analysis, .rrd and report) in this process,
  alternately with linear interpolation and with the windowed sinc (``--rounds``, 3),
  timed in CPU seconds of the process (robust against other load on the machine); the
  ratio of the best of each (target <= 1.10).

Runs are made by the firmware simulator's linear tier (``firmware_sim``) in a temporary
folder. Usage: ``python benchmarks/replay.py [--minutes 10] [--runs 2] [--stages] [--memory]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

SCENARIO = """
[vehicle]
name = "bench"
wheel_diameter_m = 0.92
tacho_pulses_per_rev = 1024
unsprung_mass_kg = 350.0
static_wheel_load_n = 73550.0
axle_spacing_m = 2.5
[daq]
sample_rate_hz = 25600
[[channel]]
index = 0
rail = "left"
axle = 1
[[channel]]
index = 1
rail = "right"
axle = 1
[[channel]]
index = 2
rail = "left"
axle = 2
[[channel]]
index = 3
rail = "right"
axle = 2
[track]
model = "seed-ballasted"
[run]
start_chainage_m = 0.0
direction = "increasing"
[sim]
seed = 1
duration_s = {duration}
start_time = 2024-06-03T09:00:00Z
[speed]
initial_kmh = 80.0
[[speed.segment]]
kind = "cruise"
duration_s = {duration}
[rail.left.roughness]
spectrum = "iso3095"
offset_db = -10.0
[rail.right.roughness]
spectrum = "iso3095"
offset_db = -10.0
[[rail.left.corrugation]]
start_m = 2000.0
end_m = 2400.0
wavelength_m = 0.06
ptp_m = 40e-6
[sensor]
noise_rms_ms2 = 0.05
"""


def make_run(folder: Path, minutes: float) -> Path:
    from firmware_sim.run import record
    from firmware_sim.scenario import parse_scenario

    text = SCENARIO.format(duration=minutes * 60.0)
    sc = parse_scenario(text, where="benchmark")
    path = folder / f"bench-{minutes:g}min.mcap"
    t0 = time.perf_counter()
    record(sc, path, physics="linear")
    print(f"simulated {minutes:g} min (linear tier) in {time.perf_counter() - t0:.1f} s "
          f"-> {path.stat().st_size / 1e6:.0f} MB")
    return path


def replay(path: Path, folder: Path) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of ``corrmeas replay`` in a fresh process."""
    env = dict(os.environ, RERUN_ANALYTICS="off", HOME=str(folder))
    # one core (the target's terms: the SDK's writer thread must not borrow a second
    # one); the peak RSS is the child's own VmHWM (ru_maxrss would carry the parent's
    # high-water mark across fork/exec on Linux)
    cmd = [sys.executable, "-c",
           "import os, sys, time; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))});"
           " from corrmeas.cli import main; t = time.perf_counter();"
           " rc = main(sys.argv[1:]); print('WALL', time.perf_counter() - t);"
           " hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0];"
           " print('RSS', hwm.split()[1]); sys.exit(rc)",
           "replay", str(path), "--no-progress", "--overwrite", "--rrd",
           str(path.with_suffix(".rrd")),
           "--report", str(path.with_suffix(".json"))]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=folder, check=True)
    wall = float(next(line.split()[1] for line in out.stdout.splitlines()
                      if line.startswith("WALL")))
    rss = float(next(line.split()[1] for line in out.stdout.splitlines()
                     if line.startswith("RSS"))) / 1024.0
    return wall, rss


def dsp_floor(path: Path) -> None:
    """The geometry filter alone vs one whole-record rfft of the same samples."""
    from corrmeas.config import parse_config
    from corrmeas.dsp.fir import StreamingFIR
    from corrmeas.dsp.geometry import GeometryFilterDesign, design_geometry_fir, geometry_transfer
    from corrmeas.protocol import dbc
    from corrmeas.protocol.logformat import read_run

    run = read_run(path)
    cfg = parse_config(run.info.config_toml)
    chans: dict[int, list[np.ndarray]] = {}
    for batch in run:
        for ch in range(4):
            sel = batch["arbitration_id"] == dbc.ABA_IDS[ch]
            if sel.any():
                chans.setdefault(ch, []).append(
                    dbc.decode_aba(np.ascontiguousarray(batch["data"][sel])).samples.ravel())
    data = [np.concatenate(v) for v in chans.values()]
    n = sum(d.size for d in data)
    design = GeometryFilterDesign(cfg.daq.sample_rate_hz)
    taps = design_geometry_fir(
        geometry_transfer(cfg.track.default.double, cfg.vehicle.unsprung_mass_kg,
                          cfg.vehicle.k_hertz), design)
    t0 = time.perf_counter()
    for d in data:
        f = StreamingFIR(taps)
        for i in range(0, d.size, 1 << 18):
            f.push(d[i : i + (1 << 18)])
    t_dsp = time.perf_counter() - t0
    import scipy.fft

    t0 = time.perf_counter()
    for d in data:  # the floor: one whole-record FFT (at a fast length) per channel
        np.fft.rfft(d, n=scipy.fft.next_fast_len(d.size, real=True))
    t_fft = time.perf_counter() - t0
    print(f"DSP stage (geometry FIR, {design.taps} taps, overlap-save) over {n / 1e6:.1f} M "
          f"samples: {t_dsp:.2f} s; one whole-record numpy rfft per channel: {t_fft:.2f} s; "
          f"ratio {t_dsp / t_fft:.2f}x (target <= 3x)")


def stages(path: Path, folder: Path, fresh_wall: float | None = None) -> None:
    """Replay in this process with the main stages timed (wall s, shares of the total);
    with ``fresh_wall`` (the best fresh-process replay) also what the fresh process spends
    beyond it (imports, the recording's set-up)."""
    import collections

    import scipy.fft

    import corrmeas.analysis.analyzer as an
    import corrmeas.decode.frames as fr
    import corrmeas.dsp.distance as dist
    import corrmeas.dsp.fir as fir
    import corrmeas.pipeline as pl
    import corrmeas.session as se
    from corrmeas.cli import main as cli_main

    spent: dict[str, float] = collections.defaultdict(float)
    in_fft: dict[str, float] = collections.defaultdict(float)  # transforms, by stage
    stack: list[str] = []

    def timed(owner: object, name: str, key: str) -> None:
        f = getattr(owner, name)

        def g(*a: object, **k: object) -> object:
            t = time.perf_counter()
            stack.append(key)
            try:
                return f(*a, **k)
            finally:
                stack.pop()
                if not stack or stack[-1] != key:  # not a nested call of the same stage
                    spent[key] += time.perf_counter() - t

        setattr(owner, name, g)

    originals = {name: getattr(scipy.fft, name) for name in ("rfft", "irfft")}

    def transform(name: str) -> None:  # the chain calls scipy.fft.rfft / irfft by name
        f = originals[name]

        def g(*a: object, **k: object) -> object:
            t = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                in_fft[stack[-1] if stack else "rest"] += time.perf_counter() - t

        setattr(scipy.fft, name, g)

    timed(fr.FrameDecoder, "push", "decoding")
    timed(fir.StreamingFIR, "push", "geometry filter (FIR)")
    timed(dist.OdometerTracker, "positions_range", "odometry (positions)")
    timed(pl, "resample_bandlimited", "resampling to 1 mm")
    timed(an.Analyzer, "push", "analysis")
    timed(an.Analyzer, "finish", "analysis")
    timed(se.Session, "_sink", "sinks (Rerun, profile)")
    for name in originals:
        transform(name)
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as the target
    t0 = time.perf_counter()
    cli_main(["replay", str(path), "--no-progress", "--overwrite", "--rrd",
              str(folder / "stages.rrd"),
              "--report", str(folder / "stages.json")])
    total = time.perf_counter() - t0
    # _sink includes nothing of the others; analysis and the FIR run inside Pipeline.push
    for name, f in originals.items():  # put scipy.fft back as it was
        setattr(scipy.fft, name, f)
    for key, sec in sorted(spent.items(), key=lambda kv: -kv[1]):
        of_fft = f"  (FFTs {in_fft[key]:.1f} s)" if in_fft.get(key) else ""
        print(f"  {key:28s} {sec:6.1f} s  {sec / total:6.1%}{of_fft}")
    rest = total - sum(spent.values())
    print(f"  {'reading, chain glue, rest':28s} {rest:6.1f} s  {rest / total:6.1%}")
    print(f"  {'total (in-process)':28s} {total:6.1f} s  -> {path_minutes(path) * 60 / total:.1f}x "
          "real time")
    others = total - spent["analysis"]
    print(f"  {'all but the analysis':28s} {others:6.1f} s  -> "
          f"{path_minutes(path) * 60 / others:.1f}x real time (the ceiling of a faster analysis)")
    ffts = sum(in_fft.values())
    print(f"  {'FFTs (pocketfft) in all':28s} {ffts:6.1f} s  {ffts / total:6.1%}  (the analysis "
          f"alone needs {in_fft['analysis']:.1f} s of them; 60x real time leaves the analysis "
          f"{path_minutes(path) - others:.1f} s in all)")
    if fresh_wall is not None:
        print(f"  {'fresh process beyond this':28s} {fresh_wall - total:6.1f} s  (imports, "
              "set-up; the in-process run has them already, and a warm page cache)")


def settings_ab(path: Path, folder: Path, variants: dict[str, Any], rounds: int = 3) -> dict[
        str, list[float]]:
    """The replay in-process with each of two ``PipelineSettings``, alternately: the CPU
    seconds of each round (robust against other load on the machine)."""
    from corrmeas.offline import DEFAULT_BATCH_FRAMES, _coalesce, configuration
    from corrmeas.session import Outputs, Session
    from corrmeas.sinks.rerun_sink import RerunTarget
    from corrmeas.sources.files import open_recording

    os.environ.setdefault("RERUN_ANALYTICS", "off")
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    cpu: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, settings in variants.items():
            rec = open_recording(path)
            cfg = configuration(rec, None)
            outputs = Outputs(rerun=RerunTarget(rrd=folder / f"ab-{name}.rrd"),
                              report=folder / f"ab-{name}.json")
            t0 = time.process_time()
            session = Session(cfg, outputs, source=str(path), settings=settings)
            for batch in _coalesce(rec.batches(), DEFAULT_BATCH_FRAMES):
                session.feed(batch)
            session.close()
            cpu[name].append(time.process_time() - t0)
    return cpu


def _ab_line(what: str, cpu: dict[str, list[float]], base: str, new: str, target: float) -> str:
    b, n = min(cpu[base]), min(cpu[new])
    median = float(np.median(cpu[new]) / np.median(cpu[base]))
    runs = "; ".join(f"{k}: " + ", ".join(f"{x:.1f}" for x in v) for k, v in cpu.items())
    return (f"replay CPU time, {what}: {n:.1f} s vs {b:.1f} s -> ratio {n / b:.3f} of the "
            f"best, {median:.3f} of the medians (target <= {target:.2f}; runs {runs} s)")


def resampling_ab(path: Path, folder: Path, rounds: int = 3) -> None:
    """The replay with linear and with windowed-sinc resampling, alternately."""
    from corrmeas.pipeline import PipelineSettings

    cpu = settings_ab(path, folder, {"linear": PipelineSettings(resampling="linear"),
                                     "sinc": PipelineSettings(resampling="sinc")}, rounds)
    print(_ab_line("windowed sinc vs linear resampling", cpu, "linear", "sinc", 1.10))


def wheels_ab(path: Path, folder: Path, rounds: int = 3) -> None:
    """The replay with and without the wheels taken out, alternately."""
    import dataclasses

    from corrmeas.pipeline import PipelineSettings

    on = PipelineSettings()
    off = dataclasses.replace(on, wheels=dataclasses.replace(on.wheels, enabled=False))
    cpu = settings_ab(path, folder, {"without": off, "with": on}, rounds)
    print(_ab_line("the wheels taken out vs not", cpu, "without", "with", 1.10))


def supports_ab(path: Path, folder: Path, rounds: int = 3) -> None:
    """The replay inverting the continuous double beam and the discrete supports' bay mean,
    alternately (the bay mean's table is computed anew in every round, as in a fresh
    process)."""
    from corrmeas.dynamics import discrete
    from corrmeas.pipeline import PipelineSettings

    class _Fresh(dict):  # type: ignore[type-arg]
        def __contains__(self, key: object) -> bool:
            return False  # every Session computes its table, as a fresh process would

    discrete._TABLES = _Fresh()  # type: ignore[assignment]
    cpu = settings_ab(path, folder, {"continuous": PipelineSettings(supports="continuous"),
                                     "discrete": PipelineSettings(supports="discrete")}, rounds)
    print(_ab_line("discrete supports vs continuous beam", cpu, "continuous", "discrete", 1.10))


def path_minutes(path: Path) -> float:
    return float(path.stem.split("-")[1].removesuffix("min"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--memory", action="store_true", help="also compare 10 vs 60 minutes")
    ap.add_argument("--stages", action="store_true", help="also time the stages")
    ap.add_argument("--resampling-ab", action="store_true",
                    help="only the cost of the band-limited resampling (CPU time, in-process)")
    ap.add_argument("--wheels-ab", action="store_true",
                    help="only the cost of taking the wheels out (CPU time, in-process)")
    ap.add_argument("--supports-ab", action="store_true",
                    help="only the cost of inverting the discrete supports (CPU time)")
    ap.add_argument("--rounds", type=int, default=3, help="--*-ab: rounds of each")
    ap.add_argument("--runs", type=int, default=2,
                    help="replays timed, each in a fresh process (the best is the figure)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = make_run(folder, args.minutes)
        if args.resampling_ab:
            resampling_ab(path, folder, args.rounds)
            return
        if args.wheels_ab:
            wheels_ab(path, folder, args.rounds)
            return
        if args.supports_ab:
            supports_ab(path, folder, args.rounds)
            return
        # several fresh processes: the first, right after the simulation wrote the run,
        # has measured up to 20 % slower than the next ones on this machine
        runs = [replay(path, folder) for _ in range(max(1, args.runs))]
        wall, rss = min(r[0] for r in runs), max(r[1] for r in runs)
        ratio = args.minutes * 60.0 / wall
        walls = ", ".join(f"{r[0]:.1f}" for r in runs)
        rrd_mb = path.with_suffix(".rrd").stat().st_size / 1e6
        print(f"replay of {args.minutes:g} min, 4 ch x 25.6 kHz: {wall:.1f} s wall (best of "
              f"runs {walls} s) -> {ratio:.1f}x real time (target >= 60x); peak RSS "
              f"{rss:.0f} MB; .rrd {rrd_mb:.0f} MB ({rrd_mb / args.minutes:.1f} MB per minute)")
        dsp_floor(path)
        if args.stages:
            stages(path, folder, wall)
        if args.memory:
            rss_by_len = {args.minutes: rss}
            long = make_run(folder, 60.0)
            path.unlink()
            wall60, rss60 = replay(long, folder)
            rss_by_len[60.0] = rss60
            print(f"replay of 60 min: {wall60:.1f} s wall ({3600 / wall60:.1f}x real time), "
                  f"peak RSS {rss60:.0f} MB vs {rss:.0f} MB for {args.minutes:g} min: "
                  f"{(rss60 / rss - 1) * 100:+.1f} % (target within 10 %, < 1024 MB)")


if __name__ == "__main__":
    main()
