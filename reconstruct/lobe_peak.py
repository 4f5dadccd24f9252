"""Whether a fitted BRDF is physical: the peak of each Lafortune lobe against what energy
conservation allows.

A lobe ``(C_xy, C_z, n)`` reaches ``max(|C_xy|, |C_z|)^n`` (1/sr) at its peak; an
energy-conserving one at most ``(n + 2) / 2 pi`` (800 at the exponent ceiling). Fits on exact
and scanned meshes peak near 1. On a visual hull, whose bridged concavities put highlights
where its normals allow none, unbounded LM grew ``|C|`` to 2e5 at exponent 95: a peak of
1e504, whose values overflow wherever a sample looks near grazing, so that every figure that
used the BRDF came out NaN or inf. Fitting now holds every lobe below ``10^PEAK_BOUND_LOG10``
(:class:`reconstruct.fit.LobePeakCost`), and a cluster whose lobe ends at that bound is named
rather than passed on silently: its samples asked for more than a physical BRDF gives.
"""

from __future__ import annotations

import numpy as np

PEAK_BOUND_LOG10 = 3.0  # 1/sr: above every energy-conserving lobe (800 at the ceiling)
AT_BOUND_LOG10 = np.log10(1.5)  # a peak within this of the bound is held by it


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
    """The clusters (rows of ``params`` (K, P)) whose BRDF peaks at or beyond the bound
    fitting holds (within a factor 1.5), and one line naming them and what it means (None
    when every one is physical)."""
    peaks = peak_log10(params)
    bad = [int(k) for k in np.nonzero(peaks > PEAK_BOUND_LOG10 - AT_BOUND_LOG10)[0]]
    if not bad:
        return [], None
    worst = max(bad, key=lambda k: peaks[k])
    names = ", ".join(str(k) for k in bad)
    return bad, (f"the BRDF of cluster{'s' if len(bad) > 1 else ''} {names} is not physical "
                 f"(cluster {worst}'s lobe peaks at {_figure(peaks[worst])}/sr, "
                 f"held at the bound of 1e{PEAK_BOUND_LOG10:.0f}/sr; a physical lobe peaks "
                 "near 1): its samples ask for highlights where the mesh's normals allow "
                 "none, and the figures that use it measure the mesh more than the material. "
                 "Is the mesh a visual hull across concavities, or registered wrong?")


def _figure(log10: float) -> str:
    """A peak (1/sr) from its log10: digits up to 1e4, a power of ten beyond."""
    return f"{10 ** log10:.0f}" if log10 < 4 else f"1e{log10:.0f}"
