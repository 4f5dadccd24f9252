"""Projection onto BRDF bases: batched NNLS against SciPy, and projection + PFA at scale.

Prints:
- the compiled exact NNLS (``reconstruct.nnls``, its normal equations built from the rows by
  ``normal_equations`` in the timed part) against ``scipy.optimize.nnls`` in a Python loop
  (baseline) on the same problems: a basis of
  6 BRDFs and 24 rows per lumitexel; time per lumitexel and the ratio (goal: at least 20x
  and at least 1 million lumitexels per second);
- projection of synthetic bird-scale lumitexels (``bench/fit.py``'s three materials) onto
  4-BRDF bases built from the materials, then PFA on 5000 lumitexels per cluster: time of
  each, peak memory.

Run: .venv/bin/python bench/project.py [--lumitexels N]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.fit import MATERIALS, synthetic
from reconstruct.brdf_error import ErrorMetric
from reconstruct.nnls import nnls_normal, normal_equations
from reconstruct.pfa import pfa
from reconstruct.projection import cluster_bases, project


def nnls_ratio(n: int = 200_000, reference: int = 20_000) -> None:
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    M = rng.random((n, 24, 6))
    M[:, :, 1:] += 0.5 * M[:, :, :1]
    truth = np.maximum(rng.normal(size=(n, 6)), 0)
    r = np.einsum("nrb,nb->nr", M, truth) + 0.05 * rng.normal(size=(n, 24))
    rows = np.ascontiguousarray(M.transpose(2, 0, 1)).reshape(6, -1, 1)
    owner = np.repeat(np.arange(n), 24)
    nnls_normal(*normal_equations(rows[:, :240], r.reshape(-1, 1)[:240], owner[:240], 10))
    t0 = time.perf_counter()  # the compiled kernels are compiled (or loaded) above
    A, b = normal_equations(rows, r.reshape(-1, 1), owner, n)
    gram = time.perf_counter() - t0
    t = nnls_normal(A, b).T
    ours = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    ref = np.array([nnls(M[i], r[i])[0] for i in range(reference)])
    theirs = (time.perf_counter() - t0) / reference

    def cost(x: np.ndarray, m: np.ndarray, y: np.ndarray) -> np.ndarray:
        return ((np.einsum("nrb,nb->nr", m, x) - y) ** 2).sum(axis=1)

    worse = (cost(t[:reference], M[:reference], r[:reference])
             - cost(ref, M[:reference], r[:reference])).max()
    print(f"NNLS, basis 6, 24 rows: normal equations and solve {ours * 1e6:.2f} us per "
          f"lumitexel (of which the normal equations {gram / n * 1e6:.2f} us) "
          f"({1 / ours / 1e6:.2f} million per s); scipy.optimize.nnls loop (baseline) "
          f"{theirs * 1e6:.2f} us; ratio {theirs / ours:.1f}x (goal >= 20x, >= 1 million/s); "
          f"objective at most {worse:.1e} above SciPy's")


def at_scale(n_lumitexels: int) -> None:
    lt, material = synthetic(n_lumitexels, 6.3, 1)
    metric = ErrorMetric()
    params = MATERIALS[[0, 1, 2, 0, 1]] * np.r_[[1.05] * 3, [1.0] * 6, [0.95] * 3]
    bases = cluster_bases(params, 4)
    labels = np.array([0, 1, 2])[material]
    t0 = time.perf_counter()
    first = project(lt, labels, bases, metric, 3, 0.01)
    t_project = time.perf_counter() - t0
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    for j in range(3):
        members = np.sort(rng.choice(np.nonzero(labels == j)[0], 5000, replace=False))
        bases[j] = pfa(bases[j], lt.samples(members), len(members), metric, max_rounds=3,
                       prior=0.01).basis
    t_pfa = time.perf_counter() - t0
    t0 = time.perf_counter()
    final = project(lt, labels, bases, metric, 3, 0.01)
    t_again = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"{len(lt)} lumitexels, {lt.n_samples} samples: projection {t_project:.1f} s "
          f"({len(lt) / t_project / 1e6:.2f} million lumitexels per s, all steps), PFA "
          f"{t_pfa:.1f} s, projection again {t_again:.1f} s; P-RMS {first.rms:.5f}, F-RMS "
          f"{final.rms:.5f}; peak memory {peak:.2f} GB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lumitexels", type=int, default=1_917_043)
    args = parser.parse_args()
    nnls_ratio()
    at_scale(args.lumitexels)


if __name__ == "__main__":
    main()
