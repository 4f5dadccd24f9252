"""The id image's compiled maps against their numpy forms: decoding, the dilated face mask,
and the surface edges with the borders wrapped."""

from __future__ import annotations

import numpy as np

from reconstruct.gbuffer_kernel import id_maps
from reconstruct.rasterize import decode_ids, encode_ids


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    grown = out.copy()
    grown[:, 1:] |= out[:, :-1]
    grown[:, :-1] |= out[:, 1:]
    return grown


def _edges(values: np.ndarray) -> np.ndarray:
    lo, hi = values.copy(), values.copy()
    for axis in (0, 1):
        for shift in (1, -1):
            lo = np.minimum(lo, np.roll(lo, shift, axis=axis))
            hi = np.maximum(hi, np.roll(hi, shift, axis=axis))
    return lo != hi


def test_the_compiled_maps_are_the_numpy_ones() -> None:
    rng = np.random.default_rng(4)
    h, w, faces = 203, 157, 70_000
    ids = np.full((h, w), -1)
    for _ in range(40):  # patches of one face, background between them and at the borders
        r, c = rng.integers(0, h), rng.integers(0, w)
        ids[r: r + rng.integers(1, 30), c: c + rng.integers(1, 30)] = rng.integers(0, faces)
    ids[0, 5], ids[-1, 9], ids[7, 0], ids[11, -1] = 3, 3, 69_999, 0  # on each border
    rgb = np.rint(encode_ids(ids.ravel())[:, :3] * 255).astype(np.uint8).reshape(h, w, 3)
    assert np.array_equal(decode_ids(rgb), ids)
    component = rng.integers(0, 4, faces)
    got_ids, near, edge = id_maps(rgb, component)
    surface = np.where(ids >= 0, component[np.maximum(ids, 0)], -1)
    assert np.array_equal(got_ids, ids.ravel()) and got_ids.dtype == np.int32
    assert np.array_equal(near, _dilate(ids >= 0).ravel())
    assert np.array_equal(edge, _edges(surface).ravel())
    assert 0.05 < edge.mean() < 0.9 and 0.05 < near.mean() < 0.95
