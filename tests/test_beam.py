"""Rail receptance: single and double beam, eqs. 2.17–2.39."""

from dataclasses import replace

import numpy as np
import pytest

from corrmeas.dynamics.beam import DoubleBeam, SingleBeam, characteristic_length
from corrmeas.dynamics.presets import load_track

SEED = load_track("seed-ballasted")
F = np.logspace(0, np.log10(3000.0), 4000)


def test_single_beam_natural_wavelength_at_1500_hz():
    """Seed 3.4.3: λ_n(1500 Hz) reaches twice the 0.6 m sleeper distance (1.2 m)."""
    lam = float(SEED.single.natural_wavelength(1500.0))
    assert 1.2 <= lam <= 1.35


def test_single_beam_matches_seed_closed_form_2_31():
    """Modulus and phase of 1/(8EIβ³) equal Esveld (1997), eqs. 2.31–2.32."""
    b = SEED.single
    fn = b.resonance_hz()
    zeta = b.c / (2 * np.sqrt(b.k * b.m))
    r = F / fn
    L = characteristic_length(b.EI, b.k)
    modulus = 1 / (2 * b.k * L) * ((1 - r**2) ** 2 + 4 * zeta**2 * r**2) ** (-3 / 8)
    phase = -0.75 * np.arctan2(2 * zeta * r, 1 - r**2)  # arctan on the branch through π/2
    H = b.receptance(F)
    np.testing.assert_allclose(np.abs(H), modulus, rtol=1e-10)
    np.testing.assert_allclose(np.angle(H), phase, atol=1e-10)


def test_single_beam_static_limit_2_33():
    b = SEED.single
    L = characteristic_length(b.EI, b.k)
    assert b.receptance(0.0) == pytest.approx(1 / (2 * b.k * L), rel=1e-12)
    assert b.static_receptance() == pytest.approx(L**3 / (8 * b.EI), rel=1e-12)


def test_double_beam_static_is_series_stiffness_closed_form():
    d = SEED.double
    k_series = d.k1 * d.k2 / (d.k1 + d.k2)
    L = (4 * d.EI / k_series) ** 0.25
    assert complex(d.receptance(0.0)) == pytest.approx(L**3 / (8 * d.EI), rel=1e-12)
    assert d.static_receptance() == pytest.approx(L**3 / (8 * d.EI), rel=1e-12)


def test_double_beam_with_rigid_sleepers_is_single_beam_on_pads():
    """B → ∞ (sleepers fixed): k_t → k1 + iωc1, the double beam becomes a single beam."""
    d = replace(SEED.double, k2=1e16, c2=0.0)
    s = SingleBeam(EI=d.EI, m=d.m1, k=d.k1, c=d.c1)
    np.testing.assert_allclose(d.receptance(F), s.receptance(F), rtol=1e-6)


def test_phase_tends_to_minus_three_quarter_pi():
    """Seed: the phase approaches −3π/4 at high frequency."""
    b = SingleBeam(EI=4.5e6, m=119.0, k=4e7, c=1e3)
    assert np.angle(b.receptance(1e5)) == pytest.approx(-0.75 * np.pi, abs=0.01)


def test_double_beam_has_two_resonances():
    """Whole-track mode (sleepers on ballast, ~100 Hz) and rail on pads (~400–600 Hz)."""
    d = replace(SEED.double, c1=1e3, c2=1e3)
    mag = np.abs(d.receptance(F))
    peaks = F[1:-1][(mag[1:-1] > mag[:-2]) & (mag[1:-1] > mag[2:])]
    assert len(peaks) == 2
    assert 50 < peaks[0] < 150
    assert 300 < peaks[1] < 800


def test_nikex_peaks_near_200_hz():
    """Seed 3.5.3, Fig. 28: a peak at about 200 Hz, rail on its rubber support."""
    nikex = load_track("nikex")
    for kind in ("single", "double"):
        mag = np.abs(nikex.rail(kind).receptance(F))
        assert 180.0 <= F[np.argmax(mag)] <= 240.0, kind


def test_embedded_rail_resonance_near_180_hz():
    """Seed 3.6, Fig. 30: the rail-on-compound resonance is at about 180 Hz."""
    erc = load_track("embedded-rail")
    for kind in ("single", "double"):
        mag = np.abs(erc.rail(kind).receptance(F))
        assert 165.0 <= F[np.argmax(mag)] <= 195.0, kind


def test_construct_rejects_nonpositive_parameters():
    from corrmeas.errors import PhysicsInputError

    with pytest.raises(PhysicsInputError, match="k2"):
        DoubleBeam(EI=1.0, m1=1.0, m2=1.0, k1=1.0, c1=0.0, k2=0.0, c2=0.0)
