"""``firmware-sim run`` end to end: MCAP files, truth files, buses, the CLI's refusals."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time

import can
import numpy as np
import pytest
from test_sim_common import make, scenario_text

from corrmeas.config import parse_config
from corrmeas.protocol import dbc
from corrmeas.protocol.logformat import load_run, read_run
from firmware_sim.cli import main
from firmware_sim.run import Simulation, record, send

FS = 25600
ROUGH = {"left": {"roughness": {"spectrum": "iso3095"},
                  "corrugation": [{"start_m": 104.0, "end_m": 112.0, "wavelength_m": 0.06,
                                   "ptp_m": 30e-6}],
                  "weld": [{"chainage_m": 114.0, "length_m": 0.3, "depth_m": 0.2e-3}]},
         "right": {"roughness": {"spectrum": "smooth"}}}
GPS = {"polyline": [[50.0, 8.0], [50.01, 8.0]], "chainage_m": 0.0}


def _write(tmp_path, changes=None, name="s.toml"):
    path = tmp_path / name
    path.write_text(scenario_text(changes))
    return path


def _expected_counts(duration_s, channels=2, odo_hz=100, gps_hz=10, status=True):
    n = math.floor(duration_s * FS) // 28 * 28
    out = {dbc.ABA_IDS[c]: n // 28 for c in range(channels)}
    out[dbc.MESSAGE_IDS["ODOMETER"]] = math.ceil(n * odo_hz / FS)
    if gps_hz:
        out[dbc.MESSAGE_IDS["GPS"]] = math.ceil(n * gps_hz / FS)
    if status:
        out[dbc.MESSAGE_IDS["DAQ_STATUS"]] = math.ceil(n / FS)
    return out


def test_cli_mcap_reads_back_with_the_expected_frames(tmp_path, capsys):
    scen = _write(tmp_path, {"rail": ROUGH, "gps": GPS, "sim": {"duration_s": 1.3}})
    out, truth = tmp_path / "run.mcap", tmp_path / "truth.json"
    assert main(["run", str(scen), "--mcap", str(out), "--truth", str(truth),
                 "--physics", "linear"]) == 0
    err = capsys.readouterr().err
    assert "load 38.3 %" in err  # the budget is printed
    run = read_run(out)
    assert run.info.creator.startswith("firmware_sim")
    assert run.info.config_toml == make({"rail": ROUGH, "gps": GPS}).config_toml
    assert parse_config(run.info.config_toml).daq.sample_rate_hz == FS
    assert run.info.metadata["firmware_sim.scenario_toml"] == scen.read_text()
    assert run.info.metadata["firmware_sim.physics"] == "linear"
    loaded = load_run(out)
    assert loaded.damage is None
    ids, counts = np.unique(loaded.frames["arbitration_id"], return_counts=True)
    assert dict(zip(ids.tolist(), counts.tolist(), strict=True)) == _expected_counts(1.3)
    assert not (tmp_path / "run.mcap.partial").exists()
    # truth: JSON with every feature, and the profile beside it
    doc = json.loads(truth.read_text())
    kinds = {(f["rail"], f["kind"]) for f in doc["features"]}
    assert kinds == {("left", "corrugation"), ("left", "weld")}
    corr = next(f for f in doc["features"] if f["kind"] == "corrugation")
    assert corr["wavelength_m"] == 0.06
    assert corr["ptp_m"] == 30e-6
    assert corr["chainage_start_m"] == 104.0
    assert corr["chainage_end_m"] == 112.0
    assert doc["speed"]["top_speed_ms"] == pytest.approx(20.0)
    assert doc["run_config"]["vehicle"]["wheel_diameter_m"] == 0.92
    prof = np.load(tmp_path / doc["geometry_npz"])
    c, left = prof["chainage_m"], prof["left_m"]
    assert c[0] <= 100.0
    assert c[-1] >= 100.0 + 20.0 * 1.3 - 1e-6
    weld = (c > 113.8) & (c < 114.2)
    assert (left - prof["left_roughness_m"])[weld].min() == pytest.approx(-0.2e-3, rel=1e-3)


def test_same_scenario_and_seed_give_a_byte_identical_mcap(tmp_path):
    sc = make({"rail": ROUGH, "gps": GPS, "sensor": {"noise_rms_ms2": 0.1},
               "sim": {"duration_s": 2.6}})
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    record(sc, a, physics="linear")
    record(sc, b, physics="linear")
    assert a.read_bytes() == b.read_bytes()
    other = make({"rail": ROUGH, "gps": GPS, "sensor": {"noise_rms_ms2": 0.1},
                  "sim": {"duration_s": 2.6, "seed": 99}})
    record(other, c, physics="linear")
    assert a.read_bytes() != c.read_bytes()
    assert read_run(a).info.start_time_ns == sc.sim.start_time_ns  # from the scenario


def test_bad_scenario_exits_2_and_writes_nothing(tmp_path, capsys):
    overlap = {"rail": {"left": {"weld": [{"chainage_m": 110.0, "length_m": 1.0, "depth_m": 1e-4},
                                          {"chainage_m": 110.4, "length_m": 1.0,
                                           "depth_m": 1e-4}]}}}
    scen = _write(tmp_path, overlap)
    out = tmp_path / "x.mcap"
    code = main(["run", str(scen), "--mcap", str(out), "--truth", str(tmp_path / "t.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1
    assert err[0].startswith("firmware-sim: error: ")
    assert "rail.left.weld[1]" in err[0]
    assert "overlaps" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]
    # an existing output is not replaced without --overwrite
    good = _write(tmp_path, name="g.toml")
    out.write_bytes(b"keep")
    assert main(["run", str(good), "--mcap", str(out), "--physics", "linear"]) == 2
    assert out.read_bytes() == b"keep"
    assert "exists" in capsys.readouterr().err


def test_budget_prints_the_load_and_refuses_above_80_percent(tmp_path, capsys):
    assert main(["budget", "tram-urban"]) == 0
    text = capsys.readouterr().out
    assert "nominal 500000 bit/s, data 5e+06 bit/s" in text
    assert "| ABA | 3657.1 |" in text
    assert "load 75.6 %" in text
    over = _write(tmp_path, {"bus": {"data_bitrate": 2e6}, "channel": [
        {"index": i, "rail": "left" if i % 2 == 0 else "right", "axle": 1 + i // 2}
        for i in range(4)]})
    assert main(["budget", str(over)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "exceeds 80 %" in err
    assert "150." in err


def test_run_on_the_virtual_bus_is_received_by_a_second_bus(capsys):
    rx = can.Bus(interface="virtual", channel="fsim-test", fd=True, rx_queue_size=0)
    try:
        code = main(["run", "smooth", "--interface", "virtual", "--channel", "fsim-test",
                     "--fast"])
        assert code == 0
        got = []
        while (m := rx.recv(timeout=0)) is not None:
            got.append(m)
    finally:
        rx.shutdown()
    assert "linear physics" in capsys.readouterr().err  # the bus default
    ids = [m.arbitration_id for m in got]
    expected = _expected_counts(20.0)
    assert {i: ids.count(i) for i in set(ids)} == expected
    assert all(m.is_fd and m.bitrate_switch for m in got)
    first = next(m for m in got if m.arbitration_id == dbc.ABA_IDS[1])
    batch = dbc.decode_aba(np.frombuffer(first.data, np.uint8)[None, :])
    assert batch.sample_index[0] == 0
    assert batch.samples.std() > 0


@pytest.mark.socketcan
def test_run_on_socketcan_vcan0_is_received(tmp_path):
    # skipped by conftest.py where vcan0 is unavailable; tests/vm/run-socketcan-tests runs it
    scen = _write(tmp_path, {"sim": {"duration_s": 0.3},
                             "channel": [{"index": 0, "rail": "left", "axle": 1}]})
    rx = can.Bus(interface="socketcan", channel="vcan0", fd=True)
    # --fast on vcan has no bit-rate pacing: give the receiving socket room for the whole
    # run, or the kernel drops what it cannot queue (about 270 FD frames by default)
    sock = rx.socket  # type: ignore[attr-defined]
    opt = getattr(socket, "SO_RCVBUFFORCE", 33) if os.geteuid() == 0 else socket.SO_RCVBUF
    sock.setsockopt(socket.SOL_SOCKET, opt, 8 << 20)
    try:
        assert main(["run", str(scen), "--interface", "socketcan", "--channel", "vcan0",
                     "--fast"]) == 0
        got = []
        while (m := rx.recv(timeout=0.5)) is not None:
            got.append(m)
    finally:
        rx.shutdown()
    counts = _expected_counts(0.3, channels=1, gps_hz=0)
    ids = [m.arbitration_id for m in got]
    assert {i: ids.count(i) for i in set(ids)} == counts
    assert all(m.is_fd and m.bitrate_switch for m in got)


def test_realtime_send_is_paced_to_the_sample_clock():
    sc = make({"sim": {"duration_s": 0.4}})
    tx = can.Bus(interface="virtual", channel="fsim-rt", fd=True)
    rx = can.Bus(interface="virtual", channel="fsim-rt", fd=True, rx_queue_size=0)
    try:
        t0 = time.monotonic()
        res = send(sc, tx, realtime=True)
        wall = time.monotonic() - t0
        stamps = []
        while (m := rx.recv(timeout=0)) is not None:
            stamps.append(m.timestamp)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert res.physics == "linear"
    span = res.simulated_s - 27 / FS
    assert wall >= 0.9 * span
    assert stamps[-1] - stamps[0] == pytest.approx(span, abs=0.05)  # arrival times


def test_independent_tier_agrees_with_the_linear_tier():
    sc = make({"rail": ROUGH, "sim": {"duration_s": 0.8}, "channel": [
        {"index": 0, "rail": "left", "axle": 1}]})
    lin = np.concatenate([b.clean for b in Simulation(sc, "linear").blocks()], axis=1)[0]
    blocks = list(Simulation(sc, "independent").blocks())
    ind = np.concatenate([b.clean for b in blocks], axis=1)[0]
    flags = np.concatenate([b.frame_flags for b in blocks], axis=1)[0]
    settle = (flags & dbc.AbaFlags.SETTLING) != 0
    assert settle[: round(0.09 * FS / 28)].all()
    assert not settle[round(0.11 * FS / 28) :].any()
    sl = slice(round(0.15 * FS), None)
    assert np.std(ind[sl]) == pytest.approx(np.std(lin[sl]), rel=0.05)
    assert np.corrcoef(ind[sl], lin[sl])[0, 1] > 0.98


def test_independent_tier_stitches_pieces_of_one_section_without_settling(monkeypatch):
    """A track section longer than MAX_SEGMENT_S is simulated in pieces; each piece after
    the first starts WARMUP_S early (the warm-up dropped), so the cut is neither flagged
    SETTLING (12 m of geometry lost at 120 km/h before) nor visible: against one piece, the
    stitched acceleration differs by less than 1 % RMS and 0.1 m/s² (the sensor noise)."""
    from firmware_sim import sources

    sc = make({"rail": ROUGH, "sim": {"duration_s": 1.6}, "channel": [
        {"index": 0, "rail": "left", "axle": 1}]})

    def run() -> tuple[np.ndarray, np.ndarray]:
        blocks = list(Simulation(sc, "independent").blocks())
        return (np.concatenate([b.clean for b in blocks], axis=1)[0],
                np.concatenate([b.frame_flags for b in blocks], axis=1)[0])

    whole, _ = run()
    monkeypatch.setattr(sources, "MAX_SEGMENT_S", 0.6)  # cuts at 0.6 and 1.2 s
    pieces, flags = run()
    settle = (flags & dbc.AbaFlags.SETTLING) != 0
    assert settle[: round(0.09 * FS / 28)].all()  # the run's start only
    assert not settle[round(0.11 * FS / 28) :].any()
    sl = slice(round(0.5 * FS), None)
    d = pieces[sl] - whole[sl]
    assert np.sqrt(np.mean(d**2)) < 0.01 * np.sqrt(np.mean(whole[sl] ** 2))
    assert np.abs(d).max() < 0.1


def test_entry_point_is_installed():
    out = subprocess.run(
        [sys.executable, "-c", "import sys; from firmware_sim.cli import main; "
         "sys.exit(main(['check', 'smooth']))"],
        capture_output=True, text=True, check=False, timeout=120,
    )
    assert out.returncode == 0
    assert "valid" in out.stdout
