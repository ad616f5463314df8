"""The offline HTML report: self-contained, images embedded, tables present."""

import base64
import re

import numpy as np
import pytest

from corrmeas.analysis import Profile
from corrmeas.analysis import synthetic as sy
from corrmeas.report_format import ReportFinding
from corrmeas.reporting.html import ReportContent, SpectrumEntry, render_html, write_html
from corrmeas.standards.acceptance import GRASSIE_PTP, GRASSIE_RMS, assess_profile
from corrmeas.standards.defects import DipInput, ImpactVehicle, assess_dips
from corrmeas.standards.en15610 import roughness_spectrum
from corrmeas.standards.grinding import grinding_list

DX = 1e-3


@pytest.fixture(scope="module")
def content():
    n = 250_000
    rng = np.random.default_rng(4)
    h = sy.roughness(n, DX, 1e-6, rng) + sy.corrugation_patch(n, DX, 120, 150, 0.05, 40e-6)
    x = np.arange(n) * DX
    h -= np.interp(x, [199.8, 200.0, 200.3], [0, 3e-4, 0])
    p = Profile.from_height(h, chainage_start_m=1000.0)
    acc = assess_profile(p, GRASSIE_RMS, channel=0)
    findings = (
        ReportFinding.from_dict({
            "rail": "left", "kind": "corrugation", "start_m": 1120.0, "end_m": 1150.0,
            "chainage_m": 1135.0, "length_m": 30.0, "severity": "high", "channel": 0,
            "dominant_wavelength_m": 0.05, "band": "30-100mm", "peak_to_peak_um": 40.0,
            "rms_um": 14.1}, "finding 0"),
        ReportFinding.from_dict({
            "rail": "left", "kind": "weld", "start_m": 1199.75, "end_m": 1200.35,
            "chainage_m": 1200.0, "length_m": 0.6, "severity": "high", "channel": 0,
            "depth_um": 300.0, "speed_ms": 20.0}, "finding 1"),
    )
    levels, spikes = roughness_spectrum(p.height_m, DX, valid=p.usable)
    dips = assess_dips([DipInput("left", "weld", 1200.0, 1199.75, 1200.35, 3e-4, 0, 20.0)],
                       {0: p}, ImpactVehicle())
    return ReportContent(
        title="corrmeas report: <script>alert(1)</script>",
        summary={"source": "run.mcap", "distance_m": 250.0,
                 "speed_ms": {"min": 20.0, "max": 20.0, "mean": 20.0},
                 "channels": {"0": {"rail": "left", "axle": 1, "analysed_m": 250.0}}},
        sources={"profile": "run.parquet"},
        criteria=GRASSIE_RMS,
        acceptance=[acc],
        grinding=grinding_list([acc], findings),
        spectra=[SpectrumEntry("left rail (ch0)", levels, len(spikes.spikes))],
        dips=dips,
        findings=findings,
        notes=["a note"],
    )


@pytest.fixture(scope="module")
def page(content):
    return render_html(content)


def test_page_has_no_external_references_and_embeds_its_images(page):
    assert "http://" not in page
    assert "https://" not in page
    assert "<link" not in page
    assert "url(" not in page
    assert "<script" not in page  # the title's markup is escaped
    assert "&lt;script&gt;" in page
    srcs = re.findall(r'\b(?:src|href)="([^"]*)"', page)
    assert srcs
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    # p-p and RMS bands for the one rail, and the spectrum
    assert len(srcs) == 3
    for s in srcs:
        png = base64.b64decode(s.split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(png) > 10_000
        assert b"matplotlib" not in png  # no software tag (it carries a URL)


def test_page_holds_the_tables(content, page):
    for heading in ("Run", "Acceptance", "Grinding list", "Roughness spectrum vs ISO 3095",
                    "Isolated defects", "Findings", "Notes"):
        assert f"<h2>{heading}" in page
    (row,) = content.grinding
    assert row.worst_band == "30-100mm"
    assert f"<td>{row.start_m:.3f}</td>" in page
    assert "grassie-rms" in page
    (dip,) = content.dips
    assert dip.forces is not None
    assert f"<td>{dip.forces.p2_n / 1e3:.1f}</td>" in page
    assert f"<td>{dip.geometry.two_alpha_rad * 1e3:.2f}</td>" in page
    assert dip.geometry.two_alpha_rad == pytest.approx(2.5e-3, rel=0.05)


def test_ptp_criteria_draw_one_band_figure_and_file_is_written(tmp_path):
    acc = assess_profile(Profile.from_height(np.zeros(30_000)), GRASSIE_PTP)
    c = ReportContent(title="t", criteria=GRASSIE_PTP, acceptance=[acc])
    page = render_html(c)
    assert page.count('src="data:image/png;base64,') == 1
    assert "Nothing to treat." in page
    assert "No findings." in page
    out = tmp_path / "r.html"
    write_html(out, c)
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert text.count('src="data:image/png;base64,') == 1
