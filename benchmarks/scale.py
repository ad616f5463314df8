"""A fleet's runs on a Dask LocalCluster against one after another; a second pass; output sizes.

Prints, as ratios measured in this one run (with the machine's load beside them, since a
shared machine slows either side unevenly):

- a batch of ``--runs`` runs (copies of the shipped ``logs/tram-urban.mcap`` and
  ``logs/mainline-fast.mcap``, alternately) one after another in this process (the same
  work as a task: replay, report, table rows, done mark) against ``corrmeas batch`` on a
  LocalCluster of ``--workers`` processes (cluster start included); target >= 1.8x with 2;
- a second pass over the same batch (every run finished: skipped after hashing its input,
  no cluster started) as a share of the first pass's time; target <= 5 %;
- the output size per hour of run for each choice (report always; ``--profile``;
  ``--rrd``), from one run written with all three.

- with ``--batch-minutes MIN``: the batch is ``--runs`` simulated 4-channel runs of MIN
  minutes (made once into ``--cache`` and kept); the workers' threads and BLAS settings,
  the CPU per task one after another and on the cluster, and the same tasks on plain
  processes (no Dask) at the same moment, to tell Dask's overhead from the machine's;

- with ``--one-run``: one ``--minutes`` run (10; ``benchmarks/replay.py``'s 4-channel
  scenario, or ``--run``) replayed serially and with ``--workers`` (report and ``.rrd``
  both ways): the ratio (target >= 1.8x with 2), each segment's lead-in and lead-out share
  of its worker's time, whether it was done again, its worker's peak RSS, the serial
  fraction (the split's time outside the workers, the workers' start included), and the
  speed-up projected for 8 and 16 idle workers: by the old formula (Amdahl, this run's
  segments for every N) and by run length (10 min, 1 h, 4 h, each cut as
  ``replay --workers N`` cuts it).

Usage: ``python benchmarks/scale.py [--runs 6] [--workers 2] [--run RUN.mcap ...]`` (about a
minute on the shipped logs); ``python benchmarks/scale.py --one-run [--minutes 10]``
(simulating the run takes a minute or two, the two replays a minute or two more).
The shipped runs are short (about 1.5 s of CPU each), so the
cluster's fixed cost (its start and the imports on each worker, some seconds) weighs on the
ratio; ``--run`` takes longer runs (e.g. made by ``benchmarks/replay.py``'s scenario).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
LOGS = ("tram-urban", "mainline-fast")


def load() -> str:
    """The 1-minute load average and the cores, for the record beside each ratio."""
    return f"load {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def autogroup() -> str:
    """Whether the kernel shares the CPU by session (autogroup): then the processes of one
    batch share one session's slice of a busy machine, however many they are."""
    try:
        on = Path("/proc/sys/kernel/sched_autogroup_enabled").read_text().strip() == "1"
    except OSError:
        return "scheduler autogroup unknown"
    return "CPU shared by session (sched_autogroup on)" if on else "sched_autogroup off"


def make_runs(folder: Path, n: int, sources: list[Path]) -> list[Path]:
    runs = []
    for i in range(n):
        src = sources[i % len(sources)]
        dst = folder / f"run{i:02d}.mcap"
        shutil.copyfile(src, dst)
        runs.append(dst)
    return runs


def batch_cli(runs: list[Path], out: Path, *extra: str) -> float:
    """Seconds of ``corrmeas batch RUNS --out OUT EXTRA`` in this process."""
    from corrmeas.cli import main

    t = time.perf_counter()
    code = main(["batch", *map(str, runs), "--out", str(out), "--no-progress", *extra])
    dt = time.perf_counter() - t
    if code != 0:
        sys.exit(f"batch exited {code}")
    return dt


