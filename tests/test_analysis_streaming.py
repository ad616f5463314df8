"""Chunked (streaming) analysis equals one-shot analysis; gaps are never bridged."""

import numpy as np
import pytest

from corrmeas.analysis import AnalysisInputError, Analyzer, BandTrace, Profile, analyse
from corrmeas.analysis import synthetic as sy

DX = 1e-3
C = 2.9


@pytest.fixture(scope="module")
def run():
    n = 260_000
    rng = np.random.default_rng(3)
    h = sy.roughness(n, DX, 2e-6, rng)
    h += sy.corrugation_patch(n, DX, 40.0, 140.0, 0.05, 20e-6)
    h += sy.cosine_dip(n, DX, 200.0, 0.6, 0.3e-3) + sy.cosine_dip(n, DX, 230.0, 0.04, 0.2e-3)
    h += sy.sine(n, DX, C / 3, 8e-6)
    h[int(90.0 / DX) : int(92.0 / DX)] = np.nan  # a 2 m data gap inside the patch
    valid = np.isfinite(h)
    valid[int(160.0 / DX) : int(161.0 / DX)] = False  # a stretch flagged invalid
    speed = np.linspace(15.0, 25.0, n)
    p = Profile("right", DX, 12.0, 5000.0, -1, h, valid, speed)  # chainage decreases along the path
    return p, analyse(p, wheel_circumference_m=C)


def _chunked(p, sizes):
    an = Analyzer(wheel_circumference_m=C)
    bands, sections, peak = [], [], 0
    i = 0
    for k in sizes:
        if i >= p.n_samples:
            break
        part = an.push(p.slice(i, i + k))
        bands.append(part.bands)
        sections.extend(part.sections)
        peak = max(peak, an.buffered_samples)
        i += k
    assert i >= p.n_samples
    end = an.finish()
    bands.append(end.bands)
    sections.extend(end.sections)
    return BandTrace.concatenate(bands, p.rail, end.bands.bands), sections, end, peak


@pytest.mark.parametrize("chunking", ["random", "tiny-then-large", "one-per-block"])
def test_chunked_equals_one_shot(run, chunking):
    p, one = run
    rng = np.random.default_rng(11)
    if chunking == "random":
        sizes = rng.integers(1, 40_000, size=1000).tolist()
    elif chunking == "tiny-then-large":
        sizes = [1, 2, 3, 997] + [250_000] * 2
    else:
        sizes = [100_000] * 3
    bands, sections, end, peak = _chunked(p, sizes)
    assert end.findings == one.findings  # bit-for-bit
    np.testing.assert_array_equal(bands.x_m, one.bands.x_m)
    np.testing.assert_array_equal(bands.ptp_m, one.bands.ptp_m)
    np.testing.assert_array_equal(bands.rms_m, one.bands.rms_m)
    np.testing.assert_array_equal(bands.valid, one.bands.valid)
    assert [s.index for s in sections] == [s.index for s in one.sections]
    for a, b in zip(sections, one.sections, strict=True):
        np.testing.assert_array_equal(a.level_db, b.level_db)
    assert end.wheel is not None
    assert one.wheel is not None
    np.testing.assert_array_equal(end.wheel.presence, one.wheel.presence)
    # bounded memory: one block (100 m) plus context, whatever the chunking
    assert peak <= 160_000 + max(sizes[:5])


def test_findings_of_the_run(run):
    _p, one = run
    kinds = [f.kind for f in one.findings]
    assert sorted(kinds) == ["corrugation", "corrugation", "squat", "weld", "wheel"]
    for f in one.findings:
        assert f.start_m <= f.chainage_m <= f.end_m
        assert f.rail == "right"
        assert f.speed_ms is not None
        assert 15.0 <= f.speed_ms <= 25.0
    weld = next(f for f in one.findings if f.kind == "weld")
    assert weld.chainage_m == pytest.approx(5000.0 - 212.0, abs=0.1)  # path 12 + 200 m


def test_no_finding_spans_a_gap(run):
    _p, one = run
    gap_path = (12.0 + 90.0, 12.0 + 92.0)
    corr = sorted(
        (f for f in one.findings if f.kind == "corrugation"), key=lambda f: f.path_start_m
    )
    assert len(corr) == 2  # the patch is split at the gap
    for f in one.findings:
        if f.kind == "wheel":
            continue  # a run-long wheel state, not a located defect
        assert f.path_end_m <= gap_path[0] or f.path_start_m >= gap_path[1]
    assert corr[0].path_start_m == pytest.approx(52.0, abs=0.5)
    assert corr[0].path_end_m == pytest.approx(gap_path[0], abs=0.5)
    assert corr[1].path_start_m == pytest.approx(gap_path[1], abs=0.5)
    assert corr[1].path_end_m == pytest.approx(152.0, abs=0.5)
    # band output next to the gap is invalid (filter + window half-lengths)
    x = one.bands.x_m
    for b, band in enumerate(one.bands.bands):
        near = (x > gap_path[0] - band.window_m / 2) & (x < gap_path[1] + band.window_m / 2)
        assert not one.bands.valid[b, near].any()
    for s in one.sections:  # no spectrum across the gap
        if s.path_start_m < gap_path[1] and s.path_end_m > gap_path[0]:
            assert not s.valid
            assert np.isnan(s.level_db).all()


def test_chunks_must_be_consecutive_and_alike():
    p = Profile.from_height(np.zeros(10_000))
    an = Analyzer()
    an.push(p.slice(0, 5_000))
    with pytest.raises(AnalysisInputError, match="consecutive"):
        an.push(p.slice(6_000, 10_000))
    other = Profile.from_height(np.zeros(10), rail="right", x0_m=5.0)
    with pytest.raises(AnalysisInputError, match="rail"):
        an.push(other)
    an.finish()
    with pytest.raises(AnalysisInputError, match="finish"):
        an.push(p.slice(5_000, 10_000))


