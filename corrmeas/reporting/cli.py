"""``corrmeas roughness`` and ``corrmeas report``: parsers and entry points.

Wired into :mod:`corrmeas.cli` with::

    from corrmeas.reporting.cli import add_report_parser, add_roughness_parser
    add_roughness_parser(sub)
    add_report_parser(sub)

Each ``add_*_parser`` adds its sub-command and sets ``func`` to the entry point,
which returns the exit code and raises :class:`~corrmeas.errors.CorrmeasError`
(one-line messages) on bad input. Heavy modules are imported only when a command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from corrmeas.argtypes import non_negative, positive
from corrmeas.errors import EXIT_OK, ConfigError
from corrmeas.outputs import add_overwrite_option, check_outputs

# --------------------------------------------------------------------------- roughness


def add_roughness_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``corrmeas roughness PROFILE [--channel N] [--csv OUT] [--segment-m 1.0]``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "roughness",
        help="1/3-octave rail roughness (EN 15610) against the ISO 3095 limit",
        description="Spike removal (EN 15610 7.2), curvature processing with a 0.375 m wheel "
        "(7.3) and Method A (7.4.2) on a profile; prints the 1/3-octave levels in dB re 1 µm "
        "with the ISO 3095 limit and the exceedance. PROFILE is a --profile Parquet export "
        "of a replay or a CSV whose header names its units (distance_m or chainage_m, "
        "height_um or height_m; without a header: distance m, height µm; .csv.gz too).",
    )
    p.add_argument("profile", metavar="PROFILE", help="Parquet profile export or CSV")
    p.add_argument("--channel", type=int, metavar="N",
                   help="channel of a Parquet export (default: every channel)")
    p.add_argument("--csv", metavar="OUT",
                   help="write wavelength_m,level_db,limit_db,exceedance_db (several "
                   "channels: channel,rail first, one row set per channel)")
    p.add_argument("--segment-m", type=positive("--segment-m"), default=1.0, metavar="M",
                   help="Method A segment length, m (>= 1; default 1). Wavelengths up to a "
                   "quarter of it are reported")
    p.add_argument("--from-m", type=float, metavar="M",
                   help="chainage where the analysed stretch starts, m (default: the start)")
    p.add_argument("--to-m", type=float, metavar="M",
                   help="chainage where it ends, m (default: the end)")
    p.add_argument("--section-m", type=positive("--section-m"), metavar="M",
                   help="also one spectrum per section of M metres of chainage: its largest "
                   "exceedance of the ISO 3095 limit, per section")
    add_overwrite_option(p)
    p.set_defaults(func=roughness_main)
    return p


def _select(channels: list[Any], channel: int | None, path: str) -> list[Any]:
    if channel is None:
        return channels
    if channels and channels[0].channel is None:
        raise ConfigError(f"--channel applies to a Parquet profile; {path} is a CSV")
    chosen = [c for c in channels if c.channel == channel]
    if not chosen:
        have = ", ".join(str(c.channel) for c in channels)
        raise ConfigError(f"{path} has no channel {channel} (channels: {have})")
    return chosen


def roughness_main(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Run ``corrmeas roughness``."""
    from corrmeas.dynamics.discrete import median_speed_ms, support_table
    from corrmeas.reporting.inputs import read_profiles
    from corrmeas.sinks.profile import read_roughness_label
    from corrmeas.standards.en15610 import MIN_LINES_PER_BAND, roughness_spectrum
    from corrmeas.standards.iso3095 import exceedance

    out = out or sys.stdout
    check_outputs(((args.csv, "--csv"),), args.overwrite)
    chans = _select(read_profiles(args.profile), args.channel, args.profile)
    label = read_roughness_label(Path(args.profile))
    support = support_table(label)
    sup_label = label.get("support_modulation") or {}
    assert isinstance(sup_label, dict)
    threshold = float(sup_label.get("threshold_db", 0.3))
    limit = label.get("not_resolvable_below_m")
    limit_m = float(limit) if isinstance(limit, int | float) else 0.0
    if args.from_m is not None and args.to_m is not None and args.to_m <= args.from_m:
        raise ConfigError(f"--to-m ({args.to_m:g}) must be greater than --from-m "
                          f"({args.from_m:g})")
    csv_levels: list[tuple[Any, Any, Any]] = []  # (channel, levels, excess) for --csv
    for c in chans:
        prof = chainage_slice(c.profile, args.from_m, args.to_m)
        if prof is None:
            raise ConfigError(f"{args.profile}: {c.label} has no geometry between chainage "
                              f"{args.from_m} and {args.to_m} m")
        try:
            levels, spikes = roughness_spectrum(prof.height_m, prof.dx_m, valid=prof.usable,
                                                segment_m=args.segment_m)
        except ConfigError as err:
            raise ConfigError(f"{args.profile}: {c.label}: {err}") from err
        # bands reaching below the contact patch's limit: not resolvable, no level at all
        gone = levels.wavelength_m / 10.0**0.05 < limit_m
        if gone.any():
            levels = dataclasses.replace(levels, level_db=np.where(gone, np.nan,
                                                                   levels.level_db))
        # the sleeper-passing modulation the run's label states: out of every level
        levels, excess = without_support(levels, prof, support)
        speed = median_speed_ms(prof.speed_ms, prof.usable) or 0.0
        ex = exceedance(levels)
        if label:
            out.write(f"shows: {label.get('shows')} ({label.get('meaning')})\n")
        span = _span(prof)
        out.write(f"{c.source}: {c.label}, chainage {span[0]:.1f}–{span[1]:.1f} m, dx "
                  f"{prof.dx_m * 1e3:g} mm, "
                  f"{levels.analysed_m:.1f} m in {levels.n_segments} segments of "
                  f"{levels.segment_m:g} m, {len(spikes.spikes)} spike(s) removed\n")
        out.write(f"{'wavelength_mm':>13} {'level_dB':>9} {'ISO3095_dB':>10} "
                  f"{'exceed_dB':>9}\n")
        for i in range(levels.index.size):
            if gone[i]:
                out.write(f"{ex.nominal_wavelength_m[i] * 1e3:>13g} not resolvable at "
                          "this patch\n")
                continue
            coarse = " *" if levels.coarse[i] else ""
            if excess[i] > threshold:
                coarse += f"  support-modulated: {excess[i]:.1f} dB taken out"
            out.write(f"{ex.nominal_wavelength_m[i] * 1e3:>13g} {_f(ex.level_db[i], '9.1f')} "
                      f"{_f(ex.limit_db[i], '10.1f')} {_f(ex.exceedance_db[i], '+9.1f')}"
                      f"{coarse}\n")
        if levels.coarse.any():
            out.write(f"  * fewer than {MIN_LINES_PER_BAND:g} DFT lines in the band: level "
                      "biased low and leaking into neighbours; use a longer --segment-m\n")
        if (excess > threshold).any():
            out.write(f"  support-modulated: at {speed * 3.6:.0f} km/h the sleepers' passing "
                      f"(pinned–pinned {sup_label.get('pinned_pinned_hz')} Hz) adds rail "
                      "waves of other lengths to these bands; the excess the track model "
                      "gives is taken out\n")
        if gone.any():
            out.write(f"  not resolvable: the bands reaching below {limit_m * 1e3:.1f} mm, "
                      f"where the contact patch attenuates by more than "
                      f"{label.get('contact_limit_db')} dB\n")
        m = ex.max_exceedance_db
        if math.isfinite(m):
            i = int(np.nanargmax(ex.exceedance_db))
            where = f"{ex.nominal_wavelength_m[i] * 1e3:g} mm"
            verdict = "above" if m > 0 else "below"
            out.write(f"max exceedance {m:+.1f} dB at {where}: {verdict} the ISO 3095 limit\n")
        if args.section_m:
            out.write(_sections_table(prof, args.section_m, args.segment_m, support))
        csv_levels.append((c, levels, excess))
    if args.csv:
        if len(csv_levels) == 1:
            write_roughness_csv(args.csv, csv_levels[0][1], csv_levels[0][2])
        else:
            write_roughness_csv_channels(args.csv, csv_levels)
        out.write(f"wrote {args.csv}\n")
    return EXIT_OK


