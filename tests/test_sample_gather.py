"""Gathered samples are the stored ones, lumitexel by lumitexel, in the selection's order."""

from __future__ import annotations

import numpy as np

from reconstruct.lumitexels import Lumitexels
from reconstruct.sample_gather import PARALLEL_MIN


def _lumitexels(n: int, seed: int) -> Lumitexels:
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 40, n)  # some without samples
    offsets = np.r_[0, np.cumsum(counts)]
    s = int(offsets[-1])

    def unit(k: int) -> np.ndarray:
        d = rng.normal(size=(k, 3))
        return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)

    return Lumitexels(
        position=rng.normal(size=(n, 3)), normal=unit(n), face=np.zeros(n, dtype=np.int32),
        bary=np.full((n, 3), 1 / 3, dtype=np.float32), best_view=np.zeros(n, dtype=np.int16),
        offsets=offsets, light_dir=unit(s), view_dir=unit(s),
        value=rng.random((s, 3), dtype=np.float32), sigma=rng.random((s, 3), dtype=np.float32),
        view=np.zeros(s, dtype=np.int16), meta={})


def test_samples_of_any_selection_are_the_stored_rows_as_float64_cosines() -> None:
    lt = _lumitexels(30_000, 4)
    assert lt.n_samples > 2 * PARALLEL_MIN  # the gather splits over threads
    rng = np.random.default_rng(5)
    for selection in (None, np.sort(rng.choice(len(lt), 9000, replace=False)),
                      rng.permutation(len(lt))[:7000], np.array([], dtype=np.int64)):
        sel = np.arange(len(lt)) if selection is None else selection
        rows = np.concatenate([np.arange(lt.offsets[j], lt.offsets[j + 1]) for j in sel]
                              + [np.zeros(0, dtype=np.int64)])
        got = lt.samples(selection)
        u, v = lt.light_dir[rows].astype(np.float64), lt.view_dir[rows].astype(np.float64)
        np.testing.assert_array_equal(got.owner, np.repeat(np.arange(len(sel)),
                                                           lt.counts[sel]))
        np.testing.assert_array_equal(got.cos_i, u[:, 2])
        np.testing.assert_array_equal(got.cos_o, v[:, 2])
        np.testing.assert_allclose(got.cos_io, np.einsum("ij,ij->i", u, v), rtol=0,
                                   atol=1e-15)
        np.testing.assert_array_equal(got.value, lt.value[rows].astype(np.float64))
        np.testing.assert_array_equal(got.sigma, lt.sigma[rows].astype(np.float64))
        assert got.value.dtype == np.float64 and got.owner.dtype == np.int64
