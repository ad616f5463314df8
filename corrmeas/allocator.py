"""Keep the C heap from growing with the run (glibc; a no-op elsewhere).

A replay allocates and frees large numpy arrays at a high rate, with the Rerun SDK's
threads allocating beside them. With glibc's default, the threshold above which a block
is memory-mapped (and given back to the system when freed) rises to 32 MB as soon as
such a block is freed, so later blocks of up to 32 MB come from the heap, whose holes
small long-lived allocations pin: the resident memory crept up by ~50 MB per hour of
replay. :func:`tune` fixes the threshold at 1 MiB (blocks from 1 MiB up — the analysis'
per-block arrays — are mapped and returned; smaller ones stay in the fast heap) and
:func:`trim` hands free heap pages back; the session calls it every few batches.

Measured (``benchmarks/replay.py --memory``): see docs/processing.md.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_MMAP_THRESHOLD = -3  # mallopt parameter numbers, glibc <malloc.h>
MMAP_THRESHOLD_BYTES = 1 << 20

_libc: ctypes.CDLL | None = None
if sys.platform.startswith("linux"):
    try:
        _lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        if hasattr(_lib, "mallopt") and hasattr(_lib, "malloc_trim"):
            _libc = _lib
    except OSError:  # not glibc (musl has neither call)
        _libc = None


def tune() -> bool:
    """Fix glibc's mmap threshold at :data:`MMAP_THRESHOLD_BYTES`; False if not glibc."""
    if _libc is None:
        return False
    return bool(_libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))


def trim() -> bool:
    """Return free heap memory to the system (``malloc_trim(0)``); False if none was."""
    if _libc is None:
        return False
    return bool(_libc.malloc_trim(0))
