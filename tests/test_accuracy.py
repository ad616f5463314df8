"""Measurement accuracy against the simulator's independent physics tier.

Cases: corrugation 30–300 mm at 30–120 km/h, 10–150 µm p-p; welds, joints and squats;
smooth track; on ballasted track, and a subset on the urban track types (Nikex, embedded
rail), each simulated and measured with its own track model. The simulation shares
nothing with the measurement's continuous-beam inverse (discrete supports, non-linear
Hertz contact, modal rail). ``benchmarks/accuracy.py`` prints the whole table.
"""

import pytest

from tests.accuracy import CORRUGATION_MATRIX, DIP_CASES, SMOOTH_CASES, URBAN_CASES, run_case

pytestmark = pytest.mark.slow


def _check_patch(o):
    """The issue's tolerances on a corrugation patch that was found."""
    assert abs(o.wavelength_err) <= 0.02
    assert abs(o.ptp_err) <= 0.15
    assert abs(o.start_err_m) <= 1.0
    assert abs(o.end_err_m) <= 1.0
    assert o.corrugation_findings == 1  # nothing else reported as corrugation


def _check_dip(o):
    """The issue's tolerances on a weld, joint or squat."""
    assert o.found  # and of the right kind
    assert abs(o.chainage_err_m) <= 0.3
    assert abs(o.depth_err) <= 0.25


@pytest.fixture(scope="module")
def corrugation_outcomes():
    return [run_case(c) for c in CORRUGATION_MATRIX]


def test_at_least_95_percent_of_patches_found(corrugation_outcomes):
    found = sum(o.found for o in corrugation_outcomes)
    assert found / len(corrugation_outcomes) >= 0.95


@pytest.mark.parametrize("i", range(len(CORRUGATION_MATRIX)))
def test_corrugation_wavelength_amplitude_extent(corrugation_outcomes, i):
    o = corrugation_outcomes[i]
    if not o.found:
        pytest.skip("not found (counted by the 95 % test)")
    _check_patch(o)


@pytest.mark.parametrize("case", DIP_CASES, ids=lambda c: f"{c.kind}-{c.speed_kmh:g}kmh"
                         + (f"-in-{c.corr_wavelength_m * 1e3:g}mm-corrugation"
                            if c.corr_ptp_um else ""))
def test_welds_joints_and_squats(case):
    _check_dip(run_case(case))


@pytest.mark.parametrize("case", SMOOTH_CASES, ids=lambda c: f"smooth-{c.speed_kmh:g}kmh")
def test_smooth_track_gives_no_corrugation(case):
    o = run_case(case)
    assert o.corrugation_findings == 0


@pytest.mark.parametrize("case", URBAN_CASES, ids=lambda c: f"{c.track}-{c.kind}-"
                         f"{c.speed_kmh:g}kmh" + (f"-{c.wavelength_m * 1e3:g}mm"
                                                  if c.wavelength_m else ""))
def test_urban_track_types(case):
    """The issue's tolerances on Nikex and embedded rail. Told the wrong model
    (ballasted), the same patches read −83…−2 % in p-p and 2 of 8 are not found
    (``benchmarks/accuracy.py``, docs/testing.md)."""
    o = run_case(case)
    if case.kind == "smooth":
        assert o.corrugation_findings == 0
    elif case.kind == "corrugation":
        assert o.found
        _check_patch(o)
    else:
        _check_dip(o)