def _worker_setup() -> tuple[str, ...]:
    """What a worker process runs with: its BLAS/OpenMP thread settings, the threads it
    has (Dask's and the libraries')."""
    import threading

    env = tuple(f"{k}={os.environ.get(k, '-')}" for k in
                ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"))
    return (*env, f"threads={threading.active_count()}",
            f"os threads={len(os.listdir('/proc/self/task'))}")


def on_cluster(runs: list[Path], out: Path, workers: int
               ) -> tuple[float, float, float, list[float]]:
    """Seconds to start a LocalCluster, to import the chain on its workers, and to process
    the runs on it (what ``corrmeas batch --workers N`` does, in three parts), and the CPU
    seconds of each task."""
    from corrmeas.runs import batch

    tasks = batch.plan(runs, out, None, rrd=False, profile=False)
    t0 = time.perf_counter()
    with batch.dask_client(workers, None, None) as client:
        t1 = time.perf_counter()
        client.run(lambda: __import__("corrmeas.offline"))
        t2 = time.perf_counter()
        setup = client.run(_worker_setup)
        print(f"workers: {client.nthreads()} (Dask threads each); "
              + "; ".join(" ".join(v) for v in setup.values()))
        todo, summary = batch.pending(tasks)
        results: list[dict[str, float]] = []
        batch.run_batch(todo, client, summary, on_done=results.append)
        t3 = time.perf_counter()
    if not summary.complete or len(summary.processed) != len(runs):
        sys.exit("\n".join(summary.lines()))
    return t1 - t0, t2 - t1, t3 - t2, [r["cpu_s"] for r in results]


def serial(runs: list[Path], out: Path) -> tuple[float, list[float]]:
    """Wall seconds of the same tasks one after another in this process (no Dask), and
    each task's CPU seconds."""
    import corrmeas.offline  # noqa: F401  (imported before the clock, as on a warm worker)
    from corrmeas.runs import batch

    tasks = batch.plan(runs, out, None, rrd=False, profile=False)
    t = time.perf_counter()
    cpus = []
    for task in tasks:
        r = batch.process_run(task)
        if r["status"] != "ok":
            sys.exit(f"{task.run_id}: {r['status']} {r['message']}")
        cpus.append(r["cpu_s"])
    return time.perf_counter() - t, cpus


def _warm() -> None:
    import corrmeas.offline  # noqa: F401


def plain_processes(runs: list[Path], out: Path, workers: int) -> tuple[float, list[float]]:
    """The same tasks on ``workers`` plain processes at once (a standard-library pool, no
    Dask; imported before the clock): what two processes sharing this machine cost
    without a scheduler, to tell Dask's overhead from the machine's."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from corrmeas.runs import batch

    tasks = batch.plan(runs, out, None, rrd=False, profile=False)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        list(pool.map(_warm_wait, range(workers)))
        t = time.perf_counter()
        results = list(pool.map(batch.process_run, tasks))
        dt = time.perf_counter() - t
    return dt, [r["cpu_s"] for r in results]


def _warm_wait(_: int) -> None:
    _warm()
    time.sleep(0.5)  # (every worker gets one: all are warm)


def long_runs(cache: Path, n: int, minutes: float) -> list[Path]:
    """``n`` simulated runs of ``minutes`` (the 4-channel scenario of
    ``benchmarks/replay.py``), made once into ``cache`` and kept there (the same run,
    copied: the batch hashes each input and treats them as ``n`` runs)."""
    cache.mkdir(parents=True, exist_ok=True)
    one = cache / f"bench-{minutes:g}min.mcap"
    if not one.exists():
        made = bench_run(cache, minutes)
        assert made == one, made
    runs = []
    for i in range(n):
        dst = cache / f"long{i:02d}-{minutes:g}min.mcap"
        if not dst.exists() or dst.stat().st_size != one.stat().st_size:
            shutil.copyfile(one, dst)
        runs.append(dst)
    return runs


def sizes(run: Path, out: Path) -> None:
    """Output size per hour of run, for each output, from one run with all of them."""
    from corrmeas.offline import configuration
    from corrmeas.runs import batch
    from corrmeas.sources.files import open_recording

    (task,) = batch.plan([run], out, None, rrd=True, profile=True)
    batch.process_run(task)
    rec = open_recording(run)
    hours = (rec.duration_s or float("nan")) / 3600.0
    channels = len(configuration(rec, None).channels)
    folder = out / task.run_id
    table = sum(p.stat().st_size for p in (out / "findings").rglob("*.parquet"))
    print(f"\noutput per hour of run ({run.name}: {hours * 60:.1f} min, {channels} channels):")
    print("| output | MB per hour of run |\n| --- | ---: |")
    for name, size in (("report (always)", (folder / batch.REPORT).stat().st_size),
                       ("fleet table rows (always)", table),
                       ("--profile", (folder / batch.PROFILE).stat().st_size),
                       ("--rrd", (folder / batch.RRD).stat().st_size)):
        print(f"| {name} | {size / 1e6 / hours:.1f} |")


def bench_run(folder: Path, minutes: float) -> Path:
    """The 4-channel run of ``benchmarks/replay.py`` (its scenario, the linear tier)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_replay", REPO / "benchmarks" / "replay.py")
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return Path(mod.make_run(folder, minutes))


def one_run(run: Path, out: Path, workers: int, segment_s: float | None,
            no_rrd: bool = False, rounds: int = 1) -> None:
    """One run serially against ``--workers N`` (report and .rrd written, as ``corrmeas
    replay`` does; the report only with ``no_rrd``): the ratio, each segment's lead-in and
    lead-out share, the serial fraction, and the speed-up they project for 8 and 16
    workers. With ``rounds`` > 1 the two alternate that many times (a shared machine's
    speed drifts: the same serial replay's CPU time varies by 20-30 % from one minute to
    the next) and each pair's ratio is printed; the tables below are the last pair's."""
    from corrmeas.offline import configuration, replay
    from corrmeas.parallel import MERGES, peak_rss_mb, replay_split
    from corrmeas.session import Outputs
    from corrmeas.sinks.rerun_sink import RerunTarget
    from corrmeas.sources.files import open_recording

    out.mkdir()
    rec = open_recording(run)
    cfg = configuration(rec, None)
    pairs: list[tuple[float, float, str, str]] = []
    for k in range(rounds):
        before = load()
        t, cpu = time.perf_counter(), time.process_time()
        replay(run, report=out / f"serial{k}.json",
               rerun=None if no_rrd else RerunTarget(rrd=out / f"serial{k}.rrd"))
        t_serial, cpu_serial = time.perf_counter() - t, time.process_time() - cpu
        mid = load()
        outputs = Outputs(rerun=None if no_rrd else RerunTarget(rrd=out / f"split{k}.rrd"),
                          report=out / f"split{k}.json")
        t = time.perf_counter()
        r = replay_split(rec, cfg, outputs, workers=workers, segment_s=segment_s,
                         batch_frames=16384)
        t_split = time.perf_counter() - t
        pairs.append((t_serial, t_split, before, mid))
    after = load()
    if rounds > 1:
        ratios = sorted(a / b for a, b, _, _ in pairs)
        print(f"\n{rounds} rounds, serial replay then --workers {workers}, each pair's ratio:")
        print("| round | serial s | --workers s | ratio | machine before |\n"
              "| ---: | ---: | ---: | ---: | --- |")
        for k, (a, b, m0, _) in enumerate(pairs):
            print(f"| {k + 1} | {a:.1f} | {b:.1f} | {a / b:.2f}x | {m0} |")
        print(f"median of the pairs' ratios {ratios[len(ratios) // 2]:.2f}x (target >= 1.8x), "
              f"range {ratios[0]:.2f}-{ratios[-1]:.2f}x; best serial / best split "
              f"{min(p[0] for p in pairs) / min(p[1] for p in pairs):.2f}x")
    before, mid = pairs[-1][2], pairs[-1][3]
    segs = r.segments
    wall = sum(s.wall_s for s in segs)
    lead = sum(s.lead_wall_s for s in segs)
    tail = sum(s.out_wall_s for s in segs)
    own = 1.0 - (lead + tail) / wall  # the share of the workers' time spent on what they own
    serial_frac = r.serial_s / t_split
    print(f"\none run ({run.name}, {(rec.duration_s or 0) / 60:.1f} min, {len(cfg.channels)} "
          f"channels), {len(segs)} segments of about {(rec.duration_s or 0) / len(segs):.0f} s, "
          f"{autogroup()}:")
    print("| | s | ratio | machine |\n| --- | ---: | ---: | --- |")
    print(f"| serial replay | {t_serial:.1f} (CPU {cpu_serial:.1f}) | 1.00 | {before} |")
    print(f"| --workers {workers} | {t_split:.1f} | {t_serial / t_split:.2f}x faster "
          f"(target >= 1.8x) | {mid} |")
    print(f"| of which outside the workers (latch pass, the last merge, close, file merges) | "
          f"{r.serial_s:.1f} | serial fraction {serial_frac:.1%} | {after} |")
    print("| of which: " + ", ".join(f"{k} {v:.1f} s" for k, v in r.phases_s.items()
                                     if k != MERGES)
          + f" (workers started by {r.start_method}); the parent merged the segments' results "
          f"in {r.phases_s.get(MERGES, 0.0):.1f} s in all | | | |")
    print("\n| segment | wall s | CPU s | lead-in | lead-out | redone | worker | "
          "worker peak RSS MB |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for s in segs:
        print(f"| {s.index} | {s.wall_s:.1f} | {s.cpu_s:.1f} | {s.lead_wall_s / s.wall_s:.0%} | "
              f"{s.out_wall_s / s.wall_s:.0%} | {s.retries} | {s.pid} | {s.peak_rss_mb:.0f} |")
    peaks: dict[int, float] = {}
    for s in segs:
        peaks[s.pid] = max(peaks.get(s.pid, 0.0), s.peak_rss_mb)
    print(f"peak RSS per worker process: {', '.join(f'{v:.0f}' for v in peaks.values())} MB "
          f"(the parent's: {peak_rss_mb():.0f} MB, after the serial replay too)")
    # Amdahl with the lead overhead: the serial part stays, the parallel part is the
    # serial replay's work less that, made 1/own longer and shared by N workers. "own" from
    # the workers' wall time before/after their segment; or, less sensitive to a loaded
    # machine, the serial replay's CPU over the workers' CPU
    f = min(r.serial_s / t_serial, 1.0)
    cpu_own = cpu_serial / sum(s.cpu_s for s in segs)
    print(f"\nserial fraction {f:.1%} of the serial replay; the workers spend {own:.0%} of "
          f"their wall time on what they own; the serial replay's CPU is {cpu_own:.0%} of "
          "theirs")
    print("| workers | projected speed-up (lead shares) | (CPU ratio) |\n| ---: | ---: | ---: |")
    for n in (2, 8, 16):
        print(f"| {n} | {1.0 / (f + (1.0 - f) / (n * own)):.2f}x | "
              f"{1.0 / (f + (1.0 - f) / (n * cpu_own)):.2f}x |")
    print("(this formula keeps this run's segments and their lead shares for every N: it "
          "assumes a run long enough for N segments of this length at a time)")
    from corrmeas.segments import read_latches

    t = time.perf_counter()
    read_latches(run, cfg)
    latch = (time.perf_counter() - t) / float(rec.duration_s or 1.0)
    project(segs, t_serial, r.serial_s, float(rec.duration_s or 0.0), r.phases_s, latch)


def project(segs: list[Any], t_serial: float, serial_s: float, duration_s: float,
            phases: dict[str, float], latch: float) -> None:
    """The speed-up projected for N idle workers on runs of several lengths, each cut as
    ``replay --workers N`` cuts it (:func:`corrmeas.parallel.balanced`: segments of at
    most ``SEGMENT_S``, a multiple of N), from the split's own measurements alone (the
    serial replay ran at another moment of a shared machine's load): the owned work per
    second of run (taken as the serial replay's too: the same computation), the mean
    lead-in and lead-out per segment (s of a worker), the close, and the latch pass
    (``latch`` s per s of run in one process) shared by this process and the workers once
    they have started, at least the workers' start. A round of N segments takes one
    segment's time with a lead-in and a lead-out; the close and the file merges grow
    with the run (taken in proportion to it)."""
    from corrmeas.parallel import LATCH, SEGMENT_S, TAIL, balanced

    own = sum(s.wall_s - s.lead_wall_s - s.out_wall_s for s in segs) / duration_s
    ins = [s.lead_wall_s for s in segs if s.index > 0]
    outs = [s.out_wall_s for s in segs if s.index < len(segs) - 1]
    lead_in_s = sum(ins) / max(len(ins), 1)
    lead_out_s = sum(outs) / max(len(outs), 1)
    start = phases.get(LATCH, 0.0)  # (taken as the workers' start: it is at least that)
    # the last segment's merge after the workers are done: in proportion to its length
    tail = phases.get(TAIL, 0.0) / (duration_s / len(segs))
    # close, file merges: per s of run
    rest = max(serial_s - start - phases.get(TAIL, 0.0), 0.0) / duration_s
    print(f"\nprojection by run length: owned work {own:.4f} s per s of run (the serial "
          f"replay measured {t_serial / duration_s:.4f} at its moment), lead-in "
          f"{lead_in_s:.2f} s and lead-out {lead_out_s:.2f} s per segment, latch pass "
          f"{latch * 1e3:.2f} ms per s of run in one process, shared with the workers' "
          f"start ({start:.2f} s), the close and file merges {rest * 1e3:.2f} ms per s "
          f"of run, the last segment's merge {tail * 1e3:.2f} ms per s of it")
    print("| run | workers | segments | leads' share | projected speed-up |\n"
          "| --- | ---: | --- | ---: | ---: |")
    for minutes in (duration_s / 60.0, 60.0, 240.0):
        t_run = minutes * 60.0
        for n in (2, 8, 16):
            seg = balanced(t_run, SEGMENT_S, n)
            rounds = round(t_run / seg / n)
            one = seg * own + lead_in_s + lead_out_s
            lat = max(start, latch * t_run / (n + 1))
            speed = own * t_run / (lat + rest * t_run + rounds * one + tail * seg)
            print(f"| {minutes:.0f} min | {n} | {rounds * n} x {seg:.0f} s | "
                  f"{(lead_in_s + lead_out_s) / one:.1%} | {speed:.2f}x |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--run", action="append", type=Path, metavar="RUN.mcap",
                    help="copy these runs instead of the shipped logs (repeatable): longer "
                    "runs make the cluster's fixed start-up cost a smaller share")
    ap.add_argument("--one-run", action="store_true",
                    help="only the one-run case: a --minutes run serially vs --workers N")
    ap.add_argument("--minutes", type=float, default=10.0, help="the one run's length (10)")
    ap.add_argument("--segment-s", type=float, default=None,
                    help="segment length (default: replay's, at most 900 s)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="one run: alternate the serial replay and --workers N this many "
                    "times and print each pair's ratio (1)")
    ap.add_argument("--no-rrd", action="store_true",
                    help="one run: the report only (no Rerun recording either way)")
    ap.add_argument("--batch-minutes", type=float, default=None, metavar="MIN",
                    help="batch: --runs simulated runs of MIN minutes (4 channels) instead of "
                    "the shipped logs, made once and kept in --cache")
    ap.add_argument("--cache", type=Path,
                    default=Path(tempfile.gettempdir()) / "corrmeas-scale-runs",
                    help="where --batch-minutes keeps its runs between invocations")
    args = ap.parse_args()
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    if args.one_run:
        with tempfile.TemporaryDirectory(prefix="corrmeas-scale-") as tmp:
            run = args.run[0] if args.run else bench_run(Path(tmp), args.minutes)
            one_run(run, Path(tmp) / "one", args.workers, args.segment_s, args.no_rrd,
                    args.rounds)
        return
    with tempfile.TemporaryDirectory(prefix="corrmeas-scale-") as tmp:
        folder = Path(tmp)
        if args.batch_minutes:
            runs = long_runs(args.cache, args.runs, args.batch_minutes)
            names = f"a {args.batch_minutes:g}-minute 4-channel run"
        else:
            sources = args.run or [REPO / "logs" / f"{name}.mcap" for name in LOGS]
            runs = make_runs(folder, args.runs, sources)
            names = "/".join(p.stem for p in sources)
        before = load()
        t_serial, cpus_serial = serial(runs, folder / "serial")
        cpu_serial = sum(cpus_serial)
        mid = load()
        t_start, t_import, t_tasks, cpus_tasks = on_cluster(runs, folder / "batch",
                                                            args.workers)
        cpu_tasks = sum(cpus_tasks)
        plain = load()
        t_plain, cpus_plain = plain_processes(runs, folder / "plain", args.workers)
        t_batch = t_start + t_import + t_tasks
        after = load()
        t_second = batch_cli(runs, folder / "batch", "--workers", str(args.workers))
        n = args.workers
        idle = cpu_tasks / n + t_start + t_import
        print(f"\nbatch of {args.runs} runs (copies of {names}), {autogroup()}:")
        print("| | s | ratio | machine |\n| --- | ---: | ---: | --- |")
        print(f"| one after another | {t_serial:.1f} (CPU {cpu_serial:.1f}) | 1.00 | {before} |")
        print(f"| LocalCluster, {n} workers, all included | {t_batch:.1f} | "
              f"{t_serial / t_batch:.2f}x faster (target >= 1.8x) | {mid} |")
        print(f"| of which: cluster start {t_start:.1f} s, imports on the workers "
              f"{t_import:.1f} s, runs {t_tasks:.1f} s (CPU {cpu_tasks:.1f}) | {t_tasks:.1f} | "
              f"{t_serial / t_tasks:.2f}x on a started cluster | {after} |")
        print(f"| projected with {n} idle cores (task CPU / {n} + start + imports) | {idle:.1f} "
              f"| {cpu_serial / idle:.2f}x (serial CPU / that) | |")
        print(f"| CPU per task: one after another {cpu_serial / len(runs):.2f} s, on the "
              f"cluster {cpu_tasks / len(runs):.2f} s | | {cpu_tasks / cpu_serial - 1:+.1%} "
              "on the cluster | |")
        print(f"| the same runs on {n} plain processes (no Dask, warm) | {t_plain:.1f} (CPU "
              f"{sum(cpus_plain):.1f}, {sum(cpus_plain) / len(runs):.2f} s a task) | "
              f"{t_serial / t_plain:.2f}x | {plain} |")
        print(f"| second pass (all skipped) | {t_second:.2f} | {t_second / t_batch:.1%} of "
              f"the first pass (target <= 5 %) | {load()} |")
        sizes(runs[0], folder / "sizes")


if __name__ == "__main__":
    main()
