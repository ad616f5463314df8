"""``firmware-sim``: the simulated axle-box acquisition unit on the command line.

Commands::

    firmware-sim run SCENARIO (--mcap OUT.mcap | --interface NAME --channel NAME)
                 [--realtime | --fast] [--truth PATH] [--physics linear|independent]
                 [--overwrite]
    firmware-sim budget SCENARIO
    firmware-sim check SCENARIO
    firmware-sim examples

SCENARIO is a scenario TOML file (``docs/scenarios.md``) or the name of a shipped
example (``tram-urban``, ``mainline-fast``, ``smooth``). Every user-facing failure is
one line ``firmware-sim: error: ...`` with the exit code of
:mod:`corrmeas.errors` (2: bad scenario or arguments; nothing is written).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from corrmeas.errors import (
    EXIT_OK,
    EXIT_USAGE,
    ConfigError,
    run_command,
)
from corrmeas.protocol import dbc
from firmware_sim import __version__
from firmware_sim.scenario import Scenario, example, list_examples, load_scenario

PROG = "firmware-sim"


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _load(name: str) -> Scenario:
    path = Path(name)
    if not path.exists() and path.suffix == "" and name in list_examples():
        return load_scenario(example(name))
    if not path.is_file():
        raise ConfigError(
            f"{name}: no such scenario file (examples: {', '.join(list_examples())})"
        )
    return load_scenario(path)


def _names() -> dict[int, str]:
    return {lay.frame_id: name for name, lay in dbc.LAYOUTS.items()}


def _budget_text(sc: Scenario) -> str:
    b = sc.budget
    assert b is not None
    return (
        f"bus budget of {sc.where}: {b.channels} channels at {b.sample_rate_hz:g} Hz, "
        f"nominal {b.nominal_bitrate:g} bit/s, data {b.data_bitrate:g} bit/s, "
        f"{b.stuffing}-case stuffing\n{b.table()}\n"
        f"load {100 * b.total_load:.1f} % (limit 80 %)"
    )


def _cmd_budget(args: argparse.Namespace) -> int:
    print(_budget_text(_load(args.scenario)))  # a scenario above 80 % does not load
    return EXIT_OK


def _cmd_check(args: argparse.Namespace) -> int:
    sc = _load(args.scenario)
    sp = sc.speed
    print(f"{sc.where}: valid")
    print(f"  {len(sc.config.channels)} channels at {sc.fs_hz:g} Hz, {sp.duration_s:.3g} s, "
          f"{sp.distance_m:.1f} m, top speed {sp.top_speed_ms * 3.6:.1f} km/h")
    for lf in sc.features():
        f = lf.feature
        print(f"  {lf.label}: {f.kind} {f.start_m:g}…{f.end_m:g} m")
    assert sc.budget is not None
    print(f"  bus load {100 * sc.budget.total_load:.1f} %")
    return EXIT_OK


def _cmd_examples(args: argparse.Namespace) -> int:
    for name in list_examples():
        print(f"{name}\t{example(name)}")
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from firmware_sim import run

    if args.mcap is None and args.interface is None:
        raise ConfigError("run needs --mcap OUT.mcap or --interface NAME --channel NAME")
    if args.mcap is not None and args.interface is not None:
        raise ConfigError("give either --mcap or --interface, not both")
    if args.interface is not None and args.channel is None:
        raise ConfigError("--interface needs --channel")
    if args.channel is not None and args.interface is None:
        raise ConfigError("--channel goes with --interface")
    sc = _load(args.scenario)
    for out in (args.mcap, args.truth):
        if out is None:
            continue
        if not Path(out).parent.is_dir():
            raise ConfigError(f"{out}: folder {Path(out).parent} does not exist")
        if Path(out).exists() and not args.overwrite:
            raise ConfigError(f"{out} exists (use --overwrite)")
    names = _names()
    if args.mcap is not None:
        print(_budget_text(sc), file=sys.stderr)
        res = run.record(
            sc,
            args.mcap,
            physics=args.physics,
            truth_path=args.truth,
            overwrite=args.overwrite,
            realtime=args.realtime is True,
        )
        where = args.mcap
    else:
        import can

        try:
            bus = can.Bus(interface=args.interface, channel=args.channel, fd=True)
        except (can.CanError, ImportError, ValueError, OSError) as err:
            raise ConfigError(f"cannot open CAN interface {args.interface!r} channel "
                              f"{args.channel!r}: {err}") from err
        print(_budget_text(sc), file=sys.stderr)
        try:
            res = run.send(sc, bus, physics=args.physics, realtime=args.realtime is not False,
                           truth_path=args.truth)
        finally:
            bus.shutdown()
        where = f"{args.interface}:{args.channel}"
    counts = ", ".join(f"{names.get(i, hex(i))} {n}" for i, n in res.frames_per_id.items())
    print(
        f"{PROG}: {res.frames} frames to {where} ({counts}); {res.simulated_s:.2f} s of "
        f"{res.physics} physics in {res.wall_s:.2f} s ({res.realtime_ratio:.1f}x real time)"
        + (f"; latest frame {1e3 * res.max_lag_s:.1f} ms late" if res.max_lag_s > 0.01 else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The ``firmware-sim`` argument parser."""
    p = _Parser(prog=PROG, description="Simulated axle-box acquisition unit (CAN FD).")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser(
        "run",
        help="simulate a scenario to an MCAP run file or onto a CAN bus",
        description="Simulate SCENARIO and write its frames to a recorded-run MCAP file "
        "(as fast as possible) or send them on a python-can bus (paced in real time).",
    )
    r.add_argument("scenario", help="scenario TOML file or example name")
    r.add_argument("--mcap", metavar="OUT", help="write a recorded run (MCAP) file")
    r.add_argument("--interface", metavar="NAME", help="python-can interface, e.g. socketcan")
    r.add_argument("--channel", metavar="NAME", help="python-can channel, e.g. vcan0")
    pace = r.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="realtime", action="store_true", default=None,
                      help="pace frames to the sample clock (default for a bus)")
    pace.add_argument("--fast", dest="realtime", action="store_false",
                      help="as fast as the output takes them (default for a file)")
    r.add_argument("--truth", metavar="PATH", help="write the truth JSON (and PATH.npz)")
    r.add_argument("--physics", choices=("linear", "independent"),
                   help="physics tier (default: [sim] physics, else independent for a file, "
                   "linear for a bus)")
    r.add_argument("--overwrite", action="store_true", help="replace existing output files")
    r.set_defaults(func=_cmd_run)

    b = sub.add_parser("budget", help="print the CAN bus budget of a scenario (refuses > 80 %%)")
    b.add_argument("scenario")
    b.set_defaults(func=_cmd_budget)

    c = sub.add_parser("check", help="validate a scenario and summarise it")
    c.add_argument("scenario")
    c.set_defaults(func=_cmd_check)

    e = sub.add_parser("examples", help="list the shipped example scenarios")
    e.set_defaults(func=_cmd_examples)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``firmware-sim`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_command(PROG, lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
