"""The highlight's spot model fit against spots of known centre: unbiased, and its standard
deviations the size of its errors (z-scores of unit spread), for sharp, clipped and
unresolved spots."""

from __future__ import annotations

import numpy as np

from calibration.spot_fit import UNRESOLVED_PX, fit_spots
from sim.optics import add_point

SIZE = 15


def _spots(count: int, sigma_px: float, energy: float, noise: float, seed: int,
           clip: float | None = None) -> tuple[list, np.ndarray]:
    """``count`` images (SIZE, SIZE) of a point at a random sub-pixel position near the
    middle through a Gaussian PSF, on a background of 2, with Gaussian noise of ``noise``
    (photon-like: grows with the signal); values above ``clip`` saturated."""
    rng = np.random.default_rng(seed)
    images, truth = [], []
    for _ in range(count):
        uv = SIZE // 2 + rng.uniform(-0.5, 0.5, 2)
        img = np.zeros((SIZE, SIZE, 3))
        add_point(img, uv, np.full(3, energy), np.full(3, sigma_px))
        clean = img[..., 0] + 2.0
        variance = noise**2 * (1.0 + clean)
        noisy = clean + rng.normal(size=clean.shape) * np.sqrt(variance)
        usable = np.ones_like(noisy, bool)
        if clip is not None:
            usable = clean < clip
            noisy = np.where(usable, noisy, clip)
        images.append((noisy, variance, usable))
        truth.append(uv)
    return images, np.array(truth)


def _fit_all(images: list) -> tuple[np.ndarray, np.ndarray, object]:
    """Every image's spot fitted in one call (the images side by side in one strip)."""
    strip = np.concatenate([i[0] for i in images], axis=1)
    var = np.concatenate([i[1] for i in images], axis=1)
    usable = np.concatenate([i[2] for i in images], axis=1)
    peaks = np.array([[SIZE // 2, SIZE // 2 + k * SIZE] for k in range(len(images))])
    fit = fit_spots(strip, var, usable, peaks)
    offsets = np.c_[np.arange(len(images)) * SIZE, np.zeros(len(images))]
    return fit.uv - offsets, fit.cov, fit


def _z(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.concatenate([err[:, 0] / np.sqrt(cov[:, 0, 0]), err[:, 1] / np.sqrt(cov[:, 1, 1])])


def test_a_lens_blurred_spot_is_found_where_it_is_with_honest_sigmas() -> None:
    """At the simulated lens's 0.45 px, 300 spots: z-scores of spread 0.85-1.15, mean within
    4 standard errors of zero, width within 2%; errors a few hundredths of a pixel."""
    images, truth = _spots(300, 0.45, 2000.0, 0.5, seed=3)
    uv, cov, fit = _fit_all(images)
    z = _z(uv - truth, cov)
    assert 0.85 < z.std() < 1.15, z.std()
    assert abs(z.mean()) < 4 / np.sqrt(len(z))
    assert abs(np.median(fit.width) / 0.45 - 1) < 0.02
    assert np.sqrt(np.mean((uv - truth) ** 2)) < 0.05
    assert not fit.unresolved.any() and not fit.clipped.any()
    assert np.allclose(np.median(fit.energy), 2000.0, rtol=0.01)


def test_a_clipped_spot_is_placed_by_its_wings_with_a_wider_sigma() -> None:
    """The same spots with their brightest photosites saturated: flagged, still unbiased and
    covered by their sigmas, which are wider than the unclipped spots'."""
    images, truth = _spots(200, 0.6, 2000.0, 0.5, seed=4, clip=300.0)
    uv, cov, fit = _fit_all(images)
    sharp_images, _ = _spots(200, 0.6, 2000.0, 0.5, seed=4)
    _, sharp_cov, _ = _fit_all(sharp_images)
    z = _z(uv - truth, cov)
    assert fit.clipped.all()
    assert 0.8 < z.std() < 1.2 and abs(z.mean()) < 4 / np.sqrt(len(z)), (z.std(), z.mean())
    assert np.median(cov[:, 0, 0]) > 1.3 * np.median(sharp_cov[:, 0, 0])  # 1.46 measured


def test_a_spot_inside_one_photosite_is_flagged_and_not_trusted_beyond_the_pixel() -> None:
    """A point with no blur lands in one photosite: flagged unresolved, its covariance at
    least a pixel's uniform 1/12 px^2, which covers its error (z spread at most 1.2)."""
    images, truth = _spots(200, 0.0, 2000.0, 0.5, seed=5)
    uv, cov, fit = _fit_all(images)
    assert fit.unresolved.mean() > 0.95 and (fit.width < UNRESOLVED_PX).mean() > 0.95
    assert (cov[:, 0, 0] >= 1 / 12).all()
    assert _z(uv - truth, cov).std() < 1.2
