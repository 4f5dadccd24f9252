"""The highlight finder's blob peaks against scipy's labelled maximum and its position."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from calibration.highlights import blob_peaks


def test_each_blobs_peak_and_position_are_scipys_in_its_label_order() -> None:
    rng = np.random.default_rng(0)
    blobs = 0
    for _ in range(60):
        image = rng.uniform(0.0, 1.0, (int(rng.integers(4, 40)), int(rng.integers(4, 40))))
        mask = image > rng.uniform(0.4, 0.98)
        value, where = blob_peaks(image, mask)
        labels, count = ndimage.label(mask)
        blobs += count
        assert where.shape == (count, 2)
        if count:
            index = np.arange(1, count + 1)
            assert np.array_equal(value, ndimage.maximum(image, labels, index))
            assert np.array_equal(where, np.array(ndimage.maximum_position(image, labels, index)))
    assert blobs > 200


def test_diagonal_neighbours_are_two_blobs_and_of_equal_values_the_first_is_taken() -> None:
    image = np.zeros((5, 6))
    image[1, 1] = image[2, 2] = 3.0  # touching at a corner only
    image[3, 4] = image[3, 5] = image[4, 4] = 2.0  # one blob, a tie
    value, where = blob_peaks(image, image > 0)
    assert value.tolist() == [3.0, 3.0, 2.0]
    assert where.tolist() == [[1, 1], [2, 2], [3, 4]]
    value, where = blob_peaks(image, image > 5)
    assert value.shape == (0,) and where.shape == (0, 2)
