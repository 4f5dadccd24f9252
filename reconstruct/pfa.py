"""Principal function analysis (Lensch et al., 6): refine a cluster's basis BRDFs.

Alternate until the error stops falling: project the lumitexels onto the basis (weights
``t``), then fit every basis BRDF but the first (the cluster's own, which lumitexels with
too few samples fall back to) at once by Levenberg-Marquardt with the weights held, the
model of a sample being ``sum_k t_k f_k``. One Ceres cost per colour channel carries all the
samples, with one parameter block per basis BRDF it refits (the error's s must be 1: the
channels are then independent).

Samples do not hold a lobe where none looked. A BRDF whose refit would peak beyond
``PEAK_GROWTH`` times the initial basis's peak is held at its values, and the others are
refitted around it. Peaks are taken at the mirror and retro pairs too, where Lafortune
lobes peak. Before, one such BRDF dropped the whole round, and the peak came from spread
pairs alone, which read 0.37 for a basis that reaches 1.19.
- In a quick demo that left the cluster fitted worst unrefined on every scanned mesh, and
  held-out relighting there 1.37-1.54x the exact mesh's.
- Holding only that BRDF but keeping the blind peak let a lobe of exponent 390 through:
  grid peak 0.25, 2.06 at its mirror pair. 20 held-out samples came out 14 where the
  noise-free radiance is 0.17.
(decision 0025)

Nor a lobe beyond the bound fitting holds (:mod:`reconstruct.lobe_peak`, 1e3/sr): the pairs
stop at 85 deg, and a refit lobe of C_xy 3.2, C_z -518 and exponent 352 peaked at 0.23 there
and at 1e176/sr at grazing retro pairs, where a held-out rendering's silhouette pixels
overflowed to inf.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pyceres

from reconstruct.brdf_error import ErrorMetric
from reconstruct.directions import direction_pairs
from reconstruct.fit import ChannelCost, bounds, channel_indices
from reconstruct.lafortune import reflectance
from reconstruct.lafortune_compiled import basis_channel_model, combination
from reconstruct.lobe_peak import PEAK_BOUND_LOG10, peak_log10
from reconstruct.lumitexels import Samples
from reconstruct.projection import project_samples


class BasisChannelCost(pyceres.CostFunction):
    """Residuals (S,) of one channel of ``sum_k t_k f_k`` against the samples, for the
    blocks of the basis BRDFs but the first (that channel's rho_d, Cxy, Cz, N), the first
    held at ``fixed`` (its channel block): its share of the model is worked out once."""

    def __init__(self, samples: Samples, weights: np.ndarray, channel: int, lobes: int,
                 t: np.ndarray, fixed: np.ndarray) -> None:
        super().__init__()
        self.model = ChannelCost(samples, weights, channel, lobes)
        self.t = np.ascontiguousarray(t[:, 1:], dtype=np.float64)
        self.target = self.model.target - t[:, 0] * self.model.value(fixed, None)
        self.lobes = lobes
        self._no_jac = np.empty((0, 1 + 3 * lobes))
        self.set_num_residuals(len(samples))
        self.set_parameter_block_sizes([1 + 3 * lobes] * self.t.shape[1])

    @np.errstate(over="ignore", invalid="ignore")  # a trial step may overflow: rejected
    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        q = 1 + 3 * self.lobes
        jacs = tuple(self._no_jac if jacobians is None or jacobians[k] is None
                     else jacobians[k].reshape(-1, q) for k in range(len(parameters)))
        m = self.model
        r = np.empty(len(m.zz))
        basis_channel_model(np.array(parameters, dtype=np.float64), self.t, m.zz, m.xy, m.wc,
                            self.target, r, jacs)
        if not np.all(np.abs(r) < 1e100):  # inf, NaN, or a square that would overflow
            return False
        residuals[:] = r
        return True


def refine_basis(basis: np.ndarray, samples: Samples, t: np.ndarray, metric: ErrorMetric,
                 max_iterations: int = 10, held: np.ndarray | None = None) -> np.ndarray:
    """Basis BRDFs (B, P) refitted to ``samples`` with per-lumitexel weights ``t`` (n, B)
    held (``samples.owner`` indexes ``t``). The first, the cluster's own BRDF, stays: it is
    what a lumitexel with too few samples falls back to; so do those ``held`` (B,) marks."""
    size, p = basis.shape
    if size == 1:
        return basis.copy()
    lobes = (p - 3) // 9
    lower, upper = bounds(lobes)
    weights = metric.weights(samples)
    per_sample = t[samples.owner]
    problem = pyceres.Problem()
    out = basis.copy()
    blocks = []
    for c in range(3):
        index = channel_indices(lobes, c)
        channel_blocks = [out[k, index].copy() for k in range(size)]
        problem.add_residual_block(
            BasisChannelCost(samples, weights, c, lobes, per_sample, channel_blocks[0]), None,
            channel_blocks[1:])
        for k, block in enumerate(channel_blocks[1:], start=1):
            if held is not None and held[k]:
                problem.set_parameter_block_constant(block)
                continue
            for i, j in enumerate(index):
                if np.isfinite(lower[j]):
                    problem.set_parameter_lower_bound(block, i, float(lower[j]))
                if np.isfinite(upper[j]):
                    problem.set_parameter_upper_bound(block, i, float(upper[j]))
        blocks.append((index, channel_blocks))
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.SPARSE_NORMAL_CHOLESKY
    options.max_num_iterations = max_iterations
    options.function_tolerance = 1e-8
    options.num_threads = 1
    # Ceres follows each step of a bounded problem by a projected line search that takes
    # the Jacobian at every trial, several an iteration where LM needs one; a step is
    # projected onto the bounds without it. Ten iterations: more fit the samples closer and
    # the BRDFs away from the surface's own where no sample looked (decision 0031).
    options.max_num_line_search_step_size_iterations = 0
    options.logging_type = pyceres.LoggingType.SILENT  # a rejected trial step is no news
    summary = pyceres.SolverSummary()
    pyceres.solve(options, problem, summary)
    for index, channel_blocks in blocks:
        for k, block in enumerate(channel_blocks):
            out[k, index] = block
    return out


@dataclass(frozen=True)
class Refined:
    """A refined basis (B, P), the weighted error before and after, and the rounds run."""

    basis: np.ndarray
    error_before: float
    error_after: float
    rounds: int


PEAK_GROWTH = 3.0


def peak(basis: np.ndarray) -> float:
    """The largest f_r cos(theta_i) (1/sr) of any basis BRDF (B, P) over the fixed direction
    pairs, mirror and retro pairs included: refining a basis on samples may grow a lobe
    without bound where no sample looked."""
    return float(max(peak_of(a) for a in basis))


def peak_of(a: np.ndarray) -> float:
    """The largest f_r cos(theta_i) (1/sr) of one BRDF ``a`` (P,): over spread pairs, and
    over the mirror and retro pairs at every incidence up to 85 deg, where the lobes of
    Lafortune BRDFs peak (a spread grid alone misses them: it read 0.25 for a lobe of
    exponent 390 that reaches 2.06 at the mirror pair)."""
    return float(max(reflectance(a, *cos).max() for cos in _peak_pairs()))


@functools.cache
def _peak_pairs() -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """Cosines (cos_i, cos_o, cos_io) of the spread, mirror and retro pairs :func:`peak_of`
    looks at, made once."""
    c = np.cos(np.radians(np.linspace(0.0, 85.0, 341)))
    mirror = 2 * c * c - 1  # cos(2 theta)
    return direction_pairs(24, max_deg=85.0), (c, c, mirror), (c, c, np.ones_like(c))


def projection_error(basis: np.ndarray, samples: Samples, n: int, metric: ErrorMetric,
                     weighted: bool = True, prior: float = 0.0) -> float:
    """The summed error of ``n`` lumitexels' samples projected onto ``basis``: weighted as
    in fitting, or in plain 1/sr as the RMS figures are."""
    return _error(basis, samples, project_samples(basis, samples, n, metric, prior), metric,
                  weighted)


def _error(basis: np.ndarray, samples: Samples, t: np.ndarray, metric: ErrorMetric,
           weighted: bool = True) -> float:
    if not weighted:
        return float(combination(basis[None], t, np.zeros(len(t), dtype=np.int64), samples,
                                 metric)[1][0])
    pred, _ = combination(basis[None], t, np.zeros(len(t), dtype=np.int64), samples, metric,
                          predictions=True)
    d = pred - samples.value
    d *= metric.weights(samples)
    return float(metric.sample_errors(d).sum())


def _refine_within(basis: np.ndarray, samples: Samples, t: np.ndarray, metric: ErrorMetric,
                   ceiling: float) -> np.ndarray | None:
    """The basis (B, P) refitted with every BRDF whose refit peaks above ``ceiling`` over
    the peak pairs, or whose lobes peak beyond fitting's bound anywhere, held at its values,
    the others refitted again around them; None when all would be held."""
    held = np.zeros(len(basis), dtype=bool)
    held[0] = True
    while True:
        candidate = refine_basis(basis, samples, t, metric, held=held)
        beyond = peak_log10(candidate) > PEAK_BOUND_LOG10
        grown = np.array([not h and (b or peak_of(a) > ceiling)
                          for a, h, b in zip(candidate, held, beyond, strict=True)])
        if not grown.any():
            return candidate
        held |= grown
        if held.all():
            return None


def pfa(basis: np.ndarray, samples: Samples, n: int, metric: ErrorMetric,
        max_rounds: int = 5, min_gain: float = 1e-3, prior: float = 0.0) -> Refined:
    """Alternate projection and basis refinement on ``n`` lumitexels' ``samples`` until the
    weighted error falls by less than ``min_gain`` (relative) in a round."""
    if metric.intensity_weight != 1.0:
        raise ValueError("PFA needs the error's intensity weight s = 1")
    t = project_samples(basis, samples, n, metric, prior)
    first = best = _error(basis, samples, t, metric)
    ceiling = PEAK_GROWTH * peak(basis)
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        candidate = _refine_within(basis, samples, t, metric, ceiling)
        if candidate is None:
            break
        t_new = project_samples(candidate, samples, n, metric, prior)
        err = _error(candidate, samples, t_new, metric)
        if err >= best * (1 - min_gain):
            if err < best:
                basis, best = candidate, err
            break
        basis, t, best = candidate, t_new, err
    return Refined(basis, first, best, rounds)