def _span(prof: Any) -> tuple[float, float]:
    ends = prof.chainage_at(np.array([prof.x0_m, prof.x0_m + (prof.n_samples - 1) * prof.dx_m]))
    return float(ends.min()), float(ends.max())


def chainage_slice(prof: Any, from_m: float | None, to_m: float | None) -> Any:
    """The samples of ``prof`` whose chainage lies in [from_m, to_m] (an open end: the
    profile's), or None if there are fewer than two."""
    if from_m is None and to_m is None:
        return prof
    lo, hi = _span(prof)
    a, b = lo if from_m is None else from_m, hi if to_m is None else to_m
    ia = (prof.chainage_sign * (a - prof.chainage_start_m) - prof.x0_m) / prof.dx_m
    ib = (prof.chainage_sign * (b - prof.chainage_start_m) - prof.x0_m) / prof.dx_m
    i0 = max(0, math.ceil(min(ia, ib) - 1e-9))
    i1 = min(prof.n_samples, math.floor(max(ia, ib) + 1e-9) + 1)
    return prof.slice(i0, i1) if i1 - i0 >= 2 else None


def without_support(levels: Any, prof: Any, support: Any) -> tuple[Any, NDArray[np.float64]]:
    """``levels`` with the sleeper-passing modulation excess of ``support`` (a
    :class:`~corrmeas.dynamics.discrete.BayMeanTable`, or None) taken out at the profile's
    median speed, and that excess per band (dB; zeros where nothing was taken out)."""
    from corrmeas.dynamics.discrete import median_speed_ms

    speed = median_speed_ms(prof.speed_ms, prof.usable)
    if support is None or not speed:
        return levels, np.zeros(levels.level_db.size)
    excess = support.band_excess_db(levels.wavelength_m, speed)
    return dataclasses.replace(levels, level_db=levels.level_db - excess), excess


