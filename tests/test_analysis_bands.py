"""Band filters and moving peak-to-peak / RMS (corrmeas.analysis.bands)."""

import numpy as np
import pytest

from corrmeas.analysis import AnalysisSettings, Profile, analyse, band_signals
from corrmeas.analysis import synthetic as sy
from corrmeas.analysis.bands import amplitude_response, band_kernels, bandpass_kernel

DX = 1e-3
A = 10e-6  # sine amplitude, m


@pytest.mark.parametrize(("wavelength_m", "band"), [(0.04, 1), (0.06, 1), (0.15, 2), (0.2, 2)])
def test_sine_band_ptp_rms_and_dominant_wavelength(wavelength_m, band):
    p = Profile.from_height(sy.sine(60_000, DX, wavelength_m, A, phase=0.3))
    res = analyse(p)
    ok = res.bands.valid.all(axis=0)
    assert ok.sum() > 400
    ptp = np.median(res.bands.ptp_m[:, ok], axis=1)
    rms = np.median(res.bands.rms_m[:, ok], axis=1)
    assert ptp[band] == pytest.approx(2 * A, rel=0.05)
    assert rms[band] == pytest.approx(A / np.sqrt(2), rel=0.05)
    others = np.delete(np.arange(4), band)
    assert np.all(ptp[others] < 0.1 * ptp[band])  # neighbours ≪ (measured ≤ 7 %)
    dom = np.array([s.dominant_wavelength_m for s in res.sections if s.valid])
    assert dom.size >= 8
    assert np.max(np.abs(dom / wavelength_m - 1)) < 0.005


