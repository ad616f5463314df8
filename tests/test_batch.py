"""``corrmeas batch`` on real Dask worker processes: per-run outputs, the fleet table, the
skipping of finished runs, the failure listing; a separately started scheduler and workers;
a worker killed mid-run; the batch itself killed and started again."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import corrmeas
from corrmeas.cli import main
from corrmeas.runs import batch, fleet
from tests.batchruns import (
    corrmeas_cmd,
    dask_cmd,
    env,
    free_port,
    make_runs,
    start,
    table_rows,
    wait_for,
)

pytestmark = pytest.mark.slow

GOOD = ("r0", "r1", "r2", "r3")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_runs(tmp_path_factory.mktemp("batch-runs"))


@pytest.fixture(scope="module")
def first_pass(runs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Path, int, str]:
    """One batch of every run on a LocalCluster of 2 worker processes, with --profile."""
    out = tmp_path_factory.mktemp("batch-out")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["batch", *map(str, runs.values()), "--out", str(out), "--workers", "2",
                     "--profile", "--no-progress"])
    return out, code, buf.getvalue()


def test_batch_writes_each_run_and_the_fleet_table(runs, first_pass):
    out, code, printed = first_pass
    assert code == 1, printed  # one damaged, one unusable: not every run fully processed
    assert "5 processed, 0 skipped" in printed  # r0-r3 and the damaged one
    assert "damaged: cut:" in printed
    assert "unusable: junk:" in printed
    table = fleet.read_table(out)
    for rid in GOOD:
        serial = corrmeas.replay(runs[rid])
        folder = out / rid
        report = json.loads((folder / "report.json").read_text())
        assert report["findings"] == serial.report["findings"]
        assert pq.read_table(folder / "profile.parquet").num_rows > 1000
        assert not (folder / "run.rrd").exists()  # not asked for
        assert not list(folder.glob(".*"))  # no temporary file left
        mine = table.filter(table["run_id"].to_numpy(zero_copy_only=False) == rid)
        kinds = [r["row_type"] for r in mine.to_pylist()]
        assert kinds.count("run") == 1
        assert kinds.count("finding") == len(serial.findings)
        run_row = next(r for r in mine.to_pylist() if r["row_type"] == "run")
        assert run_row["analysed_length_m"] == pytest.approx(serial.summary.distance_m)
        assert run_row["irr_sensor_fault"] == serial.summary.irregularities.get(
            "sensor_fault", 0)
        assert run_row["vehicle"] == "multirun"
        for f, row in zip(serial.report["findings"],
                          [r for r in mine.to_pylist() if r["row_type"] == "finding"],
                          strict=True):
            assert (row["kind"], row["rail"]) == (f["kind"], f["rail"])
            assert row["start_m"] == f["start_m"]
            assert row["peak_to_peak_um"] == f["peak_to_peak_um"]
    months = {(r["run_id"], r["month"]) for r in table.to_pylist()}
    assert ("r0", "2024-01") in months
    assert ("r2", "2024-03") in months
    # corrugation found in r0 and r2, where the simulator put it
    corr = [r for r in table.to_pylist() if r["kind"] == "corrugation"]
    assert {r["run_id"] for r in corr} >= {"r0", "r2"}
    # the damaged run's rows are in, marked; the unusable one has none
    cut = [r for r in table.to_pylist() if r["run_id"] == "cut" and r["row_type"] == "run"]
    assert len(cut) == 1
    assert cut[0]["status"] == "damaged"
    assert not [r for r in table.to_pylist() if r["run_id"] == "junk"]


def test_table_reads_in_pandas_as_it_is(first_pass):
    pd = pytest.importorskip("pandas")  # not a dependency; where it is installed
    out, _, _ = first_pass
    df = pd.read_parquet(out / "findings")
    assert set(df["run_id"]) == {*GOOD, "cut"}
    assert (df["row_type"] == "run").sum() == 5
    assert str(df["run_start"].dt.tz) == "UTC"


def test_table_reads_in_duckdb_as_it_is(first_pass):
    duckdb = pytest.importorskip("duckdb")  # not a dependency; where it is installed
    out, _, _ = first_pass
    n = duckdb.sql(f"SELECT count(*) FROM read_parquet('{out}/findings/*/*/*.parquet', "
                   "hive_partitioning = true) WHERE row_type = 'run'").fetchall()
    assert n == [(5,)]
    # the example queries of docs/scale.md, on this table
    doc = (Path(__file__).parent.parent / "docs" / "scale.md").read_text()
    sql = doc.split("```sql\n", 1)[1].split("```", 1)[0].replace("fleet/", f"{out}/")
    queries = ["\n".join(ln for ln in q.splitlines() if not ln.startswith("--")).strip()
               for q in sql.split(";")]
    worst, km = (duckdb.sql(q).fetchall() for q in queries if q)
    assert "multirun" in {row[0] for row in worst}  # (vehicle, month, rail, patches, µm)
    assert all(row[3] >= 1 and row[4] > 0 for row in worst)
    by_vehicle = {row[0]: row[1] for row in km}  # (vehicle, km, odometer gaps)
    assert by_vehicle["multirun"] > 0.2  # km: four short runs


def test_table_reads_as_a_pyarrow_dataset_by_month(first_pass):
    import pyarrow.dataset as ds

    out, _, _ = first_pass
    d = ds.dataset(out / "findings", partitioning="hive")
    march = d.to_table(filter=(ds.field("month") == "2024-03")
                       & (ds.field("row_type") == "run"))
    assert sorted(march["run_id"].to_pylist()) == ["r2", "r3"]


def test_second_pass_skips_finished_runs_and_keeps_the_table(runs, first_pass, capsys):
    out, _, _ = first_pass
    before = table_rows(out)
    code = main(["batch", *map(str, runs.values()), "--out", str(out), "--workers", "1",
                 "--profile", "--no-progress"])
    printed = capsys.readouterr().out
    assert "0 processed, 5 skipped" in printed
    assert "damaged: cut:" in printed  # still listed: still not fully processed
    assert code == 1
    assert table_rows(out) == before
    # asking for an output a finished run lacks processes it again, with the same rows
    code = main(["batch", str(runs["r1"]), "--out", str(out), "--workers", "1", "--rrd",
                 "--profile", "--no-progress"])
    assert code == 0
    assert "1 processed, 0 skipped" in capsys.readouterr().out
    assert (out / "r1" / "run.rrd").stat().st_size > 0
    assert table_rows(out) == before


def test_a_changed_configuration_replaces_the_runs_rows(runs, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["batch", str(runs["r1"]), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    first = fleet.read_table(out)
    v = tmp_path / "v.toml"
    text = corrmeas.replay(runs["r1"]).config.text.replace('name = "multirun"',
                                                            'name = "car-2"')
    v.write_text(text.split("[sim]")[0])
    assert main(["batch", str(runs["r1"]), "--out", str(out), "--workers", "1",
                 "--vehicle", str(v), "--no-progress"]) == 0
    assert "1 processed, 0 skipped" in capsys.readouterr().out
    t = fleet.read_table(out).to_pylist()
    assert len(t) == first.num_rows  # replaced, not added
    assert {r["vehicle"] for r in t} == {"car-2"}


def test_bad_arguments_are_one_line_exit_2(tmp_path, capsys, runs):
    assert main(["batch", "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "no runs given" in capsys.readouterr().err
    twin = tmp_path / "r0.blf"
    twin.write_bytes(b"")
    assert main(["batch", str(runs["r0"]), str(twin), "--out", str(tmp_path / "o")]) == 2
    assert "same run id 'r0'" in capsys.readouterr().err


def test_from_list_reads_relative_paths_and_comments(tmp_path, runs):
    listing = runs["r1"].parent / "list.txt"
    listing.write_text("# the fleet\nr1.mcap\n\nr3.mcap  # a comment\n")
    parsed = batch.plan([runs["r1"], runs["r3"]], tmp_path, None, rrd=False, profile=False)
    from corrmeas.runs.batch_cli import _runs

    args = argparse.Namespace(run=[], from_list=str(listing))
    assert [Path(p).resolve() for p in _runs(args)] == [Path(t.path).resolve() for t in parsed]


def test_the_local_cluster_listens_on_loopback_only_and_serves_no_dashboard():
    import psutil

    with batch.dask_client(2, None, None) as client:
        assert client.scheduler_info()["services"].get("dashboard") != 8787
        me = psutil.Process()
        listening = [c.laddr for p in [me, *me.children(recursive=True)]
                     for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        assert len({p.pid for p in me.children(recursive=True)}) >= 2  # worker processes
    assert listening
    assert {a.ip for a in listening} == {"127.0.0.1"}
    assert 8787 not in {a.port for a in listening}


# ----------------------------------------------------------- separately started processes


@pytest.fixture
def cluster(tmp_path):
    """``dask scheduler`` and ``dask worker`` (2 worker processes) on 127.0.0.1."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched = start(dask_cmd("scheduler", "--host", "127.0.0.1", "--port", str(port),
                           "--no-dashboard"), tmp_path / "scheduler.log")
    work = start(dask_cmd("worker", address, "--nworkers", "2", "--nthreads", "1",
                          "--host", "127.0.0.1", "--no-dashboard"), tmp_path / "worker.log")
    try:
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address, work
    finally:
        for p in (work, sched):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def _worker_pids(address: str) -> list[int]:
    """The process ids of the cluster's workers, as they tell them."""
    from distributed import Client

    with Client(address, timeout="30s") as c:
        return sorted(c.run(os.getpid).values())


