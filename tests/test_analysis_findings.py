"""Classification into findings: corrugation patches and isolated dips."""

import math

import numpy as np
import pytest

from corrmeas.analysis import (
    AnalysisSettings,
    CorrugationSettings,
    DipSettings,
    Profile,
    SpectraSettings,
    WheelSettings,
    analyse,
)
from corrmeas.analysis import synthetic as sy
from corrmeas.errors import ConfigError

DX = 1e-3


def _background(n, seed, rms=2e-6, exponent=-2.0):
    return sy.roughness(n, DX, rms, np.random.default_rng(seed), exponent=exponent, longest_m=3.0)


@pytest.mark.parametrize(("seed", "wavelength_m"), [(1, 0.05), (2, 0.05), (3, 0.023), (4, 0.21)])
def test_corrugation_patch_is_one_finding(seed, wavelength_m):
    n = 150_000
    h = _background(n, seed) + sy.corrugation_patch(n, DX, 50.0, 90.0, wavelength_m, 20e-6)
    res = analyse(Profile.from_height(h, chainage_start_m=1000.0))
    corr = [f for f in res.findings if f.kind == "corrugation"]
    assert len(corr) == 1
    assert [f.kind for f in res.findings] == ["corrugation"]
    f = corr[0]
    assert f.start_m == pytest.approx(1050.0, abs=0.5)
    assert f.end_m == pytest.approx(1090.0, abs=0.5)
    assert f.dominant_wavelength_m == pytest.approx(wavelength_m, rel=0.02)
    assert f.peak_to_peak_um == pytest.approx(20.0, rel=0.10)
    assert f.rms_um == pytest.approx(20.0 / 2 / math.sqrt(2), rel=0.10)
    assert f.band == {0.05: "30-100mm", 0.023: "10-30mm", 0.21: "100-300mm"}[wavelength_m]
    assert f.start_m <= f.chainage_m <= f.end_m


def test_chainage_decreasing_with_path():
    n = 120_000
    h = _background(n, 9) + sy.corrugation_patch(n, DX, 30.0, 70.0, 0.08, 30e-6)
    res = analyse(Profile.from_height(h, chainage_start_m=5000.0, chainage_sign=-1, x0_m=10.0))
    (f,) = res.findings
    assert (f.start_m, f.end_m) == pytest.approx((4920.0, 4960.0), abs=0.5)
    assert (f.path_start_m, f.path_end_m) == pytest.approx((40.0, 80.0), abs=0.5)


@pytest.mark.parametrize("exponent", [-3.0, -2.0, -1.0, 0.0])
def test_background_roughness_alone_gives_no_finding(exponent):
    for seed in range(3):
        res = analyse(Profile.from_height(_background(200_000, 100 + seed, exponent=exponent)))
        assert res.findings == ()


def test_weld_squat_and_joint():
    n = 120_000
    h = _background(n, 5)
    h += sy.cosine_dip(n, DX, 30.0, 0.6, 0.3e-3)  # weld
    h += sy.cosine_dip(n, DX, 60.0, 0.04, 0.2e-3)  # squat
    h += sy.cosine_dip(n, DX, 90.0, 0.5, 0.2e-3) + sy.step(n, DX, 90.0, 0.2e-3)  # battered joint
    res = analyse(Profile.from_height(h, chainage_start_m=200.0))
    kinds = [(f.kind, f.chainage_m) for f in res.findings]
    assert [k for k, _ in kinds] == ["weld", "squat", "joint"]
    weld, squat, joint = res.findings
    assert weld.chainage_m == pytest.approx(230.0, abs=0.1)
    assert weld.depth_um == pytest.approx(300.0, rel=0.15)
    assert 0.5 <= weld.length_m <= 1.0
    assert squat.chainage_m == pytest.approx(260.0, abs=0.1)
    assert squat.depth_um == pytest.approx(200.0, rel=0.15)
    assert 0.02 <= squat.length_m <= 0.08
    assert joint.chainage_m == pytest.approx(290.0, abs=0.1)
    for f in res.findings:
        assert f.start_m <= f.chainage_m <= f.end_m


