"""Gathering lumitexels' samples as float64 cosines, compiled (numba) and split over cores.

Every fitting, assignment and projection pass over the object starts by turning the stored
float32 directions of its lumitexels into the cosines the model reads; in numpy that is a
dozen passes over the samples with as many temporaries, here one pass per core.
"""

from __future__ import annotations

import numba
import numpy as np

from reconstruct.threads import cores, thread_map

PARALLEL_MIN = 200_000  # samples below which one thread is faster


@numba.njit(cache=True, nogil=True)
def _gather(light: np.ndarray, view: np.ndarray, value: np.ndarray, sigma: np.ndarray,
            starts: np.ndarray, counts: np.ndarray, dst: np.ndarray, first: int, last: int,
            cos_i: np.ndarray, cos_o: np.ndarray, cos_io: np.ndarray, out_value: np.ndarray,
            out_sigma: np.ndarray, owner: np.ndarray) -> None:
    for j in range(first, last):
        src, out = starts[j], dst[j]
        for k in range(counts[j]):
            s, o = src + k, out + k
            u0, u1, u2 = light[s, 0], light[s, 1], light[s, 2]
            v0, v1, v2 = view[s, 0], view[s, 1], view[s, 2]
            cos_i[o] = u2
            cos_o[o] = v2
            # float32 products summed in float64, as numpy's einsum over float64 copies
            cos_io[o] = np.float64(u0) * v0 + np.float64(u1) * v1 + np.float64(u2) * v2
            for c in range(3):
                out_value[o, c] = value[s, c]
                out_sigma[o, c] = sigma[s, c]
            owner[o] = j


def gather_samples(light_dir: np.ndarray, view_dir: np.ndarray, value: np.ndarray,
                   sigma: np.ndarray, starts: np.ndarray, counts: np.ndarray,
                   ) -> tuple[np.ndarray, ...]:
    """Samples of n lumitexels whose rows start at ``starts`` (n,) and run ``counts`` (n,)
    in the stored arrays ``light_dir``, ``view_dir`` (S, 3) float32 unit local directions,
    ``value`` and ``sigma`` (S, 3) float32: ``cos_i``, ``cos_o``, ``cos_io`` (s,) float64,
    ``value``, ``sigma`` (s, 3) float64 and ``owner`` (s,) int64 (position in the
    selection), the lumitexels' samples one after another in selection order."""
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.asarray(starts, dtype=np.int64)
    dst = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=dst[1:])
    total = int(dst[-1])
    out = (np.empty(total), np.empty(total), np.empty(total), np.empty((total, 3)),
           np.empty((total, 3)), np.empty(total, dtype=np.int64))
    pieces = max(1, min(cores(), total // PARALLEL_MIN))
    cuts = np.searchsorted(dst, np.linspace(0, total, pieces + 1)[1:-1])
    bounds = np.r_[0, cuts, len(counts)].astype(np.int64)

    def run(i: int) -> None:
        _gather(light_dir, view_dir, value, sigma, starts, counts, dst, int(bounds[i]),
                int(bounds[i + 1]), *out)

    thread_map(run, range(pieces))
    return out
