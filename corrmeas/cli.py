"""Command-line interface: parses arguments and wires the stages together.

Every user-facing failure is a :class:`~corrmeas.errors.CorrmeasError`, printed
as one line ``corrmeas: error: ...`` with its exit code (see
:mod:`corrmeas.errors`); argument errors exit with 2.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from corrmeas import __version__, allocator, gcpause
from corrmeas.argtypes import positive as positive_float
from corrmeas.errors import (
    EXIT_DAMAGED,
    EXIT_OK,
    EXIT_USAGE,
    ConfigError,
    FitError,
    run_command,
)
from corrmeas.outputs import add_overwrite_option, check_outputs

if TYPE_CHECKING:
    from corrmeas.sinks.rerun_sink import RerunTarget


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line (no usage dump) and exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _cmd_transfer(args: argparse.Namespace) -> int:
    from corrmeas.dynamics.presets import load_track
    from corrmeas.dynamics.transfer import axlebox_transfer
    from corrmeas.sinks import transfer_table

    if args.f_max <= args.f_min:
        raise ConfigError(f"--f-max ({args.f_max}) must be greater than --f-min ({args.f_min})")
    if args.points < 2:
        raise ConfigError(f"--points must be >= 2, got {args.points}")
    check_outputs(((args.csv, "--csv"), (args.plot, "--plot")), args.overwrite)
    track = load_track(args.track)
    f = np.geomspace(args.f_min, args.f_max, args.points)
    if args.rail == "discrete":
        t = _discrete_transfer(track, f, args.unsprung_mass, args.k_hertz)
    else:
        t = axlebox_transfer(f, track.rail(args.rail), args.unsprung_mass, args.k_hertz)
    if args.csv:
        transfer_table.write_csv(Path(args.csv), t)
    else:
        transfer_table.print_table(t, sys.stdout)
    if args.plot:
        from corrmeas.sinks.figures import plot_transfer

        title = (
            f"H_ÿ, {track.name}, {args.rail} beam, M_w = {args.unsprung_mass:g} kg, "
            f"k_H = {args.k_hertz:.3g} N/m"
        )
        plot_transfer(Path(args.plot), t, title)
    return EXIT_OK


def _discrete_transfer(track: Any, f: Any, M_w: float, k_H: float) -> Any:
    """H_ÿ of the wheel's mean over a sleeper bay, as an AxleboxTransfer (the rail term the
    bay mean's equivalent)."""
    from corrmeas.dynamics.discrete import DiscreteRail, bay_mean_transfer
    from corrmeas.dynamics.transfer import AxleboxTransfer, axlebox_transfer

    if track.sleeper_spacing_m is None:
        raise ConfigError(f"--rail discrete: track {track.name!r} has no sleeper_spacing_m "
                          "(continuously supported); use --rail double")
    cont = axlebox_transfer(f, track.double, M_w, k_H)
    mean = bay_mean_transfer(f, DiscreteRail(track.double, track.sleeper_spacing_m), M_w, k_H)
    return AxleboxTransfer(f_hz=cont.f_hz, wheel=cont.wheel, rail=mean.rail, hertz=cont.hertz)


