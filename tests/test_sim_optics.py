"""The simulated lens and pixel against closed forms: a point's energy and centroid at any
sub-pixel position, a blurred edge's profile, diffraction's width."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from sim.optics import add_point, blur, diffraction_sigma_px, pixel_weights


def _moments(image: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Total, centroid (x, y) and variance (x, y) of a 2-D image."""
    yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
    total = image.sum()
    mean = np.array([(image * xx).sum(), (image * yy).sum()]) / total
    var = np.array([(image * (xx - mean[0]) ** 2).sum(), (image * (yy - mean[1]) ** 2).sum()])
    return total, mean, var / total


def test_diffraction_at_f8_on_a_20_mp_aps_c_pixel_is_about_half_a_pixel() -> None:
    sigma = diffraction_sigma_px(8.0, 4.3, np.array([600.0, 530.0, 460.0]))
    np.testing.assert_allclose(sigma, 0.42 * np.array([0.6, 0.53, 0.46]) * 8.0 / 4.3)
    assert sigma[0] > sigma[1] > sigma[2]  # red spreads most
    # The Airy pattern's first dark ring, 1.22 lambda N, lies at 2.9 of these sigmas.
    np.testing.assert_allclose(1.22 * 0.53 * 8.0 / 4.3 / sigma[1], 2.905, rtol=1e-3)


@pytest.mark.parametrize("sigma", [0.35, 0.6, 1.2])
def test_a_point_keeps_its_energy_and_centroid_at_any_sub_pixel_position(sigma: float) -> None:
    rng = np.random.default_rng(4)
    for uv in rng.uniform(20.0, 28.0, (40, 2)):
        image = np.zeros((48, 48, 3))
        add_point(image, uv, np.array([1.0, 2.0, 3.0]), np.full(3, sigma))
        for c, energy in enumerate((1.0, 2.0, 3.0)):
            total, mean, var = _moments(image[..., c])
            assert total == pytest.approx(energy, rel=1e-12)
            # The pixels' centroid is E[round(T)] for T ~ N(u, sigma^2): u plus a ripple of
            # amplitude exp(-2 pi^2 sigma^2) / pi (its first Fourier term).
            ripple = np.exp(-2 * np.pi**2 * sigma**2) / np.pi
            np.testing.assert_allclose(mean, uv, atol=1.05 * ripple + 1e-9)
            if sigma >= 0.6:  # the spread: the PSF's and the pixel's (Sheppard's 1/12)
                np.testing.assert_allclose(var, sigma**2 + 1 / 12, rtol=0.01)


def test_without_a_psf_a_point_falls_on_the_one_pixel_whose_square_holds_it() -> None:
    for u, pixel in ((10.49, 10), (10.51, 11), (9.5, 10), (3.0, 3)):
        first, weights = pixel_weights(u, 0.0)
        assert (first, weights.tolist()) == (pixel, [1.0])
    image = np.zeros((8, 8, 3))
    add_point(image, np.array([2.7, 5.2]), np.ones(3), np.zeros(3))
    assert image[5, 3].tolist() == [1.0, 1.0, 1.0] and image.sum() == 3.0


def test_a_point_near_the_border_loses_what_falls_off_the_sensor() -> None:
    image = np.zeros((16, 16, 3))
    add_point(image, np.array([-0.5, 8.0]), np.ones(3), np.full(3, 0.8))
    # Half of the PSF lies left of the first pixel's edge at -0.5.
    np.testing.assert_allclose(image[..., 0].sum(), 0.5, atol=1e-9)
    add_point(image, np.array([40.0, 8.0]), np.ones(3), np.full(3, 0.8))
    np.testing.assert_allclose(image[..., 0].sum(), 0.5, atol=1e-9)


def _pixel_edge(x: np.ndarray, edge: float, sigma: float) -> np.ndarray:
    """A step at ``edge`` seen through a Gaussian PSF and integrated over each pixel at
    ``x``: the mean of Phi((t - edge) / sigma) over [x - 1/2, x + 1/2]."""
    def antiderivative(z: np.ndarray) -> np.ndarray:  # of Phi: z Phi(z) + phi(z)
        return z * special.ndtr(z) + np.exp(-0.5 * z**2) / np.sqrt(2 * np.pi)

    return sigma * (antiderivative((x + 0.5 - edge) / sigma)
                    - antiderivative((x - 0.5 - edge) / sigma))


