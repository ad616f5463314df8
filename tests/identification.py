"""Identification harness: runs over one stretch at several speeds, simulated by
firmware_sim's independent tier over a track whose pad and foundation differ from the
preset, measured with the preset (``corrmeas identify``; tests/test_identify.py and
benchmarks/identification.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.trackfit import DoubleBeamFit, track_toml
from firmware_sim.hammer import scaled_track
from tests.accuracy import START, TEMPLATE

BASE = "seed-ballasted"


def true_track(folder: Path, pad: float, foundation: float, base: str = BASE,
               name: str = "truth-track") -> Path:
    """The simulated track (the base with pad and foundation scaled, damping with them),
    as a track TOML ``name``.toml in ``folder``."""
    b = load_track(base)
    true = scaled_track(b, pad, foundation)
    fit = DoubleBeamFit(true.double, b, (), {}, {}, 0.0, (0.0, 0.0), 0)
    path = folder / f"{name}.toml"
    path.write_text(track_toml(fit, name="truth", provenance=f"{base} pad x{pad} "
                               f"foundation x{foundation}", how="for the simulation"))
    return path


def scenario(track: str, speed_kmh: float, length_m: float, seed: int, noise_ms2: float = 0.05,
             sections: str = "") -> str:
    """A straight run at constant speed over ISO 3095-level roughness; ``sections``:
    ``[[track.section]]`` tables added to its [track]."""
    text = (TEMPLATE.format(track=track, start=START, seed=seed, length=length_m,
                            speed=speed_kmh, features="")
            .replace('spectrum = "smooth"', 'spectrum = "iso3095"')
            .replace("noise_rms_ms2 = 0.05", f"noise_rms_ms2 = {noise_ms2}"))
    if sections:
        text = text.replace("[run]\n", sections + "\n[run]\n", 1)
    return text


def vehicle_toml(folder: Path, base: str = BASE, sections: str = "") -> Path:
    """The measurement's configuration: the scenario's vehicle, DAQ and channel, the preset
    (and ``sections``)."""
    text = scenario(base, 40.0, 100.0, 0, sections=sections)
    cut = text.index("[sim]")
    path = folder / "vehicle.toml"
    path.write_text(text[:cut])
    return path


def simulate_runs(folder: Path, pad: float, foundation: float, speeds_kmh: list[float],
                  length_m: float = 200.0, seed: int = 3, noise_ms2: float = 0.05,
                  sections: str = "", base: str = BASE) -> list[Path]:
    """Recorded runs (MCAP, by ``firmware-sim run``) at each speed over the scaled ``base``
    track (and ``sections``, whose models the caller puts in ``folder``)."""
    true_track(folder, pad, foundation, base)
    runs = []
    for v in speeds_kmh:
        sc = folder / f"run-{v:g}.toml"
        sc.write_text(scenario("truth-track.toml", v, length_m, seed, noise_ms2, sections))
        out = folder / f"run-{v:g}.mcap"
        r = subprocess.run([sys.executable, "-m", "firmware_sim.cli", "run", str(sc), "--mcap",
                            str(out), "--overwrite"], capture_output=True, text=True,
                           timeout=900)
        if r.returncode != 0:
            raise RuntimeError(f"firmware-sim run {sc}: {r.stderr.strip()}")
        runs.append(out)
    return runs


STRETCH = (START + 20.0, None)  # from 20 m after the start (the filters settle) to the end
