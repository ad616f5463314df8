"""`corrmeas identify`: the track from runs at different speeds (tests/identification.py),
against the independent tier's truth; and its refusals."""

from __future__ import annotations

import subprocess
import sys

import pytest

from corrmeas.dynamics.presets import load_track
from tests.identification import START, simulate_runs, vehicle_toml


def _identify(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "corrmeas.cli", "identify", *args],
                          capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """40 and 80 km/h over 200 m of ballasted track with pad ×1.3, foundation ×0.7."""
    folder = tmp_path_factory.mktemp("identify")
    paths = simulate_runs(folder, 1.3, 0.7, [40.0, 80.0])
    return folder, paths, vehicle_toml(folder)


def test_runs_at_two_speeds_identify_pad_and_foundation_within_10_percent(runs):
    folder, (slow, fast), vehicle = runs
    out = folder / "identified.toml"
    r = _identify(str(slow), str(fast), "--vehicle", str(vehicle), "--from-m",
                  str(START + 20), "--to-m", str(START + 200), "--track-out", str(out))
    assert r.returncode == 0, r.stderr
    base = load_track("seed-ballasted").double
    got = load_track(out).double
    for name, scale in (("k1", 1.3), ("c1", 1.3), ("k2", 0.7), ("c2", 0.7)):
        assert getattr(got, name) == pytest.approx(scale * getattr(base, name), rel=0.10), name
    line = next(s for s in r.stdout.splitlines() if "disagree" in s)
    before, after = (float(w) for w in line.split() if w.replace(".", "").isdigit())
    assert before > 1.5  # the preset's spectra disagree between the speeds ...
    assert after < 0.5   # ... the identified track's agree
    # the identified model measures: a run replayed with it
    import corrmeas

    (folder / "with-identified.toml").write_text(
        vehicle.read_text().replace('model = "seed-ballasted"', 'model = "identified.toml"', 1))
    result = corrmeas.replay(slow, folder / "with-identified.toml")
    assert result.config.track.default.double == got
    assert result.damage is None
    assert result.summary.distance_m > 150.0


@pytest.mark.parametrize(("args", "said"), [
    (["one"], "1 run given"),
    (["same"], "speeds too close"),
    (["short"], "m of usable geometry in the stretch; need >= 100 m"),
])
def test_refusals_one_line_exit_3(runs, args, said):
    folder, (slow, fast), vehicle = runs
    again = folder / "run-40-again.mcap"  # another run at the same speed
    again.write_bytes(slow.read_bytes())
    paths = {"one": [str(slow)], "same": [str(slow), str(again)],
             "short": [str(slow), str(fast)]}[args[0]]
    extra = ["--from-m", str(START + 20), "--to-m", str(START + 80)] if args[0] == "short" \
        else []
    r = _identify(*paths, "--vehicle", str(vehicle), *extra)
    assert r.returncode == 3, r.stderr
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    assert said in r.stderr


def test_per_section_builds_a_register_from_runs(tmp_path):
    """Ballasted track with a 140 m Nikex stretch in it, both with pad ×1.3 and foundation
    ×0.7: --per-section identifies the Nikex section (and writes its [[track.section]]
    entry with the identified model), k1 within 10 %."""
    import tomllib

    from tests.identification import true_track

    true_track(tmp_path, 1.3, 0.7, base="nikex", name="truth-nikex")
    lo, hi = START + 140.0, START + 280.0
    sim = f'[[track.section]]\nstart_m = {lo}\nend_m = {hi}\nmodel = "truth-nikex.toml"\n'
    meas = f'[[track.section]]\nstart_m = {lo}\nend_m = {hi}\nmodel = "nikex"\n'
    slow, fast = simulate_runs(tmp_path, 1.3, 0.7, [40.0, 80.0], length_m=300.0, sections=sim)
    vehicle = vehicle_toml(tmp_path, sections=meas)
    out = tmp_path / "register.toml"
    r = _identify(str(slow), str(fast), "--vehicle", str(vehicle), "--per-section",
                  "--track-out", str(out))
    assert r.returncode == 0, r.stderr + r.stdout
    (entry,) = tomllib.loads(out.read_text())["track"]["section"]
    assert (entry["start_m"], entry["end_m"]) == (lo, hi)
    got = load_track(tmp_path / entry["model"]).double
    assert got.k1 == pytest.approx(1.3 * load_track("nikex").double.k1, rel=0.10)
