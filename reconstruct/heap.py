"""Freed memory handed back to the operating system between the stages of a run.

glibc keeps what numpy frees inside its heaps (one per thread that allocated) when a live
block sits above it; resampling's threads leave about 1.5 GB of the full-scale capture's so,
which the later stages would not reuse as a whole. ``malloc_trim`` returns it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _trim():
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    return getattr(ctypes.CDLL(name), "malloc_trim", None)  # glibc only


def release_free_memory() -> None:
    """Return the heaps' free pages to the operating system (a no-op off glibc)."""
    trim = _trim()
    if trim is not None:
        trim(0)
