"""Spectra and 1/3-octave roughness levels (corrmeas.analysis.spectrum)."""

import numpy as np
import pytest

from corrmeas.analysis import Profile, Spectrogram, analyse, dominant_wavelength, periodogram
from corrmeas.analysis import synthetic as sy
from corrmeas.analysis.spectrum import (
    Psd,
    third_octave_bands,
    third_octave_levels,
    welch,
)

DX = 1e-3


@pytest.mark.parametrize("wavelength_m", [0.0123, 0.031, 0.0537, 0.0987, 0.173, 0.3, 0.71])
def test_dominant_wavelength_of_a_sine_within_half_a_percent(wavelength_m):
    h = sy.sine(10_000, DX, wavelength_m, 5e-6, phase=1.1)  # one 10 m section
    assert dominant_wavelength(h, DX) == pytest.approx(wavelength_m, rel=0.005)


@pytest.mark.parametrize("wavelength_m", [0.021, 0.04, 0.052, 0.1, 0.163, 0.25, 0.5])
def test_third_octave_level_of_a_sine(wavelength_m):
    a = 8e-6
    h = sy.sine(40_000, DX, wavelength_m, a, phase=0.4)
    lam, level = third_octave_levels(h, DX)
    i = int(np.argmin(np.abs(np.log(lam / wavelength_m))))
    assert level[i] == pytest.approx(20 * np.log10(a / np.sqrt(2) / 1e-6), abs=0.5)
    neighbours = [level[j] for j in (i - 1, i + 1) if 0 <= j < lam.size]
    assert all(level[i] - n >= 15.0 for n in neighbours)


def test_third_octave_bands_are_base_ten():
    b = third_octave_bands(0.01, 1.0)
    assert b.index.tolist() == list(range(21))
    np.testing.assert_allclose(b.centre_per_m, 10 ** (np.arange(21) / 10))
    np.testing.assert_allclose(b.hi_per_m[:-1], b.lo_per_m[1:])


def test_white_noise_total_level_is_parseval():
    sigma = 5e-6
    rng = np.random.default_rng(7)
    h = rng.standard_normal(200_000) * sigma
    _lam, level = third_octave_levels(h, DX, shortest_m=0.002)
    b = third_octave_bands(0.002, 1.0)
    total_db = 10 * np.log10(np.sum(10 ** (level / 10)))
    share = (b.hi_per_m[-1] - b.lo_per_m[0]) / (0.5 / DX)  # of the white spectrum
    assert total_db == pytest.approx(10 * np.log10(sigma**2 * share / 1e-12), abs=0.5)


def test_psd_integrates_to_weighted_mean_square_and_splits_edge_lines():
    rng = np.random.default_rng(1)
    h = rng.standard_normal(4096) * 1e-6
    p = periodogram(h, DX, nfft=4 * 4096)
    w = np.hanning(4097)[:-1]
    y = (h - np.polyval(np.polyfit(np.arange(4096), h, 1), np.arange(4096))) * w
    assert p.total_power_m2 == pytest.approx(np.sum(y**2) / np.sum(w**2), rel=1e-9)
    flat = Psd(np.arange(11.0), np.ones(11), 1.0, 1.0)
    # a band edge through the middle of a line takes half of it
    assert float(flat.power_between(2.0, 5.0)) == pytest.approx(3.0)
    assert float(flat.power_between(2.25, 2.75)) == pytest.approx(0.5)


def test_welch_skips_segments_with_gaps():
    h = sy.sine(30_000, DX, 0.05, 5e-6)
    h[14_000:14_010] = np.nan
    p = welch(h, DX, 10.0)
    assert p.n_segments == 3  # of 5: the two holding the gap (5–15 m, 10–20 m) are skipped
    assert p.total_power_m2 == pytest.approx((5e-6) ** 2 / 2, rel=0.02)


