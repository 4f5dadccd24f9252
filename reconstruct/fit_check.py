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
from reconstruct.relight import predict

FACTOR = 2.0
MIN_REL = 0.15
LIGHT = re.compile(r"_l(\d+)")


def _rel(d: np.ndarray, v: np.ndarray) -> float:
    scale = float(np.sqrt((v**2).mean())) if len(v) else 0.0
    return float(np.sqrt((d**2).mean())) / scale if scale > 0 else float("nan")


def fit_by_light(lumitexels: Lumitexels, labels: np.ndarray, weights: np.ndarray,
                 bases: np.ndarray) -> dict[str, Any]:
    """Per light (the plan's index, from the HDR view names): samples, relative RMS of the
    fit and RMS of its residual in noise sigmas; the worst light with its worst view, and
    whether it stands out (``misfit``)."""
    predicted, known = predict(lumitexels, labels, weights, bases)
    value = lumitexels.value[known].astype(np.float64)
    sigma = np.maximum(lumitexels.sigma[known].astype(np.float64), 1e-12)
    view = lumitexels.view[known]
    names = list(lumitexels.meta.get("hdr_views", []))
    light_of_view = np.array([int(m.group(1)) if (m := LIGHT.search(n)) else -1
                              for n in names], dtype=np.int64)
    light = light_of_view[view] if len(names) else np.full(len(view), -1)
    d = predicted - value
    per: dict[str, dict[str, float]] = {}
    for k in np.unique(light):
        sel = light == k
        per[str(int(k))] = {"samples": int(sel.sum()), "rms_rel": _rel(d[sel], value[sel]),
                            "rms_sigma": float(np.sqrt(((d[sel] / sigma[sel]) ** 2).mean()))}
    if not per:
        return {"per_light": {}, "worst": None, "misfit": False}
    rels = np.array([p["rms_rel"] for p in per.values()])
    worst_light = list(per)[int(np.nanargmax(rels))]
    sel = light == int(worst_light)
    views = np.unique(view[sel])
    by_view = [(_rel(d[sel & (view == v)], value[sel & (view == v)]), int(v)) for v in views]
    worst_rel, worst_view = max(by_view)
    median = float(np.nanmedian(rels))
    misfit = bool(per[worst_light]["rms_rel"] > max(MIN_REL, FACTOR * median))
    return {"per_light": per, "median_rms_rel": median, "misfit": misfit,
            "worst": {"light": int(worst_light), "rms_rel": per[worst_light]["rms_rel"],
                      "view": names[worst_view] if names else str(worst_view),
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
