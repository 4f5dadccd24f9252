"""The lens and the pixel: how a camera turns the scene's radiance into pixel values.

A pixel integrates the image over its own area (1 x 1 px, centred on integer coordinates as
in OpenCV), and the image it integrates is the scene blurred by the lens's point-spread
function. Diffraction at f-number N gives an Airy pattern; its core is closest to a Gaussian of
standard deviation ``0.42 lambda N`` (Zhang, Zerubia and Olivo-Marin, "Gaussian approximations
of fluorescence microscope point-spread function models", Appl. Opt. 2007), which is the PSF
here, in pixels ``0.42 lambda N / pitch``, one per colour channel at its effective wavelength.

Surfaces reach the image already integrated over each pixel's area (the renderer's
supersamples), so they are convolved with the PSF taken between pixel centres as linear
interpolation does (:func:`psf_kernel`). A point
source (an LED's mirror image on a chrome sphere, a fraction of a pixel across) lands exactly:
each pixel gets the PSF's energy over that pixel's square, ``Phi`` differences of the Gaussian
along x and y, normalised so the point's energy is kept. Without a PSF a point's energy goes
to the one pixel whose square holds it.

A lens focused at one distance blurs every other depth: a thin lens of focal length ``f`` and
aperture ``f / N`` focused at ``s_f`` images a point at depth ``s`` as a disc of diameter
``(f / N) f / (s_f - f) |s - s_f| / s`` on the sensor, whose standard deviation per axis is a
quarter of that (:func:`defocus_sigma_px`); it widens the diffraction Gaussian in quadrature.
Each sample spreads by its own depth's blur (:func:`blur_by_depth`): a scattering model, so
energy is kept; where a blurred background meets a sharp foreground its light spreads over the
foreground's edge, which the foreground's partial occlusion of the aperture would limit on a
real lens (not modelled).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy import ndimage, special

from rig.cores import cores

AIRY_GAUSSIAN = 0.42  # sigma of the Gaussian nearest the Airy core, in units of lambda N
FIRST_LEVEL_PX = 0.125  # the narrowest defocus blur level above none
LEVEL_RATIO = np.sqrt(2.0)  # between neighbouring defocus blur levels


def diffraction_sigma_px(f_number: float, pixel_pitch_um: float,
                         wavelength_nm: np.ndarray) -> np.ndarray:
    """Standard deviation (px) of the diffraction PSF per channel (``wavelength_nm`` (3,))."""
    return AIRY_GAUSSIAN * np.asarray(wavelength_nm, dtype=np.float64) * 1e-3 * f_number \
        / pixel_pitch_um


def pixel_weights(position: float, sigma: float) -> tuple[int, np.ndarray]:
    """The share of a point's energy at ``position`` (px, along one axis) that falls on each
    pixel's extent through a Gaussian PSF of ``sigma`` px: the first pixel's index and the
    weights (k,), summing to 1. ``sigma`` 0: all of it on the pixel holding the point."""
    centre = int(np.floor(position + 0.5))
    if sigma <= 0:
        return centre, np.ones(1)
    reach = int(np.ceil(6.0 * sigma)) + 1
    edges = np.arange(centre - reach, centre + reach + 2) - 0.5
    cdf = special.ndtr((edges - position) / sigma)
    weights = np.diff(cdf)
    return centre - reach, weights / weights.sum()


def add_point(image: np.ndarray, uv: np.ndarray, energy: np.ndarray,
              sigma: np.ndarray) -> None:
    """Add a point source of ``energy`` (3,) (radiance x pixel area) at sub-pixel ``uv`` (2,)
    to ``image`` (height, width, 3) in place, through PSFs of ``sigma`` (3,) px per channel;
    what falls outside the image is lost, as on a sensor."""
    h, w = image.shape[:2]
    for c in range(3):
        x0, wx = pixel_weights(float(uv[0]), float(sigma[c]))
        y0, wy = pixel_weights(float(uv[1]), float(sigma[c]))
        xs, ys = slice(max(x0, 0), min(x0 + len(wx), w)), slice(max(y0, 0), min(y0 + len(wy), h))
        if xs.start >= xs.stop or ys.start >= ys.stop:
            continue
        patch = np.outer(wy[ys.start - y0: ys.stop - y0], wx[xs.start - x0: xs.stop - x0])
        image[ys, xs, c] += energy[c] * patch


def psf_kernel(sigma: float) -> np.ndarray:
    """The 1-D kernel (2 r + 1,) that takes pixel-integrated samples through a Gaussian PSF
    of ``sigma`` px: the Gaussian convolved with the triangle of linear interpolation between
    the samples (the image between pixel centres as a pixel-integrated image is, exactly so
    across a sharp edge), at whole-pixel offsets, normalised."""
    reach = int(np.ceil(4.0 * sigma)) + 1
    t = np.linspace(-1.0, 1.0, 129)  # the triangle's support, trapezoid rule
    tri = 1.0 - np.abs(t)
    offsets = np.arange(-reach, reach + 1)
    g = np.exp(-0.5 * ((offsets[:, None] - t[None, :]) / sigma) ** 2)
    k = np.trapezoid(g * tri, t, axis=1)
    return k / k.sum()


def blur(image: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``image`` (height, width, 3) of pixel-integrated radiance through PSFs of ``sigma``
    (3,) px per channel (:func:`psf_kernel` along rows and columns; energy kept, the border
    repeats its edge pixels). Only the rectangle around the image's nonzero pixels is
    convolved, its channels on this process's cores: beyond the kernels' reach the result is
    zero, and within it every sum has the same terms in the same order, so the result is
    the whole frame's to the last bit."""
    out = np.zeros_like(image)
    lit = (image[..., 0] != 0) | (image[..., 1] != 0) | (image[..., 2] != 0)  # 4x any(axis=2)
    rows, cols = np.nonzero(lit.any(axis=1))[0], np.nonzero(lit.any(axis=0))[0]
    if len(rows) == 0:
        return out
    kernels = [psf_kernel(float(s)) if s > 0 else None for s in sigma]
    reach = max((len(k) // 2 for k in kernels if k is not None), default=0)
    h, w = image.shape[:2]
    box = (slice(max(rows[0] - reach, 0), min(rows[-1] + reach + 1, h)),
           slice(max(cols[0] - reach, 0), min(cols[-1] + reach + 1, w)))

    def channel(c: int) -> None:
        part = image[(*box, c)]
        k = kernels[c]
        out[(*box, c)] = part if k is None else ndimage.convolve1d(
            ndimage.convolve1d(part, k, axis=0, mode="nearest"), k, axis=1, mode="nearest")

    with ThreadPoolExecutor(max_workers=min(3, cores())) as pool:
        list(pool.map(channel, range(3)))
    return out


def defocus_sigma_px(depth_m: np.ndarray, focus_m: float, focal_px: float, f_number: float,
                     pixel_pitch_um: float) -> np.ndarray:
    """Standard deviation (px, per axis) of the defocus blur of points at ``depth_m`` (N,)
    (m, along the optical axis) through a thin lens of focal length ``focal_px`` px (that is
    ``focal_px`` pitches on the sensor) at ``f_number``, focused at ``focus_m``: a quarter of
    the circle of confusion's diameter, the standard deviation of a uniform disc."""
    pitch = pixel_pitch_um * 1e-6
    f = focal_px * pitch
    depth = np.asarray(depth_m, dtype=np.float64)
    diameter = (f / f_number) * f / (focus_m - f) * np.abs(depth - focus_m) / depth
    return diameter / pitch / 4.0


def blur_levels(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blur widths ``sigma`` (N,) px shared between neighbouring levels: the levels (K,) px
    (0, then ``FIRST_LEVEL_PX`` growing by ``LEVEL_RATIO``), each sample's lower level (N,)
    and its weight on the level above (N,), chosen so that the two levels' mixture has the
    variance ``sigma**2``."""
    sigma = np.asarray(sigma, dtype=np.float64)
    top = max(float(sigma.max(initial=0.0)), FIRST_LEVEL_PX)
    count = int(np.ceil(np.log(top / FIRST_LEVEL_PX) / np.log(LEVEL_RATIO) + 1e-9)) + 1
    levels = np.r_[0.0, FIRST_LEVEL_PX * LEVEL_RATIO ** np.arange(count)]
    lower = np.clip(np.searchsorted(levels, sigma, side="right") - 1, 0, len(levels) - 2)
    var_lo, var_hi = levels[lower] ** 2, levels[lower + 1] ** 2
    upper = np.clip((sigma**2 - var_lo) / (var_hi - var_lo), 0.0, 1.0)
    return levels, lower, upper


def blur_by_depth(pixel: np.ndarray, values: np.ndarray, defocus_px: np.ndarray,
                  shape: tuple[int, int], psf_sigma: np.ndarray) -> np.ndarray:
    """Pixel radiance (height, width, 3) from samples at flat pixel indices ``pixel`` (N,)
    carrying ``values`` (N, 3) (radiance times their share of the pixel), each spread by the
    lens's PSF ``psf_sigma`` (3,) px widened in quadrature by its own defocus ``defocus_px``
    (N,) px. The samples are split between blur levels (:func:`blur_levels`) and each level's
    image goes through :func:`blur` at its width; energy is kept."""
    levels, lower, upper = blur_levels(defocus_px)
    size = shape[0] * shape[1]
    split = bool(upper.any())  # else every sample sits wholly on its lower level
    out: np.ndarray | None = None
    for k, level in enumerate(levels):
        if split:
            share = np.where(lower == k, 1.0 - upper, 0.0) + np.where(lower + 1 == k, upper, 0.0)
            on = np.nonzero(share > 0)[0]
            weights = values[on] * share[on, None]
        else:
            on = np.nonzero(lower == k)[0]
            weights = values if len(on) == len(values) else values[on]
        if len(on) == 0:
            continue
        where = pixel if len(on) == len(pixel) else pixel[on]
        image = np.stack([np.bincount(where, weights=weights[:, c], minlength=size)
                          for c in range(3)], axis=1)
        blurred = blur(image.reshape(*shape, 3), np.sqrt(np.asarray(psf_sigma) ** 2 + level**2))
        if out is None:
            out = blurred
        else:
            out += blurred
    return np.zeros((*shape, 3)) if out is None else out
