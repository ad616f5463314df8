"""Live's shorter odometer smoothing: positions final sooner, and still well placed.

The latches are made independently of the measurement: a speed law integrated finely,
quantised to whole pulses of a 0.92 m wheel with 1024 pulses a revolution, latched at
100 Hz (the firmware simulator's defaults).
"""

import numpy as np
import pytest

from corrmeas.dsp.distance import OdometerTracker, interpolate_position, odometry
from corrmeas.pipeline import PipelineSettings
from corrmeas.session import LIVE_ODOMETER_SMOOTHING_S, live_settings

FS = 25600.0
MPP = np.pi * 0.92 / 1024  # ≈ 2.82 mm a pulse
RATE_HZ = 100.0


def _latches(speed_fn, duration_s):
    si = np.arange(0, int(duration_s * FS), int(FS / RATE_HZ), dtype=np.int64)
    tt = np.linspace(0, duration_s, 400_001)
    v = speed_fn(tt)
    s_true = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tt))])
    return si, np.floor(np.interp(si / FS, tt, s_true) / MPP).astype(np.int64), tt, s_true


def test_live_positions_are_final_60_ms_after_the_latch_not_110():
    assert live_settings().odometer_smoothing_s == LIVE_ODOMETER_SMOOTHING_S == 0.1
    lags = {}
    for smoothing in (LIVE_ODOMETER_SMOOTHING_S, PipelineSettings().odometer_smoothing_s):
        tr = OdometerTracker(FS, MPP, smoothing)
        si = np.arange(0, 200 * 256, 256, dtype=np.int64)
        tr.push(si, (np.arange(si.size) * 7).astype(np.uint32), np.zeros(si.size, bool))
        until = tr.final_until()
        assert until is not None
        lags[smoothing] = (int(si[-1]) - until) / FS
    # the newest final latch is half a window and one latch behind the newest latch
    assert lags[0.1] == pytest.approx(0.06)  # (11 latches: 5 + 1)
    assert lags[0.2] == pytest.approx(0.11)  # (21 latches: 10 + 1)


@pytest.mark.parametrize(("name", "speed"), [
    ("15 km/h", lambda t: np.full_like(t, 15 / 3.6)),
    ("30 km/h", lambda t: np.full_like(t, 30 / 3.6)),
    ("120 km/h", lambda t: np.full_like(t, 120 / 3.6)),
    ("braking at 1.2 m/s² from 80 km/h", lambda t: np.maximum(80 / 3.6 - 1.2 * t, 3.0)),
    ("80 km/h, a 2 Hz surge of ±0.3 m/s", lambda t: 80 / 3.6 + 0.3 * np.sin(4 * np.pi * t)),
])
def test_live_smoothing_places_samples_within_a_millimetre(name, speed):
    si, pulses, tt, s_true = _latches(speed, 12.0)
    odo = odometry(si, pulses, np.zeros(si.size, bool), fs_hz=FS, metres_per_pulse=MPP,
                   smoothing_s=LIVE_ODOMETER_SMOOTHING_S)
    q = np.arange(int(1 * FS), int(11 * FS), 7, dtype=np.int64)
    d, v = interpolate_position(odo, q, FS)
    err = d - np.interp(q / FS, tt, s_true)
    err -= err.mean()  # (the first latch's offset inside its pulse)
    # measured 0.19-0.47 mm RMS, 0.42-1.26 mm at most (the most while braking)
    assert np.sqrt(np.mean(err**2)) < 0.6e-3, name
    assert np.abs(err).max() < 1.5e-3, name
    rel = (v - speed(q / FS)) / speed(q / FS)
    # measured 0.03-0.12 %: a wavelength read wrong by as much
    assert np.sqrt(np.mean(rel**2)) < 0.2e-2, name
