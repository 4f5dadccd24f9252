"""The light solve's parts on a known rig: the mirror point, pose corrections, the cost
function against finite differences, the common sigma, the spheres' start, and what the solve
reports (outliers, held-out views, lights it cannot place)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration.lights import (
    HighlightObservation,
    LightCost,
    PosePrior,
    _assign,
    _initial_centres,
    _initial_light,
    _perturbed_many,
    calibrate_lights,
    common_sigma,
    mirror_points,
    perturbed,
)
from calibration.projection import project
from rig.errors import LumirigError
from tests.ceres_costs import evaluate, numeric_jacobian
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


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_the_mirror_point_reflects_the_light_into_the_camera() -> None:
    """On the sphere, on its side facing the camera, with the normal bisecting the
    directions to the camera and to the light (the law of reflection), to 1e-9."""
    rng = np.random.default_rng(0)
    centres = np.c_[rng.uniform(-0.1, 0.1, (20, 2)), rng.uniform(0.4, 0.8, 20)]
    lights = rng.uniform(-0.6, 0.6, (20, 3)) + np.array([0.0, 0.0, 0.2])
    p = mirror_points(centres, RADIUS, lights)
    n = (p - centres) / RADIUS
    assert np.allclose(np.linalg.norm(p - centres, axis=1), RADIUS, atol=1e-12)
    assert ((n * -p).sum(axis=1) > 0).all()
    assert np.abs(_unit(_unit(lights - p) + _unit(-p)) - n).max() < 1e-9


def test_a_pose_correction_turns_in_the_camera_frame_and_moves_the_centre_in_the_object_frame(
        ) -> None:
    T = world_camera()
    w, dc = np.array([0.01, -0.02, 0.005]), np.array([0.001, 0.002, -0.003])
    moved = perturbed(T, np.r_[w, dc])
    assert np.allclose(moved[:3, :3], Rotation.from_rotvec(w).as_matrix() @ T[:3, :3])

    def centre(pose: np.ndarray) -> np.ndarray:
        return -pose[:3, :3].T @ pose[:3, 3]

    assert np.allclose(centre(moved), centre(T) + dc)
    assert np.allclose(moved[3], [0, 0, 0, 1])
    assert np.allclose(perturbed(T, np.zeros(6)), T)
    poses = np.stack([T, perturbed(T, np.r_[0.1, 0, 0, 0, 0, 0.01])])
    deltas = np.array([np.r_[w, dc], -np.r_[w, dc]])
    many = _perturbed_many(poses, deltas)
    for pose, delta, out in zip(poses, deltas, many, strict=True):
        assert np.allclose(out, perturbed(pose, delta))


THREE_SPHERES = np.array([[0.09, 0.09], [-0.09, -0.09], [0.1, -0.08]])


def _cost_setup(world: bool, spheres: np.ndarray = SPHERES):
    """A LightCost over LED 1's highlights in 3 views, two of them with pose corrections."""
    cw = world_camera()
    poses = poses_of(cw, 3)
    obs = [o for o in highlights(poses, cw, np.random.default_rng(1), spheres=spheres)
           if o.light == 1]
    sphere = np.tile(np.arange(len(spheres)), len(obs) // len(spheres))
    names = sorted(poses)
    view_of = np.array([{names[0]: 0, names[2]: 1}.get(o.view, -1) for o in obs])
    sigma = np.tile([0.1, 0.2], (len(obs), 1))
    cost = LightCost(np.stack([poses[o.view] for o in obs]), sphere,
                     np.stack([o.uv for o in obs]), len(spheres), RADIUS, cw, K, DIST, sigma,
                     view_of, 2, world)
    rng = np.random.default_rng(2)
    params = [LEDS[1] + rng.normal(0, 0.01, 3), *(s + rng.normal(0, 0.002, 2) for s in spheres),
              *(rng.normal(0, 1e-5, 6) for _ in range(2))]
    if world:
        params.append(rng.normal(0, 1e-5, 6))
    return cost, params, obs, sigma


@pytest.mark.parametrize("world, spheres", [(False, SPHERES), (True, SPHERES),
                                            (True, THREE_SPHERES)])
def test_the_light_costs_jacobian_matches_finite_differences(world: bool,
                                                             spheres: np.ndarray) -> None:
    """Every block: the LED, each sphere's centre, each view's pose correction and the world
    frame's, against central differences of the residuals. The corrections' rotations are
    differentiated at zero (exact to first order in them): they are drawn at 1e-5, the size
    of a calibrated pose's sigma. A highlight of another sphere or view has a derivative of
    exactly zero."""
    cost, params, _, _ = _cost_setup(world, spheres)
    n = len(spheres)
    res, jac = evaluate(cost, params)
    assert len(jac) == len(params) == 3 + n + world
    assert np.allclose(res, cost.residuals(params[0], params[1:1 + n], params[1 + n:3 + n],
                                           params[3 + n] if world else None))
    for block, J in enumerate(jac):
        numeric = numeric_jacobian(lambda p: evaluate(cost, p)[0], params, block)
        scale = max(1.0, float(np.abs(numeric).max()))
        assert np.abs(J - numeric).max() < 1e-4 * scale, block
        assert np.abs(numeric).max() > 0, block
        assert (J[numeric == 0] == 0).all(), block


def test_the_light_costs_residuals_are_pixel_errors_in_their_sigmas() -> None:
    """At the true LED and spheres with no corrections, the residuals are the highlights'
    noise divided by their per-axis sigma."""
    cost, _, obs, sigma = _cost_setup(False)
    cw = world_camera()
    poses = poses_of(cw, 3)
    exact = {(o.view, i % 2): o.uv for i, o in enumerate(
        o for o in highlights(poses, cw, np.random.default_rng(1), 0.0) if o.light == 1)}
    noise = np.stack([o.uv - exact[(o.view, i % 2)] for i, o in enumerate(obs)])
    res = cost.residuals(LEDS[1], list(SPHERES), [np.zeros(6), np.zeros(6)])
    assert np.allclose(res.reshape(-1, 2), -noise / sigma, atol=1e-6)


def test_a_pose_prior_is_the_correction_in_its_sigmas() -> None:
    prior = PosePrior(np.array([0.1, 0.2, 0.5, 1.0, 2.0, 0.0]))
    res, (jac,) = evaluate(prior, [np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.0])])
    assert np.allclose(res, [1.0, 0.5, 0.2, 0.1, 0.05, 0.0])
    assert np.allclose(np.diag(jac)[:5], [10, 5, 2, 1, 0.5]) and np.isfinite(jac).all()
    assert np.count_nonzero(jac - np.diag(np.diag(jac))) == 0