def _cmd_hammer(args: argparse.Namespace) -> int:
    import datetime
    import hashlib

    from corrmeas.dynamics import hammer, trackfit
    from corrmeas.dynamics.presets import load_track

    paths = [Path(p) for p in args.file]
    path = paths[0]
    check_outputs(((args.track_out, "--track-out"), (args.plot, "--plot")), args.overwrite)
    tests = [hammer.load_hammer_test(p) for p in paths]
    if args.model == "sdof":
        if args.track_out or args.base or args.fit:
            raise ConfigError("--base, --fit and --track-out need --model double-beam")
        if len(paths) > 1:
            raise ConfigError(f"--model sdof fits one hammer test, got {len(paths)} files")
        est = hammer.inertance_h1(tests[0])
        fit = hammer.fit_sdof(est.freq_hz, est.h1, est.coherence,
                              tuple(args.band) if args.band else None,
                              exp_window=est.exp_window_s)
        if args.plot:
            _plot_hammer(args.plot, est, hammer.sdof_inertance(fit, est), fit.band_hz, path)
        hammer.check_sdof_fit(fit, est)
        print(hammer.format_fit(fit))
        return EXIT_OK
    if not args.base:
        raise ConfigError("--model double-beam needs --base PRESET|TRACK.toml (the rail, "
                          "sleeper mass and spacing the fit starts from)")
    base = load_track(args.base)
    ests = [hammer.inertance_h1(t) for t in tests]
    est = ests[0]
    names = tuple(args.fit.split(",")) if args.fit else trackfit.DEFAULT_FIT
    band = tuple(args.band) if args.band else None
    try:
        dfit = trackfit.fit_double_beam(ests, base, fit=names, band=band)
    except FitError:
        if args.plot:  # the data alone: they show why
            _plot_hammer(args.plot, est, None, band or trackfit.default_band(base), path)
        raise
    if args.plot:
        _plot_hammer(args.plot, est,
                     trackfit.double_beam_inertance(dfit.beam, est.freq_hz, est.shift),
                     dfit.band_hz, path)
    print(trackfit.format_double_beam_fit(dfit))
    if args.track_out:
        out = Path(args.track_out)
        files = ", ".join(f"{p.name} (sha256 {hashlib.sha256(p.read_bytes()).hexdigest()[:16]})"
                          for p in paths)
        when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        provenance = (f"hammer test {files}, fitted {when} by "
                      f"corrmeas {__version__} on base {base.name}, band "
                      f"{dfit.band_hz[0]:.0f}-{dfit.band_hz[1]:.0f} Hz, residual "
                      f"{dfit.residual:.2%}")
        out.write_text(trackfit.track_toml(dfit, name=out.stem, provenance=provenance),
                       encoding="utf-8")
        load_track(out)  # what was written is a track model corrmeas reads
        print(f"track model written to {out}")
    return EXIT_OK


def _plot_hammer(where: str, est: Any, fitted: Any, band: tuple[float, float],
                 path: Path) -> None:
    from corrmeas.sinks.figures import plot_hammer_fit

    plot_hammer_fit(Path(where), est, fitted, band, f"hammer test {path.name}")


def _rerun_target(args: argparse.Namespace, default_rrd: Path | None) -> RerunTarget | None:
    from corrmeas.sinks.rerun_sink import RerunTarget

    if args.connect:
        return RerunTarget(connect=args.connect)
    if args.serve is not None:
        value = args.serve
        if value.isdigit():  # --serve PORT
            host, port = "", value
        elif ":" in value:  # --serve HOST:PORT
            host, _, port = value.rpartition(":")
        else:  # --serve HOST
            host, port = value, ""
        if port and not (port.isdigit() and 0 < int(port) < 65536):
            raise ConfigError(f"--serve {value}: the port must be a number 1–65535")
        return RerunTarget(serve=True, bind=host or "127.0.0.1", port=int(port or 9876))
    rrd = Path(args.rrd) if args.rrd else default_rrd
    return RerunTarget(rrd=rrd) if rrd is not None else None


def _cmd_replay(args: argparse.Namespace) -> int:
    from corrmeas.offline import replay
    from corrmeas.progress import segment_progress
    from corrmeas.sources.files import open_recording

    rec = open_recording(args.run)
    stem = rec.path.name.split(".")[0]
    target = _rerun_target(args, Path(f"{stem}.rrd"))
    report = args.report or f"{stem}.report.json"
    check_outputs(((report, "--report"), (args.profile, "--profile"),
                   (target.rrd if target is not None else None, "--rrd")), args.overwrite)
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    bar = _progress(args, rec.duration_s)
    t0: list[int] = []

    def progress(session: Any, batch: np.ndarray) -> None:
        if bar is None or not batch.size:
            return
        if not t0:
            t0.append(int(batch["timestamp_ns"][0]))
        bar.n = round((int(batch["timestamp_ns"][-1]) - t0[0]) / 1e9, 1)
        bar.set_postfix_str(f"chainage {session.last_chainage_m:.0f} m, "
                            f"{session.last_speed_ms * 3.6:.0f} km/h", refresh=False)
        bar.update(0)

    try:
        result = replay(rec, args.vehicle, rerun=target, report=report,
                        profile=args.profile, batch_frames=args.batch_frames,
                        on_batch=progress, workers=args.workers, segment_s=args.segment_s,
                        on_segment=segment_progress(bar, args.workers)
                        if args.workers > 1 else None)
    finally:
        if bar is not None:
            bar.close()
    print(result.summary.paragraph())
    if result.damage is not None:
        print(f"corrmeas: error: {result.damage}", file=sys.stderr)
        return EXIT_DAMAGED
    return EXIT_OK


