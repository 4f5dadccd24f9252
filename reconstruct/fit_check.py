"""Whether the reconstruction fits the images under every light: the check that catches a
calibration that does not fit them.

A wrong LED position (or radiometric scale) leaves every sample lit by that LED off the
reconstructed BRDFs: with one LED 1 m off, the samples' relative RMS under it was 0.63-1.0
against 0.03-0.04 under the others when the others fitted; reconstructed end to end on such a
calibration (`tests/test_reconstruct.py`, slow), the clusters bend towards the wrong light and
every light fits badly: 0.84 under it, 0.17-0.37 under the others (median 0.29). The fit's
residuals are grouped by light and, within the worst light, by view; a light whose relative
RMS is both above ``MIN_REL`` (a good fit stays below a tenth under every light) and
``FACTOR`` times the median of the lights is reported.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from reconstruct.lumitexels import Lumitexels
from reconstruct.relight import predicted_chunks

FACTOR = 2.0
MIN_REL = 0.15
LIGHT = re.compile(r"_l(\d+)")


def _ratio(num: np.ndarray | float, den: np.ndarray | float) -> np.ndarray:
    """``sqrt(num / den)``, NaN where ``den`` is 0."""
    num, den = np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64)
    out = np.full(np.broadcast(num, den).shape, np.nan)
    np.sqrt(num / den, out=out, where=den > 0)
    return out


def view_sums(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
              bases: np.ndarray) -> np.ndarray:
    """Per HDR view (V,), over the samples whose lumitexel has a BRDF: their count and the
    sums of the fit's squared residual, of the squared value and of the squared residual in
    noise sigmas, each over the three channels: (V, 4). The samples go a chunk of
    lumitexels at a time, so that no per-sample array of all of them is ever held (at 23
    million samples that was 3.0 GB beside the lumitexels)."""
    views = max(len(lumitexels.meta.get("hdr_views", [])),
                int(lumitexels.view.max(initial=-1)) + 1)
    sums = np.zeros((views, 4))
    for part, pred, known in predicted_chunks(lumitexels, labels, weights, bases):
        view = lumitexels.view[part][known]
        value = lumitexels.value[part][known].astype(np.float64)
        sigma = np.maximum(lumitexels.sigma[part][known].astype(np.float64), 1e-12)
        d = pred[known] - value
        z = d / sigma
        # Row sums as einsum: numpy reduces a length-3 axis 3.5x slower.
        for col, w in enumerate((np.ones(len(d)), np.einsum("ij,ij->i", d, d),
                                 np.einsum("ij,ij->i", value, value),
                                 np.einsum("ij,ij->i", z, z))):
            sums[:, col] += np.bincount(view, weights=w, minlength=views)
    return sums


def fit_by_light(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
                 bases: np.ndarray) -> dict[str, Any]:
    """Per light (the plan's index, from the HDR view names): samples, relative RMS of the
    fit and RMS of its residual in noise sigmas; the worst light with its worst view, and
    whether it stands out (``misfit``)."""
    sums = view_sums(lumitexels, labels, weights, bases)
    names = list(lumitexels.meta.get("hdr_views", []))
    light_of_view = np.array([int(m.group(1)) if (m := LIGHT.search(n)) else -1
                              for n in names] + [-1] * (len(sums) - len(names)),
                             dtype=np.int64)
    seen = sums[:, 0] > 0
    per: dict[str, dict[str, float]] = {}
    for k in np.unique(light_of_view[seen]):
        n, d2, v2, z2 = sums[seen & (light_of_view == k)].sum(axis=0)
        per[str(int(k))] = {"samples": int(n), "rms_rel": float(_ratio(d2, v2)),
                            "rms_sigma": float(np.sqrt(z2 / (3 * n)))}
    if not per:
        return {"per_light": {}, "worst": None, "misfit": False}
    rels = np.array([p["rms_rel"] for p in per.values()])
    worst_light = list(per)[int(np.nanargmax(rels))]
    mine = np.flatnonzero(seen & (light_of_view == int(worst_light)))
    by_view = [(float(r), int(v)) for r, v in zip(_ratio(sums[mine, 1], sums[mine, 2]), mine,
                                                    strict=True)]
    worst_rel, worst_view = max(by_view)
    median = float(np.nanmedian(rels))
    misfit = bool(per[worst_light]["rms_rel"] > max(MIN_REL, FACTOR * median))
    return {"per_light": per, "median_rms_rel": median, "misfit": misfit,
            "worst": {"light": int(worst_light), "rms_rel": per[worst_light]["rms_rel"],
                      "view": names[worst_view] if worst_view < len(names) else str(worst_view),
                      "view_rms_rel": worst_rel}}


def misfit_line(check: dict[str, Any]) -> str | None:
    """The one line that says a light does not fit, or None."""
    if not check.get("misfit"):
        return None
    w = check["worst"]
    return (f"the reconstruction does not fit the images under light {w['light']}: relative "
            f"RMS {w['rms_rel']:.2f} against a median of {check['median_rms_rel']:.3f} over "
            f"the lights (worst view {w['view']}, {w['view_rms_rel']:.2f}); that LED's "
            "calibrated position or scale is likely wrong: check the calibration (lumirig "
            "calibrate check) before trusting these BRDFs")