def test_the_common_sigma_is_what_the_spots_own_variances_leave_unexplained() -> None:
    """Residuals drawn with each spot's variance plus a shared 0.03 px read back 0.03 px
    (within the sampling error of 40 000 draws); residuals the spots explain give the floor,
    residuals a little beyond them the sigma that makes up the rest."""
    rng = np.random.default_rng(3)
    var = np.repeat(rng.uniform(0.0, 0.05, (20000, 1)) ** 2, 2, axis=1)
    r = rng.normal(0.0, np.sqrt(var + 0.03**2))
    s = common_sigma(r, var)
    assert s == pytest.approx(0.03, rel=0.05)
    assert np.mean(r**2 / (var + s**2)) == pytest.approx(1.0, abs=1e-6)
    assert common_sigma(rng.normal(0.0, 0.5 * np.sqrt(var)), var) == 1e-3
    # Residuals 1.2x their spots' sigma: between one and two times the spots' variance.
    r = rng.normal(0.0, 1.2 * np.sqrt(var))
    s = common_sigma(r, var)
    assert s > 0.005 and np.mean(r**2 / (var + s**2)) == pytest.approx(1.0, abs=1e-6)
    assert common_sigma(rng.normal(0.0, 0.2, (500, 2)), np.zeros((500, 2))) == pytest.approx(
        0.2, rel=0.1)