def _open_bus(args: argparse.Namespace) -> Any:
    """A python-can bus from the arguments (or from can.rc / the environment)."""
    import can

    from corrmeas.protocol.dbc import can_filters

    kwargs: dict[str, Any] = {"fd": True}
    if args.interface:
        kwargs["interface"] = args.interface
    if args.channel:
        kwargs["channel"] = args.channel
    for opt in args.bus_option or []:
        key, sep, value = opt.partition("=")
        if not sep:
            raise ConfigError(f"--bus-option must be KEY=VALUE, got {opt!r}")
        kwargs[key] = int(value) if value.isdigit() else value
    if not args.no_filter:
        kwargs["can_filters"] = can_filters()
    try:
        bus = can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        where = f"{args.interface or 'configured'} {args.channel or ''}".strip()
        raise ConfigError(f"cannot open CAN bus {where}: {err}") from err
    _raise_receive_buffer(bus)
    return bus


LIVE_BATCH_S = 0.05
"""Live: the capture hands on a batch at least this often (``LiveCapture.batch_s``). A
batch's oldest frame waits this long before it is processed, so it is a term of the
latency budget (docs/processing.md); each batch also costs fixed work per channel and
stage: measured in process, 0.106 cores at 0.1 s, 0.12–0.16 at 0.05 s."""

LIVE_RERUN_FLUSH_S = 0.025
"""Live: the geometry and bands reach Rerun (file or viewer) at least this often; shorter
than the capture's batches (:data:`LIVE_BATCH_S`), so every batch's geometry is flushed
when it is processed, not one batch later."""

RECEIVE_BUFFER_BYTES = 4 * 2**20
"""Socket receive buffer asked for a SocketCAN bus: about 10 s of 4 ch × 25.6 kHz frames
(the kernel default, about 208 KiB, holds half a second; a pause of the process longer
than that loses frames before the recorder sees them)."""