def _sections_table(prof: Any, section_m: float, segment_m: float, support: Any = None
                    ) -> str:
    """Per section of ``section_m`` of chainage (aligned on its multiples): the analysed
    length and the largest exceedance of the ISO 3095 limit, at which wavelength."""
    from corrmeas.standards.en15610 import roughness_spectrum
    from corrmeas.standards.iso3095 import exceedance

    lo, hi = _span(prof)
    rows = [f"  {'from_m':>10} {'to_m':>10} {'analysed_m':>10} {'max_exceed_dB':>13} "
            f"{'at_mm':>6}\n"]
    start = math.floor(lo / section_m) * section_m
    while start < hi:
        piece = chainage_slice(prof, max(start, lo), min(start + section_m, hi))
        cells = "no geometry"
        if piece is not None:
            try:
                levels, _ = roughness_spectrum(piece.height_m, piece.dx_m, valid=piece.usable,
                                               segment_m=segment_m)
                levels, _ = without_support(levels, piece, support)
                ex = exceedance(levels)
                m = ex.max_exceedance_db
                at = (f"{ex.nominal_wavelength_m[int(np.nanargmax(ex.exceedance_db))] * 1e3:g}"
                      if math.isfinite(m) else "")
                cells = f"{levels.analysed_m:>10.1f} {_f(m, '+13.1f')} {at:>6}"
            except ConfigError as err:
                cells = f"no spectrum ({err})"
        rows.append(f"  {start:>10.1f} {start + section_m:>10.1f} {cells}\n")
        start += section_m
    return "".join(rows)


def _f(v: float, spec: str) -> str:
    width = int(spec.lstrip("+").split(".")[0])
    return format(v, spec) if math.isfinite(v) else " " * width


#: The columns of ``corrmeas roughness --csv`` (one channel); several channels add
#: ``channel,rail`` in front (:func:`write_roughness_csv_channels`).
ROUGHNESS_CSV_COLUMNS: tuple[str, ...] = ("wavelength_m", "level_db", "limit_db",
                                          "exceedance_db", "support_excess_db")


def write_roughness_csv(path: str | Path, levels: Any, excess: Any = None) -> None:
    """``wavelength_m,level_db,limit_db,exceedance_db,support_excess_db``, one row per band
    (longest first); limit and exceedance empty outside the ISO 3095 range, level empty if
    zero power; ``support_excess_db`` the sleeper-passing modulation taken out of the
    level (0 on continuous support)."""
    import csv

    from corrmeas.standards.iso3095 import exceedance

    ex = exceedance(levels)
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(list(ROUGHNESS_CSV_COLUMNS))
        e = np.zeros(ex.nominal_wavelength_m.size) if excess is None else excess
        for i in range(ex.nominal_wavelength_m.size):
            w.writerow([
                f"{ex.nominal_wavelength_m[i]:g}",
                _cell(ex.level_db[i]),
                _cell(ex.limit_db[i]),
                _cell(ex.exceedance_db[i]),
                _cell(e[i]),
            ])


