"""``corrmeas validate``: parser, inputs, the printed table, JSON, CSV and the figure.

Wired into :mod:`corrmeas.cli` with::

    from corrmeas.runs.validate_cli import add_validate_parser
    add_validate_parser(sub)

The comparison itself is :mod:`corrmeas.runs.validate`.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any, TextIO

from corrmeas.argtypes import positive
from corrmeas.errors import EXIT_DAMAGED, EXIT_OK, ConfigError

_UM = 1e6


def add_validate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``corrmeas validate RUN --reference REF.csv [...]``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "validate",
        help="check a run against a reference profile (a corrugation trolley's), EN 13231-3 "
        "Annex A",
        description="Reads a reference profile from CSV (columns by their header's units: "
        "distance_m or chainage_m, height_um or height_m; no header: distance m, height µm; "
        ".csv.gz too), aligns it to the run's chainage by cross-correlation with an offset and "
        "a distance scale, and compares the two on the stretch they share: band RMS and "
        "median moving peak-to-peak (10–30, 30–100, 100–300, 300–1000 mm), EN 15610 "
        "1/3-octave levels and the coherence per band. The verdict is EN 13231-3 Annex A's "
        "(band RMS within 1 / 1 / 2 µm of the reference in the three short bands; more with "
        "--tolerance-um). RUN is a recorded MCAP run (replayed), a --profile export or a "
        "stem.",
    )
    p.add_argument("run", metavar="RUN", help="recorded MCAP run, Parquet profile or stem")
    p.add_argument("--reference", required=True, metavar="REF.csv",
                   help="reference profile (CSV or CSV.gz)")
    p.add_argument("--vehicle", metavar="V.toml",
                   help="replay the recorded run with this configuration (default: its own)")
    p.add_argument("--rail", choices=("left", "right"), default="left",
                   help="rail of the run the reference measured (left)")
    p.add_argument("--channel", type=int, metavar="N",
                   help="channel of the run (default: the lowest on --rail)")
    p.add_argument("--from-m", type=float, metavar="A", help="compare from this chainage, m")
    p.add_argument("--to-m", type=float, metavar="B", help="compare up to this chainage, m")
    p.add_argument("--ref-start-m", type=float, default=0.0, metavar="C",
                   help="added to the reference's positions (a trolley's distance from its "
                   "start: the chainage it started at), m (0)")
    p.add_argument("--max-lag-m", type=positive("--max-lag-m"), default=20.0, metavar="M",
                   help="offsets searched within ±M, m (20)")
    p.add_argument("--tolerance-um", action="append", metavar="BAND=UM",
                   help="allowed band-RMS difference, e.g. 300-1000mm=5 (repeatable; "
                   "overrides Annex A's for its band)")
    p.add_argument("--json", metavar="OUT.json", help="write the comparison as JSON")
    p.add_argument("--csv", metavar="OUT.csv", help="write the band and 1/3-octave tables")
    p.add_argument("--plot", metavar="OUT.png", help="both profiles over a metre, both spectra")
    p.add_argument("--plot-at-m", type=float, metavar="C",
                   help="chainage where the plotted metre starts (default: mid-stretch)")
    from corrmeas.outputs import add_overwrite_option

    add_overwrite_option(p)
    p.set_defaults(func=validate_main)
    return p


def _tolerances(given: list[str] | None) -> dict[str, float]:
    from corrmeas.runs.validate import ANNEX_A_TOLERANCE_M

    tol = dict(ANNEX_A_TOLERANCE_M)
    for item in given or []:
        name, sep, value = item.partition("=")
        try:
            v = float(value) * 1e-6
        except ValueError:
            v = math.nan
        if not sep or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"--tolerance-um {item!r}: expected BAND=UM with UM > 0, "
                              "e.g. 300-1000mm=5")
        tol[name.strip()] = v
    return tol


def _run_profile(args: argparse.Namespace) -> tuple[Any, str, str | None, Any]:
    """The run's chosen channel (a ChannelProfile), what was read, any damage, and the
    run's ``roughness`` label (from its report or its profile; {} where neither says)."""
    if args.vehicle:
        from corrmeas.offline import replay

        if not Path(args.run).is_file() or args.run.lower().endswith((".parquet", ".json",
                                                                      ".csv", ".gz")):
            raise ConfigError(f"--vehicle replays a recorded run (MCAP or CAN log); "
                              f"{args.run} is not one")
        result = replay(args.run, args.vehicle, batch_frames=None, keep_profiles=True)
        chans, source, damage = result.profiles(), f"replayed {args.run} with {args.vehicle}", \
            result.damage
        roughness = result.report.get("roughness", {})
    else:
        from corrmeas.runs.compare import load_run
        from corrmeas.sinks.profile import read_roughness_label

        r = load_run(args.run)
        chans, source, damage = r.profiles, "; ".join(r.sources), r.damage
        roughness = (r.raw_report or {}).get("roughness") or next(
            (read_roughness_label(Path(c.source)) for c in chans
             if str(c.source).endswith(".parquet")), {})
    chans = [c for c in chans if c.channel is not None]
    if not chans:
        raise ConfigError(f"{args.run}: no channel profile (a recorded run or a --profile "
                          "Parquet export is needed)")
    if args.channel is not None:
        pick = [c for c in chans if c.channel == args.channel]
        what = f"channel {args.channel}"
    else:
        pick = sorted((c for c in chans if c.rail == args.rail), key=lambda c: c.channel or 0)
        what = f"{args.rail} rail"
    if not pick:
        have = ", ".join(f"ch{c.channel} {c.rail}" for c in chans)
        raise ConfigError(f"{args.run}: no {what} (channels: {have})")
    return pick[0], source, damage, roughness


