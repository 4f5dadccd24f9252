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
    """A point with no blur lands in one photosite: flagged unresolved, its covariance a
    pixel's uniform 1/12 px^2 at least, and no more than the fit adds where it is not
    degenerate: its z-scores spread near 1 (0.31 when the degenerate fit's 17 px^2 was
    kept)."""
    images, truth = _spots(200, 0.0, 2000.0, 0.5, seed=5)
    uv, cov, fit = _fit_all(images)
    assert fit.unresolved.mean() > 0.95 and (fit.width < UNRESOLVED_PX).mean() > 0.95
    assert (cov[:, 0, 0] >= 1 / 12).all() and (cov[:, 1, 1] >= 1 / 12).all()
    assert (cov[:, 0, 0] <= 2 / 12 + 1e-12).all()
    z = _z(uv - truth, cov)
    assert 0.8 < z.std() < 1.2, z.std()


def test_the_models_jacobian_is_its_derivative_for_one_width_and_a_mosaics_three() -> None:
    """The model's analytic Jacobian against central differences of its values, for every
    parameter: centre, energy, background, flat top and the width of each colour."""
    from calibration.spot_fit import HALF, WIDTHS_AT, _model

    rng = np.random.default_rng(7)
    size = 2 * HALF + 1
    xs = (10 + np.arange(size))[None].astype(float).repeat(4, axis=0)
    ys = (20 + np.arange(size))[None].astype(float).repeat(4, axis=0)
    for widths in (1, 3):
        p = np.c_[13 + rng.uniform(-0.5, 0.5, 4), 23 + rng.uniform(-0.5, 0.5, 4),
                  rng.uniform(500, 2000, 4), rng.uniform(1, 3, 4),
                  np.log(rng.uniform(0.1, 1.0, 4)),
                  np.log(rng.uniform(0.3, 1.2, (4, widths)))]
        colour = (np.arange(size * size)[None] + np.arange(4)[:, None]) % widths
        _, jac = _model(p, xs, ys, colour, widths)
        assert jac.shape == (4, size * size, WIDTHS_AT + widths)
        for i in range(p.shape[1]):
            h = 1e-6 * max(1.0, abs(p[:, i]).max())
            up, down = p.copy(), p.copy()
            up[:, i] += h
            down[:, i] -= h
            numeric = (_model(up, xs, ys, colour, widths)[0]
                       - _model(down, xs, ys, colour, widths)[0]) / (2 * h)
            np.testing.assert_allclose(jac[:, :, i], numeric, rtol=1e-5,
                                       atol=1e-6 * np.abs(numeric).max() + 1e-9)


def test_a_mosaics_spot_is_placed_and_its_colours_widths_fitted_each() -> None:
    """A Bayer mosaic (R G / G B) of a spot whose colours the lens blurs to 0.8, 0.6 and
    0.45 px: the centre within its sigmas, and the spread that of the widths' geometric mean
    (with a flat top near zero; 0.14% off measured), not of one width for all."""
    rng = np.random.default_rng(8)
    sigmas = np.array([0.8, 0.6, 0.45])
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    channel = np.where(rows % 2 == 0, np.where(cols % 2 == 0, 0, 1),
                       np.where(cols % 2 == 0, 1, 2))
    images, truth = [], []
    for _ in range(150):
        uv = SIZE // 2 + rng.uniform(-0.5, 0.5, 2)
        img = np.zeros((SIZE, SIZE, 3))
        add_point(img, uv, np.full(3, 3000.0), sigmas)
        clean = np.take_along_axis(img, channel[..., None], axis=2)[..., 0] + 2.0
        variance = 0.25 * (1.0 + clean)
        images.append((clean + rng.normal(size=clean.shape) * np.sqrt(variance), variance,
                       np.ones_like(clean, bool)))
        truth.append(uv)
    strip = np.concatenate([i[0] for i in images], axis=1)
    var = np.concatenate([i[1] for i in images], axis=1)
    mosaic = np.tile(channel, (1, len(images)))
    peaks = np.array([[SIZE // 2, SIZE // 2 + k * SIZE] for k in range(len(images))])
    fit = fit_spots(strip, var, np.ones_like(strip, bool), peaks, channel=mosaic)
    uv = fit.uv - np.c_[np.arange(len(images)) * SIZE, np.zeros(len(images))]
    z = _z(uv - np.array(truth), fit.cov)
    assert 0.8 < z.std() < 1.2 and abs(z.mean()) < 4 / np.sqrt(len(z)), (z.std(), z.mean())
    mean_width = np.exp(np.log(sigmas).mean())
    assert abs(np.median(fit.width) / mean_width - 1) < 0.015, (np.median(fit.width), mean_width)


def test_a_spot_whose_noise_is_understated_gets_sigmas_from_its_misfit() -> None:
    """Noise three times what the variance says: the reduced chi-square near 9, and the
    covariance scaled by it, so the z-scores keep a spread near one."""
    images, truth = _spots(200, 0.6, 2000.0, 1.5, seed=9)
    stated = [(noisy, variance / 9.0, usable) for noisy, variance, usable in images]
    uv, cov, fit = _fit_all(stated)
    assert 8.0 < np.median(fit.chi2) < 10.0, np.median(fit.chi2)  # 9.1 measured
    z = _z(uv - truth, cov)
    assert 0.8 < z.std() < 1.2, z.std()


def test_a_spot_at_the_images_edge_and_no_spot_at_all() -> None:
    """Spots next to the bottom right corner and on the top left one are fitted in windows
    shifted inward, where they are; no peaks give empty results of the documented shapes."""
    rng = np.random.default_rng(10)
    h, w = 20, 21
    uv = np.array([w - 1.3, h - 1.2])
    img = np.zeros((h, w, 3))
    add_point(img, uv, np.full(3, 3000.0), np.full(3, 0.5))
    clean = img[..., 0] + 2.0
    variance = 0.25 * (1.0 + clean)
    noisy = clean + rng.normal(size=clean.shape) * np.sqrt(variance)
    fit = fit_spots(noisy, variance, np.ones_like(noisy, bool), np.array([[h - 1, w - 1]]))
    err = fit.uv[0] - uv
    assert np.all(np.abs(err) < 4 * np.sqrt(np.diag(fit.cov[0]))), (err, fit.cov[0])
    assert np.all(np.abs(err) < 0.1)
    corner = np.array([0.3, 0.2])  # and one on the top left corner's photosite
    img = np.zeros((h, w, 3))
    add_point(img, corner, np.full(3, 3000.0), np.full(3, 0.5))
    clean = img[..., 0] + 2.0
    noisy = clean + rng.normal(size=clean.shape) * np.sqrt(0.25 * (1.0 + clean))
    fit = fit_spots(noisy, 0.25 * (1.0 + clean), np.ones_like(noisy, bool),
                    np.array([[0, 0]]))
    assert np.all(np.abs(fit.uv[0] - corner) < 0.1), fit.uv[0]
    none = fit_spots(noisy, variance, np.ones_like(noisy, bool), np.zeros((0, 2), int))
    assert none.uv.shape == (0, 2) and none.cov.shape == (0, 2, 2)
    assert none.width.shape == none.energy.shape == none.chi2.shape == (0,)
    assert none.clipped.shape == none.unresolved.shape == (0,)
    assert none.clipped.dtype == none.unresolved.dtype == bool
