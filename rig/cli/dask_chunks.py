"""Reconstruction's pieces as Dask tasks (:class:`reconstruct.chunk_map.ChunkMap` on a
cluster): called inside a task, the task leaves its worker's thread pool while its pieces
run, so a cluster of one thread per worker still runs them."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from reconstruct.chunk_map import ChunkMap, InProcess


@contextlib.contextmanager
def _client() -> Iterator[Any]:
    """The cluster's client: a worker's own one inside a task, else the current client."""
    import distributed

    try:
        distributed.get_worker()
    except ValueError:  # not in a task
        yield distributed.get_client()
        return
    with distributed.worker_client() as client:
        yield client


@dataclass(frozen=True)
class DaskChunks:
    """Pieces as tasks on the current Dask cluster; ``pieces`` views or images per stage
    (a few per worker thread balances them)."""

    pieces: int

    @classmethod
    def here(cls, per_thread: int = 2) -> ChunkMap:
        """Cut stages into ``per_thread`` pieces per thread of the current cluster; on a
        cluster of one thread the pieces run inside the calling task (as tasks they would
        only add their transfers: measured +25% on a small reconstruction)."""
        with _client() as client:
            threads = sum(client.nthreads().values())
        return cls(per_thread * threads) if threads > 1 else InProcess()

    def __call__(self, fn: Callable[[Any, Any], Any], shared: Any, items: Iterable[Any],
                 total: int, done: Callable[[int, int], None] | None = None) -> list[Any]:
        import distributed

        with _client() as client:
            # Copied to every worker, so losing one worker loses no input; each item travels
            # inside its task, which the scheduler can then run again elsewhere.
            [on_cluster] = client.scatter([shared], broadcast=True, hash=False)
            futures = [client.submit(fn, on_cluster, item, pure=False) for item in items]
            for finished, _ in enumerate(distributed.as_completed(futures), start=1):
                if done:
                    done(finished, total)
            return client.gather(futures)
