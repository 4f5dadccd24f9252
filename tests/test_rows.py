"""Row norms written over the columns match numpy's norm to the bit."""

import numpy as np

from reconstruct.rows import row_norms


def test_row_norms_equal_numpy_norm_bitwise() -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(size=(10_001, 3)) * rng.choice([1e-200, 1e-3, 1.0, 1e150], size=(10_001, 1))
    v[:3] = [[0.0, 0.0, 0.0], [-0.0, 3.0, -4.0], [np.inf, 0.0, 1.0]]
    got = row_norms(v)
    assert got.shape == (10_001,)
    assert np.array_equal(got, np.linalg.norm(v, axis=1))
    assert got[1] == 5.0 and got[2] == np.inf