def write_roughness_csv_channels(path: str | Path, per_channel: list[tuple[Any, Any, Any]]
                                 ) -> None:
    """Several channels in one file: ``channel,rail,`` and the columns of
    :func:`write_roughness_csv`, one row set per channel (in channel order, each longest
    band first) — a long table a spreadsheet filters or pivots by channel."""
    import csv

    from corrmeas.standards.iso3095 import exceedance

    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["channel", "rail", *ROUGHNESS_CSV_COLUMNS])
        for chan, levels, excess in per_channel:
            ex = exceedance(levels)
            ch = "" if chan.channel is None else str(chan.channel)
            for i in range(ex.nominal_wavelength_m.size):
                w.writerow([ch, chan.rail or "", f"{ex.nominal_wavelength_m[i]:g}",
                            _cell(ex.level_db[i]), _cell(ex.limit_db[i]),
                            _cell(ex.exceedance_db[i]), _cell(excess[i])])


def _cell(v: float) -> str:
    return f"{v:.2f}" if math.isfinite(v) else ""


# --------------------------------------------------------------------------- report


def add_report_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``corrmeas report RUN [--profile P] [--grinding OUT.csv] [--html OUT.html] ...``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "report",
        help="grinding list (CSV) and offline HTML report from a replay's outputs",
        description="Judges a replay's profile against corrugation acceptance criteria per "
        "band and stretch, merges the failing stretches into a grinding list, and writes an "
        "offline HTML report. RUN is the replay's JSON report (OUT.json), its --profile "
        "export (.parquet), or the recorded run itself (t1.mcap or t1): then "
        "t1.report.json and t1.parquet / t1.profile.parquet are looked for next to it and "
        "in the current folder. Without --grinding and --html the list is printed. The "
        "grinding list is the replay's own decision (recorded in its report) unless "
        "--criteria, --stretch-m or --gap-m ask for another, or the report predates it: "
        "then it is judged again here, by the same rules.",
    )
    p.add_argument("run", metavar="RUN", help="REPORT.json, PROFILE.parquet or a recorded run")
    p.add_argument("--profile", metavar="PROFILE.parquet",
                   help="profile export (the replay's --profile output)")
    p.add_argument("--grinding", metavar="OUT.csv", help="write the grinding list as CSV")
    p.add_argument("--html", metavar="OUT.html", help="write the offline HTML report")
    p.add_argument("--criteria", metavar="NAME|FILE.toml",
                   help="acceptance criteria: grassie-rms (default), grassie-ptp or a TOML file")
    p.add_argument("--stretch-m", type=positive("--stretch-m"), metavar="M",
                   help="assessment stretch length, m (default: the criteria's, 100)")
    p.add_argument("--gap-m", type=non_negative("--gap-m"), metavar="M",
                   help="merge grinding rows closer than this, m (default 10)")
    p.add_argument("--segment-m", type=positive("--segment-m"), default=1.0, metavar="M",
                   help="EN 15610 Method A segment for the HTML spectrum, m (1)")
    p.add_argument("--vehicle", metavar="FILE.toml",
                   help="run configuration whose [vehicle] gives m_u, Q_st and k_H for P1/P2 "
                   "(default: 350 kg, 7.5 t, 1.4e9 N/m)")
    p.add_argument("--impact-speed", type=positive("--impact-speed"), metavar="M/S",
                   help="speed for P1/P2, m/s (default: the speed measured at each dip)")
    p.add_argument("--diagnosis", metavar="DIAG.json",
                   help="corrmeas diagnose --json output: its fixed-frequency components "
                   "are not ground (the list is judged again with them kept out)")
    p.add_argument("--km", action="store_true",
                   help="print chainage as km+m (40+400.600) instead of metres")
    add_overwrite_option(p)
    p.set_defaults(func=report_main)
    return p


