"""Split clustering: a settled fraction ends the rounds early without moving the result."""

from __future__ import annotations

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import ClusterSettings, cluster
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Lumitexels
from tests.test_fit import TRUE, directions

# Two materials close enough that lumitexels near the boundary between their fits can swap.
OTHER = TRUE * np.r_[[0.8, 1.1, 1.3], [1.0] * 6, [0.7] * 3]


def _two_materials(n: int, per: int, seed: int) -> tuple[Lumitexels, np.ndarray]:
    rng = np.random.default_rng(seed)
    material = rng.integers(0, 2, n)
    s = n * per
    u = directions(s, rng).astype(np.float32)
    v = directions(s, rng).astype(np.float32)
    cos = (u[:, 2].astype(np.float64), v[:, 2].astype(np.float64),
           np.einsum("ij,ij->i", u.astype(np.float64), v.astype(np.float64)))
    owner = np.repeat(np.arange(n), per)
    # Each lumitexel a little off its material, as real surfaces are.
    scale = rng.uniform(0.9, 1.1, (n, 1))[owner]
    clean = np.where(material[owner, None] == 0, reflectance(TRUE, *cos),
                     reflectance(OTHER, *cos)) * scale
    sigma = 0.02 * clean + 1e-3
    value = clean + sigma * rng.normal(size=clean.shape)
    lt = Lumitexels(
        position=np.zeros((n, 3)), normal=np.tile(np.float32([0, 0, 1]), (n, 1)),
        face=np.zeros(n, dtype=np.int32), bary=np.full((n, 3), 1 / 3, dtype=np.float32),
        best_view=np.zeros(n, dtype=np.int16), offsets=np.arange(n + 1) * per, light_dir=u,
        view_dir=v, value=value.astype(np.float32), sigma=sigma.astype(np.float32),
        view=np.zeros(s, dtype=np.int16), meta={})
    return lt, material


def test_a_settled_fraction_ends_the_rounds_sooner_with_the_same_clusters() -> None:
    lt, material = _two_materials(1500, 12, 8)
    metric = ErrorMetric()
    exact = cluster(lt, np.arange(len(lt)), metric, ClusterSettings(clusters=3))
    early = cluster(lt, np.arange(len(lt)), metric, ClusterSettings(clusters=3, settled=0.02))
    rounds = [sum(h["rounds"] for h in state.history) for state in (exact, early)]
    assert rounds[1] < rounds[0]
    # The same clusters, whatever their order (which split came first may differ by a
    # rounding between machines).
    same = np.zeros((3, 3), dtype=np.int64)
    np.add.at(same, (early.labels, exact.labels), 1)
    assert same.max(axis=1).sum() / len(lt) > 0.98
    for state in (exact, early):  # both find the two materials among their three clusters
        table = np.zeros((3, 2), dtype=np.int64)
        np.add.at(table, (state.labels, material), 1)
        purity = table.max(axis=1).sum() / len(lt)
        assert purity > 0.97


def test_split_starts_keep_the_lobe_peak_within_the_bound_fitting_holds() -> None:
    """A covariance whose main axis runs along C_z (a direction the samples hardly fix)
    would throw one start's lobe to 1.9^25 = 1e7/sr; both starts stay within the bound of
    1e3/sr, on either side of the fit along the same axis, as far out as the bound lets."""
    from reconstruct.cluster import _split_start
    from reconstruct.fit import Fit
    from reconstruct.lobe_peak import PEAK_BOUND_LOG10, peak_log10

    axis = np.zeros(len(TRUE))
    axis[6] = 1.0
    covariance = np.outer(axis, axis) + 1e-8 * np.eye(len(TRUE))
    fit = Fit(TRUE, covariance, 1.0, 1, 1, True)
    a1, a2, _ = _split_start(fit, covariance, members=100, tau=0.1, lobes=1)
    assert peak_log10(np.stack([a1, a2])).max() <= PEAK_BOUND_LOG10 + 1e-6
    assert peak_log10(np.stack([a1, a2])).max() >= PEAK_BOUND_LOG10 - 1e-3
    step = a1 - TRUE
    np.testing.assert_allclose(a2 - TRUE, -step, atol=1e-12)
    assert abs(step[6]) > 0.4 and np.abs(np.delete(step, 6)).max() < 1e-3  # 1.32^25 = 1e3
