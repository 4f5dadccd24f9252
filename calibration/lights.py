"""LED positions from their mirror images on chrome spheres of known radius.

The spheres rest on the plate, so a sphere's centre is (x, y, r) in the object frame and turns
with the plate. Each highlight (view i, LED l) is the point of a sphere whose normal bisects
the directions to the camera and to the LED. Initialisation: the highlights' rays meet the
plane z = r near their sphere, which gives the centres (clustered over all views); the
camera rays reflected at those spheres pass near their LED, whose position is the
least-squares intersection of its reflected rays. Refinement: pyceres adjusts LED positions
(world frame, metres) and sphere centres to the highlights in image space, one cost function
per LED carrying all its highlights, each weighted by its spot fit's variance plus a common
sigma. The views' poses and the camera's place in the world come from the turntable
calibration with standard deviations; each gets a small correction under that prior, since
a pose's error is shared by every highlight of its view and a frame's by every LED, and
highlights fitted to a few thousandths of a pixel say more about a pose than its sigma does.
Derivatives are taken by the chain rule through the two points each residual depends on
(sphere centre and LED in the camera frame, by central differences of the closed-form
model). Highlights beyond ``outlier_sigma`` standard deviations are dropped (the image of an
LED seen past the object's edge, a reflection on the object) and the problem is solved
again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyceres

from calibration.projection import bearings, project
from calibration.turntable import hat
from rig.errors import LumirigError

MIRROR_ITERATIONS = 60
STEP_M = 1e-7


@dataclass(frozen=True)
class HighlightObservation:
    """Highlight of LED ``light`` in view ``view`` at ``uv`` (2,) px, with the variance of
    its centre ``variance`` (2,) px^2 per axis from the spot's fit (0: unknown, the solve's
    common pixel sigma alone)."""

    view: str
    light: int
    uv: np.ndarray
    variance: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass(frozen=True)
class LightsSolution:
    """LED positions ``positions_world`` {light: (3,)} m with their standard deviations
    ``std_m`` {light: (3,)} and covariances ``cov_m2`` {light: (3, 3)}, sphere centres
    (K, 3) in the object frame, the RMS highlight error (px) of the fit, per light the
    observations used, and the held-out prediction errors (px) of the views kept out of the
    fit."""

    positions_world: dict[int, np.ndarray]
    std_m: dict[int, np.ndarray]
    cov_m2: dict[int, np.ndarray]
    sphere_centres: np.ndarray
    rms_px: float
    observations: dict[int, int]
    outliers: int
    heldout_err_px: list[float]
    sigma_px: float


def mirror_points(centres: np.ndarray, radius: float, lights: np.ndarray) -> np.ndarray:
    """Points (N, 3) on spheres (centres (N, 3), camera frame) where a light at ``lights``
    (N, 3) is mirrored towards the camera at the origin (fixed-point iteration on the
    normal)."""
    def unit(v):
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    n = unit(unit(lights - centres) + unit(-centres))
    for _ in range(MIRROR_ITERATIONS):
        p = centres + radius * n
        n = unit(unit(lights - p) + unit(-p))
    return centres + radius * n


def perturbed(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A ``cam_from_object`` pose (4, 4) turned by the rotation vector ``delta[:3]`` (camera
    frame, rad) and with its camera centre moved by ``delta[3:]`` (object frame, m): the
    parameters whose standard deviations the turntable calibration reports."""
    return _perturbed_many(pose[None], np.asarray(delta)[None])[0]