def test_a_blurred_edge_has_the_pixel_integrated_gaussian_profile() -> None:
    """Exact where the edge lies on a pixel boundary; elsewhere within what pixel-integrated
    samples leave unknown (where in its pixel the edge lies): 6.5% of the step at most for
    the default lens's 0.36-0.47 px, under half the error of leaving the PSF out."""
    sigma = np.array([0.4, 1.0, 2.0])
    x = np.arange(80)
    worst, without = np.zeros(3), np.zeros(3)
    for edge in np.linspace(39.5, 40.5, 21):
        image = np.zeros((20, 80, 3))
        image[:] = np.clip(x + 0.5 - edge, 0.0, 1.0)[None, :, None]  # as the renderer has it
        out = blur(image, sigma)
        for c in range(3):
            truth = _pixel_edge(x, edge, sigma[c])
            if edge in (39.5, 40.5):
                np.testing.assert_allclose(out[10, :, c], truth, atol=2e-3)
            worst[c] = max(worst[c], np.abs(out[10, :, c] - truth).max())
            without[c] = max(without[c], np.abs(image[10, :, c] - truth).max())
    assert worst[0] < 0.065 and np.all(worst < 0.5 * without), (worst, without)
    np.testing.assert_allclose(out[:, 10:70].sum(axis=(0, 1)), image[:, 10:70].sum(axis=(0, 1)),
                               rtol=1e-9)
    assert np.array_equal(blur(image, np.zeros(3)), image)


def test_a_rendered_highlight_lands_where_the_mirror_point_projects_with_its_energy() -> None:
    """The default scene at 30 deg, LED 8, sphere 1's highlight (in sight): through the lens
    and without it, the same energy; through it, centred on the mirror point's projection."""
    from reconstruct.camera import transform
    from rig.configfile import load_config
    from sim.render import SceneRenderer, specular_points
    from sim.scene import build_scene
    from sim.scene_config import SceneConfig
    from tests.conftest import CONFIGS

    config = load_config(CONFIGS / "scene" / "default.toml", SceneConfig)
    windows, scenes = {}, {}
    for psf in (True, False):
        scenes[psf] = sc = build_scene(config.model_copy(update={
            "render": config.render.model_copy(update={"psf": psf})}))
        with SceneRenderer(sc) as renderer:
            image = renderer.unit_image(30.0, 7)
            view = renderer.view(30.0)
        centres = transform(view.poses[0], sc.sphere_centres)
        points, _ = specular_points(centres, sc.sphere_radii, sc.led_positions[7], sc.eye)
        uv = sc.camera.project(transform(sc.cam_from_world, points))[1]
        u, v = np.floor(uv + 0.5).astype(int)
        windows[psf] = image[v - 6:v + 7, u - 6:u + 7].astype(np.float64), uv - [u - 6, v - 6]
    (on, at), (off, _) = windows[True], windows[False]
    sigma = scenes[True].psf_sigma_px
    assert not scenes[False].psf_sigma_px.any()
    for c in range(3):
        total, mean, _ = _moments(on[..., c])
        assert total == pytest.approx(off[..., c].sum(), rel=1e-4)
        # Within the sampling ripple of the lens's PSF alone (the reflection's own extent
        # only widens the spot and shrinks the ripple).
        ripple = np.exp(-2 * np.pi**2 * sigma[c] ** 2) / np.pi
        np.testing.assert_allclose(mean, at, atol=1.05 * ripple + 1e-3)
        assert sigma[c] > 0.3 and np.sort(on[..., c].ravel())[-4:].sum() < 0.98 * total
        # Without the PSF only the reflection's own extent (a tenth of a pixel) spreads it:
        # all but 1% on the pixels beside the point.
        assert np.sort(off[..., c].ravel())[-4:].sum() > 0.99 * off[..., c].sum()
