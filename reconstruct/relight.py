"""The reconstructed SVBRDF's prediction of radiance samples: relighting at lumitexels."""

from __future__ import annotations

import numpy as np

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import sample_chunks
from reconstruct.lafortune_compiled import combination
from reconstruct.lumitexels import Lumitexels


def predict(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
            bases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted f_r cos(theta_i) (n, 3) in 1/sr of the samples of ``lumitexels`` whose
    lumitexel has a BRDF (``labels`` (L,) >= 0), each ``sum_k weights[k] f_k`` over its
    cluster's ``bases`` (C, B, P); and the mask (S,) of those samples."""
    owner = lumitexels.sample_owner()
    known = labels[owner] >= 0
    out = []
    for sel in sample_chunks(lumitexels):
        s = lumitexels.samples(sel)
        pred, _ = combination(bases, weights[sel], labels[sel], s, ErrorMetric(),
                              predictions=True)
        out.append(pred[labels[sel][s.owner] >= 0])
    return (np.concatenate(out) if out else np.zeros((0, 3))), known
