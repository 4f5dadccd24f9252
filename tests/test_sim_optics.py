"""The simulated lens and pixel against closed forms: a point's energy and centroid at any
sub-pixel position, a blurred edge's profile, diffraction's width."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from sim.optics import (
    add_point,
    blur,
    blur_by_depth,
    blur_levels,
    defocus_sigma_px,
    diffraction_sigma_px,
    pixel_weights,
)


def _moments(image: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Total, centroid (x, y) and variance (x, y) of a 2-D image."""
    yy, xx = np.mgrid[: image.shape[0], : image.shape[1]]
    total = image.sum()
    mean = np.array([(image * xx).sum(), (image * yy).sum()]) / total
    var = np.array([(image * (xx - mean[0]) ** 2).sum(), (image * (yy - mean[1]) ** 2).sum()])
    return total, mean, var / total


def _variance_ripple(sigma: np.ndarray) -> np.ndarray:
    """Bound on how far a pixel-integrated Gaussian's variance strays from sigma^2 + 1/12 with
    its sub-pixel position: the first Poisson-summation term, 2 G(2 pi) |(G S)''(2 pi)| / G(2 pi)
    for G the Gaussian's and S the pixel's (sinc) transform, 2 exp(-2 pi^2 sigma^2)
    (2 sigma^2 + 1 / (2 pi^2))."""
    return 2 * np.exp(-2 * np.pi**2 * sigma**2) * (2 * sigma**2 + 1 / (2 * np.pi**2))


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


def test_defocus_is_the_circle_of_confusion_of_a_thin_lens() -> None:
    """Against the lens equation: a point at depth s focuses at v = 1 / (1/f - 1/s); the cone
    from the aperture (diameter f / N) to v crosses the sensor, at v_f, in a disc of diameter
    A |v_f - v| / v; a uniform disc's standard deviation per axis is a quarter of that."""
    focal_px, pitch_um, n, focus = 2200.0, 4.3, 8.0, 0.6
    f = focal_px * pitch_um * 1e-6
    depth = np.array([0.3, 0.45, 0.6, 0.75, 2.0])
    v, v_f = 1 / (1 / f - 1 / depth), 1 / (1 / f - 1 / focus)
    diameter_px = (f / n) * np.abs(v_f - v) / v / (pitch_um * 1e-6)
    sigma = defocus_sigma_px(depth, focus, focal_px, n, pitch_um)
    np.testing.assert_allclose(sigma, diameter_px / 4, rtol=1e-9, atol=1e-12)
    assert sigma[2] == 0.0 and sigma[0] > sigma[1] > 0  # nearer is blurrier at equal steps
    # Halving the f-number doubles the blur.
    np.testing.assert_allclose(defocus_sigma_px(depth, focus, focal_px, n / 2, pitch_um),
                               2 * sigma)


@pytest.mark.parametrize("defocus", [0.0, 0.1, 0.125, 0.3, 0.77, 1.9, 3.4])
def test_a_sample_spreads_by_its_own_defocus_with_its_energy(defocus: float) -> None:
    """One sample through the PSF and its defocus: the energy it carried, centred on its
    pixel, and a spread that exceeds the in-focus one by the defocus variance (exactly so in
    the two neighbouring levels' mixture; the kernels sampled at whole pixels are Gaussian to
    within 0.008 px^2 of variance, a 0.4 px kernel's aliasing)."""
    shape, psf = (64, 64), np.array([0.5, 0.44, 0.38])
    pixel = np.array([32 * 64 + 31])
    values = np.array([[1.0, 2.0, 3.0]])
    sharp = blur_by_depth(pixel, values, np.zeros(1), shape, psf)
    blurred = blur_by_depth(pixel, values, np.array([defocus]), shape, psf)
    for c in range(3):
        total, mean, var = _moments(blurred[..., c])
        _, _, var0 = _moments(sharp[..., c])
        assert total == pytest.approx(values[0, c], rel=1e-12)
        np.testing.assert_allclose(mean, [31, 32], atol=1e-9)
        np.testing.assert_allclose(var - var0, defocus**2, rtol=2e-3, atol=8e-3)
    levels, lower, upper = blur_levels(np.array([defocus]))
    mixture = (1 - upper) * levels[lower] ** 2 + upper * levels[lower + 1] ** 2
    np.testing.assert_allclose(mixture, defocus**2, rtol=1e-12, atol=1e-15)


