"""The turntable adjustment on corners drawn from a known rig with known noise: the axis, the
camera centre, the angles and the intrinsics found where they are, with standard deviations
that match the scatter of repeated solves; its cost functions against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from calibration.projection import project
from calibration.turntable import (
    AnglePrior,
    BoardCost,
    BoardView,
    PlateView,
    RigState,
    ViewCost,
    _camera_centre,
    _derived_jacobians,
    adjust,
    exp_so3,
    hat,
    left_jacobian,
    rot_z,
)
from rig.errors import LumirigError
from tests.ceres_costs import evaluate, numeric_jacobian

K = np.array([[2200.0, 0, 640.0], [0, 2200.0, 480.0], [0, 0, 1]])
DIST = np.array([-0.08, 0.04, 0.0005, -0.0003, 0.0])
SIZE = (1280, 960)
NOISE_PX = 0.15
# The turntable's angle error, and the prior the adjustment is given for it.
ANGLE_SIGMA_DEG = 0.05
TILT = np.array([0.002, -0.001])
OFFSET = np.array([0.0008, -0.0005])
# A 12 x 12 grid of corners 25 mm apart on the plate (z = 0 in the object frame).
GRID = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2)
PLATE = np.c_[(GRID - 5.5) * 0.025, np.zeros(len(GRID))]


def _cam_from_world() -> np.ndarray:
    """A camera 0.6 m from the axis, 35 deg above the plate, looking at the origin."""
    eye = 0.6 * np.array([0.0, -np.cos(np.radians(35)), np.sin(np.radians(35))])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    R = np.stack([right, np.cross(forward, right), forward])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ eye
    return T


def _plate_rig(rng: np.random.Generator, views: int = 24, points: int = 40,
               K_seen: np.ndarray = K) -> tuple[list[PlateView], list[np.ndarray], np.ndarray]:
    """``views`` plate views (equal steps round the axis, journaled to ANGLE_SIGMA_DEG) of
    ``points`` corners each with NOISE_PX scatter; their true cam-from-object transforms and
    true angles (deg)."""
    C = _cam_from_world()
    tilt = exp_so3(np.r_[TILT, 0.0])
    out, truths, angles = [], [], []
    for k in range(views):
        angle = 360.0 * k / views + rng.normal(0, ANGLE_SIGMA_DEG)
        T = C @ np.block([[rot_z(np.radians(angle)), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
        T[:3, :3], T[:3, 3] = T[:3, :3] @ tilt, T[:3, :3] @ np.r_[OFFSET, 0.0] + T[:3, 3]
        uv = project(PLATE @ T[:3, :3].T + T[:3, 3], K_seen, DIST)
        inside = np.nonzero((uv > 5).all(axis=1) & (uv[:, 0] < SIZE[0] - 5)
                            & (uv[:, 1] < SIZE[1] - 5))[0]
        pick = rng.choice(inside, points, replace=False)
        out.append(PlateView(f"a{k}", 360.0 * k / views, PLATE[pick],
                             uv[pick] + rng.normal(0, NOISE_PX, (points, 2))))
        truths.append(T)
        angles.append(angle)
    return out, truths, np.array(angles)


def _boards(rng: np.random.Generator, count: int = 12,
            noise_px: float = NOISE_PX) -> list[BoardView]:
    """Free-board views with ``noise_px`` scatter, tilted up to 35 deg, started from a pose
    1 deg and 5 mm off the truth."""
    out = []
    for k in range(count):
        R = exp_so3(rng.uniform(-0.6, 0.6, 3) * np.array([1, 1, 0.3]))
        t = np.r_[rng.uniform(-0.06, 0.06, 2), rng.uniform(0.45, 0.7)]
        uv = project(PLATE @ R.T + t, K, DIST)
        inside = (uv > 5).all(axis=1) & (uv[:, 0] < SIZE[0] - 5) & (uv[:, 1] < SIZE[1] - 5)
        out.append(BoardView(f"b{k}", PLATE[inside],
                             uv[inside] + rng.normal(0, noise_px, (int(inside.sum()), 2)),
                             exp_so3(rng.normal(0, 0.01, 3)) @ R, t + rng.normal(0, 0.005, 3)))
    return out


def test_hat_is_the_cross_product_and_the_left_jacobian_the_derivative_of_exp() -> None:
    rng = np.random.default_rng(1)
    v, x = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    assert np.allclose((hat(v) @ x[..., None])[..., 0], np.cross(v, x))
    y = rng.normal(size=3)
    for w in (np.array([0.4, -1.1, 0.7]), np.array([2e-9, -1e-9, 3e-9])):
        numeric = numeric_jacobian(lambda p: exp_so3(p[0]) @ y, [w.copy()], 0)
        analytic = -hat(exp_so3(w) @ y) @ left_jacobian(w)
        assert np.abs(numeric - analytic).max() < 1e-6


def test_a_board_views_residuals_are_in_sigmas_and_its_jacobian_matches_differences() -> None:
    rng = np.random.default_rng(2)
    R, t = exp_so3(np.array([0.3, -0.2, 0.1])), np.array([0.01, -0.02, 0.55])
    uv = project(PLATE @ R.T + t, K, DIST)
    view = BoardView("b", PLATE, uv + np.array([0.3, 0.0]), R, t)
    intr = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], DIST]
    cost = BoardCost(view, len(intr), 0.5)
    res, _ = evaluate(cost, [intr.copy(), np.zeros(3), t.copy()])
    assert np.allclose(res.reshape(-1, 2), [-0.6, 0.0], atol=1e-6)
    params = [intr + rng.normal(0, [5, 5, 2, 2, .01, .01, 1e-4, 1e-4, 1e-3]),
              rng.normal(0, 0.02, 3), t + rng.normal(0, 0.005, 3)]
    _, jac = evaluate(cost, params)
    for block, J in enumerate(jac):
        numeric = numeric_jacobian(lambda p: evaluate(cost, p)[0], params, block)
        assert np.abs(J - numeric).max() < 1e-5 * max(1.0, np.abs(numeric).max()), block


def test_a_plate_views_residuals_are_in_sigmas_through_the_solvers_entry_point() -> None:
    """ViewCost at the true rig: a corner seen 0.3 px right of its projection is -0.6 at a
    sigma of 0.5 px, and ``Evaluate`` hands pyceres the Jacobian ``evaluate`` computes."""
    C = _cam_from_world()
    view = PlateView("v", 30.0, PLATE, np.zeros((len(PLATE), 2)))
    T = C @ np.block([[rot_z(np.radians(30.0)), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
    view = PlateView("v", 30.0, PLATE, project(PLATE @ T[:3, :3].T + T[:3, 3], K, DIST)
                     + np.array([0.3, 0.0]))
    intr = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], DIST]
    cost = ViewCost(view, C[:3, :3], len(intr), 0.5)
    params = [intr, np.zeros(3), C[:3, 3].copy(), np.zeros(2), np.zeros(2),
              np.array([np.radians(30.0)])]
    res, jac = evaluate(cost, params)
    assert np.allclose(res.reshape(-1, 2), [-0.6, 0.0], atol=1e-6)
    _, direct = cost.evaluate(*params)
    for a, b in zip(jac, direct, strict=True):
        assert np.allclose(a, b)


def test_the_angle_prior_is_the_angles_difference_in_its_sigmas() -> None:
    prior = AnglePrior(0.5, 0.01)
    res, (jac,) = evaluate(prior, [np.array([0.53])])
    assert res[0] == pytest.approx(3.0) and jac[0, 0] == pytest.approx(100.0)


def _rotation_angle(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(A @ B.T) - 1) / 2, -1, 1)))


def test_the_axis_centre_and_angles_are_found_within_sigmas_that_match_their_scatter() -> None:
    """Twelve noise draws of a 24-view rig: the errors of the axis direction, the camera
    centre on the axis, an angle and that view's rotation and camera centre in the object
    frame, in their own standard deviations, scatter as unit
    Gaussians (their chi-square over the draws within its two-sided 99% range). One angle a
    draw: the angles share the error of their common turn, which only the journal fixes."""
    C = _cam_from_world()
    axis, centre = C[:3, :3][:, 2], -C[:3, :3].T @ C[:3, 3]
    axis_z2, centre_z, angle_z, rms, view_z = [], [], [], [], []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        views, truths, angles = _plate_rig(rng)
        sol = adjust(views, K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG)
        off = np.arccos(np.clip(sol.axis_direction_cam @ axis, -1, 1))
        axis_z2.append(off**2 / sol.axis_direction_std_rad**2)
        for T in (sol.cam_from_axis, *sol.cam_from_object):
            assert T.shape == (4, 4) and np.array_equal(T[3], [0, 0, 0, 1])
        assert np.allclose(sol.cam_from_axis[:3, 2], sol.axis_direction_cam)
        assert np.allclose(sol.cam_from_axis[:3, 3], sol.axis_point_cam)
        # The axis frame's origin is on the axis in the plate's plane: the world origin.
        assert np.linalg.norm(sol.axis_point_cam - C[:3, 3]) < 1e-4  # 2e-5 measured
        centre_z.append((sol.camera_centre_axis_m - centre) / sol.camera_centre_axis_std_m)
        k = (5 * seed) % len(views)
        angle_z.append((sol.angles_deg[k] - angles[k]) / sol.angles_std_deg[k])
        est, T = sol.cam_from_object[k], truths[k]
        A = est[:3, :3] @ T[:3, :3].T
        view_z.append(np.r_[np.array([A[2, 1], A[0, 2], A[1, 0]]) / sol.rotation_std_rad[k],
                            ((-est[:3, :3].T @ est[:3, 3]) - (-T[:3, :3].T @ T[:3, 3]))
                            / sol.centre_std_m[k]])
        assert np.allclose(sol.camera_centre_axis_std_fixed_camera_m,
                           sol.camera_centre_axis_std_m)
        for T, est, std in zip(truths, sol.cam_from_object, sol.rotation_std_rad, strict=True):
            assert _rotation_angle(est[:3, :3], T[:3, :3]) < 5 * np.linalg.norm(std)
        rms.append(sol.rms_px)
        assert sol.views == [v.name for v in views] and sol.outliers == 0
        assert sol.points_used == 40 * len(views) and sol.board_rms_px is None
        assert np.array_equal(sol.intrinsics_std, np.zeros(9))
        assert np.allclose(sol.intrinsics, np.r_[2200.0, 2200.0, 640.0, 480.0, DIST])
        assert np.allclose(np.sqrt(np.mean(np.square(sol.view_rms_px))), sol.rms_px)
        # No sigma is reported for these; measured at most 5e-5 rad and 3e-6 m.
        assert np.allclose(sol.plate_tilt_rad, TILT, atol=1e-4)
        assert np.allclose(sol.plate_offset_m, OFFSET, atol=2e-5)
    # 2-D pixel residuals: RMS of their length is sqrt(2) sigma, less the fitted parameters
    # (13 of the rig and 24 angles a draw against 1920 residuals); within three times the
    # RMS's sampling error over the 23 040 residuals.
    n = 12 * 1920
    assert np.mean(rms) == pytest.approx(np.sqrt(2) * NOISE_PX * np.sqrt(1 - 37 / 1920),
                                         rel=3 / np.sqrt(2 * n))
    # The axis direction's error has two components, its squared sigma their summed variance.
    for chi2, dof in ((2 * np.sum(axis_z2), 24), (np.sum(np.square(centre_z)), 36),
                      (np.sum(np.square(angle_z)), 12), (np.sum(np.square(view_z)), 72)):
        assert stats.chi2.ppf(0.005, dof) < chi2 < stats.chi2.ppf(0.995, dof), (dof, chi2)


def test_refined_intrinsics_are_recovered_and_their_uncertainty_reaches_the_centre() -> None:
    """The camera known 1% and 4 px off: refined jointly with 12 free-board views, the
    intrinsics come back within four of their standard deviations, the boards' RMS is that
    of their noise, and the centre's standard deviation with the camera free exceeds the one
    conditional on it."""
    rng = np.random.default_rng(7)
    views, truths, _ = _plate_rig(rng, views=12)
    boards = _boards(rng)
    K_start = K.copy()
    K_start[0, 0] *= 1.01
    K_start[1, 1] *= 0.99
    K_start[0, 2] += 4.0
    sol = adjust(views, K_start, DIST * 0.8, angle_sigma_deg=ANGLE_SIGMA_DEG, boards=boards,
                 refine_intrinsics=True)
    truth = np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], DIST]
    z = (sol.intrinsics - truth)[:8] / sol.intrinsics_std[:8]
    assert np.abs(z).max() < 4 and (sol.intrinsics_std[:4] > 0).all()
    assert (sol.intrinsics_std[:4] < 1.0).all() and (sol.intrinsics_std[4:8] < 0.1).all()
    # About 3000 board residuals: an RMS's sampling error of 1.3%.
    assert sol.board_rms_px == pytest.approx(np.sqrt(2) * NOISE_PX, rel=0.04)
    assert sol.points_used == 40 * len(views) + sum(len(b.uv) for b in boards)
    free, fixed = sol.camera_centre_axis_std_m, sol.camera_centre_axis_std_fixed_camera_m
    assert (fixed < free).all() and (fixed > 0).all()
    for T, est in zip(truths, sol.cam_from_object, strict=True):
        assert np.linalg.norm(est[:3, 3] - T[:3, 3]) < 5e-4  # 1.3e-4 measured
    held = adjust(views, K_start, DIST * 0.8, angle_sigma_deg=ANGLE_SIGMA_DEG, boards=boards)
    assert held.board_rms_px is None and held.rms_px > 2 * sol.rms_px


@pytest.mark.parametrize("noise_px, off_px", [(NOISE_PX, 3.0), (2.0, 15.0)])
def test_a_board_corner_astray_is_dropped_and_counted(noise_px: float, off_px: float) -> None:
    """A free-board corner 20 sigma off (7.5 among corners scattered 2 px: a cut that
    follows the noise) is dropped as an outlier, and only it."""
    rng = np.random.default_rng(8)
    views, _, _ = _plate_rig(rng, views=12)
    boards = _boards(rng, noise_px=noise_px)
    b = boards[4]
    uv = b.uv.copy()
    uv[10, 1] += off_px
    boards[4] = BoardView(b.name, b.obj, uv, b.R0, b.t0)
    sol = adjust(views, K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG, boards=boards,
                 refine_intrinsics=True)
    assert sol.outliers == 1
    assert sol.points_used == 40 * len(views) + sum(len(b.uv) for b in boards) - 1
    assert sol.board_rms_px == pytest.approx(np.sqrt(2) * noise_px, rel=0.1)


def test_noise_free_corners_solve_at_the_sigma_floor() -> None:
    """Exact corners (a rendered target without noise): the pixel sigma stops at its floor
    of 1e-3 px instead of dividing by zero, and the rig is exact."""
    rng = np.random.default_rng(9)
    views, truths, _ = _plate_rig(rng, views=8)
    exact = [PlateView(v.name, v.angle_deg, v.obj,
                       project(v.obj @ T[:3, :3].T + T[:3, 3], K, DIST))
             for v, T in zip(views, truths, strict=True)]
    sol = adjust(exact, K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG)
    assert sol.sigma_px == 1e-3 and sol.outliers == 0 and sol.rms_px < 1e-6
    for T, est in zip(truths, sol.cam_from_object, strict=True):
        assert np.abs(est - T).max() < 1e-8


def test_the_camera_centres_covariance_is_that_of_centres_drawn_from_its_pose() -> None:
    """The centre's covariance propagated from a (w_ca, t_ca) covariance against the scatter
    of 20 000 centres computed from poses drawn from it (within its sampling error)."""
    C = _cam_from_world()
    state = RigState(C[:3, :3], np.zeros(3), C[:3, 3].copy(), np.zeros(2), np.zeros(2), [],
                     np.zeros(9), [], [])
    rng = np.random.default_rng(10)
    A = rng.normal(size=(6, 6)) * np.r_[np.full(3, 1e-3), np.full(3, 2e-3)]
    cov = A @ A.T
    centre, centre_cov = _camera_centre(state, cov)
    assert np.allclose(centre, -C[:3, :3].T @ C[:3, 3])
    draws = rng.multivariate_normal(np.r_[state.w_ca, state.t_ca], cov, 20000)
    scattered = np.array([-(exp_so3(x[:3]) @ C[:3, :3]).T @ x[3:] for x in draws])
    empirical = np.cov(scattered.T)
    assert np.allclose(np.diag(centre_cov), np.diag(empirical), rtol=0.05)
    assert np.abs(centre_cov - empirical).max() < 0.05 * np.diag(empirical).max()


def test_views_with_too_few_corners_are_left_out_and_two_views_are_the_least() -> None:
    rng = np.random.default_rng(3)
    views, _, _ = _plate_rig(rng, views=8)
    views[2] = PlateView(views[2].name, views[2].angle_deg, views[2].obj[:5], views[2].uv[:5])
    views[5] = PlateView(views[5].name, views[5].angle_deg, views[5].obj[:6], views[5].uv[:6])
    sol = adjust(views, K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG)
    assert sol.views == ["a0", "a1", "a3", "a4", "a5", "a6", "a7"]
    assert sol.points_used == 6 * 40 + 6
    with pytest.raises(LumirigError, match="1 turntable views with at least 6 plate corners"):
        adjust([views[0], views[2]], K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG)
    assert adjust([views[0], views[1]], K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG).views == [
        "a0", "a1"]


def test_views_all_at_one_angle_are_refused() -> None:
    """Four views journaled within 0.5 deg (and at 0 and 360 deg): no axis to find, an
    error that says so rather than an axis of any direction."""
    rng = np.random.default_rng(4)
    views, _, _ = _plate_rig(rng, views=4)
    for angles in ((0.0, 0.2, 0.5, 0.1), (0.0, 360.0, 0.3, 359.8)):
        same = [PlateView(v.name, a, views[0].obj, views[0].uv + rng.normal(0, 0.1, (40, 2)))
                for v, a in zip(views, angles, strict=True)]
        with pytest.raises(LumirigError, match=r"within 0\.5 deg of each other"):
            adjust(same, K, DIST, angle_sigma_deg=ANGLE_SIGMA_DEG)


def test_a_views_rotation_and_centre_jacobians_match_poses_drawn_from_the_rig() -> None:
    """A view's rotation error (camera frame, rad, as scipy's exact rotation vector) and
    camera centre (object frame) over 20 000 rig parameters (w_ca, t_ca, tilt, t_ap, theta)
    drawn from an uneven covariance: their covariance is the one the Jacobians propagate."""
    from scipy.spatial.transform import Rotation

    C = _cam_from_world()
    rng = np.random.default_rng(11)
    state = RigState(C[:3, :3], np.zeros(3), C[:3, 3].copy(), TILT.copy(),
                     OFFSET.copy(), [np.array([0.7])], np.zeros(9), [], [])
    base = np.concatenate([state.w_ca, state.t_ca, state.tilt, state.t_ap])
    J_rot, J_c = _derived_jacobians(state, 0, base)
    A = rng.normal(size=(11, 11)) * np.r_[1e-3, 3e-3, 2e-3, 1e-3, 2e-3, 4e-3, 3e-3, 1e-3,
                                          2e-3, 1e-3, 2e-3]
    cov = A @ A.T
    x0 = np.r_[base, state.theta[0]]
    T0 = state.cam_from_object(0)

    def pose(x: np.ndarray) -> np.ndarray:
        drawn = RigState(C[:3, :3], x[0:3], x[3:6], x[6:8], x[8:10], [x[10:11]],
                         np.zeros(9), [], [])
        return drawn.cam_from_object(0)

    draws = [pose(x) for x in rng.multivariate_normal(x0, cov, 20000)]
    rot = Rotation.from_matrix(np.stack([T[:3, :3] @ T0[:3, :3].T for T in draws])).as_rotvec()
    centre = np.stack([-T[:3, :3].T @ T[:3, 3] for T in draws])
    for J, sample in ((J_rot, rot), (J_c, centre)):
        empirical = np.cov(sample.T)
        assert np.allclose(np.diag(J @ cov @ J.T), np.diag(empirical), rtol=0.05)
        assert np.abs(J @ cov @ J.T - empirical).max() < 0.05 * np.diag(empirical).max()