def _reference(path: str, start_m: float) -> Any:
    from corrmeas.analysis.profile import Profile
    from corrmeas.reporting.inputs import read_profiles

    if not Path(path).is_file():
        raise ConfigError(f"--reference {path} does not exist")
    (c,) = read_profiles(path)
    if c.channel is not None:
        raise ConfigError(f"--reference {path}: a Parquet profile; the reference is a CSV")
    p = c.profile
    return Profile(p.rail, p.dx_m, p.x0_m + start_m, 0.0, 1, p.height_m, p.valid)


def validate_main(args: argparse.Namespace, out: TextIO | None = None,
                  err: TextIO | None = None) -> int:
    """Run ``corrmeas validate``."""
    from corrmeas.outputs import check_output
    from corrmeas.runs.refalign import AlignSettings
    from corrmeas.runs.validate import ValidateSettings, check_spacing, validate

    out = out or sys.stdout
    err = err or sys.stderr
    for opt in ("json", "csv", "plot"):
        if getattr(args, opt):
            check_output(getattr(args, opt), f"--{opt}", args.overwrite)
    settings = ValidateSettings(tolerance_m=_tolerances(args.tolerance_um),
                                align=AlignSettings(max_lag_m=args.max_lag_m))
    ref = _reference(args.reference, args.ref_start_m)
    check_spacing(ref, settings, args.reference)
    from corrmeas.dynamics.discrete import support_table

    chan, source, damage, roughness = _run_profile(args)
    v = validate(chan.profile, ref, settings, from_m=args.from_m, to_m=args.to_m,
                 where=args.reference, support=support_table(roughness))
    out.write(f"run: {args.run} ({source}), {chan.label}\n"
              f"reference: {args.reference}, {ref.dx_m * 1e3:g} mm spacing\n")
    out.write(format_validation(v) + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(validation_dict(v, args), indent=2,
                                              allow_nan=False) + "\n", encoding="utf-8")
        out.write(f"wrote {args.json}\n")
    if args.csv:
        write_validation_csv(args.csv, v)
        out.write(f"wrote {args.csv}\n")
    if args.plot:
        write_validation_plot(Path(args.plot), v, args.plot_at_m)
        out.write(f"wrote {args.plot}\n")
    if damage:
        err.write(f"corrmeas: error: {damage}\n")
        return EXIT_DAMAGED
    return EXIT_OK