def test_samples_at_different_depths_blur_apart_and_keep_the_image_total() -> None:
    """Two samples at one pixel, one in focus and one 2 px out: the sum of each alone."""
    shape, psf = (40, 40), np.full(3, 0.4)
    pixel = np.array([20 * 40 + 20, 20 * 40 + 20])
    values = np.array([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    both = blur_by_depth(pixel, values, np.array([0.0, 2.0]), shape, psf)
    apart = sum(blur_by_depth(pixel[k:k + 1], values[k:k + 1], np.array([d]), shape, psf)
                for k, d in enumerate((0.0, 2.0)))
    np.testing.assert_allclose(both, apart, atol=1e-12)
    np.testing.assert_allclose(both.sum(axis=(0, 1)), [3.0, 3.0, 3.0], rtol=1e-12)


def test_a_highlight_out_of_focus_widens_by_its_depths_defocus() -> None:
    """The default scene, LED 8's highlight on sphere 1 with the lens focused at 0.35 m: the
    same energy as in focus, the same centre, and a spread wider by the circle of confusion
    of the mirror point's depth; the plate and object images keep their total."""
    from reconstruct.camera import transform
    from rig.configfile import load_config
    from sim.render import SceneRenderer, specular_points
    from sim.scene import build_scene
    from sim.scene_config import SceneConfig
    from tests.conftest import CONFIGS

    config = load_config(CONFIGS / "scene" / "default.toml", SceneConfig)
    out = {}
    for focus in (None, 0.35):
        images = []
        for reflectance in (0.9, 0.0):  # the highlight alone is the difference
            sc = build_scene(config.model_copy(update={
                "camera": config.camera.model_copy(update={"focus_distance_m": focus}),
                "spheres": [s.model_copy(update={"reflectance": reflectance})
                            for s in config.spheres]}))
            with SceneRenderer(sc) as renderer:
                images.append(renderer.unit_image(30.0, 7).astype(np.float64))
                view = renderer.view(30.0)
        centres = transform(view.poses[0], sc.sphere_centres)
        points, _ = specular_points(centres, sc.sphere_radii, sc.led_positions[7], sc.eye)
        local = transform(sc.cam_from_world, points)[1]
        uv = sc.camera.project(local[None])[0]
        u, v = np.floor(uv + 0.5).astype(int)
        window = (images[0] - images[1])[v - 9:v + 10, u - 9:u + 10]
        out[focus] = window, sc.defocus_px(local[2:3]), images[1]
        psf = sc.psf_sigma_px
    (sharp, none, whole), (soft, defocus, whole_soft) = out[None], out[0.35]
    assert none is None and 0.5 < defocus[0] < 2.0
    for c in range(3):
        total, mean, var = _moments(soft[..., c])
        total0, mean0, var0 = _moments(sharp[..., c])
        assert total == pytest.approx(total0, rel=1e-6)
        # Within both spots' ripples (centroid and variance) with their sub-pixel position.
        wide = np.hypot(psf[c], defocus[0])
        ripple = (np.exp(-2 * np.pi**2 * psf[c] ** 2) + np.exp(-2 * np.pi**2 * wide**2)) / np.pi
        np.testing.assert_allclose(mean, mean0, atol=1.05 * ripple)
        np.testing.assert_allclose(var - var0, defocus[0] ** 2,
                                   atol=_variance_ripple(psf[c]) + _variance_ripple(wide))
    margin = (slice(40, -40), slice(40, -40))
    np.testing.assert_allclose(whole_soft[margin].sum(axis=(0, 1)),
                               whole[margin].sum(axis=(0, 1)), rtol=2e-3)


@pytest.mark.parametrize("corner", [(0, 0), (30, 50), (57, 94)])
def test_the_blur_of_a_patch_is_the_whole_frames_to_the_last_bit(corner) -> None:
    """Only the rectangle around the nonzero pixels is convolved: at the frame's edge (its
    border repeats), inside it (zeros around), and with one channel left sharp, the result is
    the whole frame's separable convolution exactly, zero beyond the kernels' reach."""
    from scipy import ndimage

    from sim.optics import psf_kernel

    rng = np.random.default_rng(3)
    image = np.zeros((64, 100, 3))
    y, x = corner
    image[y:y + 7, x:x + 6] = rng.uniform(0.0, 1.0, (min(7, 64 - y), min(6, 100 - x), 3))
    for sigma in (np.array([0.47, 0.41, 2.3]), np.array([0.8, 0.0, 0.36])):
        want = np.empty_like(image)
        for c in range(3):
            if sigma[c] == 0:
                want[..., c] = image[..., c]
                continue
            k = psf_kernel(float(sigma[c]))
            want[..., c] = ndimage.convolve1d(ndimage.convolve1d(
                image[..., c], k, axis=0, mode="nearest"), k, axis=1, mode="nearest")
        got = blur(image, sigma)
        assert np.array_equal(got, want)
        assert np.count_nonzero(got) > np.count_nonzero(image)
    assert not blur(np.zeros((8, 9, 3)), np.ones(3)).any()
