"""Fitting one Lafortune BRDF to many radiance samples: Levenberg-Marquardt in pyceres.

One cost function carries every residual of the samples at once (3 per sample: the RGB
difference divided by the sample's standard deviation and mixed into intensity and colour as
in :mod:`reconstruct.brdf_error`), with its analytic Jacobian, so no Python runs per sample.
The bounds keep the BRDF physical: non-negative diffuse albedo, exponents between
``EXPONENT_FLOOR`` and ``EXPONENT_CEILING``, and every lobe's peak ``max(|C_xy|, |C_z|)^n``
below :data:`reconstruct.lobe_peak.PEAK_BOUND_LOG10` (a stiff penalty, :class:`LobePeakCost`:
Ceres bounds only single parameters).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyceres

from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune import EXPONENT_FLOOR, n_params, reflectance, reflectance_jacobian
from reconstruct.lafortune_compiled import channel_model
from reconstruct.lobe_peak import PEAK_BOUND_LOG10
from reconstruct.lumitexels import Samples

EXPONENT_CEILING = 5000.0
PEAK_STIFFNESS = 100.0  # per sqrt(sample): a peak 1% past the bound costs as much as the data
INITIAL_SAMPLES = 20000
INITIAL_EXPONENTS = (1.5, 3.0, 6.0, 12.0, 25.0, 50.0, 100.0, 200.0, 500.0)


@dataclass(frozen=True)
class Fit:
    """A fitted BRDF: ``params`` (P,), ``covariance`` (P, P) of the parameters scaled by the
    reduced chi-square (zero rows and columns for parameters held at a bound; None when not
    asked for), ``chi2`` the
    sum of squared weighted residuals, ``dof`` its degrees of freedom, ``iterations`` of LM,
    ``converged`` as Ceres reports it."""

    params: np.ndarray
    covariance: np.ndarray | None
    chi2: float
    dof: int
    iterations: int
    converged: bool

    @property
    def reduced_chi2(self) -> float:
        """chi2 / dof (about 1 when the model explains the samples to their noise)."""
        return self.chi2 / max(self.dof, 1)


class ChannelCost(pyceres.CostFunction):
    """Residuals (S,) of one colour channel against S samples, for its parameter block
    (rho_d, then Cxy, Cz, N per lobe), with the analytic Jacobian written straight into
    Ceres' buffer. With s = 1 the error is the plain weighted RGB distance and the channels
    are independent problems: three dense blocks instead of one two-thirds-zero one."""

    def __init__(self, samples: Samples, weights: np.ndarray, channel: int, lobes: int) -> None:
        super().__init__()
        self.zz = samples.cos_i * samples.cos_o
        self.xy = samples.cos_io - self.zz
        self.wc = weights[:, channel] * samples.cos_i
        self.target = weights[:, channel] * samples.value[:, channel]
        self.lobes = lobes
        self._no_jac = np.empty((0, 1 + 3 * lobes))
        self.set_num_residuals(len(samples))
        self.set_parameter_block_sizes([1 + 3 * lobes])

    def value(self, b: np.ndarray, jac: np.ndarray | None) -> np.ndarray:
        """Weighted model values (S,) at block ``b``; fills ``jac`` (S, 1 + 3K) when given."""
        r = np.empty(len(self.zz))
        channel_model(np.asarray(b, dtype=np.float64), self.zz, self.xy, self.wc, r,
                      self._no_jac if jac is None else jac)
        return r

    def evaluate(self, b: np.ndarray, jac: np.ndarray | None) -> np.ndarray:
        """Weighted residuals (S,) at block ``b``; fills ``jac`` (S, 1 + 3K) when given."""
        r = self.value(b, jac)
        r -= self.target
        return r

    @np.errstate(over="ignore", invalid="ignore")  # a trial step may overflow: rejected
    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        jac = None
        if jacobians is not None and jacobians[0] is not None:
            jac = jacobians[0].reshape(-1, 1 + 3 * self.lobes)
        r = self.evaluate(parameters[0], jac)
        if not np.all(np.abs(r) < 1e100):  # inf, NaN, or a square that would overflow
            return False
        residuals[:] = r
        return True


class MixedCost(pyceres.CostFunction):
    """Residuals (3S,) of one parameter block (P,) against S samples, mixed into intensity
    and colour (s != 1 couples the channels), with the Jacobian."""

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
            pred = reflectance_jacobian(a, s.cos_i, s.cos_o, s.cos_io, jac, self.w)
            self.metric.mix(jac, axis=1)
            pred -= self.w * s.value
            return self.metric.mix(pred)
        pred -= s.value
        pred *= self.w
        return self.metric.mix(pred)

    @np.errstate(over="ignore", invalid="ignore")  # a trial step may overflow: rejected
    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        jac = None
        if jacobians is not None and jacobians[0] is not None:
            jac = jacobians[0].reshape(len(self.samples), 3, self.p)
        r = self.evaluate(np.asarray(parameters[0]), jac)
        if not np.all(np.abs(r) < 1e100):  # inf, NaN, or a square that would overflow
            return False
        residuals[:] = r.ravel()
        return True


class LobePeakCost(pyceres.CostFunction):
    """Residuals (2 per lobe coefficient pair) that hold each lobe's peak below the bound:
    ``k max(0, n ln|C| - ln B)`` for ``C`` its ``C_xy`` and its ``C_z``, zero (with zero
    derivatives) inside the bound. ``pairs`` (Q, 2): the positions of each ``C`` and its
    exponent ``n`` in the parameter block (P,); ``stiffness`` k."""

    def __init__(self, pairs: np.ndarray, size: int, stiffness: float) -> None:
        super().__init__()
        self.pairs, self.size, self.stiffness = np.asarray(pairs), size, stiffness
        self.log_bound = PEAK_BOUND_LOG10 * np.log(10.0)
        self.set_num_residuals(len(self.pairs))
        self.set_parameter_block_sizes([size])

    def evaluate(self, b: np.ndarray, jac: np.ndarray | None) -> np.ndarray:
        """Residuals (Q,) at block ``b`` (P,); fills ``jac`` (Q, P) when given."""
        c, n = np.abs(b[self.pairs[:, 0]]), b[self.pairs[:, 1]]
        with np.errstate(divide="ignore"):
            log_c = np.log(c)
        over = np.where(c > 0, n * log_c - self.log_bound, -np.inf)
        active = over > 0
        r = self.stiffness * np.where(active, over, 0.0)
        if jac is not None:
            jac[:] = 0.0
            rows = np.nonzero(active)[0]
            jac[rows, self.pairs[rows, 0]] = self.stiffness * n[rows] / b[self.pairs[rows, 0]]
            jac[rows, self.pairs[rows, 1]] = self.stiffness * log_c[rows]
        return r

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        jac = None
        if jacobians is not None and jacobians[0] is not None:
            jac = jacobians[0].reshape(len(self.pairs), self.size)
        residuals[:] = self.evaluate(np.asarray(parameters[0]), jac)
        return True


def peak_pairs(index: np.ndarray, lobes: int) -> np.ndarray:
    """The (C, n) position pairs (Q, 2) within a block whose parameters sit at positions
    ``index`` of the full vector: every lobe's C_xy and C_z of each channel in the block,
    each with its exponent."""
    where = {int(j): i for i, j in enumerate(index)}
    pairs = []
    for k in range(lobes):
        o = 3 + 9 * k
        for c in range(3):
            if o + 6 + c in where:
                pairs += [(where[o + c], where[o + 6 + c]), (where[o + 3 + c], where[o + 6 + c])]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def channel_indices(lobes: int, channel: int) -> np.ndarray:
    """Positions in a parameter vector of one channel's block: rho_d, then Cxy, Cz, N of
    each lobe."""
    per_lobe = [3 + 9 * k + 3 * j + channel for k in range(lobes) for j in range(3)]
    return np.array([channel, *per_lobe])


def initial_guess(samples: Samples, metric: ErrorMetric, lobes: int) -> np.ndarray:
    """A starting point (P,): diffuse plus mirror lobes ``(c (2 uz vz - u.v))^N``.

    For each exponent of ``INITIAL_EXPONENTS`` the diffuse albedo and lobe amplitude c^N are
    linear, solved per channel by non-negative weighted least squares; the best exponent
    wins. Further lobes start at the next best exponents with a tenth of their amplitude.
    Only every k-th sample is used, at most ``INITIAL_SAMPLES`` of them: this is a start.
    """
    samples = samples.take(slice(None, None, max(1, len(samples) // INITIAL_SAMPLES)))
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
    singular = np.abs(det) <= 1e-300
    safe = np.where(singular, 1.0, det)
    t1 = np.where(singular, 0.0, (a22 * b1 - a12 * b2) / safe)
    t2 = np.where(singular, 0.0, (a11 * b2 - a12 * b1) / safe)
    only1 = np.maximum(b1 / np.maximum(a11, 1e-300), 0.0)
    only2 = np.maximum(b2 / np.maximum(a22, 1e-300), 0.0)
    bad = singular | (t1 < 0) | (t2 < 0)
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
             tolerance: float = 1e-10, covariance: bool = True) -> Fit:
    """Fit a Lafortune BRDF with ``lobes`` lobes to ``samples`` (at least P of them).

    ``start`` (P,) is the initial parameter vector (:func:`initial_guess` if None);
    ``tolerance`` is Ceres' relative function and parameter tolerance; ``covariance``
    False leaves :attr:`Fit.covariance` None (it costs one more Jacobian).
    """
    p = n_params(lobes)
    if 3 * len(samples) < p:
        raise ValueError(f"{len(samples)} samples cannot determine {p} BRDF parameters")
    a = (initial_guess(samples, metric, lobes) if start is None
         else np.array(start, dtype=np.float64))
    lower, upper = bounds(lobes)
    a = np.clip(a, lower, upper)
    problem = pyceres.Problem()
    if metric.intensity_weight == 1.0:
        weights = metric.weights(samples)
        blocks = [(channel_indices(lobes, c), a[channel_indices(lobes, c)].copy())
                  for c in range(3)]
        costs = [ChannelCost(samples, weights, c, lobes) for c in range(3)]
    else:
        blocks = [(np.arange(p), a.copy())]
        costs = [MixedCost(samples, metric, lobes)]
    stiffness = PEAK_STIFFNESS * np.sqrt(len(samples))
    peaks = [LobePeakCost(peak_pairs(index, lobes), len(index), stiffness)
             for index, _ in blocks]
    for cost, peak, (index, block) in zip(costs, peaks, blocks, strict=True):
        problem.add_residual_block(cost, None, [block])
        problem.add_residual_block(peak, None, [block])
        for i, j in enumerate(index):
            if np.isfinite(lower[j]):
                problem.set_parameter_lower_bound(block, i, float(lower[j]))
            if np.isfinite(upper[j]):
                problem.set_parameter_upper_bound(block, i, float(upper[j]))
    options = pyceres.SolverOptions()
    # The sparse normal equations skip the copy of the Jacobian into a dense matrix; with a
    # dozen parameters the factorization itself is free either way.
    options.linear_solver_type = pyceres.LinearSolverType.SPARSE_NORMAL_CHOLESKY
    options.max_num_iterations = max_iterations
    options.function_tolerance = tolerance
    options.parameter_tolerance = tolerance
    options.gradient_tolerance = tolerance * 1e-2
    # The projected line search Ceres runs after each step of a bounded problem keeps LM off
    # the peak penalty's wall from far starts; with quadratic interpolation its trials cost
    # a residual each, with the default cubic one a Jacobian each (decision 0032).
    options.line_search_interpolation_type = pyceres.LineSearchInterpolationType.QUADRATIC
    options.num_threads = 1
    summary = pyceres.SolverSummary()
    pyceres.solve(options, problem, summary)
    for index, block in blocks:
        a[index] = block
    penalty = sum(float((peak.evaluate(block, None) ** 2).sum())
                  for peak, (_, block) in zip(peaks, blocks, strict=True))
    chi2 = max(2.0 * summary.final_cost - penalty, 0.0)
    dof = max(3 * len(samples) - p, 1)
    cov = scaled_covariance(samples, metric, a, lobes, chi2 / dof) if covariance else None
    converged = summary.termination_type == pyceres.TerminationType.CONVERGENCE
    return Fit(a, cov, chi2, dof, int(summary.num_successful_steps), converged)


def parameter_covariance(samples: Samples, metric: ErrorMetric, a: np.ndarray,
                         lobes: int) -> np.ndarray:
    """(J^T J)^-1 (P, P) of the weighted residuals at ``a``, unscaled; zero rows and
    columns for parameters at a bound, without influence on any sample, or whose derivatives
    overflow (a lobe grown far past what its samples show: ``|C|^n`` beyond 1e300 where no
    sample looked). When J^T J overflows, the finite columns of J are scaled to unit size
    before the product."""
    p = len(a)
    lower, upper = bounds(lobes)
    jac = np.empty((len(samples), 3, p))
    with np.errstate(over="ignore", invalid="ignore"):
        MixedCost(samples, metric, lobes).evaluate(a, jac)
        jac = jac.reshape(-1, p)
        jtj = jac.T @ jac
    bounded = (a > lower + 1e-12) & (a < upper - 1e-12)
    cov = np.zeros((p, p))
    if np.isfinite(jtj).all():
        free = bounded & (np.diag(jtj) > 0)
        if free.any():
            cov[np.ix_(free, free)] = np.linalg.pinv(jtj[np.ix_(free, free)])
        return cov
    finite = np.isfinite(jac).all(axis=0)
    size = np.zeros(p)
    size[finite] = np.abs(jac[:, finite]).max(axis=0, initial=0.0)
    free = bounded & finite & (size > 0)
    if free.any():
        scaled = jac[:, free] / size[free]
        inner = np.linalg.pinv(scaled.T @ scaled)
        cov[np.ix_(free, free)] = inner / np.outer(size[free], size[free])
    return cov


def scaled_covariance(samples: Samples, metric: ErrorMetric, a: np.ndarray, lobes: int,
                      reduced_chi2: float) -> np.ndarray:
    """The parameter covariance (P, P) at ``a``, :func:`parameter_covariance` scaled by the
    fit's chi2/dof; zero when that is not finite (a fit whose residuals overflowed says
    nothing about its parameters' spread)."""
    if not np.isfinite(reduced_chi2):
        return np.zeros((len(a), len(a)))
    return parameter_covariance(samples, metric, a, lobes) * reduced_chi2


def bounds(lobes: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (P,) of a parameter vector (infinite where there is none)."""
    p = n_params(lobes)
    lower, upper = np.full(p, -np.inf), np.full(p, np.inf)
    lower[:3] = 0.0
    for k in range(lobes):
        o = 3 + 9 * k + 6
        lower[o: o + 3], upper[o: o + 3] = EXPONENT_FLOOR, EXPONENT_CEILING
    return lower, upper