def test_dips_do_not_fire_on_corrugation_and_welds_not_as_corrugation():
    n = 200_000
    h = _background(n, 6)
    h += sy.corrugation_patch(n, DX, 20.0, 80.0, 0.04, 100e-6)  # heavy, 100 µm p-p
    h += sy.corrugation_patch(n, DX, 100.0, 140.0, 0.5, 150e-6)
    for c, length, depth in ((160.0, 1.2, 0.6e-3), (175.0, 0.3, 0.5e-3), (190.0, 1.5, 1e-3)):
        h += sy.cosine_dip(n, DX, c, length, depth)
    res = analyse(Profile.from_height(h))
    kinds = [f.kind for f in res.findings]
    assert kinds == ["corrugation", "corrugation", "weld", "weld", "weld"]
    assert [f.dominant_wavelength_m for f in res.findings[:2]] == pytest.approx(
        [0.04, 0.5], rel=0.02
    )
    assert [f.depth_um for f in res.findings[2:]] == pytest.approx([600, 500, 1000], rel=0.15)


@pytest.mark.parametrize(("wavelength_m", "ptp_m", "depth_m", "length_m"), [
    (0.05, 20e-6, 0.25e-3, 0.03), (0.03, 50e-6, 0.2e-3, 0.05), (0.04, 60e-6, 0.15e-3, 0.06),
    (0.025, 40e-6, 0.15e-3, 0.04), (0.1, 60e-6, 0.2e-3, 0.06)])
def test_squat_inside_corrugation_is_found_at_its_own_depth(wavelength_m, ptp_m, depth_m,
                                                           length_m):
    """A squat is too short for the corrugation's moving mean (it would take the squat
    too): the sine fitted beside it is taken away. The straight edge on the crests read
    the squat 3–22 % deep (up to the corrugation's p-p more) before."""
    n = 100_000
    h = _background(n, 8) + sy.corrugation_patch(n, DX, 20.0, 80.0, wavelength_m, ptp_m)
    h += sy.cosine_dip(n, DX, 50.0, length_m, depth_m)
    res = analyse(Profile.from_height(h))
    assert sorted(f.kind for f in res.findings) == ["corrugation", "squat"]
    (squat,) = [f for f in res.findings if f.kind == "squat"]
    assert squat.chainage_m == pytest.approx(50.0, abs=0.01)
    assert squat.depth_um == pytest.approx(depth_m * 1e6, rel=0.02)


@pytest.mark.parametrize(("wavelength_m", "ptp_m", "depth_m"), [
    (0.06, 80e-6, 150e-6), (0.04, 120e-6, 150e-6), (0.03, 60e-6, 80e-6), (0.1, 100e-6, 120e-6)])
def test_squat_shallower_than_the_threshold_in_heavy_corrugation(wavelength_m, ptp_m, depth_m):
    """In corrugation the detection threshold (2.5 × the local equivalent p-p) is 2.5 × the
    corrugation's p-p: these squats lie below it. One that stands out 1.2× from the
    troughs around it is measured with the sine nulled and kept if it passes the same
    rule on what the fit leaves."""
    n = 100_000
    h = _background(n, 8) + sy.corrugation_patch(n, DX, 20.0, 80.0, wavelength_m, ptp_m)
    h += sy.cosine_dip(n, DX, 50.0, 0.05, depth_m)
    res = analyse(Profile.from_height(h))
    (squat,) = [f for f in res.findings if f.kind != "corrugation"]
    assert squat.kind == "squat"
    assert squat.chainage_m == pytest.approx(50.0, abs=0.01)
    assert squat.depth_um == pytest.approx(depth_m * 1e6, rel=0.03)


@pytest.mark.parametrize(("ptp", "ratio"), [(60e-6, 1.0), (60e-6, 1.25), (150e-6, 0.4)])
@pytest.mark.parametrize("wavelength_m", [0.04, 0.06, 0.1])
def test_squat_as_deep_as_the_troughs_at_any_phase_of_the_corrugation(wavelength_m, ptp, ratio):
    """A squat 1.0 or 1.25 × the corrugation's p-p deep, 30 or 50 mm long, at six phases
    of the corrugation. On a crest it stands out of the troughs by less than 1.5 × (a
    1.5 × stand-out misses 4 of these 12 at 1.25 ×), or at 1.0 × not at all: its depth
    under the closing runs into the next trough's (the 1.2 × stand-out alone misses 4 of
    12; notching the corrugation out finds them). Laid only by the closing of the
    corrugated profile, the straight edge rests on what the null left of crests far out
    (0.14 m for a 30 mm squat in 100 mm corrugation, one sample from a weld); the second
    edge, on the nulled profile, measures the squat. A squat of 0.4 × the
    p-p (60 µm in 150 µm corrugation) is found too: the limit is the least depth of a dip
    (50 µm), as on plain rail, not the corrugation."""
    n = 100_000
    for k, shift in enumerate(np.linspace(0.0, wavelength_m, 6, endpoint=False)):
        for length in (0.03, 0.05):
            h = _background(n, k) + sy.corrugation_patch(n, DX, 20.0, 80.0, wavelength_m, ptp)
            h += sy.cosine_dip(n, DX, 50.0 + shift, length, ratio * ptp)
            res = analyse(Profile.from_height(h))
            dips = [f for f in res.findings if f.kind != "corrugation"]
            where = (shift, length)
            assert len(dips) == 1, where
            assert dips[0].kind == "squat", where
            assert dips[0].chainage_m == pytest.approx(50.0 + shift, abs=0.01), where
            assert dips[0].depth_um == pytest.approx(ratio * ptp * 1e6, rel=0.03), where
            assert length <= dips[0].length_m <= 1.65 * length, where


