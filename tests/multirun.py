"""Several simulated runs over the same stretch (for the diagnosis and trend tests).

Every run is simulated with firmware_sim's *independent* tier (discretely supported
rail, non-linear Hertz contact), recorded to MCAP, and replayed through the
measurement chain like ``corrmeas replay RUN --report STEM.report.json --profile
STEM.parquet`` would (in-process, no Rerun output). The runs share the rail: the
same roughness seed and explicit feature phases; each has its own scenario seed
(sensor noise), speed, date and, if asked, a misstated start chainage.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from corrmeas.analysis.profile import Profile
from corrmeas.config import parse_config
from corrmeas.session import Outputs, Session
from corrmeas.sources.files import open_recording
from firmware_sim.run import record
from firmware_sim.scenario import parse_scenario

START = 1000.0

TEMPLATE = """
[vehicle]
name = "multirun"
wheel_diameter_m = 0.92
tacho_pulses_per_rev = 1024
unsprung_mass_kg = 350.0
static_wheel_load_n = 73550.0
[daq]
sample_rate_hz = 25600
[[channel]]
index = 0
rail = "left"
axle = 1
[track]
model = "seed-ballasted"
[run]
start_chainage_m = {start}
direction = "increasing"
[sim]
seed = {seed}
length_m = {length}
physics = "independent"
start_time = {date}
chainage_error_m = {error}
[speed]
initial_kmh = {speed}
{segments}
[rail.left.roughness]
spectrum = "smooth"
seed = 4242
[sensor]
noise_rms_ms2 = 0.05
{features}
"""


@dataclass(frozen=True)
class RunSpec:
    """One run: speed (constant, or accelerating to ``final_kmh``), date, features."""

    name: str
    speed_kmh: float
    features: str
    seed: int
    length_m: float = 80.0
    date: str = "2024-01-01T08:00:00Z"
    chainage_error_m: float = 0.0
    final_kmh: float | None = None
    extra: str = ""

    def scenario_text(self) -> str:
        if self.final_kmh is None:
            seg = f'[[speed.segment]]\nkind = "cruise"\ndistance_m = {self.length_m}\n'
        else:
            seg = (f'[[speed.segment]]\nkind = "accelerate"\nspeed_kmh = {self.final_kmh}\n'
                   f"distance_m = {self.length_m}\n")
        return TEMPLATE.format(start=START, seed=self.seed, length=self.length_m,
                               date=self.date, error=self.chainage_error_m,
                               speed=self.speed_kmh, segments=seg,
                               features=self.features + self.extra)


def simulate(spec: RunSpec, folder: Path) -> Path:
    """Record the run to ``folder/NAME.mcap`` and replay it to ``NAME.report.json`` and
    ``NAME.parquet`` beside it; returns the MCAP path."""
    sc = parse_scenario(spec.scenario_text(), where=f"{spec.name}.toml")
    mcap = folder / f"{spec.name}.mcap"
    record(sc, mcap, physics="independent")
    rec = open_recording(mcap)
    assert rec.config_toml
    cfg = parse_config(rec.config_toml)
    session = Session(cfg, Outputs(report=folder / f"{spec.name}.report.json",
                                   profile=folder / f"{spec.name}.parquet"), source=str(mcap))
    for batch in rec.batches():
        session.feed(batch)
    session.close()
    return mcap


def corrugation(start: float, end: float, wavelength_m: float, ptp_um: float) -> str:
    """A ``[[rail.left.corrugation]]`` table (1 m tapers, phase 0)."""
    return (f"[[rail.left.corrugation]]\nstart_m = {start}\nend_m = {end}\n"
            f"wavelength_m = {wavelength_m}\nptp_m = {ptp_um * 1e-6}\ntaper_m = 1.0\n"
            "phase_deg = 0.0\n")


def resonance(start: float, end: float, frequency_hz: float, ptp_um: float) -> str:
    """A ``[[rail.left.resonance]]`` table (1 m tapers, phase 0)."""
    return (f"[[rail.left.resonance]]\nstart_m = {start}\nend_m = {end}\n"
            f"frequency_hz = {frequency_hz}\nptp_m = {ptp_um * 1e-6}\ntaper_m = 1.0\n"
            "phase_deg = 0.0\n")


def write_profile(path: Path, profile: Profile, channel: int = 0) -> None:
    """Write ``profile`` as a ``--profile`` Parquet export (the columns and metadata of
    :mod:`corrmeas.sinks.profile`; only usable points, like the replay)."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    ok = np.flatnonzero(profile.usable)
    first = round(profile.x0_m / profile.dx_m)
    speed = (np.full(profile.n_samples, np.nan) if profile.speed_ms is None
             else profile.speed_ms)
    schema = pa.schema(
        [("channel", pa.int8()), ("rail", pa.string()), ("index", pa.int64()),
         ("chainage_m", pa.float64()), ("height_m", pa.float64()), ("speed_ms", pa.float32())],
        metadata={"dx_m": repr(profile.dx_m), "chainage_start_m": repr(profile.chainage_start_m),
                  "chainage_sign": str(profile.chainage_sign), "height_unit": "m"},
    )
    cols = {
        "channel": np.full(ok.size, channel, np.int8),
        "rail": np.full(ok.size, profile.rail),
        "index": first + ok.astype(np.int64),
        "chainage_m": profile.chainage_at(profile.x0_m + ok * profile.dx_m),
        "height_m": profile.height_m[ok],
        "speed_ms": speed[ok].astype(np.float32),
    }
    pq.write_table(pa.table(cols, schema=schema), str(path))
