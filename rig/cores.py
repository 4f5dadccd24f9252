"""How many cores this process may use."""

from __future__ import annotations

import os


def cores() -> int:
    """CPU cores this process may run on, or fewer where ``OMP_NUM_THREADS`` says so (a Dask
    worker's share of the machine: ``lumirig reprocess`` sets it)."""
    try:
        n = max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        n = max(1, os.cpu_count() or 1)
    share = os.environ.get("OMP_NUM_THREADS", "")
    return min(n, int(share)) if share.isdigit() and int(share) > 0 else n