def test_a_dip_hidden_in_the_troughs_is_a_candidate_and_corrugation_alone_is_not():
    from corrmeas.analysis import dips as dp

    n, lam, ptp = 20_000, 0.06, 80e-6
    s = AnalysisSettings()
    v = np.ones(n, dtype=bool)
    corr = _background(n, 4) + sy.corrugation_patch(n, DX, 0.0, 20.0, lam, ptp)
    crest = 0.06 * 166.25  # sin(2πx/λ) peaks at a quarter period
    for h, expect in ((corr, []), (corr + sy.cosine_dip(n, DX, crest, 0.04, ptp),
                                   [round(crest / DX)])):
        h0 = np.asarray(h)
        n_close = dp._odd(s.dips.closing_m / DX)
        D = dp._depth_under_closing(h0, n_close, 0.5 * s.dips.min_depth_m)
        where = np.flatnonzero(D >= 0.5 * s.dips.min_depth_m)
        all_dmax, all_pos = dp._run_maxima(D, where, n)
        got = dp._hidden_in_corrugation(h0, v, all_pos, all_dmax, (5000, 15000), n_close,
                                        500, s).tolist()
        assert len(got) == len(expect)
        assert all(abs(g - e) <= 5 for g, e in zip(got, expect, strict=True))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_corrugation_alone_gives_no_dips(seed):
    """Corrugation of 25–200 mm and 40–120 µm p-p, growing by half along its 60 m, on
    rough rail: no trough is taken for a squat or weld."""
    n = 100_000
    x = np.arange(n) * DX
    grow = 1.0 + 0.5 * np.clip((x - 20.0) / 60.0, 0.0, 1.0)
    for lam in (0.025, 0.04, 0.06, 0.1, 0.2):
        for ptp in (40e-6, 80e-6, 120e-6):
            h = _background(n, seed) + grow * sy.corrugation_patch(n, DX, 20.0, 80.0, lam, ptp)
            kinds = {f.kind for f in analyse(Profile.from_height(h)).findings}
            assert kinds == {"corrugation"}, (lam, ptp)


def test_a_dip_stands_out_of_steady_troughs_only():
    from corrmeas.analysis.dips import _stands_out_of_troughs

    near = 500
    pos = np.arange(0, 3000, 60)  # troughs every 60 mm
    d = np.full(pos.size, 80e-6)
    d[25] = 100e-6  # 1.25× the troughs
    d[10] = 88e-6  # 1.1×: a trough a little deeper than the others
    got = _stands_out_of_troughs(d, pos, d, pos, near)
    assert np.flatnonzero(got).tolist() == [25]
    rng = np.random.default_rng(1)
    rand = np.cumsum(rng.exponential(60.0, pos.size)).astype(np.intp)  # random spacing
    assert not _stands_out_of_troughs(d, rand, d, rand, near)[25]
    for k in (1, 2, 3):  # too few maxima (and the last one without a gap pair): never
        assert not _stands_out_of_troughs(d[:k], pos[:k], d[:k], pos[:k], near).any()


