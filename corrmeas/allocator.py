"""Keep the C heap from growing with the run (glibc; a no-op elsewhere).

A replay allocates and frees large numpy arrays at a high rate, with the Rerun SDK's
threads allocating beside them. With glibc's default, the threshold above which a block
is memory-mapped (and given back to the system when freed) rises to 32 MB as soon as
such a block is freed, so later blocks of up to 32 MB come from the heap, whose holes
small long-lived allocations pin: the resident memory crept up by ~50 MB per hour of
replay. :func:`tune` fixes the threshold at 1 MiB (blocks from 1 MiB up — the analysis'
per-block arrays — are mapped and returned; smaller ones stay in the fast heap) and
has the Rerun SDK's mimalloc give freed pages back at once; :func:`trim` hands free
heap pages back; the session calls it every ~35 s of run (130 000 frames).

Measured (``benchmarks/replay.py --memory``): see docs/processing.md.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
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


# The Rerun SDK's native code allocates with its own mimalloc, which by default keeps
# freed pages for a while and does not purge pages of abandoned (thread) heaps: its
# share of the resident memory rose through a replay. Read when the SDK is loaded, so
# set before the first ``import rerun`` (the user's own settings win).
MIMALLOC_ENV = {"MIMALLOC_PURGE_DELAY": "0", "MIMALLOC_ABANDONED_PAGE_PURGE": "1"}


def tune() -> bool:
    """Set up both allocators for a long run; False if glibc's could not be tuned.

    glibc: the mmap threshold fixed at :data:`MMAP_THRESHOLD_BYTES`. mimalloc (the
    Rerun SDK's): :data:`MIMALLOC_ENV`, unless the variables are set already — only
    effective if ``rerun`` is not imported yet.
    """
    for k, v in MIMALLOC_ENV.items():
        os.environ.setdefault(k, v)
    if _libc is None:
        return False
    return bool(_libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))


def trim() -> bool:
    """Return free heap memory to the system (``malloc_trim(0)``); False if none was."""
    if _libc is None:
        return False
    return bool(_libc.malloc_trim(0))