def test_band_kernels_sum_to_flat_passband():
    """Bands sharing an edge use the same low-pass there: together they pass 10 mm – 1 m flat."""
    s = AnalysisSettings()
    kernels = band_kernels(s, DX)
    n = max(k.size for k in kernels)
    total = np.zeros(n)
    for k in kernels:
        total[(n - k.size) // 2 : (n + k.size) // 2] += k
    wl = np.geomspace(0.0135, 0.78, 200)  # clear of the outer transitions
    resp = amplitude_response(total, DX, 1.0 / wl)
    assert np.max(np.abs(resp - 1.0)) < 0.02
    edges = amplitude_response(
        bandpass_kernel(10.0, 1 / 0.03, DX, 0.45, 40.0), DX, [10.0, 1 / 0.03]
    )
    np.testing.assert_allclose(edges, 0.5, atol=0.02)  # −6 dB on the band edges


def test_gap_marks_outputs_invalid_and_is_not_filtered_over():
    h = sy.sine(40_000, DX, 0.05, A)
    h[20_000:20_500] = np.nan
    p = Profile.from_height(h)
    sig, ok = band_signals(p, AnalysisSettings())
    assert not ok[:, 20_000:20_500].any()
    half = [k.size // 2 for k in band_kernels(AnalysisSettings(), DX)]
    for b, k in enumerate(half):
        assert not ok[b, 20_000 - k : 20_500 + k].any()
        assert ok[b, 20_500 + k + 1 : 20_600 + k].all()
    # the filtered sine next to the gap is the undisturbed one
    clean, _ = band_signals(Profile.from_height(sy.sine(40_000, DX, 0.05, A)), AnalysisSettings())
    sel = ok[1]
    np.testing.assert_allclose(sig[1, sel], clean[1, sel], atol=1e-12)
    res = analyse(p)
    x = res.bands.x_m
    for b, band in enumerate(res.bands.bands):
        near = (x > 20.0 - band.window_m / 2) & (x < 20.5 + band.window_m / 2)
        assert not res.bands.valid[b, near].any()
        assert np.isnan(res.bands.ptp_m[b, near]).all()


def test_block_filter_bank_and_tiles_equal_windowed_stats():
    """The analyser's block path (overlap-save filter bank, tiled windows) = windowed_stats."""
    from corrmeas.analysis.bands import (
        FilterBank,
        block_band_stats,
        fft_size,
        windowed_stats,
    )

    s = AnalysisSettings()
    kernels = band_kernels(s, DX)
    halves = [round(0.5 * b.window_m / DX) for b in s.bands]
    margin = max(k.size // 2 + w for k, w in zip(kernels, halves, strict=True))
    n = 30_000 + 2 * margin
    rng = np.random.default_rng(2)
    x = sy.roughness(n, DX, 2e-6, rng) + sy.sine(n, DX, 0.071, A) + 2e-3  # an offset too
    v = np.ones(n, dtype=bool)
    v[margin + 12_000 : margin + 12_700] = False  # a gap
    x = np.where(v, x, 0.0)
    bank = FilterBank(kernels, n, 30_000 + 2 * max(halves))
    bad = np.concatenate(([0], np.cumsum(~v)))
    ptp, rms, ok = block_band_stats(bank, x, bad, halves, margin, 100, 300)
    centres = margin + 100 * np.arange(300)
    for b, (kern, w) in enumerate(zip(kernels, halves, strict=True)):
        p, r, o = windowed_stats(x, v, kern, w, centres)
        np.testing.assert_array_equal(ok[b], o)
        assert 0 < o.sum() < o.size
        np.testing.assert_allclose(ptp[b, o], p[o], rtol=1e-9)
        np.testing.assert_allclose(rms[b, o], r[o], rtol=1e-9)
        assert np.isnan(ptp[b, ~o]).all()
    assert fft_size(108_002) == 110_592  # 27·2^12, faster than 5-smooth 108 000
    assert all(fft_size(m) >= m for m in (1, 2, 3, 1000, 65_537, 10**6))


@pytest.mark.parametrize("wavelength_m", [0.023, 0.05, 0.21, 0.9])
def test_narrow_envelope_equals_envelope_stats(wavelength_m):
    from corrmeas.analysis.bands import analytic_kernel, envelope_stats, narrow_envelope

    kern = analytic_kernel(wavelength_m, DX, 0.3, 0.2, 30.0)
    w, smooth = (500 if wavelength_m < 0.3 else 1500), round(wavelength_m / DX)
    margin = kern.size // 2 + max(w, smooth) + 1
    n = 2 * margin + 19_901
    rng = np.random.default_rng(7)
    x = sy.roughness(n, DX, 2e-6, rng) + sy.sine(n, DX, wavelength_m, 10e-6)
    v = np.ones(n, dtype=bool)
    v[n // 2 : n // 2 + 300] = False
    x = np.where(v, x, 0.0)
    ref = envelope_stats(x, v, kern, w, smooth, margin + 100 * np.arange(200))
    bad = np.concatenate(([0], np.cumsum(~v)))
    got = narrow_envelope(x, bad, kern, w, smooth, margin, 100, 200)
    for a, b in zip(got[3:], ref[3:], strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(got[:3], ref[:3], strict=True):
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_allclose(a[np.isfinite(b)], b[np.isfinite(b)], rtol=1e-9)


@pytest.mark.parametrize("wavelength_m", [0.05, 0.12, 0.21, 0.45, 0.9])
def test_decimated_narrow_envelope_is_within_half_a_percent(wavelength_m):
    """The envelope formed on the decimated grid (40 samples per wavelength) against the
    full-rate one: p-p, RMS and amplitude within 0.5 % wherever both are defined."""
    from corrmeas.analysis.bands import (
        envelope_decimation,
        narrow_envelope,
        narrow_kernel,
        quantise_wavelength,
    )

    nk = narrow_kernel(quantise_wavelength(wavelength_m), DX, 0.3, 0.2, 30.0)
    assert abs(quantise_wavelength(wavelength_m) / wavelength_m - 1) <= 0.0025
    w, smooth = (500 if wavelength_m < 0.3 else 1500), round(wavelength_m / DX)
    d = envelope_decimation(wavelength_m, DX, 100, w)
    assert d == {0.05: 1, 0.12: 2, 0.21: 5, 0.45: 10, 0.9: 20}[wavelength_m]
    margin = nk.size // 2 + max(w, smooth) + 1
    margin += -margin % d
    n = 2 * margin + 19_901
    rng = np.random.default_rng(3)
    x = sy.roughness(n, DX, 2e-6, rng) + sy.sine(n, DX, wavelength_m * 1.013, 10e-6)
    v = np.ones(n, dtype=bool)
    v[n // 2 : n // 2 + 300] = False
    x = np.where(v, x, 0.0)
    bad = np.concatenate(([0], np.cumsum(~v)))
    full = narrow_envelope(x, bad, nk, w, smooth, margin, 100, 200)
    dec = narrow_envelope(x, bad, nk, w, smooth, margin, 100, 200, d)
    for a, b in zip(dec[3:], full[3:], strict=True):
        np.testing.assert_array_equal(a, b)
    assert full[3].sum() > 50
    for a, b in zip(dec[:3], full[:3], strict=True):
        ok = np.isfinite(b)
        np.testing.assert_allclose(a[ok], b[ok], rtol=5e-3)
    with pytest.raises(ValueError, match="must divide"):
        narrow_envelope(x, bad, nk, w, smooth, margin | 1, 100, 200, 2)