def _raise_receive_buffer(bus: Any) -> None:
    """Best effort: a larger receive buffer for a socket-based bus (SocketCAN).

    As root ``SO_RCVBUFFORCE`` passes ``net.core.rmem_max``; otherwise ``SO_RCVBUF`` is
    capped by it. Buses without a socket are left alone.
    """
    import socket

    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket):
        return
    force = getattr(socket, "SO_RCVBUFFORCE", 33 if sys.platform.startswith("linux") else None)
    for opt in (force, socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue


def _cmd_live(args: argparse.Namespace) -> int:
    import signal
    import threading
    import time

    from corrmeas.config import load_config
    from corrmeas.protocol.logformat import RunWriter
    from corrmeas.session import Outputs, Session, live_settings
    from corrmeas.sources.live import LiveCapture

    cfg = load_config(args.vehicle) if args.vehicle else None
    if cfg is None and args.command == "live":
        raise ConfigError("live ingest needs the vehicle/run configuration: --vehicle FILE.toml")
    # SIGTERM / Ctrl-C ask for a stop: the batch in hand is finished, what is queued is
    # still processed, the files are closed. (Raising inside Session.feed would leave a
    # batch half decoded.) A second signal stops at once. Installed before the set-up
    # (its imports can take seconds): a stop asked for meanwhile stops at the first batch.
    stop_requested = threading.Event()

    def _stop(_signo: int, _frame: object) -> None:
        if stop_requested.is_set():
            raise KeyboardInterrupt
        stop_requested.set()

    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, _stop)

    def restore_signals() -> None:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    try:
        out = getattr(args, "out", None) or args.record
        check_outputs(((out, "recording"), (getattr(args, "report", None), "--report"),
                       (getattr(args, "profile", None), "--profile"),
                       (getattr(args, "rrd", None), "--rrd")), args.overwrite)
        recorder = RunWriter(out, config_toml=cfg.text if cfg else "", overwrite=True) \
            if out else None
        bus = _open_bus(args)
        session = None
        if args.command == "live":
            assert cfg is not None
            target = _rerun_target(args, Path("live.rrd"))
            if target is not None:  # a shift's .rrd: no manifest kept in memory (RerunTarget)
                target = dataclasses.replace(target, footer=False)
            outputs = Outputs(rerun=target,
                              report=Path(args.report) if args.report else None,
                              profile=Path(args.profile) if args.profile else None,
                              rerun_flush_s=LIVE_RERUN_FLUSH_S, analysis_thread=True)
            allocator.tune()
            source = f"{args.interface or 'bus'}:{args.channel or ''}"
            session = Session(cfg, outputs, source=source, start_time_ns=time.time_ns(),
                              settings=live_settings())
        capture = LiveCapture(bus, recorder, batch_s=LIVE_BATCH_S,
                              bus_factory=lambda: _open_bus(args))
        # the start-up's objects out of the collector's full passes (each walked them all:
        # 170-520 ms with the geometry path stopped; corrmeas.gcpause)
        gcpause.settle()
        capture.start()
    except BaseException:
        restore_signals()
        raise

    t_start = time.monotonic()
    stopping = False
    try:
        for batch in capture.batches():
            if session is not None and batch.size:
                session.feed(batch)
            now = time.monotonic()
            if not stopping and (
                stop_requested.is_set()
                or (args.duration and now - t_start >= args.duration)
                or (args.idle_timeout and now - capture.last_frame_wall_s >= args.idle_timeout)
            ):
                stopping = True
                capture.stop()
    except KeyboardInterrupt:
        capture.stop()
        if session is not None:  # what was already queued is still analysed
            for batch in capture.batches():
                if batch.size:
                    session.feed(batch)
    finally:
        capture.stop()
        gcpause.release()
        with contextlib.suppress(Exception):
            capture.bus.shutdown()
        if recorder is not None:
            recorder.close()
        restore_signals()
    st = capture.stats
    print(f"received {st.frames_received} frames, recorded {st.frames_recorded}, "
          f"not analysed (overload) {st.dropped_frames}, bus errors {st.bus_errors}")
    if session is not None:
        session.summary.frames_not_analysed_overload = st.dropped_frames
        summary = session.close()
        print(summary.paragraph())
    return EXIT_OK