def test_spectrogram_from_sections():
    h = sy.sine(60_000, DX, 0.063, 5e-6) + sy.corrugation_patch(60_000, DX, 30, 60, 0.25, 40e-6)
    res = analyse(Profile.from_height(h, chainage_start_m=100.0))
    sg = Spectrogram.from_sections(res.sections)
    assert sg.level_db.shape == (len(res.sections), 21)
    i63 = int(np.argmin(np.abs(sg.wavelength_m - 0.063)))
    i250 = int(np.argmin(np.abs(sg.wavelength_m - 0.25)))
    early, late = sg.chainage_m < 120, sg.chainage_m > 140
    assert np.all(sg.level_db[:, i63] == pytest.approx(20 * np.log10(5 / np.sqrt(2)), abs=0.5))
    assert np.all(sg.level_db[late, i250] - sg.level_db[early, i250] > 20)


def test_batch_section_spectra_equal_the_single_section_functions_bit_for_bit():
    """The analyser's batch path (all sections of a block at once) changes nothing: the
    batch spectra are the periodograms, and each function gives row r of a batch exactly
    what it gives for that section alone (a batch of one, as the analyser treats a section
    with unusable samples), and for its PSD where it takes one."""
    from corrmeas.analysis import AnalysisSettings
    from corrmeas.analysis.findings import spectral_peaks
    from corrmeas.analysis.spectrum import (
        SectionGrid,
        SectionSpectra,
        band_levels,
        dominant_wavenumber,
        section_spectra,
    )
    from corrmeas.analysis.wheel import harmonic_power

    s = AnalysisSettings()
    c = 2.9
    n = 60_000
    rng = np.random.default_rng(4)
    h = sy.roughness(n, DX, 2e-6, rng, longest_m=3.0) + sy.sine(n, DX, c / 7, 3e-6)
    h += sy.corrugation_patch(n, DX, 10.0, 40.0, 0.05, 25e-6) + 1e-3  # and an offset
    h += sy.cosine_dip(n, DX, 33.3, 0.5, 0.2e-3)
    sec, nfft = 10_000, 65_536
    rows = np.array([h[i : i + sec] for i in range(0, n - sec + 1, sec // 2)])
    grid = SectionGrid.make(sec, DX, nfft, 130.0)
    batch = section_spectra(rows, grid)
    levels = third_octave_bands(0.01, 1.0)
    k_lo = np.array([b.k_lo for b in s.bands])
    k_hi = np.array([b.k_hi for b in s.bands])
    pw_rows, bg_rows = harmonic_power(batch, c, 58)
    present = [
        (np.arange(1, 59)[p > s.wheel.snr_min * b] / c, p[p > s.wheel.snr_min * b])
        for p, b in zip(pw_rows, bg_rows, strict=True)
    ]
    peaks_rows, lam_rows, conc_rows = spectral_peaks(batch, s.bands, s, present)
    k_dom = dominant_wavenumber(batch, 1.0, 100.0)
    level_rows = band_levels(batch, levels)
    for r, x in enumerate(rows):
        psd = periodogram(x, DX, nfft=nfft)
        one = SectionSpectra.of_psd(psd, grid)
        assert np.array_equal(batch.density_m3[r], psd.density_m3[: grid.lines])
        assert np.array_equal(one.cumulative[0], batch.cumulative[r])
        assert np.array_equal(batch.power_between(k_lo, k_hi)[r], psd.power_between(k_lo, k_hi))
        assert np.array_equal(level_rows[r], band_levels(psd, levels))
        assert np.array_equal(level_rows[r], band_levels(one, levels)[0])
        assert k_dom[r] == dominant_wavenumber(psd, 1.0, 100.0)
        assert k_dom[r] == dominant_wavenumber(one, 1.0, 100.0)[0]
        pw, bg = harmonic_power(psd, c, 58)
        assert np.array_equal(pw_rows[r], pw)
        assert np.array_equal(bg_rows[r], bg)
        peaks, lam, conc = spectral_peaks(one, s.bands, s, [present[r]])
        assert peaks_rows[r] == peaks[0]
        np.testing.assert_array_equal(lam_rows[r], lam[0])
        np.testing.assert_array_equal(conc_rows[r], conc[0])
    assert sum(len(p) for p in peaks_rows) >= 5  # the patch's peaks were exercised
