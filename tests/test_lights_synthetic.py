"""The light solve on highlights drawn from a known rig with known noise: LEDs found where
they are, with standard deviations that match the scatter of repeated solves."""

from __future__ import annotations

import numpy as np

from calibration.lights import HighlightObservation, _initial_light, calibrate_lights
from tests.light_rig import (
    DIST,
    LEDS,
    NOISE_PX,
    RADIUS,
    SPHERES,
    K,
    highlights,
    poses_of,
    world_camera,
)


def test_leds_are_found_where_they_are_with_standard_deviations_matching_their_scatter(
        ) -> None:
    cam_from_world = world_camera()
    poses = poses_of(cam_from_world)
    rng = np.random.default_rng(7)
    found, stds = [], []
    for _ in range(10):
        sol = calibrate_lights(highlights(poses, cam_from_world, rng), poses, cam_from_world,
                               K, DIST, RADIUS, len(SPHERES), set())
        found.append([sol.positions_world[light] for light in range(len(LEDS))])
        stds.append([sol.std_m[light] for light in range(len(LEDS))])
        assert abs(sol.rms_px / (NOISE_PX * np.sqrt(2)) - 1) < 0.3  # the noise is read back
    found, stds = np.array(found), np.array(stds)
    err = found - LEDS
    assert np.abs(err).max() < 0.003  # metres: the right place, a mirror the right way round
    z = err / stds
    assert np.abs(z).max() < 4.5
    spread = err.std(axis=0, ddof=1)  # 10 solves: the ratio within about 0.6..1.5 of 1
    ratio = stds.mean(axis=0) / spread
    assert 0.5 < np.median(ratio) < 2.0, ratio
    # Two-sided (measured 0.82): a covariance left unscaled (28x) or doubled (0.58) fails.
    assert 0.65 < np.sqrt((z**2).mean()) < 1.5


def test_highlights_with_their_own_sigmas_are_weighted_by_them() -> None:
    """Half the highlights 10x noisier than the rest (clipped or unresolved spots), each with
    its fit's variance: the solve weighs them by it. Over 10 solves the LEDs' errors are
    covered by their standard deviations (z RMS 0.65-1.5; 0.93 measured) and under 0.4 of a
    solve's that takes every highlight alike (2.4 mm against 15 mm), whose common sigma
    (0.33 px) is the noisy half's; with the variances the common sigma is its floor."""
    cam_from_world = world_camera()
    poses = poses_of(cam_from_world)
    rng = np.random.default_rng(11)
    z, err_weighted, err_alike, common = [], [], [], []
    for _ in range(10):
        obs = []
        for o in highlights(poses, cam_from_world, rng):
            noisy = rng.random() < 0.5
            extra = rng.normal(0.0, 0.5, 2) if noisy else np.zeros(2)
            variance = np.full(2, 0.5**2 if noisy else NOISE_PX**2)
            obs.append(HighlightObservation(o.view, o.light, o.uv + extra, variance))
        sol = calibrate_lights(obs, poses, cam_from_world, K, DIST, RADIUS, len(SPHERES), set())
        alike = calibrate_lights([HighlightObservation(o.view, o.light, o.uv) for o in obs],
                                 poses, cam_from_world, K, DIST, RADIUS, len(SPHERES), set())
        found = np.array([sol.positions_world[light] for light in range(len(LEDS))])
        std = np.array([sol.std_m[light] for light in range(len(LEDS))])
        z.append((found - LEDS) / std)
        err_weighted.append(np.linalg.norm(found - LEDS, axis=1))
        err_alike.append(np.linalg.norm(
            np.array([alike.positions_world[light] for light in range(len(LEDS))]) - LEDS,
            axis=1))
        common.append((sol.sigma_px, alike.sigma_px))
    assert 0.65 < np.sqrt(np.mean(np.square(z))) < 1.5, z
    assert np.mean(err_weighted) < 0.4 * np.mean(err_alike), (err_weighted, err_alike)
    assert np.median([c[0] for c in common]) < 0.02 < 0.2 < np.median([c[1] for c in common])


def test_pose_errors_shared_by_a_views_highlights_reach_the_led_covariance() -> None:
    """Each view's pose off by a draw of known standard deviations (0.01 deg, 0.2 mm), the
    highlights otherwise exact to 0.005 px: given those sigmas, the solve corrects the poses
    under them, its LED sigmas cover the errors over 10 solves (z RMS 0.5-1.5; 1.06
    measured) and its LEDs are far closer than a solve's that takes the poses as exact
    (0.35 mm against 17 mm)."""
    from calibration.lights import perturbed

    cam_from_world = world_camera()
    poses = poses_of(cam_from_world)
    rng = np.random.default_rng(5)
    std = np.r_[np.full(3, np.radians(0.01)), np.full(3, 2e-4)]
    z_with, err_with, err_without = [], [], []
    for _ in range(10):
        obs = [HighlightObservation(o.view, o.light, o.uv, np.full(2, 0.005**2))
               for o in highlights(poses, cam_from_world, rng, noise_px=0.005)]
        drawn = {view: perturbed(T, rng.normal(0.0, std)) for view, T in poses.items()}
        for pose_std, errs in (({view: std for view in poses}, err_with), (None, err_without)):
            sol = calibrate_lights(obs, drawn, cam_from_world, K, DIST, RADIUS, len(SPHERES),
                                   set(), pose_std=pose_std)
            err = np.array([sol.positions_world[light] - LEDS[light]
                            for light in range(len(LEDS))])
            errs.append(np.linalg.norm(err, axis=1))
            if pose_std is not None:
                z_with.append(err / np.array([sol.std_m[light] for light in range(len(LEDS))]))
    rms = np.sqrt(np.mean(np.square(z_with)))
    assert 0.5 < rms < 1.5, rms
    assert np.mean(err_with) < 0.2 * np.mean(err_without), (np.mean(err_with),
                                                              np.mean(err_without))


def test_the_solves_start_is_where_the_mirrored_rays_meet() -> None:
    """The light solve starts each LED where the camera rays, mirrored on their spheres,
    meet (least squares): for exact highlights that is the LED itself. A ray mirrored the
    wrong way round puts the start half a metre off, and a solve from there takes its
    chances."""
    cam_from_world = world_camera()
    poses = poses_of(cam_from_world)
    obs = highlights(poses, cam_from_world, np.random.default_rng(0), noise_px=0.0)
    sphere_of = np.tile(np.arange(len(SPHERES)), len(obs) // len(SPHERES))
    for light, led in enumerate(LEDS):
        mine = np.array([o.light == light for o in obs])
        start = _initial_light([o for o, m in zip(obs, mine, strict=True) if m],
                               sphere_of[mine], poses, K, DIST, SPHERES, RADIUS,
                               np.linalg.inv(cam_from_world))
        assert np.linalg.norm(start - led) < 1e-6, (light, start, led)
