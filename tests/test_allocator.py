"""The allocator settings the CLI applies (glibc on this project's machines)."""

import os
import sys

import numpy as np
import pytest

from corrmeas import allocator


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_tune_and_trim_on_glibc():
    assert allocator._libc is not None
    assert allocator.tune() is True
    blocks = [np.ones(200_000) for _ in range(50)]  # 1.6 MB each: memory-mapped blocks
    assert sum(b.sum() for b in blocks) == 50 * 200_000
    del blocks
    assert isinstance(allocator.trim(), bool)


def test_mimalloc_settings_set_unless_given(monkeypatch):
    monkeypatch.delenv("MIMALLOC_PURGE_DELAY", raising=False)
    monkeypatch.setenv("MIMALLOC_ABANDONED_PAGE_PURGE", "0")  # the user's own choice wins
    allocator.tune()
    assert os.environ["MIMALLOC_PURGE_DELAY"] == "0"
    assert os.environ["MIMALLOC_ABANDONED_PAGE_PURGE"] == "0"


def test_no_glibc_is_a_no_op(monkeypatch):
    monkeypatch.setattr(allocator, "_libc", None)
    assert allocator.tune() is False
    assert allocator.trim() is False