def _progress(args: argparse.Namespace, total_s: float | None) -> Any:
    if args.no_progress or not sys.stdout.isatty():
        return None
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: --workers forks from a lone main thread
    return tqdm(total=round(total_s, 1) if total_s else None, unit="s", desc="replay",
                bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s {postfix}")


def _add_hammer_parser(sub: Any) -> None:
    """``corrmeas hammer``: the SDOF or double-beam fit of a hammer test."""
    h = sub.add_parser(
        "hammer",
        help="identify track parameters from a hammer test (H1 inertance + SDOF or "
        "double-beam fit)",
        description="Reads a hammer-test CSV (time_s, force_1_n, accel_1_ms2, ...), "
        "estimates the H1 inertance and its coherence and fits a single degree of freedom "
        "(default; Esveld (1997) Fig. 31) or the double beam (pad and foundation stiffness "
        "and damping on a base track), with uncertainties; --track-out writes the fitted "
        "track model. A fit that does not describe the data exits 3 with one line.",
    )
    h.add_argument("file", nargs="+", help="hammer-test CSV; for the double beam on a "
                   "discretely supported rail, a test at mid-span and one above a sleeper")
    h.add_argument("--model", choices=("sdof", "double-beam"), default="sdof",
                   help="the model fitted (sdof)")
    h.add_argument("--base", metavar="PRESET|TRACK.toml",
                   help="double beam: the track giving rail EI and mass, sleeper mass and "
                   "spacing, and the start values")
    h.add_argument("--fit", metavar="NAMES",
                   help="double beam: parameters to fit, comma-separated, of k1,c1,k2,c2,m2 "
                   "(k1,c1,k2,c2)")
    h.add_argument("--band", nargs=2, type=positive_float("--band"), metavar=("LO", "HI"),
                   help="frequencies to fit, Hz (SDOF: around the peak; double beam: 20 Hz to "
                   "0.6 x the pinned-pinned frequency, at most 2 kHz)")
    h.add_argument("--track-out", metavar="OUT.toml", help="double beam: write the track model")
    h.add_argument("--plot", metavar="OUT.png", help="draw measured vs fitted inertance and the "
                   "coherence")
    add_overwrite_option(h)
    h.set_defaults(func=_cmd_hammer)


def build_parser() -> argparse.ArgumentParser:
    """The ``corrmeas`` argument parser."""
    p = _Parser(prog="corrmeas", description="Rail corrugation from axle-box acceleration.")
    p.add_argument("--version", action="version", version=f"corrmeas {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    t = sub.add_parser(
        "transfer",
        help="tabulate or plot the axle-box transfer function H_ÿ (Esveld eq. 2.53)",
        description="Moduli of the wheel, rail and Hertz contributions of H_ÿ and of H_ÿ "
        "itself, in m per (m/s²), at log-spaced frequencies.",
    )
    t.add_argument("--track", default="seed-ballasted", help="preset name or track TOML file")
    t.add_argument("--rail", choices=("double", "single", "discrete"), default="double",
                   help="rail model: the double or single beam, or the double beam's "
                        "parameters on the track's sleepers (the wheel's mean over a bay)")
    t.add_argument("--f-min", type=positive_float("--f-min"), default=1.0, help="Hz (1)")
    t.add_argument("--f-max", type=positive_float("--f-max"), default=3000.0, help="Hz (3000)")
    t.add_argument("--points", type=int, default=200, help="number of frequencies (200)")
    t.add_argument(
        "--unsprung-mass",
        type=positive_float("--unsprung-mass"),
        default=350.0,
        help="unsprung mass per wheel M_w in kg (350, Esveld (1997), Fig. 16)",
    )
    t.add_argument(
        "--k-hertz",
        type=positive_float("--k-hertz"),
        default=1.4e9,
        help="linearised Hertz stiffness k_H in N/m (1.4e9, Esveld (1997), Fig. 16)",
    )
    t.add_argument("--csv", metavar="PATH", help="write the table as CSV instead of printing it")
    t.add_argument("--plot", metavar="PATH", help="draw Esveld (1997), Fig. 23 to a PNG")
    add_overwrite_option(t)
    t.set_defaults(func=_cmd_transfer)

    _add_hammer_parser(sub)

    r = sub.add_parser(
        "replay",
        help="process a recorded run: rail geometry, corrugation findings, Rerun view",
        description="Replays a recorded run (the project's MCAP, or a CAN log python-can "
        "reads: .blf, .asc, .log) through the measurement chain and writes a Rerun "
        "recording, a JSON report and optionally the geometry profile. Exit codes: 0 ok, "
        "1 file damaged (everything before the damage processed), 2 unusable input.",
    )
    r.add_argument("run", help="recorded run (.mcap, .blf, .asc, .log)")
    r.add_argument("--vehicle", metavar="FILE.toml",
                   help="vehicle/run configuration (required for CAN logs; overrides the "
                   "configuration embedded in an MCAP run)")
    _add_output_args(r)
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--batch-frames", type=int, default=16384, metavar="N",
                   help="frames processed at a time (16384; results do not depend on it)")
    r.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes (1): an MCAP run cut into time segments, each "
                   "processed in its own process and merged; the same results (docs/scale.md)")
    r.add_argument("--segment-s", type=positive_float("--segment-s"), default=None, metavar="S",
                   help="with --workers: segment length, s of run (default: at most 900, "
                   "a multiple of the workers' count of segments)")
    r.set_defaults(func=_cmd_replay)

    live = sub.add_parser(
        "live",
        help="live ingest from a CAN FD bus (optionally recording every frame)",
        description="Ingests the acquisition unit's frames from a python-can bus, records "
        "them (--record) and processes them as they come. Ctrl-C or SIGTERM ends the "
        "session normally (exit 0): the recording is finalised, the Rerun file completed.",
    )
    _add_bus_args(live)
    live.add_argument("--vehicle", metavar="FILE.toml", required=True,
                      help="vehicle/run configuration")
    live.add_argument("--record", metavar="RUN.mcap", help="record every frame that arrives")
    _add_output_args(live)
    live.set_defaults(func=_cmd_live)

    rec = sub.add_parser("record", help="record a CAN FD bus to an MCAP run (no processing)",
                         description="Records every frame from the bus into an MCAP run "
                         "file until Ctrl-C/SIGTERM, --duration or --idle-timeout.")
    _add_bus_args(rec)
    rec.add_argument("--vehicle", metavar="FILE.toml",
                     help="configuration to embed, so the run replays on its own")
    rec.add_argument("out", metavar="OUT.mcap")
    add_overwrite_option(rec)
    rec.set_defaults(func=_cmd_live, record=None)

    from corrmeas.reporting.cli import add_report_parser, add_roughness_parser
    from corrmeas.reporting.export import add_export_parser
    from corrmeas.runs.batch_cli import add_batch_parser
    from corrmeas.runs.compare import add_compare_parser, add_diagnose_parser
    from corrmeas.runs.identify import add_identify_parser
    from corrmeas.runs.validate_cli import add_validate_parser

    for add, arg in ((add_roughness_parser, "profile"), (add_report_parser, "run"),
                     (add_export_parser, "run")):
        sp = add(sub)
        sp.set_defaults(func=_replaying(sp.get_default("func"), arg))
    add_compare_parser(sub)
    add_diagnose_parser(sub)
    add_identify_parser(sub)
    add_validate_parser(sub)
    add_batch_parser(sub)
    _add_view_parser(sub)
    return p


