"""Short waves through the independent tier: line speed, the contact patch, what is reported.

A rail with the ISO 3095 limit spectrum, simulated by firmware_sim's independent tier
(non-linear Hertz, discrete supports; with point contact or its own Hertzian patch) and
reconstructed by the chain (``tests/shortwaves.py``). The table these tolerances come
from is printed by ``benchmarks/accuracy.py --shortwaves``.
"""

import numpy as np
import pytest

from corrmeas.dsp.contact import ContactPatch
from corrmeas.pipeline import PipelineSettings
from tests.shortwaves import (
    excess,
    judged,
    levels,
    line_amplitude_db,
    line_text,
    rms_errors,
    simulate_and_measure,
)

PATCH = 'contact_patch = "hertz"'  # the simulator's own patch: a = √(R·δ) = 6.0 mm
RAIL = PipelineSettings(roughness="rail")


@pytest.mark.parametrize("kmh", [30.0, 80.0, 120.0])
def test_point_contact_levels_from_10_mm_up_within_0_3_db(kmh):
    run = simulate_and_measure(kmh)
    lam, meas, rail = levels(run)
    ok = judged(lam)
    assert ok.sum() >= 13
    err = (meas - rail)[ok]
    assert np.abs(err).max() < 0.3, dict(zip((lam[ok] * 1e3).round(1), err.round(2), strict=False))
    # what the sleepers' passing added (the levels before the excess is taken out) is the
    # excess the quasi-static bay model predicts, to 0.3 dB
    raw = levels(run, corrected=False)[1]
    ex = excess(run, lam)
    modulated = ex > 0.3
    assert modulated.any() == (kmh >= 80)
    assert (np.abs(raw - rail - ex)[modulated] < 0.3).all()
    assert ((raw - rail)[modulated] > 0.3).all()
    rms = rms_errors(run)
    assert abs(rms[1]) < 0.02
    assert abs(rms[2]) < 0.02
    assert abs(rms[0]) < 0.05


def test_the_chain_itself_loses_nothing_at_120_kmh():
    """With the continuous-beam (linear) tier there is no track-model error: what is left
    is the chain's own short-wave loss (linear interpolation: −0.49 dB at 10 mm)."""
    continuous = PipelineSettings(supports="continuous")  # the linear tier's own track
    run = simulate_and_measure(120.0, physics="linear", settings=continuous)
    lam, meas, rail = levels(run)
    assert np.abs(meas - rail).max() < 0.1  # every band 7.9–315 mm
    lin = simulate_and_measure(120.0, physics="linear", settings=PipelineSettings(
        resampling="linear", supports="continuous"))
    lam, meas, rail = levels(lin)
    assert (meas - rail)[np.argmin(np.abs(lam - 0.01))] < -0.35


@pytest.mark.parametrize("kmh", [30.0, 80.0, 120.0])
def test_patch_corrected_rail_within_0_5_db_where_resolvable_and_marked_below(kmh):
    run = simulate_and_measure(kmh, contact=PATCH, settings=RAIL)
    limit = run.roughness["not_resolvable_below_m"]
    assert run.roughness["shows"] == "rail roughness"
    assert limit == pytest.approx(ContactPatch(0.00605).limit_wavelength_m, rel=0.01)
    lam, meas, rail = levels(run)
    resolvable = lam / 10**0.05 >= limit
    ok = judged(lam) & resolvable
    assert ok.sum() >= 11
    err = (meas - rail)[ok]
    assert np.abs(err).max() < 0.5, dict(zip((lam[ok] * 1e3).round(1), err.round(2), strict=False))
    # the analysis' section levels: bands reaching below the limit are not resolvable
    # (NaN, with the limit stated), never low levels
    sec = run.sections[len(run.sections) // 2]
    assert sec.shortest_measured_m == pytest.approx(limit)
    gone = sec.level_wavelength_m / 10**0.05 < limit
    assert gone.any()
    assert np.isnan(sec.level_db[gone]).all()
    assert np.isfinite(sec.level_db[~gone]).all()


def test_without_correction_the_effective_roughness_is_reported_and_labelled():
    """The default output is what the wheel felt through its patch: it matches the
    simulator's own patch average of the rail (and not the rail at short waves)."""
    run = simulate_and_measure(60.0, contact=PATCH)
    assert run.roughness["shows"] == "effective roughness"
    assert run.roughness["not_resolvable_below_m"] is None
    lam, meas, eff = levels(run, truth="effective")
    ok = judged(lam)
    assert np.abs((meas - eff)[ok]).max() < 0.3
    _, _, rail = levels(run)
    i = np.argmin(np.abs(lam - 0.02))
    assert meas[i] - rail[i] < -3.5  # the patch: about −4.2 dB at 20 mm
    # without the patch limit, the sections are measured down to the grid's flat band
    sec = run.sections[len(run.sections) // 2]
    assert sec.shortest_measured_m < 0.007
    assert np.isfinite(sec.level_db).all()


def test_roughness_command_marks_the_bands_the_patch_hides(tmp_path, capsys):
    """The profile says what it shows; ``corrmeas roughness`` on a rail-roughness profile
    gives no level to the bands reaching below the patch's limit."""
    from corrmeas.cli import main
    from corrmeas.session import Outputs, Session
    from firmware_sim.run import frames
    from firmware_sim.scenario import parse_scenario
    from tests.shortwaves import scenario_text

    sc = parse_scenario(scenario_text(60.0, 20.0, contact=PATCH), where="test")
    out = tmp_path / "rail.parquet"
    session = Session(sc.config, Outputs(profile=out), source="test", settings=RAIL)
    session.feed(frames(sc, physics="independent"))
    session.close()
    assert main(["roughness", str(out), "--channel", "0"]) == 0
    text = capsys.readouterr().out
    assert "shows: rail roughness" in text
    rows = {line.split()[0]: line for line in text.splitlines()
            if line.strip() and line.split()[0].replace(".", "").isdigit()}
    assert "not resolvable" in rows["12.5"]
    assert "not resolvable" in rows["10"]
    assert "not resolvable" not in rows["16"]
    assert "13.9 mm" in text


@pytest.mark.parametrize(("hz", "tol_db"), [(1100.0, 0.15), (1550.0, 0.15), (1250.0, 2.0)])
def test_corrugation_line_amplitude_on_sleepers_at_120_kmh(hz, tol_db):
    """A 20 µm corrugation line on the sleepered rail: off the pinned–pinned peak the bay
    mean gives its amplitude (the part coherent with the rail) within 0.15 dB where the
    continuous beam is 0.4–0.6 dB off at 1.55 kHz; at the peak (1.25 kHz) the quasi-static
    bay mean over-reads by up to 2 dB — the wheel's travel during the rail's decay
    (Doppler, f_pp ± v/2d) is not in it (docs/dynamics.md)."""
    lam = 120.0 / 3.6 / hz
    run = simulate_and_measure(120.0, 60.0, extra=line_text(lam), roughness_db=-30.0)
    err = line_amplitude_db(run, lam)
    assert abs(err) < tol_db
    if hz == 1250.0:
        assert err > 0.5  # the limit as documented: reads high at the peak
    if hz == 1550.0:
        cont = simulate_and_measure(120.0, 60.0, extra=line_text(lam), roughness_db=-30.0,
                                    settings=PipelineSettings(supports="continuous"))
        assert line_amplitude_db(cont, lam) > 0.4
