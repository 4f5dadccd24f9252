"""A fitted BRDF whose lobe peaks at the bound fitting holds (beyond what energy conservation
allows) is named."""

from __future__ import annotations

import numpy as np

from reconstruct.lobe_peak import peak_log10, unphysical
from tests.test_fit import TRUE


def test_physical_lobes_pass_and_a_grown_one_is_named_with_its_peak() -> None:
    """The test BRDF (|C| 0.9, n 20-30) and a near-mirror (|C| 1, n 5000) peak at or below
    1/sr; a lobe grown to |C| = 2e5 at n = 95 (what unbounded LM made of a visual hull's
    bridged grooves) peaks at 1e504, a figure the logs keep finite where the value
    overflows; one held at the bound (1e3/sr) is named too, one at a third of it is not."""
    mirror = TRUE.copy()
    mirror[3:9], mirror[9:12] = [-1.0] * 3 + [1.0] * 3, 5000.0
    grown = TRUE.copy()
    grown[4], grown[10] = -2e5, 95.0
    params = np.stack([TRUE, mirror, grown])
    peaks = peak_log10(params)
    assert peaks[0] < 0 and abs(peaks[1]) < 1e-12
    assert abs(peaks[2] - 95 * np.log10(2e5)) < 1e-9 and np.isfinite(peaks[2])
    assert unphysical(params[:2]) == ([], None)
    bad, line = unphysical(params)
    assert bad == [2]
    assert line.startswith("the BRDF of cluster 2 is not physical (cluster 2's lobe peaks at "
                           "1e504/sr, held at the bound of 1e3/sr") and "visual hull" in line
    held, third = TRUE.copy(), TRUE.copy()
    held[4], held[10] = -1.2, 3.0 / np.log10(1.2)  # 1.2^37.9 = 1e3
    third[4], third[10] = -1.2, np.log10(1e3 / 3) / np.log10(1.2)
    bad, line = unphysical(np.stack([TRUE, third, held]))
    assert bad == [2] and "lobe peaks at 1000/sr" in line


def test_the_highest_of_two_lobes_counts() -> None:
    second = np.r_[TRUE, [0.3] * 3, [3.0] * 3, [40.0] * 3]  # a retro lobe, 3^40 = 1e19
    assert abs(peak_log10(second[None])[0] - 40 * np.log10(3.0)) < 1e-9
    assert unphysical(second[None])[0] == [0]


def test_the_report_shows_the_warning_above_the_figures() -> None:
    from reconstruct.report import _unphysical

    assert _unphysical(None) == ""
    grown = np.r_[TRUE[:3], [-1.5] * 6, [100.0] * 3]  # 1.5^100 = 4e17
    shown = _unphysical(unphysical(np.stack([TRUE, grown]))[1])
    assert shown.startswith('<p id="unphysical"><strong>warning: the BRDF of cluster 1')


def test_each_lobe_and_channel_is_read_from_its_own_place() -> None:
    """Two lobes whose coefficients differ per channel: the peak is the second lobe's blue
    C_z to its blue exponent, the last triple of the vector, which a window shifted by one
    slot would miss."""
    two = np.r_[[0.5, 0.3, 0.2], [-0.9, -0.8, -0.7], [0.6, 0.5, 0.4], [20.0, 30.0, 40.0],
                [0.2, 0.3, 0.4], [1.1, 1.3, 2.5], [7.0, 9.0, 11.0]]
    expected = 11 * np.log10(2.5)
    assert abs(peak_log10(two[None])[0] - expected) < 1e-12
    shifted = max((two[o + 6: o + 9] * np.log10(np.maximum(np.abs(two[o: o + 3]),
                                                           np.abs(two[o + 3: o + 6])))).max()
                  for o in (2, 11))
    assert shifted < expected - 0.3


def test_two_clusters_at_the_bound_are_named_together_and_half_the_bound_is_not() -> None:
    def at(peak: float) -> np.ndarray:
        a = TRUE.copy()
        a[4], a[10] = -1.2, np.log10(peak) / np.log10(1.2)
        return a

    bad, line = unphysical(np.stack([TRUE, at(1e3), at(2.4e4), at(500.0)]))
    assert bad == [1, 2]
    assert line.startswith("the BRDF of clusters 1, 2 is not physical (cluster 2's lobe peaks "
                           "at 1e4/sr")
    bad, line = unphysical(np.stack([TRUE, at(9e3)]))
    assert line.startswith("the BRDF of cluster 1 is not physical (cluster 1's lobe peaks at "
                           "9000/sr")