def _add_view_parser(sub: Any) -> None:
    """``corrmeas view``: a recording rendered headless to a PNG, for reports."""
    v = sub.add_parser(
        "view", help="render a Rerun recording (.rrd) headless to a PNG, for reports",
        description="Opens the recording in a headless Rerun viewer (127.0.0.1 only, "
        "software rendering where there is no GPU) and saves its first tab, the overview, "
        "as a PNG. Exit codes: 0 ok, 2 the file is missing or not a Rerun recording, "
        "3 no renderer (the viewer is not installed or does not start).")
    v.add_argument("rrd", metavar="RUN.rrd", help="Rerun recording (corrmeas replay --rrd)")
    v.add_argument("--png", metavar="OUT.png", required=True, help="the picture to write")
    v.add_argument("--size", type=_size, default=(1600, 1000), metavar="WxH",
                   help="window size in pixels (1600x1000)")
    v.add_argument("--tab", metavar="NAME", help="the tab to draw (default: the first, "
                   "the overview); 'all' draws every tab to OUT-<tab>.png")
    v.add_argument("--at", type=float, metavar="M",
                   help="chainage of the time cursor, m (default: the last finding)")
    add_overwrite_option(v)
    v.set_defaults(func=_cmd_view)


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if sep and w.isdigit() and h.isdigit() and 200 <= int(w) <= 8000 and 200 <= int(h) <= 8000:
        return int(w), int(h)
    raise argparse.ArgumentTypeError(f"--size {text!r}: expected WxH, 200 to 8000 pixels "
                                     "each, e.g. 1600x1000")


def _cmd_view(args: argparse.Namespace) -> int:
    from corrmeas.sinks.rerun_render import check_recording, render_png

    rrd, out = Path(args.rrd), Path(args.png)
    check_recording(rrd)
    check_outputs(((out, "--png"),), args.overwrite)
    at = None if args.at is None else round(args.at * 1000)
    for path, share in render_png(rrd, out, args.size, at_mm=at, tab=args.tab).items():
        print(f"wrote {path} ({args.size[0]}x{args.size[1]}, {share:.1%} data pixels)")
    return EXIT_OK


