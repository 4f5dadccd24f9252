"""Camera intrinsics from a board shown in several poses (OpenCV's calibrateCamera).

The distortion model is chosen by the data: k1 k2 p1 p2 k3 first, OpenCV's rational model
(k4 k5 k6 added) only when it lowers the Bayesian information criterion ``n log(RSS / n) +
p log(n)``, that is, when the residuals show structure the five coefficients cannot take.
Views whose RMS exceeds ``outlier_factor`` times the median are dropped and the fit repeated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.turntable import BoardView
from rig.errors import LumirigError

MIN_VIEWS = 3
MIN_POINTS = 8


@dataclass(frozen=True)
class ViewPoints:
    """One view's correspondences: ``name``, ``obj`` (N, 3) target points in metres and
    ``uv`` (N, 2) their pixels."""

    name: str
    obj: np.ndarray
    uv: np.ndarray


@dataclass(frozen=True)
class Intrinsics:
    """A calibrated camera: ``K`` (3, 3) px, ``dist`` (5,) or (8,) OpenCV coefficients,
    ``width`` and ``height`` px, ``std`` standard deviations of (fx, fy, cx, cy, dist...),
    ``rms_px`` over all used points, per-view RMS, the views used and rejected, the residuals
    (M, 2) px at ``residual_uv`` (M, 2) for plots, and each used view with its pose, to
    start a joint adjustment from."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    std: np.ndarray
    rms_px: float
    model: str
    view_rms_px: dict[str, float]
    rejected: dict[str, str]
    residuals: np.ndarray
    residual_uv: np.ndarray
    board_views: list[BoardView] = field(default_factory=list)


def _fit(views: list[ViewPoints], size: tuple[int, int], rational: bool):
    import cv2

    flags = cv2.CALIB_RATIONAL_MODEL if rational else 0
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    obj = [v.obj.astype(np.float32) for v in views]
    img = [v.uv.astype(np.float32).reshape(-1, 1, 2) for v in views]
    out = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=flags,
                                      criteria=criteria)
    _, K, dist, rvecs, tvecs, std, _, per_view = out
    residuals = []
    for v, r, t in zip(views, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(v.obj.astype(np.float64), r, t, K, dist)
        residuals.append(v.uv - proj.reshape(-1, 2))
    return K, dist.ravel(), std.ravel(), rvecs, tvecs, per_view.ravel(), residuals


def calibrate_intrinsics(views: list[ViewPoints], width: int, height: int,
                         outlier_factor: float = 3.0) -> Intrinsics:
    """Calibrate from the views (each with at least 8 points; at least 3 views)."""
    import cv2

    rejected = {v.name: f"{len(v.uv)} corners (< {MIN_POINTS})" for v in views
                if len(v.uv) < MIN_POINTS}
    usable = [v for v in views if len(v.uv) >= MIN_POINTS]
    if len(usable) < MIN_VIEWS:
        raise LumirigError(f"intrinsics: {len(usable)} usable board views, at least "
                           f"{MIN_VIEWS} needed ({len(views)} views, rejected: {rejected})")
    size = (width, height)
    while True:
        fit = _fit(usable, size, rational=False)
        per_view = fit[5]
        limit = outlier_factor * max(float(np.median(per_view)), 0.05)
        worst = int(np.argmax(per_view))
        if per_view[worst] <= limit or len(usable) <= MIN_VIEWS:
            break
        rejected[usable[worst].name] = f"RMS {per_view[worst]:.2f} px > {limit:.2f} px"
        usable = usable[:worst] + usable[worst + 1:]
    n = 2 * sum(len(v.uv) for v in usable)
    candidates = {"k1k2p1p2k3": fit}
    rational = _fit(usable, size, rational=True)
    candidates["rational"] = rational

    def bic(f, params: int) -> float:
        rss = sum(float((r**2).sum()) for r in f[6])
        return n * np.log(max(rss, 1e-300) / n) + params * np.log(n)

    extrinsic = 6 * len(usable)
    model = min(candidates, key=lambda m: bic(candidates[m], extrinsic + 4 +
                                              (5 if m == "k1k2p1p2k3" else 8)))
    K, dist, std, rvecs, tvecs, per_view, residuals = candidates[model]
    count = 5 if model == "k1k2p1p2k3" else 8
    res = np.concatenate(residuals)
    return Intrinsics(
        K=K, dist=dist[:count], width=width, height=height, std=std[:4 + count],
        rms_px=float(np.sqrt((res**2).sum(axis=1).mean())), model=model,
        view_rms_px={v.name: float(r) for v, r in zip(usable, per_view, strict=True)},
        rejected=rejected, residuals=res,
        residual_uv=np.concatenate([v.uv for v in usable]),
        board_views=[BoardView(v.name, v.obj, v.uv, cv2.Rodrigues(np.asarray(r))[0],
                               np.asarray(t).ravel()) for v, r, t in zip(usable, rvecs, tvecs,
                                                                         strict=True)],
    )