def test_profile_is_validated():
    with pytest.raises(AnalysisInputError, match="valid"):
        Profile("left", DX, 0.0, 0.0, 1, np.zeros(3), np.ones(3))
    with pytest.raises(AnalysisInputError, match="chainage_sign"):
        Profile("left", DX, 0.0, 0.0, 0, np.zeros(3), np.ones(3, dtype=bool))


def test_chunked_equals_one_shot_with_partly_valid_sections(run):
    """Sections holding a gap (section_min_valid_fraction < 1) go the single-section way."""
    from corrmeas.analysis import AnalysisSettings, SpectraSettings

    p, _ = run
    s = AnalysisSettings(spectra=SpectraSettings(min_valid_fraction=0.75))
    one = analyse(p, s, wheel_circumference_m=C)
    an = Analyzer(s, wheel_circumference_m=C)
    sections = []
    for i in range(0, p.n_samples, 33_333):
        sections.extend(an.push(p.slice(i, i + 33_333)).sections)
    end = an.finish()
    sections.extend(end.sections)
    assert end.findings == one.findings
    partial = [x for x in one.sections if x.valid and x.valid_fraction < 1.0]
    assert partial  # the gaps are inside analysed sections
    for a, b in zip(sections, one.sections, strict=True):
        np.testing.assert_array_equal(a.level_db, b.level_db)
        assert a.dominant_wavelength_m == b.dominant_wavelength_m or (
            np.isnan(a.dominant_wavelength_m) and np.isnan(b.dominant_wavelength_m)
        )


def _rough_run(seed):
    """Random roughness (many isolated spectral peaks) with corrugation patches, one of
    them drifting in wavelength along its length."""
    n = 400_000
    rng = np.random.default_rng(seed)
    h = sy.roughness(n, DX, 8e-6, rng)
    h += sy.corrugation_patch(n, DX, 30.0, 90.0, 0.08, 25e-6)
    x = np.arange(n) * DX
    drift = (x > 200.0) & (x < 300.0)  # 60 → 66 mm over 100 m
    lam = 0.060 * (1.0 + 0.1 * np.clip((x - 200.0) / 100.0, 0.0, 1.0))
    h += np.where(drift, 15e-6 * np.sin(2 * np.pi * np.cumsum(DX / lam)), 0.0)
    return Profile("left", DX, 0.0, 0.0, 1, h, np.ones(n, bool), np.full(n, 20.0))


@pytest.mark.parametrize("seed", [1, 2])
def test_envelopes_only_for_chainable_candidates(seed, monkeypatch):
    """Skipping the envelopes of candidates that cannot chain changes no finding."""
    p = _rough_run(seed)
    lazy = Analyzer(wheel_circumference_m=C)
    lazy.push(p)
    res = lazy.finish()
    skipped = sum(c.envelope is None for c in lazy.candidates)
    assert lazy.envelopes_computed == len(lazy.candidates) - skipped
    assert skipped >= 5  # the saving is real on rough rail
    from corrmeas.analysis.corrugation import CandidateTracker

    monkeypatch.setattr(CandidateTracker, "chainable", lambda self, index, wavelength_m: True)
    full = Analyzer(wheel_circumference_m=C)
    full.push(p)
    ref = full.finish()
    assert full.envelopes_computed == len(full.candidates)
    assert res.findings == ref.findings
    assert [f.kind for f in res.findings].count("corrugation") >= 2


def test_single_precision_ffts_match_double_precision(run):
    """The default single-precision FFTs (band filters, section spectra, envelopes)
    against double precision on the same run: the same findings to 1e-4 relative
    (chainage to 1 mm), band values to 1e-4 of each band's largest, 1/3-octave levels
    to 0.01 dB wherever the level is within 100 dB of the section's highest."""
    from corrmeas.analysis import AnalysisSettings

    p, f32 = run
    assert AnalysisSettings().fft_float32
    f64 = analyse(p, AnalysisSettings(fft_float32=False), wheel_circumference_m=C)
    assert [f.kind for f in f32.findings] == [f.kind for f in f64.findings]
    for a, b in zip(f32.findings, f64.findings, strict=True):
        assert a.start_m == pytest.approx(b.start_m, abs=1e-3)
        assert a.end_m == pytest.approx(b.end_m, abs=1e-3)
        for name in ("dominant_wavelength_m", "peak_to_peak_um", "rms_um", "depth_um"):
            va, vb = getattr(a, name), getattr(b, name)
            assert (va is None) == (vb is None)
            if va is not None:
                assert va == pytest.approx(vb, rel=1e-4)
    np.testing.assert_array_equal(f32.bands.valid, f64.bands.valid)
    for i in range(f32.bands.ptp_m.shape[0]):
        ok = f64.bands.valid[i]
        for x32, x64 in ((f32.bands.ptp_m[i, ok], f64.bands.ptp_m[i, ok]),
                         (f32.bands.rms_m[i, ok], f64.bands.rms_m[i, ok])):
            assert not np.array_equal(x32, x64)  # it did run in single precision
            assert np.max(np.abs(x32 - x64)) < 1e-4 * np.max(np.abs(x64))
    for a, b in zip(f32.sections, f64.sections, strict=True):
        if b.valid:
            near = b.level_db > np.nanmax(b.level_db) - 100.0
            np.testing.assert_allclose(a.level_db[near], b.level_db[near], rtol=0, atol=0.01)