def _f(v: float | None, spec: str, width: int) -> str:
    if v is None or not math.isfinite(v):
        return " " * (width - 1) + "-"
    return format(v, f">{width}{spec}")  # spec may start with a sign: "+.2f"


def format_validation(v: Any) -> str:
    """The alignment, the Annex A table, the 1/3-octave table and the verdict."""
    a = v.alignment
    ru = "" if not math.isfinite(a.runner_up_correlation) else \
        f", next best peak {a.runner_up_correlation:.3f}"
    lines = [
        f"alignment: offset {a.offset_m:+.4f} m at reference position {a.anchor_m:.3f} m, "
        f"scale {a.scale:.5f} ({(a.scale - 1) * 100:+.3f} %), correlation {a.correlation:.3f}"
        f"{ru}; {a.pieces} pieces, residual {a.piece_residual_m * 1e3:.2f} mm",
        f"common stretch: {v.start_m:.3f}–{v.end_m:.3f} m chainage, "
        f"{v.common_length_m:.1f} m usable in both",
        "",
        f"{'band':<11}{'RMS run':>9}{'RMS ref':>9}{'diff':>8}{'allowed':>9}{'p-p run':>9}"
        f"{'p-p ref':>9}{'coh':>7}  verdict   (µm; EN 13231-3 Annex A)",
    ]
    for b in v.bands:
        verdict = "-" if b.ok is None else ("ok" if b.ok else "FAIL")
        allowed = None if b.allowed_m is None else b.allowed_m * _UM
        lines.append(
            f"{b.band:<11}{_f(b.rms_run_m * _UM, '.2f', 9)}{_f(b.rms_ref_m * _UM, '.2f', 9)}"
            f"{_f(b.diff_m * _UM, '.2f', 8)}{_f(allowed, '.2f', 9)}"
            f"{_f(b.ptp_run_m * _UM, '.2f', 9)}{_f(b.ptp_ref_m * _UM, '.2f', 9)}"
            f"{_f(b.coherence, '.3f', 7)}  {verdict}")
    lines += ["", f"{'λ mm':>7}{'run dB':>9}{'ref dB':>9}{'diff dB':>9}   (EN 15610, re 1 µm)"]
    for t in v.third_octave:
        note = "  coarse" if t.coarse else ""
        if t.support_excess_db > 0.3:
            note += f"  support-modulated: {t.support_excess_db:.2f} dB taken out"
        lines.append(f"{t.wavelength_m * 1e3:>7.1f}{_f(t.level_run_db, '.2f', 9)}"
                     f"{_f(t.level_ref_db, '.2f', 9)}{_f(t.diff_db, '.2f', 9)}{note}")
    lines += ["", f"verdict: {v.verdict.upper()}"]
    return "\n".join(lines)


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(y) for k, y in x.items()}
    if isinstance(x, list):
        return [_clean(y) for y in x]
    return x


def band_rows(v: Any) -> list[dict[str, Any]]:
    """The band table (µm, coherence)."""
    return [{"band": b.band, "rms_run_um": b.rms_run_m * _UM, "rms_ref_um": b.rms_ref_m * _UM,
             "diff_um": b.diff_m * _UM,
             "allowed_um": None if b.allowed_m is None else b.allowed_m * _UM, "ok": b.ok,
             "ptp_run_um": b.ptp_run_m * _UM, "ptp_ref_um": b.ptp_ref_m * _UM,
             "coherence": b.coherence} for b in v.bands]


