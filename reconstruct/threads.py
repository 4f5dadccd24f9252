"""Thread-level parallelism for numpy-heavy work: numpy's ufuncs release the GIL on large
arrays, so independent per-cluster evaluations and fits overlap on several cores.

A ``thread_map`` called from inside another runs its items on the calling thread: the pool's
threads are all busy with the outer items, and waiting on the same pool would deadlock."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

from rig.cores import cores

T = TypeVar("T")
R = TypeVar("R")
_POOL: ThreadPoolExecutor | None = None
_PREFIX = "lumirig-pool"


def thread_map(fn: Callable[[T], R], items: Iterable[T]) -> list[R]:
    """``[fn(x) for x in items]``, run on one thread per core; order kept, errors raised."""
    items = list(items)
    if len(items) < 2 or cores() == 1 or threading.current_thread().name.startswith(_PREFIX):
        return [fn(x) for x in items]
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=cores(), thread_name_prefix=_PREFIX)
    return list(_POOL.map(fn, items))


def core_ranges(n: int, minimum: int) -> list[tuple[int, int]]:
    """``range(n)`` cut into one contiguous ``(lo, hi)`` piece per core for
    :func:`thread_map`, or into one piece when ``n`` is below ``minimum`` (too little work to
    share)."""
    cuts = np.linspace(0, n, (cores() if n >= minimum else 1) + 1).astype(np.int64)
    return [(int(lo), int(hi)) for lo, hi in itertools.pairwise(cuts)]