def report_main(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """Run ``corrmeas report``."""
    from corrmeas.geo import km_text
    from corrmeas.reporting.inputs import read_profiles, read_report, resolve_run
    from corrmeas.standards.acceptance import assess_profile
    from corrmeas.standards.grinding import format_table, write_csv

    out = out or sys.stdout
    check_outputs(((args.grinding, "--grinding"), (args.html, "--html")), args.overwrite)
    report_path, profile_path = resolve_run(args.run, args.profile)
    report = read_report(report_path) if report_path is not None else None
    chans = read_profiles(profile_path) if profile_path is not None else []
    criteria = _criteria(args, report)
    acceptance = [assess_profile(c.profile, criteria, channel=c.channel) for c in chans]
    decision, how = _decision(args, report, acceptance, criteria)
    rows = list(decision.rows)
    sources = []
    if report_path is not None:
        sources.append(f"report {report_path}")
    if profile_path is not None:
        sources.append(f"profile {profile_path}")
    out.write(f"{', '.join(sources)}; criteria {decision.criteria_text}\n")
    out.write(f"grinding decision {how}: {decision.headline()}\n")
    for line in decision.not_ground_lines(km=args.km):
        out.write(line + "\n")
    odometry = _odometry_warning(report)
    if odometry:
        out.write(odometry + "\n")
    if args.grinding:
        from corrmeas.geo import GpsTrack

        write_csv(rows, args.grinding, run=report.run if report is not None else None,
                  gps=GpsTrack.of(report.gps_track) if report is not None else None,
                  not_ground=decision.fixed_frequency)
        out.write(f"grinding list: {len(rows)} row(s) -> {args.grinding}\n")
    if args.html:
        _write_html(args, report, report_path, profile_path, chans, criteria, acceptance,
                    decision)
        out.write(f"wrote {args.html}\n")
    if not args.grinding and not args.html:
        out.write(format_table(rows, decision.gap_m, km=args.km) + "\n")
        for f in decision.isolated:
            ch = "" if f.channel is None else f" ch{f.channel}"
            where = (f"{km_text(f.start_m)}–{km_text(f.end_m)}" if args.km
                     else f"{f.start_m:.3f}–{f.end_m:.3f} m")
            out.write(f"isolated {f.kind}, {f.rail} rail{ch}, {where}: "
                      "its own treatment, not ground\n")
    return EXIT_OK


def _odometry_warning(report: Any) -> str:
    """The replay's odometry check, when it warns (above 1 %)."""
    from corrmeas.report_format import odometry_warning

    odometry = report.summary.get("odometry") if report is not None else None
    if not isinstance(odometry, dict) or odometry.get("status") not in ("warn", "unreliable"):
        return ""
    return odometry_warning(odometry)


def _criteria(args: argparse.Namespace, report: Any) -> Any:
    """The criteria asked for, else those the replay judged by (if a preset), else the
    default."""
    from corrmeas.standards.acceptance import PRESETS, load_criteria

    spec = args.criteria
    recorded = (report.grinding_decision or {}).get("criteria") if report is not None else None
    if spec is None and recorded in PRESETS:
        spec = recorded
    criteria = load_criteria(spec)
    if args.stretch_m is not None:
        criteria = criteria.with_(stretch_m=args.stretch_m)
    return criteria


def _decision(args: argparse.Namespace, report: Any, acceptance: list[Any],
              criteria: Any) -> tuple[Any, str]:
    """The replay's recorded decision, unless other criteria are asked for (or none was
    recorded): then :func:`~corrmeas.standards.grinding.decide` from the same inputs."""
    from corrmeas.standards.fixedfrequency import of_run
    from corrmeas.standards.grinding import GrindingDecision, decide

    fixed = _fixed_frequency(args.diagnosis) if args.diagnosis else []
    asked = (args.criteria is not None or args.stretch_m is not None or args.gap_m is not None
             or bool(args.diagnosis))
    if report is not None and report.grinding_decision is not None and not asked:
        return (GrindingDecision.from_dict(report.grinding_decision, report.path,
                                           report.findings), "(the replay's)")
    if fixed and not acceptance:
        raise ConfigError("--diagnosis needs the profile (the band values to keep the "
                          "fixed-frequency components out of): give --profile")
    findings = report.findings if report is not None else None
    # the run's own evidence, as the replay judged it, and what the diagnosis adds
    fixed = [*of_run(findings or ()), *fixed]
    gap = 10.0 if args.gap_m is None else args.gap_m
    why = "as asked" if asked else "(the report records none)"
    return (decide(acceptance, findings, criteria, gap_m=gap, fixed_frequency=fixed),
            f"judged here {why}")


def _fixed_frequency(path: str) -> list[Any]:
    """The fixed-frequency components of a diagnosis JSON."""
    import json

    from corrmeas.standards.grinding import FixedFrequency

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"cannot read diagnosis {path}: {err.strerror or err}") from err
    except ValueError as err:
        raise ConfigError(f"{path}: not a JSON diagnosis: {err}") from err
    return FixedFrequency.from_diagnosis(doc, path)