def test_the_step_between_rail_ends_is_told_from_a_short_smooth_dip():
    from corrmeas.analysis.dips import _rise_profile, _step_profile

    x = np.arange(2001, dtype=np.float64)
    for degree in range(5):  # polynomials up to the fourth degree read nothing
        assert np.abs(_step_profile((x / 1000.0) ** degree, 20)).max() < 1e-12
    step = np.where(x > 1000, 1.0, 0.0)
    assert _step_profile(step, 20).max() == pytest.approx(1.0)
    # a raised cosine 0.14 m long, 1 deep (1 mm grid), over its straight edge's span:
    # the rise of _rise_profile reads 0.16 of its depth, the step profile 0.03
    n = 140
    dip = -0.5 * (1.0 + np.cos(2.0 * np.pi * (x - 1000.0) / n)) * (np.abs(x - 1000.0) < n / 2)
    part = dip[1000 - n // 2 : 1000 + n // 2 + 1]
    assert np.abs(_rise_profile(part, 20)).max() > 0.15
    assert np.abs(_step_profile(part, 20)).max() < 0.04


def test_the_sine_search_starts_at_the_periodogram_peak_or_its_harmonic():
    from corrmeas.analysis.dips import _periodogram_period

    idx = np.concatenate((np.arange(0, 500), np.arange(560, 1060)))  # a dip left out
    rng = np.random.default_rng(2)
    y = np.sin(2 * np.pi * idx / 37.3 + 0.7) + 0.2 * rng.standard_normal(idx.size)
    assert _periodogram_period(idx, y, 0.85 * 33, 1.15 * 33) == pytest.approx(37.3, rel=0.003)
    # the corrugation's period found twice too long: its second harmonic is the sine
    y = np.sin(2 * np.pi * idx / 20.0) + 0.2 * rng.standard_normal(idx.size)
    assert _periodogram_period(idx, y, 0.85 * 41, 1.15 * 41) == pytest.approx(40.0, rel=0.003)


def test_sine_nulling_needs_a_steady_sine_beside_the_dip():
    from corrmeas.analysis.dips import _sine_nulled

    n, a, b = 4000, 1960, 2040
    v = np.ones(n, dtype=bool)
    x = np.arange(n) * DX
    sine = 30e-6 * np.sin(2 * np.pi * x / 0.037 + 0.4)
    fit = _sine_nulled(sine, v, a, b, 33, DX)  # the period from the 4 % grid, 11 % off
    assert fit is not None
    out, left = fit
    assert np.abs(out[a - 500 : b + 500]).max() < 0.01 * 30e-6  # the phase carried across
    assert left < 0.01 * 30e-6
    rough = sy.roughness(n, DX, 20e-6, np.random.default_rng(3), exponent=-2.0, longest_m=3.0)
    assert _sine_nulled(rough, v, a, b, 33, DX) is None
    v[b + 10] = False
    assert _sine_nulled(sine, v, a, b, 33, DX) is None


@pytest.mark.parametrize(("wavelength_m", "ptp_m"), [(0.03, 50e-6), (0.04, 80e-6), (0.06, 40e-6),
                                                 (0.1, 80e-6)])
def test_weld_and_joint_inside_corrugation(wavelength_m, ptp_m):
    """A weld in corrugation stays a weld, at its own depth; a joint stays a joint.

    At the 20 mm scale a sine reads 4·A·sin³(π·0.02/λ) as a step between rail ends (80 µm
    for 40 µm p-p at 40 mm: above the 50 µm joint step), and a straight edge on its crests
    adds its p-p to the depth; both hold unless the corrugation is nulled."""
    n = 120_000
    h = _background(n, 12) + sy.corrugation_patch(n, DX, 10.0, 110.0, wavelength_m, ptp_m)
    h += sy.cosine_dip(n, DX, 40.0, 0.8, 0.3e-3)  # weld
    h += sy.cosine_dip(n, DX, 80.0, 0.8, 0.4e-3) + sy.step(n, DX, 80.0, 0.1e-3)  # joint
    res = analyse(Profile.from_height(h))
    dips = [f for f in res.findings if f.kind != "corrugation"]
    assert [f.kind for f in dips] == ["weld", "joint"]
    weld, joint = dips
    assert weld.chainage_m == pytest.approx(40.0, abs=0.1)
    assert weld.depth_um == pytest.approx(300.0, rel=0.08)
    assert joint.chainage_m == pytest.approx(80.0, abs=0.1)
    assert joint.depth_um == pytest.approx(400.0 + 50.0, rel=0.10)  # the step's half


def test_corrugation_period_beside_a_dip():
    from corrmeas.analysis.dips import _corrugation_period

    n, a, b = 4000, 1500, 2500
    v = np.ones(n, dtype=bool)
    x = np.arange(n) * DX
    for lam in (0.025, 0.047, 0.08, 0.11):
        p = _corrugation_period(30e-6 * np.sin(2 * np.pi * x / lam), v, a, b, DX)
        assert p * DX == pytest.approx(lam, rel=0.03) or p * DX == pytest.approx(2 * lam, rel=0.03)
    # broadband roughness (even rough: 20 µm RMS) has no period; nor a faint sine
    rough = sy.roughness(n, DX, 20e-6, np.random.default_rng(3), exponent=-2.0, longest_m=3.0)
    assert _corrugation_period(rough, v, a, b, DX) == 0
    assert _corrugation_period(3e-6 * np.sin(2 * np.pi * x / 0.04), v, a, b, DX) == 0
    v[a - 100] = False  # no usable rail beside the dip: nothing nulled
    assert _corrugation_period(30e-6 * np.sin(2 * np.pi * x / 0.04), v, a, b, DX) == 0


def test_severity_follows_thresholds():
    n = 100_000
    s = AnalysisSettings()
    # 30–100 mm band: medium from 2√2·7 µm ≈ 19.8 µm, high from 39.6 µm
    for ptp, expected in ((12e-6, "low"), (28e-6, "medium"), (60e-6, "high")):
        h = _background(n, 10) + sy.corrugation_patch(n, DX, 20.0, 70.0, 0.05, ptp)
        (f,) = analyse(Profile.from_height(h), s).findings
        assert f.severity == expected


def test_settings_are_validated():
    with pytest.raises(ConfigError, match=r"AnalysisSettings\.spectra\.section_m must be"):
        SpectraSettings(section_m=-1.0)
    with pytest.raises(ConfigError, match=r"corrugation\.severity_ptp_m needs one"):
        AnalysisSettings(corrugation=CorrugationSettings(severity_ptp_m=((1e-6, 2e-6),)))
    with pytest.raises(ConfigError, match=r"dips: max_length_m must not exceed closing_m"):
        DipSettings(max_length_m=3.0)
    with pytest.raises(ConfigError, match=r"AnalysisSettings\.wheel\.min_dips must be an"):
        WheelSettings(min_dips=0)
    with pytest.raises(ConfigError, match=r"AnalysisSettings\.dips must be a DipSettings"):
        AnalysisSettings(dips=WheelSettings())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="block_m"):
        AnalysisSettings(block_m=12.3)


