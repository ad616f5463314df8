"""The report's findings: one field list, written and read by corrmeas.report_format."""

import dataclasses
import json
import math

import pytest

from corrmeas.analysis.model import Finding
from corrmeas.errors import LogFormatError
from corrmeas.report_format import (
    ReportFinding,
    finding_dict,
    jsonable,
    report_fields,
    report_from_dict,
)


def _finding(**kw):
    base = {"rail": "left", "kind": "wheel", "start_m": 100.0, "end_m": 130.0,
            "chainage_m": 115.0, "dominant_wavelength_m": 0.05, "band": "30-100mm",
            "peak_to_peak_um": 30.0, "rms_um": 10.0, "depth_um": None, "length_m": 30.0,
            "severity": "medium", "path_start_m": 10.0, "path_end_m": 40.0,
            "speed_ms": 12.5, "harmonics": (1, 3), "count": 4}
    base.update(kw)
    return Finding(**base)


def test_the_fields_are_those_of_finding_and_where_it_was_found():
    assert report_fields() == (*(f.name for f in dataclasses.fields(Finding)),
                               "channel", "seen_by_channels")
    assert issubclass(ReportFinding, Finding)


def test_the_writer_writes_the_fields_the_reader_reads_in_order():
    d = finding_dict(2, _finding(), (0, 2))
    assert tuple(d) == report_fields()
    assert d["harmonics"] == [1, 3]
    assert d["seen_by_channels"] == [0, 2]
    assert finding_dict(3, _finding())["seen_by_channels"] == [3]  # by itself


def test_a_written_finding_reads_back_equal():
    f = _finding()
    text = json.dumps(finding_dict(2, f, (0, 2)), default=jsonable)
    back = ReportFinding.from_dict(json.loads(text), "f")
    assert back == ReportFinding.of(2, f, (0, 2))
    assert back.harmonics == (1, 3)
    assert back.channel == 2
    assert back.seen_by_channels == (0, 2)


def test_not_finite_is_written_null_and_read_back_as_absent():
    d = finding_dict(0, _finding(path_start_m=math.nan, rms_um=math.inf))
    assert d["path_start_m"] is None
    assert d["rms_um"] is None
    back = ReportFinding.from_dict(d, "f")
    assert math.isnan(back.path_start_m)
    assert back.rms_um is None


def test_a_short_entry_gets_the_documented_defaults():
    f = ReportFinding.from_dict({"rail": "left", "kind": "weld", "start_m": 10.0,
                                 "end_m": 10.6, "channel": 1}, "f")
    assert (f.chainage_m, f.length_m, f.severity) == (10.3, pytest.approx(0.6), "")
    assert math.isnan(f.path_start_m)
    assert math.isnan(f.path_end_m)
    assert (f.count, f.harmonics, f.seen_by_channels) == (1, (), (1,))
    assert f.dominant_wavelength_m is None


@pytest.mark.parametrize(("entry", "message"), [
    ({"rail": "left"}, "missing 'kind'"),
    ({"rail": "left", "kind": "weld", "start_m": 1.0}, "missing 'end_m'"),
    ({"rail": "left", "kind": "weld", "start_m": "1", "end_m": 2.0}, "start_m must be a num"),
    ({"rail": "left", "kind": "weld", "start_m": 1.0, "end_m": 2.0, "channel": True},
     "channel must be an integer"),
    ({"rail": "left", "kind": "weld", "start_m": 1.0, "end_m": 2.0, "band": 3},
     "band must be a string"),
    ({"rail": "left", "kind": "wheel", "start_m": 1.0, "end_m": 2.0, "harmonics": [1, "2"]},
     "harmonics must be a list of integers"),
])
def test_bad_entries_are_one_line_errors(entry, message):
    with pytest.raises(LogFormatError, match=message):
        report_from_dict({"findings": [entry]}, "r.json")