def _write_html(
    args: argparse.Namespace,
    report: Any,
    report_path: Path | None,
    profile_path: Path | None,
    chans: list[Any],
    criteria: Any,
    acceptance: list[Any],
    decision: Any,
) -> None:
    from corrmeas.dynamics.discrete import support_table
    from corrmeas.reporting.html import ReportContent, SpectrumEntry, write_html
    from corrmeas.sinks.profile import read_roughness_label
    from corrmeas.standards.defects import DipInput, ImpactVehicle, assess_dips
    from corrmeas.standards.en15610 import roughness_spectrum

    notes: list[str] = []  # the odometry warning is the page's banner (html.odometry_status)
    spectra = []
    support = support_table(read_roughness_label(profile_path) if profile_path else None)
    for c in chans:
        p = c.profile
        try:
            levels, spikes = roughness_spectrum(p.height_m, p.dx_m, valid=p.usable,
                                                segment_m=args.segment_m)
        except ConfigError as err:
            notes.append(f"{c.label}: no roughness spectrum ({err})")
            continue
        levels, excess = without_support(levels, p, support)
        if (excess > 0.3).any():
            worst = int(np.argmax(excess))
            notes.append(f"{c.label}: the sleepers' passing modulation taken out of the "
                         f"1/3-octave levels (up to {excess[worst]:.1f} dB, at "
                         f"{levels.nominal_wavelength_m[worst] * 1e3:g} mm)")
        spectra.append(SpectrumEntry(c.label, levels, len(spikes.spikes)))
    vehicle = ImpactVehicle()
    run_toml = (report.run.get("config_toml") if report is not None else None) or ""
    if args.vehicle:
        from corrmeas.config import load_config

        vehicle = ImpactVehicle.from_vehicle(load_config(args.vehicle).vehicle)
    elif run_toml:  # the run's own vehicle, as the replay used it
        from corrmeas.config import parse_config

        vehicle = ImpactVehicle.from_vehicle(
            parse_config(run_toml, where=f"{report_path} (run configuration)").vehicle)
    if args.impact_speed is not None:
        vehicle = ImpactVehicle(vehicle.unsprung_mass_kg, vehicle.static_load_n,
                                vehicle.k_hertz_n_per_m, args.impact_speed)
    notes.append(f"P1/P2 for m_u {vehicle.unsprung_mass_kg:g} kg, Q_st "
                 f"{vehicle.static_load_n / 1e3:.1f} kN, k_H {vehicle.k_hertz_n_per_m:.3g} N/m, "
                 + ("the speed measured at each dip" if vehicle.speed_ms is None
                    else f"v {vehicle.speed_ms:g} m/s")
                 + "; track m_t 245 kg, k_t 150 MN/m, c_t 55 kN·s/m, m_e 30 kg")
    findings = report.findings if report is not None else ()
    dips = [DipInput(f.rail, f.kind, f.chainage_m, f.start_m, f.end_m,
                     (f.depth_um or 0.0) * 1e-6, f.channel, f.speed_ms)
            for f in findings if f.kind in ("weld", "joint", "squat") and f.depth_um is not None]
    profiles = {c.channel: c.profile for c in chans}
    assessed = assess_dips(dips, profiles, vehicle)
    srcs = {}
    if report_path is not None:
        srcs["report"] = str(report_path)
    if profile_path is not None:
        srcs["profile"] = str(profile_path)
    title = "corrmeas report"
    if report is not None and report.summary.get("source"):
        title += f": {report.summary['source']}"
    if report is not None and report.run:
        r = report.run
        notes.insert(0, "Run: " + "; ".join(
            f"{k} {r[k]}" for k in ("start_time", "vehicle", "line", "track", "direction",
                                    "corrmeas_version", "config_sha256") if r.get(k)))
    content = ReportContent(
        title=title,
        summary=report.summary if report is not None else {},
        sources=srcs,
        criteria=criteria,
        acceptance=acceptance,
        grinding=list(decision.rows),
        grinding_headline=decision.headline(),
        not_ground=decision.not_ground_lines(),
        spectra=spectra,
        dips=assessed,
        findings=findings,
        notes=notes,
        wheels=report.wheels if report is not None else (),
        rail_estimate=report.rail_estimate if report is not None else "",
        axle_agreement=report.axle_agreement if report is not None else (),
    )
    write_html(args.html, content)
