"""The reconstructed SVBRDF's prediction of radiance samples: relighting at lumitexels."""

from __future__ import annotations

import numpy as np

from reconstruct.cluster import sample_chunks
from reconstruct.lafortune import reflectance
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
        label = labels[sel][s.owner]
        pred = np.zeros((len(s), 3))
        for j in np.unique(label[label >= 0]):
            rows = np.nonzero(label == j)[0]
            sub = s.take(rows)
            w = weights[sel][sub.owner]
            for k, a in enumerate(bases[j]):
                pred[rows] += w[:, k, None] * reflectance(a, sub.cos_i, sub.cos_o, sub.cos_io)
        out.append(pred[label >= 0])
    return (np.concatenate(out) if out else np.zeros((0, 3))), known
