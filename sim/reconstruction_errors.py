"""A reconstruction's clusters and BRDFs against the simulator's truth materials.

Used by the evaluation and the tests only. Clusters are mapped to materials by majority
(2M - 1 clusters for M materials: several clusters may map to one material); agreement is the
adjusted Rand index over lumitexels. A BRDF's error is the relative L1 distance of
``f_r cos(theta_i)`` over a fixed set of direction pairs (:func:`direction_pairs`), against
the mean of the truth BRDFs of the material's lumitexels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from reconstruct.directions import direction_pairs
from reconstruct.lafortune import reflectance
from sim.svbrdf import MaterialField


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """Adjusted Rand index (Hubert and Arabie) of two labelings (N,) of the same items."""
    _, ia = np.unique(a, return_inverse=True)
    _, ib = np.unique(b, return_inverse=True)
    table = np.zeros((ia.max() + 1, ib.max() + 1))
    np.add.at(table, (ia, ib), 1)

    def pairs(x: np.ndarray) -> float:
        return float((x * (x - 1) / 2).sum())

    both, rows, cols = pairs(table), pairs(table.sum(1)), pairs(table.sum(0))
    total = len(a) * (len(a) - 1) / 2
    expected = rows * cols / total
    top = (rows + cols) / 2 - expected
    return (both - expected) / top if top > 0 else 1.0


def cluster_errors(params: np.ndarray, labels: np.ndarray, positions: np.ndarray,
                   field: MaterialField, per_material: int = 300,
                   seed: int = 0) -> dict[str, Any]:
    """Cluster ``labels`` (L,) of lumitexels at object-frame ``positions`` (L, 3) with
    cluster BRDFs ``params`` (C, P) against the truth ``field``: the majority mapping, the
    adjusted Rand index, and per material the relative BRDF error (mean over up to
    ``per_material`` of its lumitexels)."""
    ok = labels >= 0
    region = field.region(positions)
    table = np.zeros((len(params), len(field.materials)), dtype=np.int64)
    np.add.at(table, (labels[ok], region[ok]), 1)
    mapping = table.argmax(axis=1)
    ari = adjusted_rand_index(mapping[labels[ok]], region[ok])
    cos = direction_pairs()
    rng = np.random.default_rng(seed)
    errors = []
    for m in range(len(field.materials)):
        members = np.nonzero(ok & (region == m))[0]
        if len(members) == 0:
            errors.append(None)
            continue
        pick = rng.choice(members, min(per_material, len(members)), replace=False)
        truth = field.params(m, positions[pick])
        true_f = np.zeros((len(cos[0]), 3))
        fit_f = np.zeros_like(true_f)
        for k, lumitexel in enumerate(pick):
            one = type(truth)(*(np.asarray(getattr(truth, f))[k] for f in vars(truth)))
            true_f += one.eval(*cos) * cos[0][:, None]
            fit_f += reflectance(params[labels[lumitexel]], *cos)
        errors.append(float(np.abs(fit_f - true_f).sum() / true_f.sum()))
    return {"mapping": mapping.tolist(), "ari": float(ari), "table": table.tolist(),
            "brdf_err_rel": errors}


def lumitexel_brdf_errors(positions: np.ndarray, labels: np.ndarray, weights: np.ndarray,
                          bases: np.ndarray, field: MaterialField, count: int = 2000,
                          seed: int = 0) -> dict[str, Any]:
    """Each lumitexel's own reconstructed BRDF (its weights over its cluster's basis)
    against the truth at its position: the relative L1 distance of f_r cos over
    :func:`direction_pairs`, for ``count`` lumitexels drawn at random; median and 90th
    percentile, and the median over each true material's lumitexels among them."""
    cos = direction_pairs(20)
    known = np.nonzero(labels >= 0)[0]
    pick = np.random.default_rng(seed).choice(known, min(count, len(known)), replace=False)
    region = field.region(positions[pick])
    errors = np.empty(len(pick))
    for n, (i, m) in enumerate(zip(pick, region, strict=True)):
        truth = field.params(int(m), positions[[i]])
        one = type(truth)(*(np.asarray(getattr(truth, f))[0] for f in vars(truth)))
        true_f = one.eval(*cos) * cos[0][:, None]
        fit_f = sum(w * reflectance(a, *cos) for w, a in zip(weights[i], bases[labels[i]],
                                                             strict=True))
        errors[n] = np.abs(fit_f - true_f).sum() / true_f.sum()
    per_material = [float(np.median(errors[region == m])) if (region == m).any() else None
                    for m in range(len(field.materials))]
    return {"lumitexels": len(pick), "median": float(np.median(errors)),
            "p90": float(np.percentile(errors, 90)), "per_material_median": per_material}
