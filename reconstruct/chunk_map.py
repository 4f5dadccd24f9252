"""How reconstruction runs its independent pieces of work (the views to render, the images
to sample, the chunks of lumitexels to assign and project): one after another in this
process, or as tasks on a cluster (``rig.cli.dask_chunks``).

A piece is ``fn(shared, item)``: ``shared`` is what every piece reads (sent once), ``item``
its own input; results come back in the order of the items, so the outcome does not depend
on where or in which order the pieces ran.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol, TypeVar

S = TypeVar("S")
T = TypeVar("T")
R = TypeVar("R")


class ChunkMap(Protocol):
    """Runs ``fn(shared, item)`` for every item; results in the items' order. ``pieces`` is
    how many items a stage should cut a list of views or images into (0: one per entry)."""

    pieces: int

    def __call__(self, fn: Callable[[S, T], R], shared: S, items: Iterable[T], total: int,
                 done: Callable[[int, int], None] | None = None) -> list[R]:
        """``[fn(shared, x) for x in items]`` (``total`` items; ``done`` called with
        (items finished, total) as they finish)."""
        ...


@dataclass(frozen=True)
class InProcess:
    """Every piece in this process, in order, as the items come (they may be generated
    lazily, so only one item's data is held at a time)."""

    pieces: int = 0

    def __call__(self, fn: Callable[[S, T], R], shared: S, items: Iterable[T], total: int,
                 done: Callable[[int, int], None] | None = None) -> list[R]:
        out = []
        for item in items:
            out.append(fn(shared, item))
            if done:
                done(len(out), total)
        return out


def split(count: int, pieces: int) -> list[range]:
    """``range(count)`` cut into ``pieces`` consecutive ranges of near equal length (one per
    entry when ``pieces`` is 0 or at least ``count``)."""
    if pieces <= 0 or pieces >= count:
        return [range(i, i + 1) for i in range(count)]
    bounds = [round(k * count / pieces) for k in range(pieces + 1)]
    return [range(a, b) for a, b in itertools.pairwise(bounds) if b > a]
