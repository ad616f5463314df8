"""`corrmeas transfer` and the CLI's error contract (one line, exit code 2)."""

import csv
import subprocess
import sys

import numpy as np
import pytest

from corrmeas.cli import main
from corrmeas.dynamics.discrete import DiscreteRail, bay_mean_transfer
from corrmeas.dynamics.presets import load_track
from corrmeas.dynamics.transfer import axlebox_transfer


def test_csv_has_exact_columns_and_consistent_values(tmp_path):
    out = tmp_path / "h.csv"
    assert main(["transfer", "--f-min", "2", "--f-max", "2000", "--points", "50",
                 "--csv", str(out)]) == 0
    with out.open() as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data = np.array([[float(v) for v in row] for row in reader])
    assert header == ["f_hz", "wheel_abs", "rail_abs", "hertz_abs", "total_abs",
                      "total_phase_rad"]
    assert data.shape == (50, 6)
    np.testing.assert_allclose(data[[0, -1], 0], [2.0, 2000.0])
    assert np.allclose(np.diff(np.log(data[:, 0])), np.log(1000.0) / 49)  # log-spaced
    t = axlebox_transfer(data[:, 0], load_track("seed-ballasted").double, 350.0, 1.4e9)
    np.testing.assert_allclose(data[:, 4], np.abs(t.total), rtol=1e-15)
    np.testing.assert_allclose(data[:, 5], np.angle(t.total), rtol=1e-15)
    np.testing.assert_allclose(data[:, 1], 1 / (2 * np.pi * data[:, 0]) ** 2, rtol=1e-12)


def test_single_beam_option_changes_rail_column(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    main(["transfer", "--points", "10", "--csv", str(a)])
    main(["transfer", "--points", "10", "--rail", "single", "--csv", str(b)])
    ra = np.loadtxt(a, delimiter=",", skiprows=1)[:, 2]
    rb = np.loadtxt(b, delimiter=",", skiprows=1)[:, 2]
    assert not np.allclose(ra, rb, rtol=0.01)


def test_discrete_rail_option_is_the_bay_mean(tmp_path):
    """--rail discrete: the wheel's mean over a sleeper bay; the double beam away from the
    pinned–pinned region, the bay mean's own values in it."""
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    args = ["transfer", "--f-min", "100", "--f-max", "2000", "--points", "60"]
    assert main([*args, "--csv", str(a)]) == 0
    assert main([*args, "--rail", "discrete", "--csv", str(b)]) == 0
    da, db = (np.loadtxt(x, delimiter=",", skiprows=1) for x in (a, b))
    f = db[:, 0]
    mean = bay_mean_transfer(f, DiscreteRail(load_track("seed-ballasted").double, 0.6),
                             350.0, 1.4e9)
    np.testing.assert_allclose(db[:, 4], np.abs(mean.total), rtol=1e-12)
    low = f < 500
    assert np.abs(20 * np.log10(db[low, 4] / da[low, 4])).max() < 0.15
    near = (f > 1100) & (f < 1500)
    assert np.abs(20 * np.log10(db[near, 4] / da[near, 4])).max() > 1.0


def test_prints_table_without_csv(capsys):
    assert main(["transfer", "--points", "3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split() == ["f_hz", "wheel_abs", "rail_abs", "hertz_abs", "total_abs",
                                "total_phase_rad"]
    assert len(lines) == 4


def test_plot_writes_png(tmp_path):
    png = tmp_path / "fig23.png"
    assert main(["transfer", "--points", "20", "--csv", str(tmp_path / "x.csv"),
                 "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def _run(*args):
    return subprocess.run([sys.executable, "-m", "corrmeas.cli", *args],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["transfer", "--f-min", "-5"], "--f-min"),
        (["transfer", "--f-min", "100", "--f-max", "10"], "--f-max"),
        (["transfer", "--track", "no-such-preset"], "no-such-preset"),
        (["transfer", "--points", "1"], "--points"),
        (["transfer", "--unsprung-mass", "0"], "--unsprung-mass"),
        (["transfer", "--rail", "discrete", "--track", "embedded-rail"], "sleeper_spacing_m"),
    ],
)
def test_bad_arguments_one_line_exit_2(args, named):
    r = _run(*args)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1
    assert named in r.stderr
    assert "Traceback" not in r.stderr


def test_toml_missing_parameter_named(tmp_path):
    from importlib import resources

    src = resources.files("corrmeas.dynamics").joinpath("presets", "nikex.toml").read_text()
    bad = "\n".join(line for line in src.splitlines() if not line.startswith("pad_damping"))
    p = tmp_path / "mytrack.toml"
    p.write_text(bad)
    r = _run("transfer", "--track", str(p))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert "double_beam.pad_damping_Ns_per_m2" in r.stderr


def test_hammer_command_prints_fitted_parameters():
    from corrmeas.dynamics.hammer import embedded_rail_csv

    r = _run("hammer", str(embedded_rail_csv()))
    assert r.returncode == 0, r.stderr
    line = next(s for s in r.stdout.splitlines() if "natural frequency" in s)
    assert abs(float(line.split()[2]) - 180.0) < 0.5


def test_hammer_command_bad_file_one_line(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("time_s,force_1_n\n0,1\n")
    r = _run("hammer", str(p))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