class LightCost(pyceres.CostFunction):
    """Highlight residuals (2M,) of one LED in standard deviations (``sigma`` (M, 2) px per
    highlight and axis); blocks: the LED position (3, world frame), every sphere's centre
    (2, object frame x, y), where the views' poses are uncertain a correction of each view's
    pose (6: :func:`perturbed`; ``view_of`` (M,) the highlight's view among them), and with
    ``world`` one of ``cam_from_world``."""

    def __init__(self, poses: np.ndarray, sphere: np.ndarray, uv: np.ndarray, spheres: int,
                 radius: float, cam_from_world: np.ndarray, K: np.ndarray, dist: np.ndarray,
                 sigma: np.ndarray, view_of: np.ndarray | None = None, views: int = 0,
                 world: bool = False) -> None:
        super().__init__()
        self.set_num_residuals(2 * len(uv))
        self.set_parameter_block_sizes([3] + [2] * spheres + [6] * views + [6] * world)
        self.poses, self.sphere, self.uv, self.radius = poses, sphere, uv, radius
        self.cam_from_world, self.K, self.dist, self.sigma = cam_from_world, K, dist, sigma
        self.spheres, self.views, self.world = spheres, views, world
        self.view_of = np.full(len(uv), -1) if view_of is None else np.asarray(view_of)

    def _frames(self, light, centres, deltas, world) -> tuple[np.ndarray, ...]:
        """Per highlight the sphere centre ``c_cam`` (M, 3) and LED ``l_cam`` (M, 3) in the
        camera frame, the poses' rotations (M, 3, 3) and the camera's from the world."""
        poses = self.poses
        if deltas:
            moved = self.view_of >= 0
            if moved.any():
                poses = poses.copy()
                poses[moved] = _perturbed_many(poses[moved],
                                               np.asarray(deltas)[self.view_of[moved]])
        c_obj = np.c_[np.asarray(centres)[self.sphere], np.full(len(self.sphere), self.radius)]
        c_cam = np.einsum("mij,mj->mi", poses[:, :3, :3], c_obj) + poses[:, :3, 3]
        cw = self.cam_from_world if world is None else perturbed(self.cam_from_world, world)
        l_cam = np.broadcast_to(cw[:3, :3] @ light + cw[:3, 3], c_cam.shape)
        return c_cam, l_cam, poses[:, :3, :3], cw[:3, :3]

    def _image_residuals(self, c_cam: np.ndarray, l_cam: np.ndarray) -> np.ndarray:
        p = mirror_points(c_cam, self.radius, l_cam)
        return (project(p, self.K, self.dist) - self.uv) / self.sigma

    def residuals(self, light: np.ndarray, centres: list[np.ndarray],
                  deltas: list[np.ndarray] | None = None,
                  world: np.ndarray | None = None) -> np.ndarray:
        """Residuals (2M,) for an LED position, sphere centres, the views' pose corrections
        and the world frame's (a correction of ``cam_from_world``, as :func:`perturbed`)."""
        c_cam, l_cam, _, _ = self._frames(light, centres, deltas, world)
        return self._image_residuals(c_cam, l_cam).ravel()

    def _split(self, blocks: list[np.ndarray]) -> tuple:
        k, v = 1 + self.spheres, 1 + self.spheres + self.views
        return blocks[0], blocks[1:k], blocks[k:v], blocks[v] if self.world else None

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        """Residuals, and Jacobians by the chain rule through the two points every residual
        depends on (sphere centre and LED in the camera frame; their derivatives by central
        differences, every highlight at once)."""
        light, centres, deltas, world = self._split([np.array(p) for p in parameters])
        c_cam, l_cam, R_obj, R_world = self._frames(light, centres, deltas, world)
        residuals[:] = self._image_residuals(c_cam, l_cam).ravel()
        if jacobians is None:
            return True
        m = len(c_cam)
        d_c, d_l = np.zeros((m, 2, 3)), np.zeros((m, 2, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = STEP_M
            d_c[:, :, k] = (self._image_residuals(c_cam + e, l_cam)
                            - self._image_residuals(c_cam - e, l_cam)) / (2 * STEP_M)
            d_l[:, :, k] = (self._image_residuals(c_cam, l_cam + e)
                            - self._image_residuals(c_cam, l_cam - e)) / (2 * STEP_M)
        def put(b: int, J: np.ndarray) -> None:
            if jacobians[b] is not None:
                jacobians[b][:] = J.reshape(2 * m, -1).ravel()
        put(0, d_l @ R_world)
        for k in range(self.spheres):
            put(1 + k, np.where((self.sphere == k)[:, None, None],
                                d_c @ R_obj[:, :, :2], 0.0))
        # d(exp(w) v)/dw = -[v]x at a small correction; d c_cam / d centre = -R
        first = 1 + self.spheres
        for v in range(self.views):
            mine = (self.view_of == v)[:, None, None]
            J = np.concatenate([-d_c @ hat(c_cam), -d_c @ R_obj], axis=2)
            put(first + v, np.where(mine, J, 0.0))
        if self.world:
            put(first + self.views, np.concatenate([-d_l @ hat(l_cam), -d_l @ R_world],
                                                   axis=2))
        return True


def _perturbed_many(poses: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """:func:`perturbed` of poses (M, 4, 4) by deltas (M, 6)."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(deltas[:, :3]).as_matrix() @ poses[:, :3, :3]
    centre = -np.einsum("mji,mj->mi", poses[:, :3, :3], poses[:, :3, 3]) + deltas[:, 3:]
    out = np.tile(np.eye(4), (len(poses), 1, 1))
    out[:, :3, :3] = R
    out[:, :3, 3] = -np.einsum("mij,mj->mi", R, centre)
    return out


class PosePrior(pyceres.CostFunction):
    """A view's pose correction (6) against its calibrated standard deviations ``std`` (6):
    residuals ``delta / std``."""

    def __init__(self, std: np.ndarray) -> None:
        super().__init__()
        self.set_num_residuals(6)
        self.set_parameter_block_sizes([6])
        self.std = np.maximum(np.asarray(std, dtype=np.float64), 1e-12)

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        residuals[:] = np.asarray(parameters[0]) / self.std
        if jacobians is not None and jacobians[0] is not None:
            jacobians[0][:] = np.diag(1.0 / self.std).ravel()
        return True


def _initial_centres(obs, poses, K, dist, radius: float, count: int) -> np.ndarray:
    """Sphere centres (count, 2) from where highlight rays meet the plane z = radius."""
    points = []
    for o in obs:
        T = poses[o.view]
        ray = T[:3, :3].T @ bearings(o.uv[None], K, dist)[0]
        origin = -T[:3, :3].T @ T[:3, 3]
        if abs(ray[2]) < 1e-9:
            continue
        s = (radius - origin[2]) / ray[2]
        points.append((origin + s * ray)[:2])
    points = np.asarray(points)
    centres = []
    free = np.ones(len(points), bool)
    while free.any() and len(centres) < count:
        idx = np.nonzero(free)[0]
        near = np.linalg.norm(points[idx][:, None] - points[idx][None], axis=2) < 2 * radius
        best = idx[np.argmax(near.sum(axis=1))]
        member = free & (np.linalg.norm(points - points[best], axis=1) < 2 * radius)
        centres.append(np.median(points[member], axis=0))
        free &= ~member
    if len(centres) < count:
        raise LumirigError(f"lights: highlights of {len(centres)} chrome spheres found, "
                           f"{count} expected (targets.spheres.count)")
    return np.asarray(centres)


def _assign(obs, poses, K, dist, centres: np.ndarray, radius: float) -> np.ndarray:
    """Index of the sphere each highlight lies on (-1: none within the sphere's image)."""
    out = np.full(len(obs), -1)
    for k, o in enumerate(obs):
        T = poses[o.view]
        c_cam = (T[:3, :3] @ np.c_[centres, np.full(len(centres), radius)].T).T + T[:3, 3]
        uv = project(c_cam, K, dist)
        image_r = K[0, 0] * radius / c_cam[:, 2]
        d = np.linalg.norm(uv - o.uv, axis=1)
        j = int(np.argmin(d))
        if d[j] < 1.2 * image_r[j]:
            out[k] = j
    return out


def _initial_light(obs, sphere_of, poses, K, dist, centres, radius, world_from_cam):
    """Least-squares intersection (3,) in the world frame of the reflected rays of one LED."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for o, k in zip(obs, sphere_of, strict=True):
        T = poses[o.view]
        c = T[:3, :3] @ np.r_[centres[k], radius] + T[:3, 3]
        v = bearings(o.uv[None], K, dist)[0]
        t_c = v @ c
        disc = t_c**2 - (c @ c - radius**2)
        t = t_c - np.sqrt(disc) if disc > 0 else t_c
        p = t * v
        n = (p - c) / np.linalg.norm(p - c)
        d = v - 2 * (v @ n) * n
        p_w = world_from_cam[:3, :3] @ p + world_from_cam[:3, 3]
        d_w = world_from_cam[:3, :3] @ d
        P = np.eye(3) - np.outer(d_w, d_w)
        A += P
        b += P @ p_w
    return np.linalg.solve(A, b)


def calibrate_lights(obs: list[HighlightObservation], poses: dict[str, np.ndarray],
                     cam_from_world: np.ndarray, K: np.ndarray, dist: np.ndarray,
                     radius: float, count: int, heldout_views: set[str],
                     outlier_sigma: float = 5.0,
                     pose_std: dict[str, np.ndarray] | None = None,
                     world_std: np.ndarray | None = None) -> LightsSolution:
    """LED positions in the world (turntable) frame from highlights in views with known
    ``cam_from_object`` poses; views in ``heldout_views`` only validate. ``pose_std`` {view:
    (6,)}: the poses' standard deviations (rotation vector in the camera frame, rad; camera
    centre in the object frame, m); each such view's pose is corrected under that prior, so
    that its error, which every highlight of the view shares, reaches the LEDs' covariance.
    ``world_std`` (6,): likewise for ``cam_from_world``, whose error moves every LED alike
    in the world frame they are given in."""
    fit = [o for o in obs if o.view not in heldout_views and o.view in poses]
    if not fit:
        raise LumirigError("lights: no highlight on a chrome sphere in any posed view of the "
                           "lights part")
    centres = _initial_centres(fit, poses, K, dist, radius, count)
    sphere_of = _assign(fit, poses, K, dist, centres, radius)
    keep = sphere_of >= 0
    fit = [o for o, k in zip(fit, keep, strict=True) if k]
    sphere_of = sphere_of[keep]
    world_from_cam = np.linalg.inv(cam_from_world)
    lights = sorted({o.light for o in fit})
    positions = {}
    for light in lights:
        mine = [i for i, o in enumerate(fit) if o.light == light]
        if len(mine) < 2:
            continue
        positions[light] = _initial_light([fit[i] for i in mine], sphere_of[mine], poses, K,
                                          dist, centres, radius, world_from_cam)
    solved = np.array([o.light in positions for o in fit], dtype=bool)
    fit = [o for o, k in zip(fit, solved, strict=True) if k]
    sphere_of = sphere_of[solved]
    centre_blocks = [c.astype(np.float64).copy() for c in centres]
    pose_blocks = {view: (np.zeros(6), np.asarray(std, dtype=np.float64))
                   for view, std in (pose_std or {}).items()
                   if any(o.view == view for o in fit)}
    world_block = None if world_std is None else (np.zeros(6),
                                                  np.asarray(world_std, dtype=np.float64))
    sigma, outliers = 1.0, 0
    for _ in range(4):
        spot_var = np.stack([o.variance for o in fit])
        total = np.sqrt(spot_var + sigma**2)
        problem, costs = _problem(fit, sphere_of, poses, positions, centre_blocks, radius,
                                  cam_from_world, K, dist, total, pose_blocks, world_block)
        options = pyceres.SolverOptions()
        options.linear_solver_type = pyceres.LinearSolverType.DENSE_QR
        options.max_num_iterations = 100
        summary = pyceres.SolverSummary()
        pyceres.solve(options, problem, summary)
        raw = _raw_residuals(fit, costs, positions, centre_blocks, total)
        new_sigma = common_sigma(raw, spot_var)
        far = np.abs(raw).max(axis=1) > outlier_sigma * np.sqrt(spot_var + new_sigma**2).max(
            axis=1)
        converged = not far.any() and abs(new_sigma / sigma - 1) < 0.05
        sigma = new_sigma
        if far.any():
            outliers += int(far.sum())
            fit = [o for o, bad in zip(fit, far, strict=True) if not bad]
            sphere_of = sphere_of[~far]
        if converged:
            break
    total = np.sqrt(np.stack([o.variance for o in fit]) + sigma**2)
    problem, costs = _problem(fit, sphere_of, poses, positions, centre_blocks, radius,
                              cam_from_world, K, dist, total, pose_blocks, world_block)
    pyceres.solve(options, problem, pyceres.SolverSummary())
    cov = pyceres.Covariance(pyceres.CovarianceOptions())
    if not cov.compute([(positions[light], positions[light]) for light in positions], problem):
        raise LumirigError("lights: the LED positions are not determined by the highlights "
                           "(too few spheres or views)")
    covariance = {light: np.asarray(cov.get_covariance_block(p, p))
                  for light, p in positions.items()}
    std = {light: np.sqrt(np.maximum(np.diag(c), 0.0)) for light, c in covariance.items()}
    flat = _raw_residuals(fit, costs, positions, centre_blocks, total)
    centres3 = np.c_[np.asarray(centre_blocks), np.full(len(centre_blocks), radius)]
    heldout = [o for o in obs if o.view in heldout_views and o.view in poses
               and o.light in positions]
    errors = []
    for o in heldout:
        T = poses[o.view]
        c_cam = centres3 @ T[:3, :3].T + T[:3, 3]
        l_cam = cam_from_world[:3, :3] @ positions[o.light] + cam_from_world[:3, 3]
        p = mirror_points(c_cam, radius, np.broadcast_to(l_cam, c_cam.shape))
        errors.append(float(np.linalg.norm(project(p, K, dist) - o.uv, axis=1).min()))
    counts = {light: sum(o.light == light for o in fit) for light in positions}
    return LightsSolution(positions, std, covariance, centres3,
                          float(np.sqrt((flat**2).sum(axis=1).mean())), counts, outliers,
                          errors, sigma)


def common_sigma(residuals: np.ndarray, spot_variance: np.ndarray) -> float:
    """The pixel sigma (px) all highlights share beyond their spots' own (the poses',
    the sphere's and the model's errors): the ``s`` at which ``residuals`` (N, 2) px divided
    by ``sqrt(spot_variance + s^2)`` (N, 2) have unit mean square; at least 1e-3 px."""
    r2 = residuals**2

    def excess(log_s: float) -> float:
        return float(np.mean(r2 / (spot_variance + np.exp(2 * log_s)))) - 1.0

    lo, hi = np.log(1e-3), np.log(max(float(np.sqrt(r2.mean())), 1e-3) * 2 + 1e-3)
    if excess(lo) <= 0:
        return 1e-3
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


def _raw_residuals(fit, costs, positions, centre_blocks, total) -> np.ndarray:
    """Residuals (N, 2) px of every observation in ``fit``'s order."""
    raw = np.zeros((len(fit), 2))
    for light in positions:
        idx = [i for i, o in enumerate(fit) if o.light == light]
        cost, deltas, world = costs[light]
        raw[idx] = cost.residuals(positions[light], centre_blocks, deltas, world).reshape(
            -1, 2) * total[idx]
    return raw


def _problem(fit, sphere_of, poses, positions, centre_blocks, radius, cam_from_world, K,
             dist, sigma, pose_blocks, world_block):
    """The light problem; ``pose_blocks`` {view: (correction (6,), std (6,))} adds each
    view's pose correction under its prior (empty: poses taken as exact), ``world_block``
    (correction (6,), std (6,)) or None the world frame's."""
    problem = pyceres.Problem()
    costs = {}
    for delta, std in [*pose_blocks.values(), *([world_block] if world_block else [])]:
        problem.add_residual_block(PosePrior(std), None, [delta])
    world = world_block[0] if world_block else None
    for light, position in positions.items():
        idx = [i for i, o in enumerate(fit) if o.light == light]
        views = sorted({fit[i].view for i in idx if fit[i].view in pose_blocks})
        local = {v: k for k, v in enumerate(views)}
        view_of = np.array([local.get(fit[i].view, -1) for i in idx])
        cost = LightCost(np.stack([poses[fit[i].view] for i in idx]), sphere_of[idx],
                         np.stack([fit[i].uv for i in idx]), len(centre_blocks), radius,
                         cam_from_world, K, dist, sigma[idx], view_of, len(views),
                         world is not None)
        deltas = [pose_blocks[v][0] for v in views]
        costs[light] = (cost, deltas, world)
        problem.add_residual_block(cost, None, [position, *centre_blocks, *deltas,
                                                *([world] if world is not None else [])])
    return problem, costs