RECORDED_SUFFIXES = (".mcap", ".blf", ".asc", ".log")


def _replay_output(run: Path, what: str) -> Path | None:
    """The report (``what="run"``) or the profile (``"profile"``) ``replay`` left for
    ``run``, next to it or here."""
    stem = run.name.split(".")[0]
    names = ((f"{stem}.report.json",) if what == "run"
             else (f"{stem}.parquet", f"{stem}.profile.parquet"))
    return next((d / n for d in dict.fromkeys([run.parent, Path(".")]) for n in names
                 if (d / n).exists()), None)


def _replaying(func: Any, arg: str) -> Any:
    """``func`` (report, roughness, export) on a recorded run as on its replay's outputs:
    when ``args.<arg>`` is a recorded run without its report (report, export) or profile
    (roughness) beside it or here, the run is replayed first (progress on a terminal) into
    a temporary folder and ``func`` reads those."""

    def run(args: argparse.Namespace) -> int:
        import tempfile

        from corrmeas.offline import replay
        from corrmeas.progress import ReplayBar
        from corrmeas.sources.files import open_recording

        given = Path(getattr(args, arg))
        if given.suffix.lower() not in RECORDED_SUFFIXES or not given.is_file():
            return int(func(args))
        if _replay_output(given, arg) is not None:
            return int(func(args))
        with tempfile.TemporaryDirectory(prefix="corrmeas-") as tmp:
            rec = open_recording(given)
            report, prof = Path(tmp) / "replay.report.json", Path(tmp) / "replay.parquet"
            bar = ReplayBar(f"replay {given.name}", rec.duration_s)
            try:
                replay(rec, getattr(args, "vehicle", None) if arg == "run" else None,
                       report=report, profile=prof, on_batch=bar.on_batch)
            finally:
                bar.close()
            print(f"replayed {given} (no {'report' if arg == 'run' else 'profile'} beside it)",
                  file=sys.stderr)
            setattr(args, arg, str(report if arg == "run" else prof))
            if arg == "run" and getattr(args, "profile", "") is None:
                args.profile = str(prof)
            return int(func(args))

    return run


def _add_bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--interface", help="python-can interface (socketcan, virtual, ...); "
                   "default: from can.rc / the environment")
    p.add_argument("--channel", help="interface channel, e.g. vcan0")
    p.add_argument("--bus-option", action="append", metavar="KEY=VALUE",
                   help="extra python-can bus argument (repeatable), e.g. bitrate=500000")
    p.add_argument("--no-filter", action="store_true",
                   help="receive every identifier (default: acceptance filters on the "
                   "protocol's IDs; with --no-filter foreign IDs are recorded and counted)")
    p.add_argument("--duration", type=positive_float("--duration"), metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C / SIGTERM)")
    p.add_argument("--idle-timeout", type=positive_float("--idle-timeout"), metavar="S",
                   help="stop when no frame arrived for S seconds")


def _add_output_args(p: argparse.ArgumentParser) -> None:
    out = p.add_mutually_exclusive_group()
    out.add_argument("--rrd", metavar="OUT.rrd",
                     help="Rerun recording file (default: <run>.rrd in the current folder)")
    out.add_argument("--connect", metavar="URL",
                     help="stream to a Rerun viewer instead, e.g. "
                     "rerun+http://127.0.0.1:9876/proxy")
    out.add_argument("--serve", metavar="[HOST:]PORT", nargs="?", const="127.0.0.1:9876",
                     help="serve the recording for viewers (binds 127.0.0.1 unless a host "
                     "is given)")
    p.add_argument("--report", metavar="OUT.json",
                   help="JSON report (default: <run>.report.json)")
    p.add_argument("--profile", metavar="OUT.parquet",
                   help="export the reconstructed geometry per rail (Parquet)")
    add_overwrite_option(p)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``corrmeas`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_command("corrmeas", lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
