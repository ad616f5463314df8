"""Streaming overlap-save FIR equals whole-record convolution for any split."""

import itertools

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from corrmeas.dsp.fir import StreamingFIR
from corrmeas.errors import ConfigError

RNG = np.random.default_rng(1)
X = RNG.standard_normal(20_000)
H = RNG.standard_normal(777) * np.exp(-np.arange(777) / 200)
REF = scipy.signal.fftconvolve(X, H)[: X.size]


@settings(max_examples=40, deadline=None)
@given(
    cuts=st.lists(st.integers(0, X.size), max_size=12),
    nfft=st.integers(778, 9000),
)
def test_any_split_any_block_size_equals_whole_record(cuts, nfft):
    f = StreamingFIR(H, nfft=nfft)
    edges = [0, *sorted(cuts), X.size]
    y = np.concatenate([f.push(X[a:b]) for a, b in itertools.pairwise(edges)])
    assert y.shape == X.shape
    np.testing.assert_allclose(y, REF, rtol=0, atol=1e-10 * np.abs(REF).max())


@settings(max_examples=40, deadline=None)
@given(cuts=st.lists(st.integers(0, X.size), min_size=1, max_size=12), data=st.data())
def test_advanced_stretches_leave_the_rest_exact(cuts, data):
    """Pieces only advanced over (a track model not in force) do not disturb the others."""
    f = StreamingFIR(H, nfft=2048)
    edges = [0, *sorted(cuts), X.size]
    for a, b in itertools.pairwise(edges):
        if data.draw(st.booleans()):
            np.testing.assert_allclose(f.push(X[a:b]), REF[a:b], rtol=0,
                                       atol=1e-10 * np.abs(REF).max())
        else:
            f.advance(X[a:b])
    assert f.samples_in == X.size


def test_sample_by_sample_equals_whole_record():
    f = StreamingFIR(H[:50])
    x = X[:300]
    y = np.concatenate([f.push(x[i : i + 1]) for i in range(x.size)])
    np.testing.assert_allclose(y, np.convolve(x, H[:50])[: x.size], atol=1e-12)


def test_single_tap_and_reset():
    f = StreamingFIR([2.0])
    assert f.push([1.0, -1.0]).tolist() == [2.0, -2.0]
    g = StreamingFIR([1.0, 1.0])
    g.push([5.0])
    g.reset()
    assert g.push([1.0]).tolist() == [1.0]


def test_bad_configuration():
    with pytest.raises(ConfigError, match="nfft"):
        StreamingFIR(H, nfft=100)
    with pytest.raises(ConfigError, match="finite"):
        StreamingFIR([1.0, np.nan])
