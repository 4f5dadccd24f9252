"""Radiometric scale: HDR units per unit of (BRDF x cosine / distance^2), per LED and channel.

An HDR value (DN/s) of a surface point lit by LED l is ``k[l, c] * f_r * cos(theta_i) / d^2``,
with ``k = s_c * I_l`` the camera's response in channel c times the LED's radiant intensity.
The plate's white print is a Lambertian reflector of known albedo rho (``targets.plate.
paper_albedo``), so on it ``k = value * d^2 / (rho / pi * cos(theta_i))``. Its pixels are found
by intersecting every (second) pixel's ray with the plate plane under the calibrated pose and
keeping those on the white margins of the marker squares, away from every edge by half a
millimetre or three pixels' footprint on the plate, whichever is more (the lens's blur and the
demosaic draw the black print into the pixels beside it: 0.5 mm alone put the scale 2.1% low
through the simulated lens at 1280x960), and from the plate's rim; pixels that in fact see
the object, a sphere or a shadow are outliers of the per-LED ratio and are dropped by an
iterated 10% window about the median.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.projection import rays
from calibration.targets import Target

EDGE_M = 0.0005
EDGE_PX = 3.0
RIM_M = 0.004
STRIDE = 2
WINDOW = 0.1


@dataclass(frozen=True)
class Scale:
    """``k`` (3,) DN/s per (W/sr x sr^-1), i.e. per unit of rho/pi cos/d^2 of a unit LED,
    per channel; ``std`` (3,) its standard error; ``pixels`` used of ``candidates``."""

    k: np.ndarray
    std: np.ndarray
    pixels: int
    candidates: int


def white_print(plate: Target, xy: np.ndarray, radius_m: float,
                margin_m: np.ndarray | float = EDGE_M) -> np.ndarray:
    """Whether object-frame plate points (N, 2) lie on white print at least ``margin_m`` (m;
    (N,) or one for all) from every edge of the print."""
    cfg = plate.config
    s, m = cfg.square_m, cfg.marker_m
    b = np.c_[xy[:, 0] + cfg.squares_x * s / 2, cfg.squares_y * s / 2 - xy[:, 1]]
    sq = np.floor(b / s).astype(np.int64)
    u = b - sq * s
    centres = plate.marker_corners[..., :2].mean(axis=1)
    cb = np.c_[centres[:, 0] + cfg.squares_x * s / 2, cfg.squares_y * s / 2 - centres[:, 1]]
    white = np.zeros((cfg.squares_y, cfg.squares_x), bool)
    mc = np.floor(cb / s).astype(np.int64)
    white[mc[:, 1], mc[:, 0]] = True
    inside = (sq >= 0).all(axis=1) & (sq[:, 0] < cfg.squares_x) & (sq[:, 1] < cfg.squares_y)
    on_white = np.zeros(len(xy), bool)
    on_white[inside] = white[sq[inside, 1], sq[inside, 0]]
    e = np.broadcast_to(np.asarray(margin_m, dtype=np.float64), (len(xy),))[:, None]
    lo, hi = (s - m) / 2 - e, (s + m) / 2 + e
    off_marker = ((u < lo) | (u > hi)).any(axis=1)
    off_edge = ((u > e) & (u < s - e)).all(axis=1)
    on_plate = np.hypot(xy[:, 0], xy[:, 1]) < radius_m - RIM_M
    return on_white & off_marker & off_edge & on_plate


def plate_samples(cam_from_object: np.ndarray, K: np.ndarray, dist: np.ndarray,
                  width: int, height: int, plate: Target, radius_m: float):
    """Pixels (N, 2) int that see white print, and their object-frame points (N, 3)."""
    vv, uu = np.mgrid[0:height:STRIDE, 0:width:STRIDE]
    uv = np.c_[uu.ravel(), vv.ravel()].astype(np.float64)
    directions = rays(uv, K, dist) @ cam_from_object[:3, :3]  # to the object frame
    origin = -cam_from_object[:3, :3].T @ cam_from_object[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -origin[2] / directions[:, 2]
    hit = t > 0
    points = origin + t[:, None] * directions
    grid = points.reshape(*uu.shape, 3)
    with np.errstate(invalid="ignore"):
        along_u = np.linalg.norm(np.gradient(grid, axis=1), axis=2)
        along_v = np.linalg.norm(np.gradient(grid, axis=0), axis=2)
    footprint = np.nan_to_num(np.maximum(along_u, along_v).ravel() / STRIDE, nan=np.inf)
    margin = np.maximum(EDGE_M, EDGE_PX * footprint)
    keep = hit & white_print(plate, points[:, :2], radius_m, margin)
    return uv[keep].astype(np.int64), points[keep]


def scale_from_view(rgb: np.ndarray, saturated: np.ndarray, pixels: np.ndarray,
                    points_obj: np.ndarray, light_obj: np.ndarray, albedo: float) -> np.ndarray:
    """Per-pixel ratios (N, 3) value / (rho/pi cos/d^2) on white print; NaN where unusable."""
    to_light = light_obj - points_obj
    d2 = (to_light**2).sum(axis=1)
    cos = to_light[:, 2] / np.sqrt(d2)
    value = rgb[pixels[:, 1], pixels[:, 0]]
    geometry = albedo / np.pi * cos / d2
    ratio = value / geometry[:, None]
    bad = (cos <= 0.05) | (saturated[pixels[:, 1], pixels[:, 0]] > 0)
    ratio[bad] = np.nan
    return ratio


def robust_scale(ratios: np.ndarray) -> Scale:
    """The ratios' robust mean per channel: median, then the mean within 10% of it, twice."""
    candidates = len(ratios)
    ok = np.isfinite(ratios).all(axis=1) & (ratios > 0).all(axis=1)
    r = ratios[ok]
    if len(r) == 0:
        return Scale(np.full(3, np.nan), np.full(3, np.nan), 0, candidates)
    centre = np.median(r, axis=0)
    for _ in range(3):
        near = (np.abs(r / centre - 1) < WINDOW).all(axis=1)
        if near.sum() < 10:
            break
        centre = r[near].mean(axis=0)
    used = r[near]
    std = used.std(axis=0) / np.sqrt(max(len(used), 1))
    return Scale(centre, std, len(used), candidates)


def position_gradient(views: list[tuple[np.ndarray, np.ndarray]], position_world: np.ndarray,
                      step_m: float = 1e-3) -> np.ndarray:
    """How the scale of one LED moves with its position: d(log k) / d(position) (3,) per
    metre, world frame. ``views`` (points (N, 3) on white print in the object frame,
    object_from_world (4, 4)) are the pixels the scale was taken from; ``k`` is their ratios'
    mean, each ratio ``value / (rho/pi cos / d^2)``, so moving the LED scales every ratio by
    the change of ``cos / d^2`` at its point (the median change over the pixels, central
    differences of ``step_m``)."""
    def log_geometry(offset: np.ndarray) -> np.ndarray:
        out = []
        for points, obj_from_world in views:
            light = obj_from_world[:3, :3] @ (position_world + offset) + obj_from_world[:3, 3]
            to_light = light - points
            d2 = (to_light**2).sum(axis=1)
            out.append(np.log(np.maximum(to_light[:, 2], 1e-12)) - 1.5 * np.log(d2))
        return np.concatenate(out)

    grad = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = step_m
        grad[i] = -np.median(log_geometry(e) - log_geometry(-e)) / (2 * step_m)
    return grad