def test_depth_under_closing_is_exact_where_it_matters():
    """The dip detector's closing (exact near dips, an upper bound elsewhere)."""
    from scipy import ndimage

    from corrmeas.analysis.dips import _depth_under_closing

    n = 60_000
    h = _background(n, 11) + sy.cosine_dip(n, DX, 20.0, 0.6, 0.3e-3)
    h += sy.cosine_dip(n, DX, 21.5, 0.04, 0.1e-3) + sy.cosine_dip(n, DX, 45.0, 1.2, 0.05e-3)
    thr = 25e-6
    exact = ndimage.grey_closing(h, size=2001, mode="nearest") - h
    got = _depth_under_closing(h, 2001, thr)
    hot = got >= thr
    np.testing.assert_array_equal(hot, exact >= thr)
    np.testing.assert_array_equal(got[hot], exact[hot])  # bit for bit
    assert np.all(got >= exact)
    assert hot.any()
    flat = _background(n, 12)  # nothing that could be a dip: the erosion is skipped
    np.testing.assert_array_equal(_depth_under_closing(flat, 2001, thr) >= thr, False)


@pytest.mark.parametrize(("kind", "wavelength_m", "spacing_m", "expected"), [
    ("corrugation", 0.600, 0.6, True),   # the sleeper passing itself
    ("corrugation", 0.615, 0.6, True),   # within 3 %
    ("corrugation", 0.625, 0.6, False),  # 4 % off: corrugation
    ("corrugation", 0.300, 0.6, False),  # half the spacing is a real corrugation wavelength
    ("corrugation", 0.600, None, False),  # continuously supported track
    ("weld", None, 0.6, False),
])
def test_sleeper_passing_is_the_fundamental_of_the_support_spacing(kind, wavelength_m,
                                                                    spacing_m, expected):
    from corrmeas.analysis.findings import is_sleeper_passing
    from corrmeas.analysis.model import Finding

    f = Finding("left", kind, 10.0, 20.0, 15.0, wavelength_m, None, 30.0, 10.0, None, 10.0,
                "medium", 10.0, 20.0)
    assert is_sleeper_passing(f, spacing_m) is expected
