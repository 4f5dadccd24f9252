"""The highlight finder on chrome-sphere highlights it did not render: each pixel's value is
the mean of 96 x 96 rays over its area, traced from a pinhole to a mirror sphere and on to a
disc-shaped LED emitter (no splat, no Gaussian spot, nothing of ``sim.render``). The true
mirror point is where the emitter's centre reflects (the law of reflection solved apart)."""

from __future__ import annotations

import numpy as np
from scipy import optimize

from calibration.highlights import find_highlights
from sim.optics import add_point, diffraction_sigma_px

FOCAL, SPHERE_R, SS, HALF = 2200.0, 0.0125, 96, 7
TRACED = 2  # half size (px) of the block of pixels whose rays are traced: the emitter's image
PAD = 40  # px of background around the traced window, so the image is mostly background
GAIN = 300.0  # the default emitter's radiance over the diffuse background's
NOISE = 0.05  # of the background, per pixel: the spot fit's sigma about 0.005 px


def _mirror_point(centre: np.ndarray, light: np.ndarray) -> np.ndarray:
    """The point (3,) of the sphere at ``centre`` where a ray from the pinhole (the origin)
    reflects towards ``light``: the normal there halves the angle between the two directions.
    Solved as a root in the two angles of the normal."""
    def normal(a: np.ndarray) -> np.ndarray:
        return np.array([np.sin(a[0]) * np.cos(a[1]), np.sin(a[0]) * np.sin(a[1]), np.cos(a[0])])

    def residual(a: np.ndarray) -> np.ndarray:
        n = normal(a)
        p = centre + SPHERE_R * n
        half = -p / np.linalg.norm(p) + (light - p) / np.linalg.norm(light - p)
        off = np.cross(half / np.linalg.norm(half), n)
        return off[:2] if abs(n[2]) < 0.9 else off[1:]

    guess = -centre / np.linalg.norm(centre) + (light - centre) / np.linalg.norm(light - centre)
    guess /= np.linalg.norm(guess)
    a0 = np.array([np.arccos(guess[2]), np.arctan2(guess[1], guess[0])])
    sol = optimize.least_squares(residual, a0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return centre + SPHERE_R * normal(sol.x)


def _traced(centre: np.ndarray, light: np.ndarray, emitter_r: float, corner: np.ndarray,
            psf_sigma: np.ndarray) -> np.ndarray:
    """The share (2 HALF + 1, 2 HALF + 1, 3) of each pixel's SS x SS rays that reach the
    emitter disc (facing the sphere, radius ``emitter_r``) by way of the mirror, in the window
    whose first pixel is ``corner`` (u, v), rays traced over its central (2 TRACED + 1)^2
    pixels; each ray that does is a point of the optical image, spread by the lens's PSF
    ``psf_sigma`` (3,) px before the pixels integrate it."""
    n, first = 2 * HALF + 1, HALF - TRACED
    sub = (np.arange(SS) + 0.5) / SS - 0.5
    block = first + np.arange(2 * TRACED + 1)[:, None] + sub[None, :]
    u, v = corner[0] + block, corner[1] + block
    uu, vv = np.meshgrid(u.ravel(), v.ravel())
    d = np.stack([uu / FOCAL, vv / FOCAL, np.ones_like(uu)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ centre
    disc = b**2 - centre @ centre + SPHERE_R**2
    hit = disc > 0
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    p = t[..., None] * d
    nrm = (p - centre) / SPHERE_R
    r = d - 2 * np.sum(d * nrm, axis=-1, keepdims=True) * nrm
    axis = (light - centre) / np.linalg.norm(light - centre)
    to_light = light - p
    along = np.sum(r * axis, axis=-1)
    s = np.sum(to_light * axis, axis=-1) / np.where(along > 0, along, np.inf)
    miss = to_light - s[..., None] * r  # where the ray crosses the emitter's plane, from its centre
    inside = hit & (along > 0) & (np.linalg.norm(miss, axis=-1) < emitter_r)
    x, y = uu[inside] - corner[0], vv[inside] - corner[1]
    image = np.zeros((n, n, 3))
    if not psf_sigma.any():
        np.add.at(image, (np.floor(y + 0.5).astype(int), np.floor(x + 0.5).astype(int)),
                  1.0 / SS**2)
        return image
    for point in zip(x, y, strict=True):
        add_point(image, np.array(point), np.full(3, 1.0 / SS**2), psf_sigma)
    return image


def _errors(emitter_r: float, psf: bool, draws: int = 40):
    """Found minus true mirror point (draws, 2) px, the fits' covariances and flags, for a
    sphere 0.6 m away at random sub-pixel placements and an LED 0.8 m from it."""
    rng = np.random.default_rng(11)
    sigma = diffraction_sigma_px(8.0, 4.3, np.array([600.0, 530.0, 460.0])) if psf \
        else np.zeros(3)
    err, cov, unresolved = [], [], []
    for _ in range(draws):
        centre = np.array([*rng.uniform(-0.01, 0.01, 2), 0.6])
        light = centre + 0.8 * np.array([0.5, -0.6, -0.62]) / np.linalg.norm([0.5, -0.6, -0.62])
        truth_p = _mirror_point(centre, light)
        truth = FOCAL * truth_p[:2] / truth_p[2]
        corner = np.floor(truth + 0.5) - HALF
        # One radiant intensity whatever the emitter's size: its radiance goes as 1 / r^2.
        traced = _traced(centre, light, emitter_r, corner, sigma)
        image = np.pad(GAIN * (0.004 / emitter_r) ** 2 * traced, ((PAD, PAD), (PAD, PAD), (0, 0)))
        corner = corner - PAD
        image += 1.0 + rng.normal(0.0, NOISE, image.shape)
        shape = image.shape[:2]
        # On a raw mosaic each photosite has its channel's blur; without a lens the channels
        # are alike and their mean is used.
        cfa = [[0, 1], [1, 2]] if psf else None
        found = find_highlights(image, np.zeros(shape), contrast=3.0, cfa_2x2=cfa,
                                sigma=np.full(shape, NOISE if psf else NOISE / np.sqrt(3)))
        assert len(found.uv) == 1
        err.append(found.uv[0] + corner - truth)
        cov.append(found.cov[0])
        unresolved.append(found.unresolved[0])
    return np.array(err), np.array(cov), np.array(unresolved)


def test_the_ray_traced_reference_reflects_where_the_law_of_reflection_says() -> None:
    """A tiny emitter's traced spot sits on the solved mirror point (to the rays' spacing)."""
    centre, light = np.array([0.003, -0.002, 0.6]), np.array([0.35, -0.4, 0.2])
    p = _mirror_point(centre, light)
    truth = FOCAL * p[:2] / p[2]
    corner = np.floor(truth + 0.5) - HALF
    value = _traced(centre, light, 0.03, corner, np.zeros(3))[..., 0]
    yy, xx = np.mgrid[: value.shape[0], : value.shape[1]]
    centroid = np.array([(value * xx).sum(), (value * yy).sum()]) / value.sum() + corner
    np.testing.assert_allclose(centroid, truth, atol=0.02)


def _coverage(err: np.ndarray, cov: np.ndarray) -> float:
    """The share of the error components within 3 of their standard deviations."""
    z = np.concatenate([err[:, 0] / np.sqrt(cov[:, 0, 0]), err[:, 1] / np.sqrt(cov[:, 1, 1])])
    return float(np.mean(np.abs(z) < 3))


def test_a_highlight_through_the_lens_is_found_with_sigmas_the_size_of_its_errors() -> None:
    """The default scene's 4 mm emitter, through the lens at f/8 (its image a tenth of a pixel
    across, spread over photosites by diffraction, each colour to its own width), on a raw
    mosaic: resolved, within 0.05 px RMS at this noise, and the errors in their sigmas of
    RMS 0.7-1.5 (1.15 measured; 1.29 before the spot model had a flat top)."""
    err, cov, unresolved = _errors(0.004, psf=True)
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert not unresolved.any()
    z = np.concatenate([err[:, 0] / np.sqrt(cov[:, 0, 0]), err[:, 1] / np.sqrt(cov[:, 1, 1])])
    assert 0.7 < np.sqrt(np.mean(z**2)) < 1.5
    assert _coverage(err, cov) >= 0.95


def test_a_large_emitters_highlight_is_found_within_a_tenth_of_a_pixel_without_a_lens() -> None:
    """Diffused 50 and 70 mm emitters with pixel area alone (no PSF): their mirror images,
    1.4 and 2 px across, are placed within 0.1 px RMS (0.046 and 0.016 measured). The 70 mm
    one's sigmas cover its errors. The 50 mm one's do not (0.046 px against 0.013 px, 64%
    within 3 sigma): a sharp disc about a pixel across is not the model's square flat top,
    and the misfit moves the centre with the sub-pixel position. Through the default lens's
    blur the difference washes out (the test above)."""
    err, _, _ = _errors(0.025, psf=False)
    assert np.sqrt(np.mean(err**2)) < 0.1
    err, cov, _ = _errors(0.035, psf=False)
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert _coverage(err, cov) >= 0.97


def test_a_highlight_inside_one_photosite_is_flagged_and_its_sigma_covers_the_error() -> None:
    """The default 4 mm emitter without a lens's blur: its mirror image (0.1 px) carries no
    sub-pixel position. The fit says so (unresolved) and its sigma covers the error."""
    err, cov, unresolved = _errors(0.004, psf=False)
    assert unresolved.mean() >= 0.95
    assert np.sqrt(np.mean(err**2)) > 0.15  # the pixel's own spread, not found better
    assert _coverage(err, cov) >= 0.97
