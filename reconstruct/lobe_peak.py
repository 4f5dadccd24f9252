"""Whether a fitted BRDF is physical: the peak of each Lafortune lobe against what energy
conservation allows.

A lobe ``(C_xy, C_z, n)`` reaches ``max(|C_xy|, |C_z|)^n`` (1/sr) at its peak; an
energy-conserving one at most ``(n + 2) / 2 pi`` (800 at the exponent ceiling). Fits on exact
and scanned meshes peak near 1. On a visual hull, whose bridged concavities put highlights
where its normals allow none, LM grew ``|C|`` to 2e5 at exponent 95: a peak of 1e504, whose
values overflow wherever a sample looks near grazing, and every figure that uses the BRDF
comes out NaN or inf. Such a cluster is named rather than passed on silently.
"""

from __future__ import annotations

import numpy as np

PEAK_LIMIT_LOG10 = 6.0  # 1/sr: a thousand times the largest energy-conserving lobe


def peak_log10(params: np.ndarray) -> np.ndarray:
    """log10 of the highest lobe peak (1/sr) of each BRDF ``params`` (K, P), over its lobes
    and channels (K,); computed in logs, so an overflowing lobe has a finite figure."""
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    lobes = (params.shape[1] - 3) // 9
    out = np.full(len(params), -np.inf)
    for k in range(lobes):
        o = 3 + 9 * k
        c = np.maximum(np.abs(params[:, o: o + 3]), np.abs(params[:, o + 3: o + 6]))
        with np.errstate(divide="ignore"):
            peak = params[:, o + 6: o + 9] * np.log10(c)
        out = np.maximum(out, peak.max(axis=1))
    return out


def unphysical(params: np.ndarray) -> tuple[list[int], str | None]:
    """The clusters (rows of ``params`` (K, P)) whose BRDF peaks beyond
    ``10^PEAK_LIMIT_LOG10`` 1/sr, and one line naming them and what it means (None when
    every one is physical)."""
    peaks = peak_log10(params)
    bad = [int(k) for k in np.nonzero(peaks > PEAK_LIMIT_LOG10)[0]]
    if not bad:
        return [], None
    worst = max(bad, key=lambda k: peaks[k])
    names = ", ".join(str(k) for k in bad)
    return bad, (f"the BRDF of cluster{'s' if len(bad) > 1 else ''} {names} is not physical "
                 f"(cluster {worst}'s lobe peaks at 1e{peaks[worst]:.0f}/sr; an "
                 "energy-conserving lobe peaks below 1e3): its samples ask for highlights "
                 "where the mesh's normals allow none, and the figures that use it are no "
                 "measurement (they overflow where a sample looks near grazing). Is the mesh "
                 "a visual hull across concavities, or registered wrong?")