def test_the_spheres_start_where_the_highlight_rays_meet_their_plane() -> None:
    cw = world_camera()
    poses = poses_of(cw, 6)
    obs = highlights(poses, cw, np.random.default_rng(4))
    centres = _initial_centres(obs, poses, K, DIST, RADIUS, 2)
    # Each start within a radius of its sphere (highlights lie off the centres' image).
    order = np.argsort(centres[:, 0])
    assert np.abs(centres[order] - SPHERES[np.argsort(SPHERES[:, 0])]).max() < RADIUS
    with pytest.raises(LumirigError, match="2 chrome spheres found, 3 expected"):
        _initial_centres(obs, poses, K, DIST, RADIUS, 3)
    sphere_of = _assign(obs, poses, K, DIST, SPHERES, RADIUS)
    assert np.array_equal(sphere_of, np.tile([0, 1], len(obs) // 2))
    astray = HighlightObservation(obs[0].view, 0, obs[0].uv + np.array([200.0, 0.0]))
    assert _assign([astray], poses, K, DIST, SPHERES, RADIUS)[0] == -1
    # 1.5 image radii from a sphere's centre: a reflection beside it, not on it.
    T = poses[obs[0].view]
    c_cam = T[:3, :3] @ np.r_[SPHERES[0], RADIUS] + T[:3, 3]
    beside = project(c_cam[None], K, DIST)[0] + np.array([1.5 * K[0, 0] * RADIUS / c_cam[2], 0])
    assert _assign([HighlightObservation(obs[0].view, 0, beside)], poses, K, DIST, SPHERES,
                   RADIUS)[0] == -1
    # A stray first (a reflection on the object): the spheres are still where most rays meet.
    strays = [HighlightObservation(obs[0].view, 0, obs[0].uv + np.array([250.0, 120.0])),
              HighlightObservation(obs[3].view, 1, obs[3].uv + np.array([-180.0, 90.0]))]
    centres = _initial_centres(strays + obs, poses, K, DIST, RADIUS, 2)
    assert len(centres) == 2
    assert np.abs(centres[np.argsort(centres[:, 0])]
                  - SPHERES[np.argsort(SPHERES[:, 0])]).max() < RADIUS


def test_a_highlight_just_past_its_spheres_rim_is_kept_and_starts_its_light_finite() -> None:
    """A spot on the limb, its centre 1.1 image radii from the sphere's (noise on a grazing
    highlight): assigned to its sphere, and its ray, which misses the sphere, enters the
    light's start at the point nearest the sphere rather than as NaN (the solve's outlier
    cut judges it later)."""
    cw = world_camera()
    poses = poses_of(cw, 4)
    obs = [o for o in highlights(poses, cw, np.random.default_rng(14), 0.0) if o.light == 0]
    T = poses[obs[0].view]
    c_cam = T[:3, :3] @ np.r_[SPHERES[0], RADIUS] + T[:3, 3]
    centre_uv = project(c_cam[None], K, DIST)[0]
    image_r = K[0, 0] * RADIUS / c_cam[2]
    out = (obs[0].uv - centre_uv) / np.linalg.norm(obs[0].uv - centre_uv)
    rim = HighlightObservation(obs[0].view, 0, centre_uv + 1.1 * image_r * out)
    assert _assign([rim], poses, K, DIST, SPHERES, RADIUS)[0] == 0
    sphere_of = np.r_[0, np.tile([0, 1], len(obs) // 2)]
    start = _initial_light([rim, *obs], sphere_of, poses, K, DIST, SPHERES, RADIUS,
                           np.linalg.inv(cw))
    assert np.isfinite(start).all()


def _solve(obs, poses, cw, heldout=frozenset(), **kw):
    return calibrate_lights(obs, poses, cw, K, DIST, RADIUS, len(SPHERES), set(heldout), **kw)


def test_the_solve_reports_its_noise_drops_an_outlier_and_predicts_held_out_views() -> None:
    """8 views, 2 held out: the LEDs within four of their sigmas, the highlights' RMS and
    the common sigma those of their 0.05 px noise, a highlight 3 px off (60 sigma, on its
    sphere's image) dropped and counted, the held-out views predicted to their noise."""
    cw = world_camera()
    poses = poses_of(cw, 8)
    obs = highlights(poses, cw, np.random.default_rng(5))
    astray = 7
    obs[astray] = HighlightObservation(obs[astray].view, obs[astray].light,
                                       obs[astray].uv + np.array([3.0, 0.0]))
    # On no sphere (a reflection on the object): left out before the solve, not an outlier.
    obs.append(HighlightObservation(obs[0].view, 0, obs[0].uv + np.array([250.0, 120.0])))
    held = {"lights/a003", "lights/a006"}
    sol = _solve(obs, poses, cw, held)
    assert sol.outliers == 1
    per_view = len(SPHERES)
    fitted = [o for o in obs if o.view not in held]
    assert sol.observations == {light: 6 * per_view - (light == obs[astray].light)
                                for light in range(len(LEDS))}
    assert len(fitted) - 2 == sum(sol.observations.values())
    for light, led in enumerate(LEDS):
        assert (sol.std_m[light] > 0).all()
        assert np.abs((sol.positions_world[light] - led) / sol.std_m[light]).max() < 4
        assert np.allclose(np.sqrt(np.diag(sol.cov_m2[light])), sol.std_m[light])
    # 70 coordinates less 13 parameters (3 LEDs, 2 spheres), within three times the RMS's
    # sampling error; without spot variances the common sigma is the residuals' per axis.
    dof = 2 * sum(sol.observations.values()) - 13
    assert sol.rms_px == pytest.approx(np.sqrt(2) * NOISE_PX * np.sqrt(dof / (dof + 13)),
                                       rel=3 / np.sqrt(2 * dof))
    assert sol.sigma_px == pytest.approx(sol.rms_px / np.sqrt(2))
    assert len(sol.heldout_err_px) == 2 * len(LEDS) * per_view
    # A distance's median is 1.18 sigma for the noise alone (1.47 measured, with the fit's).
    assert np.median(sol.heldout_err_px) < 2 * NOISE_PX
    assert np.allclose(sol.sphere_centres[:, 2], RADIUS)
    assert np.abs(sol.sphere_centres[:, :2] - SPHERES).max() < 5e-5  # 6e-6 measured


def test_the_outlier_cut_follows_the_noise_it_measures() -> None:
    """Highlights scattered 2 px (unresolved spots), one 15 px off (7.5 sigma): it alone is
    dropped, and the 2 px are read back. (16 views: among their 96 highlights' 192
    coordinates some are beyond 2.5 sigma, where a cut at half the noise's variance falls.)"""
    cw = world_camera()
    poses = poses_of(cw, 16)
    obs = highlights(poses, cw, np.random.default_rng(15), noise_px=2.0)
    obs[5] = HighlightObservation(obs[5].view, obs[5].light, obs[5].uv + np.array([0.0, 15.0]))
    sol = _solve(obs, poses, cw)
    assert sol.outliers == 1 and sol.sigma_px == pytest.approx(2.0, rel=0.2)


def test_lights_the_views_cannot_place_are_left_out_and_no_highlight_is_an_error() -> None:
    """An LED with one highlight has no position, one with two (one view) has; the LEDs
    after it are placed too; highlights of unposed views are ignored; without a highlight in
    a posed view of the fit the solve says so."""
    cw = world_camera()
    poses = poses_of(cw, 6)
    every = highlights(poses, cw, np.random.default_rng(6))
    obs = [o for o in every if o.light == 2]
    obs += [o for o in every if o.light == 0][:1] + [o for o in every if o.light == 1][:2]
    obs.append(HighlightObservation("lights/unposed", 2, np.array([640.0, 480.0])))
    sol = _solve(obs, poses, cw)
    assert sorted(sol.positions_world) == [1, 2] and sorted(sol.observations) == [1, 2]
    assert sol.observations == {1: 2, 2: 6 * len(SPHERES)}
    assert np.linalg.norm(sol.positions_world[1] - LEDS[1]) < 0.05
    with pytest.raises(LumirigError, match="no highlight on a chrome sphere"):
        _solve(obs, poses, cw, heldout=set(poses))


def test_the_world_frames_sigma_reaches_every_led() -> None:
    """Highlights to 0.005 px, the camera's place in the world given 1 mm of standard
    deviation per axis: every LED's standard deviation grows by exactly that millimetre per
    axis in quadrature (the frame's correction is independent of the rest); without it it
    stays at the highlights' few tenths of a millimetre."""
    cw = world_camera()
    poses = poses_of(cw, 6)
    obs = [HighlightObservation(o.view, o.light, o.uv, np.full(2, 0.005**2))
           for o in highlights(poses, cw, np.random.default_rng(7), 0.005)]
    world_std = np.r_[np.full(3, 1e-6), np.full(3, 1e-3)]
    free = _solve(obs, poses, cw, world_std=world_std)
    fixed = _solve(obs, poses, cw)
    for light in range(len(LEDS)):
        assert np.linalg.norm(fixed.std_m[light]) < 5e-4
        assert np.allclose(free.std_m[light] ** 2 - fixed.std_m[light] ** 2, 1e-6, rtol=1e-3)


def test_highlights_are_weighted_by_their_spots_variance() -> None:
    """Half the highlights 10x noisier, each with its spot fit's variance: the common sigma
    left over is near its floor and the LEDs land closer than where every highlight counts
    alike (whose common sigma is the noisy half's)."""
    cw = world_camera()
    poses = poses_of(cw, 8)
    rng = np.random.default_rng(12)
    obs, alike = [], []
    for o in highlights(poses, cw, rng):
        noisy = rng.random() < 0.5
        uv = o.uv + (rng.normal(0.0, 0.5, 2) if noisy else 0.0)
        obs.append(HighlightObservation(o.view, o.light, uv,
                                        np.full(2, 0.5**2 if noisy else NOISE_PX**2)))
        alike.append(HighlightObservation(o.view, o.light, uv))
    weighted, even = _solve(obs, poses, cw), _solve(alike, poses, cw)
    assert weighted.sigma_px < 0.02 and even.sigma_px > 0.2
    err = [np.mean([np.linalg.norm(sol.positions_world[light] - led)
                    for light, led in enumerate(LEDS)]) for sol in (weighted, even)]
    assert err[0] < 0.5 * err[1], err


def test_pose_errors_are_corrected_under_their_sigmas() -> None:
    """Each of 6 views' poses off by a draw of 0.01 deg and 0.2 mm, 2 more exact, highlights
    to 0.005 px: given the 6 sigmas (by names read apart from the highlights'), the LEDs land
    within a fifth of where the poses taken as exact put them, and their standard deviations
    cover the errors; the exact views are held where they are."""
    cw = world_camera()
    poses = poses_of(cw, 8)
    rng = np.random.default_rng(13)
    std = np.r_[np.full(3, np.radians(0.01)), np.full(3, 2e-4)]
    obs = [HighlightObservation(o.view, o.light, o.uv, np.full(2, 0.005**2))
           for o in highlights(poses, cw, rng, noise_px=0.005)]
    names = sorted(poses)
    drawn = {view: perturbed(T, rng.normal(0.0, std)) if view in names[1:7] else T
             for view, T in poses.items()}
    pose_std = {"".join(list(view)): std for view in names[1:7]}
    corrected = _solve(obs, drawn, cw, pose_std=pose_std)
    exact = _solve(obs, drawn, cw)
    err = [np.array([sol.positions_world[light] - led for light, led in enumerate(LEDS)])
           for sol in (corrected, exact)]
    assert np.linalg.norm(err[0], axis=1).mean() < 0.2 * np.linalg.norm(err[1], axis=1).mean()
    z = err[0] / np.array([corrected.std_m[light] for light in range(len(LEDS))])
    assert np.abs(z).max() < 4
