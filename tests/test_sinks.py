"""The Sink interface: every pipeline output and one end of the run, errors not lost."""

import json
from pathlib import Path

import pytest

from corrmeas.config import parse_config
from corrmeas.offline import replay
from corrmeas.protocol.logformat import load_run
from corrmeas.session import Outputs, Session
from corrmeas.sinks.base import RunEnd

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "logs" / "tram-urban.mcap"


class Recorder:
    """A sink keeping what it is given."""

    def __init__(self):
        self.outputs = []
        self.ends = []

    def on_output(self, out):
        assert not self.ends, "no output after the end"
        self.outputs.append(out)

    def close(self, run):
        self.ends.append(run)


class Fails:
    def __init__(self, when):
        self.when = when

    def on_output(self, out):
        if self.when(out):
            raise RuntimeError("the sink failed")

    def close(self, run):
        pass


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    sink = Recorder()
    batches = []
    report = tmp_path_factory.mktemp("sinks") / "r.json"
    result = replay(RUN, sinks=[sink], report=report, batch_frames=None,
                    on_batch=lambda s, b: batches.append(b.size))
    return result, sink, batches, report


def test_a_sink_gets_every_output_and_one_end(recorded):
    result, sink, batches, _ = recorded
    assert len(sink.outputs) == len(batches) + 1  # one per batch, one at the finish
    assert len(sink.ends) == 1
    end = sink.ends[0]
    assert isinstance(end, RunEnd)
    assert end.summary is result.summary
    assert list(end.findings) == result.findings
    assert list(end.seen_by) == result.seen_by
    assert list(end.grinding) == result.grinding
    assert end.sample_rate_hz == result.config.daq.sample_rate_hz
    got = [cf for out in sink.outputs for cf in out.findings]
    assert sorted(got, key=repr) == sorted(result.findings, key=repr)
    points = {}
    for out in sink.outputs:
        for p in out.geometry:
            points[p.channel] = points.get(p.channel, 0) + p.grid.values.size
    dx = 1e-3
    for ch, info in result.summary.channels.items():
        assert points.get(ch, 0) * dx == pytest.approx(info["analysed_m"])


def test_the_report_sink_writes_the_text_the_result_holds(recorded):
    result, _, _, report = recorded
    assert json.loads(report.read_text(encoding="utf-8")) == result.report


def test_a_sink_that_raises_stops_the_replay_with_its_error():
    with pytest.raises(RuntimeError, match="the sink failed"):
        replay(RUN, sinks=[Fails(lambda out: True)])


def test_a_sink_error_on_the_analysis_thread_outputs_is_raised_not_lost():
    """Live: the analysis runs in a worker thread, its outputs are sunk in the feeding
    thread; a sink failing on them makes feed() or close() raise."""
    run = load_run(RUN)
    cfg = parse_config(run.info.config_toml)
    s = Session(cfg, Outputs(analysis_thread=True), source="t",
                sinks=[Fails(lambda out: bool(out.sections))])
    with pytest.raises(RuntimeError, match="the sink failed"):  # noqa: PT012
        for i in range(0, run.frames.size, 4096):
            s.feed(run.frames[i : i + 4096])
        s.close()
