"""A point of light's image fitted with a model of the spot: the sub-pixel centre of an LED's
mirror highlight, with its standard deviation.

A highlight on a chrome sphere is the image of the LED's emitter: a small flat-topped disc
(its mirror image) seen through the lens's PSF (near a Gaussian) and integrated over each
photosite's area, on a locally flat background. The model of a window is
``b + A * Px(x) * Py(y)``, where ``Px(x)`` is the share of the photosite at column ``x`` of a
flat top of half-width ``a`` blurred by a Gaussian of width ``s``:
``[G(x + 1/2 - u + a) - G(x - 1/2 - u + a) - G(x + 1/2 - u - a) + G(x - 1/2 - u - a)] / 2a``
with ``G(t) = s Psi(t / s)`` and ``Psi(z) = z Phi(z) + phi(z)`` (the antiderivative of Phi),
and likewise ``Py``; ``u``, ``v`` the centre (px, OpenCV convention: pixel centres at
integers), ``s`` the blur's width (px; on a raw mosaic one per colour, whose photosites the
lens blurs to different widths), ``a`` the flat top's (one per spot: it is geometry), ``A``
the energy, ``b`` the background. As ``a`` goes to 0 the share is the Gaussian's,
``Phi((x + 1/2 - u) / s) - Phi((x - 1/2 - u) / s)``. Without the flat top a Gaussian fitted
to a disc larger than the blur misplaces it with its sub-pixel position (a 70 mm emitter's
highlight without a lens: 0.036 px RMS, twice its sigmas; 0.016 px and within them with the
flat top; ``tests/test_highlight_raytrace.py``, decision 0023). Every spot of an image is
fitted at once by damped Gauss-Newton steps (numpy over spots and window pixels), each
photosite weighted by its HDR variance; photosites saturated in every frame say only that the
signal is above the clip, so they get no weight. The centre's covariance is the fit's, scaled
by its reduced chi-square where that exceeds one (a spot that does not look like the model is
not trusted more than its misfit allows).

A spot whose spread (its standard deviation per axis, ``sqrt(s^2 + a^2 / 3)``) is below
``UNRESOLVED_PX`` falls into one photosite: where in it the point lies is then not in the
data, and the centre's covariance is that of a position uniform over a pixel (1/12 px^2 per
axis) plus the fit's. Where the fit's own variance exceeds the pixel's, the fit is
degenerate (its width at the floor, nothing in the data moves with the centre inside the
photosite) and its covariance says only how ill-conditioned it is: 17 px^2 at the median
for points with no blur, whose errors lie within half a pixel; the pixel's alone is kept.
A spot with saturated photosites is flagged ``clipped``: its wings still place it, with the
wider covariance the fit gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

HALF = 3  # half size of the fitted window, px
UNRESOLVED_PX = 0.25  # a spot's width below which its photosite's sub-pixel position is unknown
STEPS = 30
START_TOP_PX = 0.2  # the flat top's starting half-width
TOP_RANGE_PX = (1e-3, 3.0)  # the flat top's half-width is kept within these, px
_SQRT2PI = np.sqrt(2.0 * np.pi)
WIDTHS_AT = 5  # p: u, v, A, b, log a, then log s per channel


@dataclass(frozen=True)
class SpotFit:
    """Fitted spots: centres ``uv`` (B, 2) px, their covariances ``cov`` (B, 2, 2) px^2,
    spreads ``width`` (B,) px (the standard deviation per axis of the flat top blurred by the
    channels' geometric mean width), energies ``energy`` (B,) (image units x px^2), reduced
    chi-square ``chi2`` (B,), and the flags ``clipped`` and ``unresolved`` (B,) bool."""

    uv: np.ndarray
    cov: np.ndarray
    width: np.ndarray
    energy: np.ndarray
    chi2: np.ndarray
    clipped: np.ndarray
    unresolved: np.ndarray


def _pixel_shares(offset: np.ndarray, s: np.ndarray,
                  a: np.ndarray) -> tuple[np.ndarray, ...]:
    """The spot's share of each photosite (B, 2H+1) at ``offset`` (B, 2H+1) = pixel centre
    minus spot centre, for a flat top of half-width ``a`` (B, 1) blurred by a Gaussian of
    width ``s`` (B, 1); its derivatives by the centre, by log s and by log a."""
    edges = np.stack([offset + 0.5 + a, offset - 0.5 + a, offset + 0.5 - a, offset - 0.5 - a])
    sign = np.array([1.0, -1.0, -1.0, 1.0])[:, None, None]
    z = edges / s
    cdf = sign * ndtr(z)
    pdf = sign * np.exp(-0.5 * z**2) / _SQRT2PI
    share = s * (z * cdf + pdf).sum(axis=0) / (2 * a)  # Psi(z) = z Phi(z) + phi(z)
    d_offset = cdf.sum(axis=0) / (2 * a)
    d_log_s = s * pdf.sum(axis=0) / (2 * a)
    d_a = cdf[0] + cdf[1] - cdf[2] - cdf[3]  # by a: the edges at -a enter with signs flipped
    return share, -d_offset, d_log_s, 0.5 * d_a - share


def _model(p: np.ndarray, xs: np.ndarray, ys: np.ndarray, channel: np.ndarray,
           widths: int) -> tuple[np.ndarray, np.ndarray]:
    """Model values (B, N) and Jacobian (B, N, WIDTHS_AT + widths) of parameters ``p``
    (B, WIDTHS_AT + widths) = (u, v, A, b, log a, log s per channel) at window columns ``xs``
    and rows ``ys`` (B, 2H+1), each photosite (B, N) of channel ``channel`` seeing its own
    width."""
    size = xs.shape[1]
    n = size * size
    A = p[:, 2, None]
    a = np.exp(p[:, 4:5])
    value = np.repeat(p[:, 3, None], n, axis=1)
    jac = np.zeros((len(p), n, WIDTHS_AT + widths))
    jac[:, :, 3] = 1.0
    for c in range(widths):
        s = np.exp(p[:, WIDTHS_AT + c: WIDTHS_AT + 1 + c])
        px, dpx_du, dpx_ds, dpx_da = _pixel_shares(xs - p[:, 0:1], s, a)
        py, dpy_dv, dpy_ds, dpy_da = _pixel_shares(ys - p[:, 1:2], s, a)
        mine = channel == c

        def pair(fy: np.ndarray, fx: np.ndarray, mine: np.ndarray = mine) -> np.ndarray:
            return np.where(mine, (fy[:, :, None] * fx[:, None, :]).reshape(-1, n), 0.0)

        outer = pair(py, px)
        value += A * outer
        jac[:, :, 0] += A * pair(py, dpx_du)
        jac[:, :, 1] += A * pair(dpy_dv, px)
        jac[:, :, 2] += outer
        jac[:, :, 4] += A * (pair(dpy_da, px) + pair(py, dpx_da))
        jac[:, :, WIDTHS_AT + c] = A * (pair(dpy_ds, px) + pair(py, dpx_ds))
    return value, jac


def fit_spots(image: np.ndarray, variance: np.ndarray, usable: np.ndarray,
              peaks: np.ndarray, channel: np.ndarray | None = None,
              start_width: float = 0.5) -> SpotFit:
    """Fit the spots whose brightest photosites are ``peaks`` (B, 2) int (row, col) in
    ``image`` (H, W) with per-photosite ``variance`` (H, W) (inf: unknown) and ``usable``
    (H, W) bool (False: saturated in every frame). ``channel`` (H, W) int: each photosite's
    colour (0 R, 1 G, 2 B) in a raw mosaic, whose colours the lens blurs to different widths
    (diffraction grows with the wavelength), each fitted; None: one width. Windows are
    (2 HALF + 1)^2 photosites, shifted inward at the image's edge."""
    h, w = image.shape
    peaks = np.asarray(peaks, dtype=np.int64).reshape(-1, 2)
    b_count = len(peaks)
    if b_count == 0:
        empty = np.zeros(0)
        return SpotFit(np.zeros((0, 2)), np.zeros((0, 2, 2)), empty, empty, empty,
                       np.zeros(0, bool), np.zeros(0, bool))
    size = 2 * HALF + 1
    r0 = np.clip(peaks[:, 0] - HALF, 0, h - size)
    c0 = np.clip(peaks[:, 1] - HALF, 0, w - size)
    ys = (r0[:, None] + np.arange(size)).astype(np.float64)
    xs = (c0[:, None] + np.arange(size)).astype(np.float64)
    rows = np.repeat(ys.astype(np.int64), size, axis=1)
    cols = np.tile(xs.astype(np.int64), (1, size))
    data, site_variance, site_usable = image[rows, cols], variance[rows, cols], usable[rows, cols]
    ok = site_usable & np.isfinite(site_variance) & np.isfinite(data)
    weight = np.where(ok, 1.0 / np.maximum(np.where(ok, site_variance, 1.0), 1e-300), 0.0)
    data = np.where(ok, data, 0.0)
    widths = 1 if channel is None else 3
    colour = np.zeros_like(rows) if channel is None else channel[rows, cols]
    p = _start(data, ok, rows, cols, start_width, widths)
    k = p.shape[1]
    damping = np.full(b_count, 1e-3)
    value, jac = _model(p, xs, ys, colour, widths)
    cost = (weight * (data - value) ** 2).sum(axis=1)
    for _ in range(STEPS):
        jtw = jac * weight[:, :, None]
        normal = np.einsum("bni,bnj->bij", jtw, jac)
        grad = np.einsum("bni,bn->bi", jtw, data - value)
        scaled = normal + damping[:, None, None] * np.eye(k) * np.diagonal(
            normal, axis1=1, axis2=2)[:, None, :].clip(1e-300)
        step = np.linalg.solve(scaled + 1e-12 * np.eye(k), grad[..., None])[..., 0]
        trial = p + step
        trial[:, 4] = np.clip(trial[:, 4], *np.log(TOP_RANGE_PX))
        trial[:, WIDTHS_AT:] = np.clip(trial[:, WIDTHS_AT:], np.log(0.02), np.log(3.0))
        t_value, t_jac = _model(trial, xs, ys, colour, widths)
        t_cost = (weight * (data - t_value) ** 2).sum(axis=1)
        better = t_cost < cost
        p = np.where(better[:, None], trial, p)
        value = np.where(better[:, None], t_value, value)
        jac = np.where(better[:, None, None], t_jac, jac)
        cost = np.where(better, t_cost, cost)
        damping = np.where(better, damping * 0.3, damping * 10.0).clip(1e-9, 1e9)
    return _result(p, jac, weight, cost, ok, site_usable)


def _start(data: np.ndarray, ok: np.ndarray, rows: np.ndarray, cols: np.ndarray,
           width: float, widths: int) -> np.ndarray:
    """Starting parameters (B, WIDTHS_AT + widths): the centroid above the window's border
    median, the signal's sum, that median, ``START_TOP_PX`` and the given width for every
    channel."""
    size = 2 * HALF + 1
    grid = np.where(ok, data, np.nan).reshape(-1, size, size)
    border = np.concatenate([grid[:, 0], grid[:, -1], grid[:, 1:-1, 0], grid[:, 1:-1, -1]],
                            axis=1)
    background = np.nan_to_num(np.nanmedian(border, axis=1), nan=0.0)
    signal = np.where(ok, np.maximum(data - background[:, None], 0.0), 0.0)
    total = np.maximum(signal.sum(axis=1), 1e-300)
    u = (signal * cols).sum(axis=1) / total
    v = (signal * rows).sum(axis=1) / total
    return np.c_[u, v, total, background, np.full(len(u), np.log(START_TOP_PX)),
                 np.full((len(u), widths), np.log(width))]


def _result(p: np.ndarray, jac: np.ndarray, weight: np.ndarray, cost: np.ndarray,
            ok: np.ndarray, usable: np.ndarray) -> SpotFit:
    dof = np.maximum(ok.sum(axis=1) - p.shape[1], 1)
    chi2 = cost / dof
    normal = np.einsum("bni,bnj->bij", jac * weight[:, :, None], jac)
    cov = np.linalg.pinv(normal)[:, :2, :2] * np.maximum(chi2, 1.0)[:, None, None]
    width = np.sqrt(np.exp(2 * p[:, WIDTHS_AT:].mean(axis=1)) + np.exp(2 * p[:, 4]) / 3)
    unresolved = width < UNRESOLVED_PX
    pixel = np.eye(2) / 12.0
    degenerate = unresolved & (np.diagonal(cov, axis1=1, axis2=2).max(axis=1) > pixel[0, 0])
    cov = np.where(degenerate[:, None, None], pixel, cov + unresolved[:, None, None] * pixel)
    return SpotFit(p[:, :2].copy(), cov, width, p[:, 2].copy(), chi2,
                   ~usable.all(axis=1), unresolved)