def _long_runs(folder: Path, n: int) -> list[Path]:
    """``n`` copies of the shipped tram run (a replay of some seconds each)."""
    src = Path(__file__).resolve().parent.parent / "logs" / "tram-urban.mcap"
    out = []
    for i in range(n):
        p = folder / f"tram{i}.mcap"
        p.write_bytes(src.read_bytes())
        out.append(p)
    return out


def _expected(runs: list[Path], tmp: Path) -> list[tuple[object, ...]]:
    """The table of an uninterrupted batch of ``runs`` (one worker, in-process Dask)."""
    out = tmp / "expected"
    assert main(["batch", *map(str, runs), "--out", str(out), "--workers", "1",
                 "--no-progress"]) == 0
    return table_rows(out)


def test_batch_on_a_separately_started_scheduler(cluster, runs, first_pass, tmp_path):
    address, _ = cluster
    out = tmp_path / "o"
    good = [str(runs[r]) for r in GOOD]
    p = subprocess.run(corrmeas_cmd("batch", *good, "--out", str(out), "--scheduler", address,
                                    "--no-progress"), env=env(), capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "4 processed, 0 skipped" in p.stdout
    ref = first_pass[0]
    mine = table_rows(out)
    theirs = [r for r in table_rows(ref) if "cut" not in r]
    # the same rows as the local cluster's (the profile asked there changes no row)
    assert mine == theirs


def test_a_worker_killed_mid_run_is_retried_and_the_table_is_exact(cluster, tmp_path):
    address, _ = cluster
    runs = _long_runs(tmp_path, 3)
    out = tmp_path / "o"
    b = start(corrmeas_cmd("batch", *map(str, runs), "--out", str(out), "--scheduler",
                           address, "--no-progress"), tmp_path / "batch.log")
    # a run has started (its folder exists) and is not finished: kill every worker process
    wait_for(lambda: any((out / f"tram{i}").is_dir() and not (out / f"tram{i}" / "done.json")
                         .exists() for i in range(3)), 120, "a run in progress")
    victims = _worker_pids(address)
    assert len(victims) == 2
    for pid in victims:
        os.kill(pid, signal.SIGKILL)
    assert b.wait(timeout=300) == 0, (tmp_path / "batch.log").read_text()
    assert "3 processed" in (tmp_path / "batch.log").read_text()
    for r in runs:
        assert not list((out / r.stem).glob(".*")), "a partial output is left"
    assert table_rows(out) == _expected(runs, tmp_path)


def test_a_killed_batch_started_again_ends_with_the_same_table(tmp_path):
    runs = _long_runs(tmp_path, 3)  # 2 workers: the third waits while the first two run
    out = tmp_path / "o"
    cmd = corrmeas_cmd("batch", *map(str, runs), "--out", str(out), "--workers", "2",
                       "--no-progress")
    b = start(cmd, tmp_path / "batch1.log")
    wait_for(lambda: any((out / f"tram{i}" / "done.json").exists() for i in range(3)), 180,
             "the first finished run")
    os.killpg(b.pid, signal.SIGKILL)  # the batch, its cluster and its workers
    b.wait()
    finished = sum((out / f"tram{i}" / "done.json").exists() for i in range(3))
    assert finished < 3, "the batch was not killed mid-way; the test proves nothing"
    p = subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"{3 - finished} processed, {finished} skipped" in p.stdout
    assert table_rows(out) == _expected(runs, tmp_path)
