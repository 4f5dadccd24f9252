"""Dead lobes: a lobe of one channel whose base ``C_xy (u.v - uz vz) + C_z uz vz`` is negative
at (nearly) every sample gives nothing and has no derivative there, so no later fit moves it
again; a cluster that inherited one from its parent keeps it dead for good
(docs/decisions/0033-dead-lobes.md). Such a lobe starts again from
:func:`reconstruct.fit.initial_guess` on the cluster's own samples, and the restart is kept
when it fits them better.
"""

from __future__ import annotations

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.fit import Fit, initial_guess
from reconstruct.lafortune import Lafortune
from reconstruct.lumitexels import Samples

DEAD_SHARE = 1e-3


def lobe_shares(a: np.ndarray, samples: Samples) -> np.ndarray:
    """Each lobe's share (K, 3) of each channel's summed reflectance ``f_r cos(theta_i)``
    over ``samples`` under the parameter vector ``a`` (3 + 9K,); 0 where a channel's
    reflectance sums to 0."""
    brdf = Lafortune.from_vector(a)
    base = np.maximum(brdf.lobe_bases(samples.cos_i, samples.cos_o, samples.cos_io), 0.0)
    with np.errstate(over="ignore"):
        parts = np.einsum("skc,s->kc", base ** brdf.n, samples.cos_i)
    total = brdf.rho_d / np.pi * samples.cos_i.sum() + parts.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, parts / total, 0.0)


def revival_start(fit: Fit, samples: Samples, metric: ErrorMetric) -> np.ndarray | None:
    """A start (P,) that replaces every dead lobe of ``fit`` (a share below ``DEAD_SHARE``)
    with :func:`reconstruct.fit.initial_guess`'s lobe, and its channel's diffuse albedo with
    the guess's, on ``samples``; None when no lobe is dead, or when the guess's lobe is dead
    too in each dead one's channel (a channel without a highlight)."""
    a = fit.params
    dead = lobe_shares(a, samples) < DEAD_SHARE
    if not dead.any():
        return None
    guess = initial_guess(samples, metric, len(dead))
    dead &= lobe_shares(guess, samples) >= DEAD_SHARE
    if not dead.any():
        return None
    start = a.copy()
    for k, c in zip(*np.nonzero(dead), strict=True):
        o = 3 + 9 * k
        start[[o + c, o + 3 + c, o + 6 + c]] = guess[[o + c, o + 3 + c, o + 6 + c]]
        start[c] = guess[c]
    return start
