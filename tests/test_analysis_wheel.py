"""Wheel-related components are reported as "wheel", not as rail corrugation."""

import numpy as np
import pytest

from corrmeas.analysis import AnalysisSettings, Profile, analyse, wheel_lines_from_profile
from corrmeas.analysis import synthetic as sy
from corrmeas.analysis.errors import AnalysisInputError

DX = 1e-3
C = 2.9  # wheel circumference, m (diameter 0.92 m)
N = 200_000


def _run(seed, *parts):
    h = sy.roughness(N, DX, 2e-6, np.random.default_rng(seed), longest_m=3.0)
    for p in parts:
        h = h + p
    return Profile.from_height(h, chainage_start_m=10_000.0)


def test_out_of_roundness_is_wheel_and_corrugation_still_found():
    oor = sy.sine(N, DX, C / 3, 10e-6)  # 3rd-order polygon, 20 µm p-p along the whole run
    corr = sy.corrugation_patch(N, DX, 80.0, 120.0, 0.06, 20e-6)
    res = analyse(_run(1, oor, corr), wheel_circumference_m=C)
    assert res.wheel is not None
    assert res.wheel.related_orders == (3,)
    kinds = sorted(f.kind for f in res.findings)
    assert kinds == ["corrugation", "wheel"]
    (wheel,) = [f for f in res.findings if f.kind == "wheel"]
    assert wheel.harmonics == (3,)
    assert wheel.dominant_wavelength_m == pytest.approx(C / 3)
    assert wheel.peak_to_peak_um == pytest.approx(20.0, rel=0.1)
    assert wheel.end_m - wheel.start_m > 0.9 * N * DX
    (corr_f,) = [f for f in res.findings if f.kind == "corrugation"]
    assert corr_f.dominant_wavelength_m == pytest.approx(0.06, rel=0.02)
    assert (corr_f.start_m, corr_f.end_m) == pytest.approx((10_080.0, 10_120.0), abs=0.5)
    # without the circumference the same polygon is (wrongly) a run-long "corrugation"
    blind = analyse(_run(1, oor, corr))
    assert sorted(round(f.dominant_wavelength_m, 2) for f in blind.findings) == [0.06, 0.97]


def test_wheel_flat_comb_is_wheel_not_squats_or_corrugation():
    flat = sy.wheel_flat_train(N, DX, C, 1.3, 0.04, 0.1e-3)  # an impact every revolution
    corr = sy.corrugation_patch(N, DX, 80.0, 120.0, 0.06, 20e-6)  # at no harmonic of C
    res = analyse(_run(2, flat, corr), wheel_circumference_m=C)
    kinds = sorted(f.kind for f in res.findings)
    assert kinds == ["corrugation", "wheel"]
    (wheel,) = [f for f in res.findings if f.kind == "wheel"]
    assert wheel.count == pytest.approx(N * DX / C, abs=2)  # every impact
    assert wheel.depth_um == pytest.approx(100.0, rel=0.15)
    assert len(wheel.harmonics) >= 10  # the comb
    (corr_f,) = [f for f in res.findings if f.kind == "corrugation"]
    assert corr_f.dominant_wavelength_m == pytest.approx(0.06, rel=0.02)
    assert corr_f.peak_to_peak_um == pytest.approx(20.0, rel=0.1)


def test_corrugation_on_a_wheel_harmonic_but_local_is_kept():
    # a local patch exactly at C/20 stands 6 dB above the wheel line's run median
    oor = sy.sine(N, DX, C / 20, 2e-6)
    corr = sy.corrugation_patch(N, DX, 60.0, 100.0, C / 20, 30e-6)
    res = analyse(_run(3, oor, corr), wheel_circumference_m=C)
    assert res.wheel is not None
    assert 20 in res.wheel.related_orders
    (corr_f,) = [f for f in res.findings if f.kind == "corrugation"]
    assert corr_f.dominant_wavelength_m == pytest.approx(C / 20, rel=0.02)


def test_wheel_lines_from_profile():
    p = _run(4, sy.sine(N, DX, C / 5, 4e-6), sy.sine(N, DX, C / 11, 3e-6))
    lines = wheel_lines_from_profile(p, C)
    assert lines.related_orders == (5, 11)
    assert lines.presence[4] == 1.0
    assert lines.median_power_m2[4] == pytest.approx((4e-6) ** 2 / 2, rel=0.1)
    assert lines.wavelength_m[10] == pytest.approx(C / 11)
    assert wheel_lines_from_profile(_run(4), C).related_orders == ()


def test_circumference_must_be_resolvable():
    with pytest.raises(AnalysisInputError, match="circumference"):
        wheel_lines_from_profile(_run(5), 5.0, AnalysisSettings())


def test_corrugation_next_to_a_wheel_line_keeps_it_out_of_its_narrow_band():
    """A 0.45 m, 15 µm corrugation on a run with an 8th-order wheel polygon (C/8 =
    0.3625 m, 10 µm p-p): the line lies 24 % from the patch's wavenumber, inside the
    default narrow band (stop band from ±40 %). The two beat in the envelope and, with
    the default band, the patch fails the persistence test (missed on seeds 4 and 5 at
    6, 10 and 16 µm p-p); with the band narrowed around present wheel lines it is found,
    measured and bounded as without the polygon, and the polygon is the wheel finding."""
    oor = sy.sine(N, DX, C / 8, 5e-6)
    corr = sy.corrugation_patch(N, DX, 80.0, 140.0, 0.45, 15e-6)
    res = analyse(_run(5, oor, corr), wheel_circumference_m=C)
    assert sorted(f.kind for f in res.findings) == ["corrugation", "wheel"]
    (corr_f,) = [f for f in res.findings if f.kind == "corrugation"]
    assert corr_f.dominant_wavelength_m == pytest.approx(0.45, rel=0.02)
    assert corr_f.peak_to_peak_um == pytest.approx(15.0, rel=0.15)
    assert (corr_f.start_m, corr_f.end_m) == pytest.approx((10_080.0, 10_140.0), abs=1.0)
    (wheel,) = [f for f in res.findings if f.kind == "wheel"]
    assert wheel.harmonics == (8,)