def third_octave_rows(v: Any) -> list[dict[str, Any]]:
    """The 1/3-octave table (dB re 1 µm)."""
    return [{"wavelength_m": t.wavelength_m, "level_run_db": t.level_run_db,
             "level_ref_db": t.level_ref_db, "diff_db": t.diff_db, "coarse": t.coarse,
             "support_excess_db": t.support_excess_db}
            for t in v.third_octave]


def validation_dict(v: Any, args: argparse.Namespace | None = None) -> dict[str, Any]:
    """The JSON document of ``corrmeas validate --json``."""
    a = v.alignment
    doc = {
        "units": {"length": "m", "amplitude": "µm (fields *_um)", "level": "dB re 1 µm"},
        "run": None if args is None else args.run,
        "reference": None if args is None else args.reference,
        "offset_m": a.offset_m, "anchor_m": a.anchor_m, "scale": a.scale,
        "correlation": a.correlation, "runner_up_correlation": a.runner_up_correlation,
        "pieces": a.pieces, "piece_residual_m": a.piece_residual_m,
        "start_m": v.start_m, "end_m": v.end_m, "common_length_m": v.common_length_m,
        "bands": band_rows(v), "third_octave": third_octave_rows(v), "verdict": v.verdict,
    }
    return dict(_clean(doc))


VALIDATION_COLUMNS = ("table", "band", "wavelength_m", "rms_run_um", "rms_ref_um", "diff_um",
                      "allowed_um", "ok", "ptp_run_um", "ptp_ref_um", "coherence",
                      "level_run_db", "level_ref_db", "diff_db", "support_excess_db")


def write_validation_csv(path: str | Path, v: Any) -> None:
    """Both tables in one CSV: ``table`` is ``band`` or ``third_octave``; the columns that
    do not apply to a row are empty."""
    with Path(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=VALIDATION_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in band_rows(v):
            w.writerow({"table": "band", **{k: _cell(x) for k, x in r.items()}})
        for r in third_octave_rows(v):
            r.pop("coarse")
            w.writerow({"table": "third_octave", **{k: _cell(x) for k, x in r.items()}})


def _cell(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return f"{x:.6g}" if math.isfinite(x) else ""
    return str(x)


def write_validation_plot(path: Path, v: Any, at_m: float | None) -> None:
    """Both profiles band-passed to the bands' range over one metre from ``at_m`` (default:
    the middle of the common stretch), and both 1/3-octave spectra."""
    import numpy as np

    from corrmeas.analysis.bands import bandpass_kernel, filter_signal
    from corrmeas.sinks.figures import plot_validation

    p_run, p_ref = v.run, v.reference
    start = 0.5 * (v.start_m + v.end_m) - 0.5 if at_m is None else at_m
    if not v.start_m <= start <= v.end_m - 1.0:
        raise ConfigError(f"--plot-at-m {start:g}: the metre must lie in the common stretch "
                          f"{v.start_m:.3f}–{v.end_m:.3f} m")
    bands = v.settings.analysis.bands
    lo = min(b.shortest_m for b in bands)
    hi = max(b.longest_m for b in bands)
    f = v.settings.analysis.filters
    k = bandpass_kernel(1.0 / hi, 1.0 / lo, p_run.dx_m, f.transition_rel, f.attenuation_db)
    y_run, _ = filter_signal(p_run.height_m, p_run.usable, k)
    y_ref, _ = filter_signal(p_ref.height_m, p_ref.usable, k)
    c = p_run.x_m()
    sel = (c >= start) & (c <= start + 1.0)
    t = v.third_octave
    plot_validation(path, c[sel], y_run[sel], y_ref[sel],
                    np.array([x.wavelength_m for x in t]), np.array([x.level_run_db for x in t]),
                    np.array([x.level_ref_db for x in t]),
                    f"run against reference, {start:.2f}–{start + 1.0:.2f} m "
                    f"(verdict {v.verdict})", f"{lo * 1e3:g}–{hi * 1e3:g} mm")
