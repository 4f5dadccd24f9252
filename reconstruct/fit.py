"""Fitting one Lafortune BRDF to many radiance samples: Levenberg-Marquardt in pyceres.

One cost function carries every residual of the samples at once (3 per sample: the RGB
difference divided by the sample's standard deviation and mixed into intensity and colour as
in :mod:`reconstruct.brdf_error`), with its analytic Jacobian, so no Python runs per sample.
The bounds keep the BRDF physical: non-negative diffuse albedo, exponents between
``EXPONENT_FLOOR`` and ``EXPONENT_CEILING``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyceres

from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune import EXPONENT_FLOOR, n_params, reflectance, reflectance_jacobian
from reconstruct.lumitexels import Samples

EXPONENT_CEILING = 5000.0
INITIAL_EXPONENTS = (1.5, 3.0, 6.0, 12.0, 25.0, 50.0, 100.0, 200.0, 500.0)


@dataclass(frozen=True)
class Fit:
    """A fitted BRDF: ``params`` (P,), ``covariance`` (P, P) of the parameters scaled by the
    reduced chi-square (zero rows and columns for parameters held at a bound), ``chi2`` the
    sum of squared weighted residuals, ``dof`` its degrees of freedom, ``iterations`` of LM,
    ``converged`` as Ceres reports it."""

    params: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    iterations: int
    converged: bool

    @property
    def reduced_chi2(self) -> float:
        """chi2 / dof (about 1 when the model explains the samples to their noise)."""
        return self.chi2 / max(self.dof, 1)


class SamplesCost(pyceres.CostFunction):
    """Residuals (3S,) of one parameter block (P,) against S samples, with the Jacobian."""

    def __init__(self, samples: Samples, metric: ErrorMetric, lobes: int) -> None:
        super().__init__()
        self.samples, self.metric, self.p = samples, metric, n_params(lobes)
        self.w = metric.weights(samples)
        self.set_num_residuals(3 * len(samples))
        self.set_parameter_block_sizes([self.p])

    def evaluate(self, a: np.ndarray, jac: np.ndarray | None) -> np.ndarray:
        """Weighted, mixed residuals (S, 3); fills ``jac`` (S, 3, P) when given."""
        s = self.samples
        if jac is None:
            pred = reflectance(a, s.cos_i, s.cos_o, s.cos_io)
        else:
            pred = reflectance_jacobian(a, s.cos_i, s.cos_o, s.cos_io, jac)
            jac *= self.w[:, :, None]
            self.metric.mix(jac, axis=1)
        pred -= s.value
        pred *= self.w
        return self.metric.mix(pred)

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        a = np.asarray(parameters[0])
        jac = None
        if jacobians is not None and jacobians[0] is not None:
            jac = np.empty((len(self.samples), 3, self.p))
        r = self.evaluate(a, jac)
        if not np.all(np.isfinite(r)):
            return False
        residuals[:] = r.ravel()
        if jac is not None:
            jacobians[0][:] = jac.ravel()
        return True


def initial_guess(samples: Samples, metric: ErrorMetric, lobes: int) -> np.ndarray:
    """A starting point (P,): diffuse plus mirror lobes ``(c (2 uz vz - u.v))^N``.

    For each exponent of ``INITIAL_EXPONENTS`` the diffuse albedo and lobe amplitude c^N are
    linear, solved per channel by non-negative weighted least squares; the best exponent
    wins. Further lobes start at the next best exponents with a tenth of their amplitude.
    """
    w = metric.weights(samples)
    mirror = np.maximum(2 * samples.cos_i * samples.cos_o - samples.cos_io, 0.0)
    diffuse = samples.cos_i / np.pi
    results = []
    for n in INITIAL_EXPONENTS:
        lobe = samples.cos_i * mirror**n
        coef, err = _nonneg_pair(diffuse, lobe, samples.value, w)
        results.append((err, n, coef))
    results.sort(key=lambda r: r[0])
    a = np.zeros(n_params(lobes))
    a[:3] = results[0][2][0]
    for k in range(lobes):
        _, n, coef = results[k]
        amplitude = np.maximum(coef[1] * (0.1 if k else 1.0), 1e-6)
        c = amplitude ** (1.0 / n)
        o = 3 + 9 * k
        a[o: o + 3], a[o + 3: o + 6], a[o + 6: o + 9] = -c, c, n
    return a


def _nonneg_pair(x1: np.ndarray, x2: np.ndarray, y: np.ndarray,
                 w: np.ndarray) -> tuple[np.ndarray, float]:
    """Per channel, the least-squares ``y ~ t1 x1 + t2 x2`` with t >= 0 and weights ``w``
    (S, 3): coefficients (2, 3) and the total weighted squared error."""
    w2 = w**2
    a11, a22 = w2.T @ x1**2, w2.T @ x2**2
    a12 = w2.T @ (x1 * x2)
    b1, b2 = (w2 * y).T @ x1, (w2 * y).T @ x2
    det = a11 * a22 - a12**2
    safe = np.where(np.abs(det) > 1e-300, det, 1.0)
    t1 = np.where(np.abs(det) > 1e-300, (a22 * b1 - a12 * b2) / safe, 0.0)
    t2 = np.where(np.abs(det) > 1e-300, (a11 * b2 - a12 * b1) / safe, 0.0)
    only1 = np.maximum(b1 / np.maximum(a11, 1e-300), 0.0)
    only2 = np.maximum(b2 / np.maximum(a22, 1e-300), 0.0)
    bad = (t1 < 0) | (t2 < 0)
    err_only1 = (w2 * y**2).sum(0) - only1 * b1
    err_only2 = (w2 * y**2).sum(0) - only2 * b2
    use1 = bad & (err_only1 <= err_only2)
    use2 = bad & ~use1
    t1 = np.where(use1, only1, np.where(use2, 0.0, t1))
    t2 = np.where(use2, only2, np.where(use1, 0.0, t2))
    pred = x1[:, None] * t1 + x2[:, None] * t2
    return np.stack([t1, t2]), float((w2 * (pred - y) ** 2).sum())


def fit_brdf(samples: Samples, metric: ErrorMetric, lobes: int = 1,
             start: np.ndarray | None = None, max_iterations: int = 100,
             tolerance: float = 1e-10) -> Fit:
    """Fit a Lafortune BRDF with ``lobes`` lobes to ``samples`` (at least P of them).

    ``start`` (P,) is the initial parameter vector (:func:`initial_guess` if None);
    ``tolerance`` is Ceres' relative function and parameter tolerance.
    """
    p = n_params(lobes)
    if 3 * len(samples) < p:
        raise ValueError(f"{len(samples)} samples cannot determine {p} BRDF parameters")
    a = (initial_guess(samples, metric, lobes) if start is None
         else np.array(start, dtype=np.float64))
    lower, upper = bounds(lobes)
    a = np.clip(a, lower, upper)
    cost = SamplesCost(samples, metric, lobes)
    problem = pyceres.Problem()
    problem.add_residual_block(cost, None, [a])
    for i in range(p):
        if np.isfinite(lower[i]):
            problem.set_parameter_lower_bound(a, i, float(lower[i]))
        if np.isfinite(upper[i]):
            problem.set_parameter_upper_bound(a, i, float(upper[i]))
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.DENSE_NORMAL_CHOLESKY
    options.max_num_iterations = max_iterations
    options.function_tolerance = tolerance
    options.parameter_tolerance = tolerance
    options.gradient_tolerance = tolerance * 1e-2
    options.num_threads = 1
    summary = pyceres.SolverSummary()
    pyceres.solve(options, problem, summary)
    return _finish(cost, a, lower, upper, summary)


def bounds(lobes: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (P,) of a parameter vector (infinite where there is none)."""
    p = n_params(lobes)
    lower, upper = np.full(p, -np.inf), np.full(p, np.inf)
    lower[:3] = 0.0
    for k in range(lobes):
        o = 3 + 9 * k + 6
        lower[o: o + 3], upper[o: o + 3] = EXPONENT_FLOOR, EXPONENT_CEILING
    return lower, upper


def _finish(cost: SamplesCost, a: np.ndarray, lower: np.ndarray, upper: np.ndarray,
            summary) -> Fit:
    p = len(a)
    jac = np.empty((len(cost.samples), 3, p))
    r = cost.evaluate(a, jac)
    jac = jac.reshape(-1, p)
    chi2 = float((r**2).sum())
    dof = max(r.size - p, 1)
    at_bound = (a <= lower + 1e-12) | (a >= upper - 1e-12)
    free = ~at_bound & (np.abs(jac).sum(axis=0) > 0)
    cov = np.zeros((p, p))
    if free.any():
        jtj = jac[:, free].T @ jac[:, free]
        cov[np.ix_(free, free)] = np.linalg.pinv(jtj) * (chi2 / dof)
    converged = summary.termination_type == pyceres.TerminationType.CONVERGENCE
    return Fit(a.copy(), cov, chi2, dof, int(summary.num_successful_steps), converged)
