"""The reconstructed SVBRDF's prediction of radiance samples: relighting at lumitexels."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import sample_chunks
from reconstruct.lafortune_compiled import combination
from reconstruct.lumitexels import Lumitexels


def predicted_chunks(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
                     bases: np.ndarray) -> Iterator[tuple[slice, np.ndarray, np.ndarray]]:
    """A chunk of lumitexels at a time: the slice of the samples it holds, their predicted
    f_r cos(theta_i) (n, 3) in 1/sr (see :func:`predict`; every sample of the slice) and the
    mask (n,) of those whose lumitexel has a BRDF. No array of all samples is made."""
    for sel in sample_chunks(lumitexels):
        s = lumitexels.samples(sel)
        pred, _ = combination(bases, weights[sel], labels[sel], s, ErrorMetric(),
                              predictions=True)
        lo = int(lumitexels.offsets[sel[0]])
        yield slice(lo, lo + len(s)), pred, labels[sel][s.owner] >= 0


def predict(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
            bases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted f_r cos(theta_i) (n, 3) in 1/sr of the samples of ``lumitexels`` whose
    lumitexel has a BRDF (``labels`` (L,) >= 0), each ``sum_k weights[k] f_k`` over its
    cluster's ``bases`` (C, B, P); and the mask (S,) of those samples."""
    known = labels[lumitexels.sample_owner()] >= 0
    out = [pred[mine] for _, pred, mine in predicted_chunks(lumitexels, labels, weights, bases)]
    return (np.concatenate(out) if out else np.zeros((0, 3))), known
