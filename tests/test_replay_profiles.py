"""ReplayResult.profiles(): the geometry handed over in memory equals the Parquet round
trip (what `corrmeas compare`/`diagnose` on an .mcap run read through a temporary file
before)."""

from pathlib import Path

import numpy as np
import pytest

from corrmeas.offline import replay
from corrmeas.reporting.inputs import read_profiles
from corrmeas.runs.compare import load_run

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "logs" / "tram-urban.mcap"


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    parquet = tmp_path_factory.mktemp("profiles") / "run.parquet"
    # as compare replayed before: the file's own batches, a profile file, read back
    result = replay(RUN, profile=parquet, batch_frames=None, keep_profiles=True)
    return result, read_profiles(parquet)


def _assert_same(got, want):
    assert [c.channel for c in got] == [c.channel for c in want]
    assert len(got) >= 2
    for g, w in zip(got, want, strict=True):
        a, b = g.profile, w.profile
        assert (a.rail, a.dx_m, a.x0_m, a.chainage_start_m, a.chainage_sign) == (
            b.rail, b.dx_m, b.x0_m, b.chainage_start_m, b.chainage_sign)
        assert np.array_equal(a.height_m, b.height_m, equal_nan=True)
        assert np.array_equal(a.valid, b.valid)
        assert a.speed_ms is not None
        assert b.speed_ms is not None
        assert np.array_equal(a.speed_ms, b.speed_ms, equal_nan=True)
        assert np.array_equal(a.chainage_at(a.x_m()), b.chainage_at(b.x_m()))


def test_kept_profiles_equal_the_parquet_round_trip(replayed):
    result, from_file = replayed
    _assert_same(result.profiles(), from_file)
    assert sum(int(c.profile.valid.sum()) for c in result.profiles()) == result.profile_points


def test_compare_gets_the_profiles_it_got_through_the_file(replayed):
    _, from_file = replayed
    run = load_run(str(RUN))
    assert run.sources == [f"replayed {RUN}"]
    _assert_same(run.profiles, from_file)


def test_profiles_not_kept_unless_asked(replayed):
    result, _ = replayed
    assert result.profiles()  # kept: may be asked again
    plain = replay(RUN, batch_frames=None)
    with pytest.raises(ValueError, match="keep_profiles=True"):
        plain.profiles()
