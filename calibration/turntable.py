"""Bundle adjustment of the turntable rig model with pyceres: poses, axis, angles, covariance.

Model, for a plate point P (object frame, z = 0 on the plate top) seen in view i::

    X_cam = R_ca Rz(theta_i) (R_ap P + t_ap) + t_ca

``cam_from_axis`` (R_ca, t_ca): the axis frame has +z along the rotation axis and its origin
on the axis in the plate's plane; ``axis_from_plate`` (R_ap = exp([a, b, 0]), t_ap = (x, y,
0)): how the print sits on the axis (tilt and offset; its turn about the axis and its height
are the angle's and the origin's gauge); ``theta_i`` the plate angle of view i, with the
journaled angle as a Gaussian prior. Optionally the intrinsics (fx, fy, cx, cy, distortion) are
refined jointly with the free-board views of the intrinsics part (each with its own pose), so
that the poses' covariance carries the camera's uncertainty. Pixel residuals are in units of
their standard deviation (estimated per target from the previous solve), so (J^T J)^-1 is the
covariance. Rotations are updated as
``exp([w]) R0`` about the initial rotation, with the SO(3) left Jacobian. Every view is one
cost function carrying all its residuals; its Jacobian comes from OpenCV's projection
derivatives and the chain rule, vectorized over points. Outliers (beyond ``outlier_sigma``)
are dropped and the problem solved again (a hard robust loss: a lost corner never pulls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyceres

from rig.errors import LumirigError

MIN_VIEW_POINTS = 6
# Views closer in angle than this leave the axis direction to the solver's drift.
MIN_ANGLE_SPREAD_DEG = 1.0


def hat(v: np.ndarray) -> np.ndarray:
    """Skew matrices (..., 3, 3) of vectors (..., 3)."""
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,)."""
    import cv2

    return cv2.Rodrigues(np.asarray(w, dtype=np.float64))[0]


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """SO(3) left Jacobian (3, 3): d exp([w]) y / dw = -[exp([w]) y]_x J_l(w)."""
    t = float(np.linalg.norm(w))
    K = hat(np.asarray(w, dtype=np.float64))
    if t < 1e-8:
        return np.eye(3) + K / 2
    return np.eye(3) + (1 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * K @ K


def rot_z(theta: float) -> np.ndarray:
    """Rotation (3, 3) about +z by ``theta`` rad."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PlateView:
    """A turntable view: ``name``, the journaled angle ``angle_deg``, plate points ``obj``
    (N, 3) in the object frame and their pixels ``uv`` (N, 2)."""

    name: str
    angle_deg: float
    obj: np.ndarray
    uv: np.ndarray


@dataclass(frozen=True)
class BoardView:
    """An intrinsics view: ``name``, board points ``obj`` (N, 3) in the board frame, their
    pixels ``uv`` (N, 2), and the initial board rotation ``R0`` (3, 3) and translation ``t0``
    (3,) in the camera frame."""

    name: str
    obj: np.ndarray
    uv: np.ndarray
    R0: np.ndarray
    t0: np.ndarray


@dataclass
class RigState:
    """The model's parameters: rotation references and their updates, translations, angles."""

    R_ca0: np.ndarray
    w_ca: np.ndarray
    t_ca: np.ndarray
    tilt: np.ndarray
    t_ap: np.ndarray
    theta: list[np.ndarray]
    intr: np.ndarray
    w_b: list[np.ndarray]
    t_b: list[np.ndarray]

    def rot_ca(self) -> np.ndarray:
        """Camera-from-axis rotation (3, 3)."""
        return exp_so3(self.w_ca) @ self.R_ca0

    def rot_ap(self) -> np.ndarray:
        """Axis-from-plate rotation (3, 3)."""
        return exp_so3(np.r_[self.tilt, 0.0])

    def board_pose(self, i: int, board: BoardView) -> np.ndarray:
        """4x4 camera-from-board transform of free-board view i."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = exp_so3(self.w_b[i]) @ board.R0, self.t_b[i]
        return out

    def cam_from_object(self, i: int) -> np.ndarray:
        """4x4 camera-from-object transform of view i."""
        Rz = rot_z(float(self.theta[i][0]))
        R = self.rot_ca() @ Rz @ self.rot_ap()
        t = self.rot_ca() @ Rz @ np.r_[self.t_ap, 0.0] + self.t_ca
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = R, t
        return out


def camera_of(intr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and distortion of an intrinsics block (fx, fy, cx, cy, k1, k2, p1, p2, k3...)."""
    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    return K, np.asarray(intr[4:], dtype=np.float64)


def _project(X_cam: np.ndarray, intr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-frame points and OpenCV's Jacobian (2N, 10 + d): columns
    d/d(rvec, tvec) of a zero pose (tvec's are d/dX), then d/d(fx, fy, cx, cy, dist...)."""
    import cv2

    K, dist = camera_of(intr)
    uv, J = cv2.projectPoints(X_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    return uv.reshape(-1, 2), J


class ViewCost(pyceres.CostFunction):
    """Residuals (2N,) of one turntable view in standard deviations, with Jacobians for the
    blocks (intrinsics 4 + d, w_ca 3, t_ca 3, tilt 2, t_ap 2, theta 1)."""

    def __init__(self, view: PlateView, R_ca0: np.ndarray, n_intr: int, sigma_px: float) -> None:
        super().__init__()
        self.set_num_residuals(2 * len(view.uv))
        self.set_parameter_block_sizes([n_intr, 3, 3, 2, 2, 1])
        self.view, self.R_ca0, self.sigma = view, R_ca0, sigma_px

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        r, jac = self.evaluate(*parameters)
        residuals[:] = r
        if jacobians is not None:
            for k, block in enumerate(jac):
                if jacobians[k] is not None:
                    jacobians[k][:] = block.ravel()
        return True

    def evaluate(self, intr, w_ca, t_ca, tilt, t_ap, theta):
        """Residuals (2N,) and the Jacobian blocks (2N, size) at these parameters."""
        P = self.view.obj
        R_ap = exp_so3(np.r_[tilt, 0.0])
        X_axis = P @ R_ap.T + np.r_[t_ap, 0.0]
        Rz = rot_z(float(theta[0]))
        X_rot = X_axis @ Rz.T
        R_ca = exp_so3(w_ca) @ self.R_ca0
        X_cam = X_rot @ R_ca.T + t_ca
        uv, J = _project(X_cam, intr)
        n = len(P)
        res = ((uv - self.view.uv) / self.sigma).ravel()
        d_uv_dX = J[:, 3:6].reshape(n, 2, 3) / self.sigma
        d_w_ca = -hat(X_cam - t_ca) @ left_jacobian(w_ca)
        RcRz = R_ca @ Rz
        d_tilt = RcRz @ (-hat(P @ R_ap.T) @ left_jacobian(np.r_[tilt, 0.0])[:, :2])
        d_tap = np.broadcast_to(RcRz[:, :2], (n, 3, 2))
        d_theta = (R_ca @ np.cross([0.0, 0.0, 1.0], X_rot).T).T[:, :, None]
        blocks = [J[:, 6:] / self.sigma, d_uv_dX @ d_w_ca, np.broadcast_to(d_uv_dX, (n, 2, 3)),
                  d_uv_dX @ d_tilt, d_uv_dX @ d_tap, d_uv_dX @ d_theta]
        return res, [np.ascontiguousarray(b).reshape(2 * n, -1) for b in blocks]


class BoardCost(pyceres.CostFunction):
    """Residuals (2N,) of one free-board view in standard deviations, with Jacobians for the
    blocks (intrinsics 4 + d, w 3, t 3); the board pose is ``exp([w]) R0``, t."""

    def __init__(self, view: BoardView, n_intr: int, sigma_px: float) -> None:
        super().__init__()
        self.set_num_residuals(2 * len(view.uv))
        self.set_parameter_block_sizes([n_intr, 3, 3])
        self.view, self.sigma = view, sigma_px

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        intr, w, t = parameters
        R = exp_so3(w) @ self.view.R0
        X_cam = self.view.obj @ R.T + t
        uv, J = _project(X_cam, intr)
        n = len(X_cam)
        residuals[:] = ((uv - self.view.uv) / self.sigma).ravel()
        if jacobians is not None:
            d_uv_dX = J[:, 3:6].reshape(n, 2, 3) / self.sigma
            blocks = [J[:, 6:] / self.sigma, d_uv_dX @ (-hat(X_cam - t) @ left_jacobian(w)),
                      d_uv_dX]
            for k, block in enumerate(blocks):
                if jacobians[k] is not None:
                    jacobians[k][:] = np.ascontiguousarray(block).ravel()
        return True


class AnglePrior(pyceres.CostFunction):
    """(theta - journaled) / sigma for one view, a residual of its own."""

    def __init__(self, angle_rad: float, sigma_rad: float) -> None:
        super().__init__()
        self.set_num_residuals(1)
        self.set_parameter_block_sizes([1])
        self.angle, self.sigma = angle_rad, sigma_rad

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        residuals[0] = (parameters[0][0] - self.angle) / self.sigma
        if jacobians is not None and jacobians[0] is not None:
            jacobians[0][0] = 1.0 / self.sigma
        return True


@dataclass(frozen=True)
class RigSolution:
    """The adjusted rig: per view ``cam_from_object`` (4x4) with the standard deviations of
    its rotation (rad, as a rotation vector in the camera frame) and of the camera centre in the
    object frame (m); the axis in the camera frame (point, direction) with the direction's
    standard deviation (rad); the plate's tilt (rad) and offset (m) on the axis; the angles
    (deg) and their standard deviations; RMS reprojection error and per-view RMS (px); points
    used and dropped as outliers; the pixel standard deviation the plate residuals were scaled
    by; the intrinsics block (fx, fy, cx, cy, dist...) and its standard deviations (zero when
    held fixed) and the free-board views' RMS (px) when they took part."""

    views: list[str]
    cam_from_object: list[np.ndarray]
    rotation_std_rad: list[np.ndarray]
    centre_std_m: list[np.ndarray]
    axis_point_cam: np.ndarray
    axis_direction_cam: np.ndarray
    axis_direction_std_rad: float
    cam_from_axis: np.ndarray
    camera_centre_axis_m: np.ndarray
    camera_centre_axis_std_m: np.ndarray
    camera_centre_axis_std_fixed_camera_m: np.ndarray
    plate_tilt_rad: np.ndarray
    plate_offset_m: np.ndarray
    angles_deg: np.ndarray
    angles_std_deg: np.ndarray
    rms_px: float
    view_rms_px: list[float]
    points_used: int
    outliers: int
    sigma_px: float
    intrinsics: np.ndarray
    intrinsics_std: np.ndarray
    board_rms_px: float | None


def initial_state(views: list[PlateView], boards: list[BoardView], K: np.ndarray,
                  dist: np.ndarray) -> RigState:
    """Start from the PnP pose of the view with most points, the plate on the axis."""
    import cv2

    best = max(range(len(views)), key=lambda i: len(views[i].uv))
    v = views[best]
    ok, rvec, tvec = cv2.solvePnP(v.obj, v.uv, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise LumirigError(f"calibration: no pose could be found for view {v.name}")
    R = cv2.Rodrigues(rvec)[0] @ rot_z(np.radians(v.angle_deg)).T
    return RigState(R, np.zeros(3), tvec.ravel().astype(np.float64), np.zeros(2), np.zeros(2),
                    [np.array([np.radians(w.angle_deg)]) for w in views],
                    np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist].astype(np.float64),
                    [np.zeros(3) for _ in boards], [b.t0.astype(np.float64).copy() for b in boards])


def adjust(views: list[PlateView], K: np.ndarray, dist: np.ndarray, angle_sigma_deg: float,
           boards: list[BoardView] | None = None, refine_intrinsics: bool = False,
           max_iterations: int = 100, outlier_sigma: float = 5.0) -> RigSolution:
    """Adjust the rig model to the turntable views (at least 2 with 6 points or more) and,
    with ``refine_intrinsics``, the camera too, jointly with the free-board views ``boards``:
    then the poses' standard deviations include the intrinsics' uncertainty. Points beyond
    ``outlier_sigma`` standard deviations are dropped."""
    boards = list(boards or []) if refine_intrinsics else []
    views = [v for v in views if len(v.uv) >= MIN_VIEW_POINTS]
    if len(views) < 2:
        raise LumirigError(f"calibration: {len(views)} turntable views with at least "
                           f"{MIN_VIEW_POINTS} plate corners; at least 2 needed")
    angles = np.radians([v.angle_deg for v in views])
    spread = float(np.degrees(np.abs(np.angle(np.exp(1j * (angles[:, None] - angles)))).max()))
    if spread < MIN_ANGLE_SPREAD_DEG:
        raise LumirigError(f"calibration: the {len(views)} turntable views were journaled "
                           f"within {spread:.1f} deg of each other; the axis needs views at "
                           f"least {MIN_ANGLE_SPREAD_DEG:g} deg apart (did the turntable turn?)")
    state = initial_state(views, boards, K, dist)
    sigma = {"plate": 1.0, "board": 1.0}
    outliers = 0
    for _ in range(4):
        _solve(views, boards, state, sigma, angle_sigma_deg, max_iterations, refine_intrinsics)
        res_v = [_pixel_residuals(v.obj, state.cam_from_object(i), state.intr, v.uv)
                 for i, v in enumerate(views)]
        res_b = [_pixel_residuals(b.obj, state.board_pose(i, b), state.intr, b.uv)
                 for i, b in enumerate(boards)]
        new = {name: max(float(np.sqrt(np.mean(np.concatenate(r).ravel() ** 2))), 1e-3)
               for name, r in (("plate", res_v), ("board", res_b)) if r}
        keep_v = [np.abs(r).max(axis=1) <= outlier_sigma * new["plate"] for r in res_v]
        keep_b = [np.abs(r).max(axis=1) <= outlier_sigma * new["board"] for r in res_b]
        dropped = sum(int((~k).sum()) for k in keep_v + keep_b)
        converged = dropped == 0 and all(abs(new[k] / sigma[k] - 1) < 0.05 for k in new)
        sigma.update(new)
        if dropped:
            outliers += dropped
            views = [PlateView(v.name, v.angle_deg, v.obj[k], v.uv[k])
                     for v, k in zip(views, keep_v, strict=True)]
            boards = [BoardView(b.name, b.obj[k], b.uv[k], b.R0, b.t0)
                      for b, k in zip(boards, keep_b, strict=True)]
        if converged:
            break
    problem = _solve(views, boards, state, sigma, angle_sigma_deg, max_iterations,
                     refine_intrinsics)
    return _solution(views, boards, state, problem, sigma, outliers, refine_intrinsics)


def _solve(views, boards, state: RigState, sigma, angle_sigma_deg, max_iterations,
           refine_intrinsics: bool):
    problem = pyceres.Problem()
    n_intr = len(state.intr)
    for i, v in enumerate(views):
        problem.add_residual_block(ViewCost(v, state.R_ca0, n_intr, sigma["plate"]), None,
                                   [state.intr, state.w_ca, state.t_ca, state.tilt, state.t_ap,
                                    state.theta[i]])
        problem.add_residual_block(AnglePrior(np.radians(v.angle_deg),
                                              np.radians(angle_sigma_deg)),
                                   None, [state.theta[i]])
    for i, b in enumerate(boards):
        problem.add_residual_block(BoardCost(b, n_intr, sigma["board"]), None,
                                   [state.intr, state.w_b[i], state.t_b[i]])
    if not refine_intrinsics:
        problem.set_parameter_block_constant(state.intr)
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.DENSE_QR
    options.max_num_iterations = max_iterations
    options.function_tolerance = 1e-12
    options.parameter_tolerance = 1e-12
    options.gradient_tolerance = 1e-12
    summary = pyceres.SolverSummary()
    pyceres.solve(options, problem, summary)
    return problem


def _pixel_residuals(obj: np.ndarray, T: np.ndarray, intr: np.ndarray,
                     uv: np.ndarray) -> np.ndarray:
    proj, _ = _project(obj @ T[:3, :3].T + T[:3, 3], intr)
    return proj - uv


def _solution(views, boards, state: RigState, problem, sigma, outliers,
              refine_intrinsics: bool) -> RigSolution:
    blocks = [state.w_ca, state.t_ca, state.tilt, state.t_ap]
    if refine_intrinsics:
        blocks = [state.intr, *blocks]
    pairs = []
    for i, a in enumerate(blocks):
        pairs += [(a, b) for b in blocks[i:]]
        pairs += [(a, th) for th in state.theta]
    pairs += [(th, th) for th in state.theta]
    cov = pyceres.Covariance(pyceres.CovarianceOptions())
    if not cov.compute(pairs, problem):
        raise LumirigError("calibration: the rig model's covariance is rank deficient (are "
                           "the views all at one angle?)")
    pose_blocks = blocks[-4:]
    sizes = [3, 3, 2, 2, 1]

    def joint(i: int) -> np.ndarray:
        """Marginal covariance (11, 11) of (w_ca, t_ca, tilt, t_ap, theta_i)."""
        group = [*pose_blocks, state.theta[i]]
        out = np.zeros((11, 11))
        offs = np.cumsum([0, *sizes])
        for a in range(5):
            for b in range(5):
                x, y = (a, b) if a <= b else (b, a)
                block = np.asarray(cov.get_covariance_block(group[x], group[y]))
                block = block if a <= b else block.T
                out[offs[a]:offs[a + 1], offs[b]:offs[b + 1]] = block
        return out

    base = np.concatenate([state.w_ca, state.t_ca, state.tilt, state.t_ap])
    poses, rot_std, centre_std, view_rms = [], [], [], []
    residuals = []
    for i, v in enumerate(views):
        T = state.cam_from_object(i)
        poses.append(T)
        C = joint(i)
        J_rot, J_c = _derived_jacobians(state, i, base)
        rot_std.append(np.sqrt(np.maximum(np.diag(J_rot @ C @ J_rot.T), 0)))
        centre_std.append(np.sqrt(np.maximum(np.diag(J_c @ C @ J_c.T), 0)))
        r = _pixel_residuals(v.obj, T, state.intr, v.uv)
        residuals.append(r)
        view_rms.append(float(np.sqrt((r**2).sum(axis=1).mean())))
    flat = np.concatenate(residuals)
    cov_wt = joint(0)[:6, :6]
    centre, centre_cov = _camera_centre(state, cov_wt)
    if refine_intrinsics:
        # Conditional on the intrinsics (what a check against the same camera compares).
        c_ii = np.asarray(cov.get_covariance_block(state.intr, state.intr))
        c_iw = np.c_[np.asarray(cov.get_covariance_block(state.intr, state.w_ca)),
                     np.asarray(cov.get_covariance_block(state.intr, state.t_ca))]
        cov_wt = cov_wt - c_iw.T @ np.linalg.solve(c_ii, c_iw)
    _, centre_cov_fixed = _camera_centre(state, cov_wt)
    R_ca = state.rot_ca()
    C_w = np.asarray(cov.get_covariance_block(state.w_ca, state.w_ca))
    d_dir = -hat(R_ca[:, 2]) @ left_jacobian(state.w_ca)
    dir_cov = d_dir @ C_w @ d_dir.T
    cam_from_axis = np.eye(4)
    cam_from_axis[:3, :3], cam_from_axis[:3, 3] = R_ca, state.t_ca
    theta_std = np.array([np.sqrt(np.asarray(cov.get_covariance_block(t, t))[0, 0])
                          for t in state.theta])
    intr_std = (np.sqrt(np.maximum(np.diag(cov.get_covariance_block(state.intr, state.intr)),
                                   0)) if refine_intrinsics else np.zeros(len(state.intr)))
    board_res = [_pixel_residuals(b.obj, state.board_pose(i, b), state.intr, b.uv)
                 for i, b in enumerate(boards)]
    board_flat = np.concatenate(board_res) if board_res else np.zeros((0, 2))
    return RigSolution(
        views=[v.name for v in views], cam_from_object=poses, rotation_std_rad=rot_std,
        centre_std_m=centre_std, axis_point_cam=state.t_ca.copy(),
        axis_direction_cam=R_ca[:, 2].copy(),
        axis_direction_std_rad=float(np.sqrt(max(np.trace(dir_cov), 0.0))),
        cam_from_axis=cam_from_axis, camera_centre_axis_m=centre,
        camera_centre_axis_std_m=np.sqrt(np.maximum(np.diag(centre_cov), 0.0)),
        camera_centre_axis_std_fixed_camera_m=np.sqrt(np.maximum(np.diag(centre_cov_fixed),
                                                                 0.0)),
        plate_tilt_rad=state.tilt.copy(),
        plate_offset_m=state.t_ap.copy(),
        angles_deg=np.degrees([float(t[0]) for t in state.theta]),
        angles_std_deg=np.degrees(theta_std),
        rms_px=float(np.sqrt((flat**2).sum(axis=1).mean())), view_rms_px=view_rms,
        points_used=len(flat) + len(board_flat), outliers=outliers, sigma_px=sigma["plate"],
        intrinsics=state.intr.copy(), intrinsics_std=intr_std,
        board_rms_px=float(np.sqrt((board_flat**2).sum(axis=1).mean())) if len(board_flat)
        else None,
    )


def _camera_centre(state: RigState, cov_wt: np.ndarray,
                   step: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """The camera centre (3,) in the axis frame and its covariance (3, 3), from the
    covariance (6, 6) of (w_ca, t_ca)."""
    def centre(x: np.ndarray) -> np.ndarray:
        R = exp_so3(x[:3]) @ state.R_ca0
        return -R.T @ x[3:]

    x0 = np.r_[state.w_ca, state.t_ca]
    J = np.zeros((3, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = step
        J[:, k] = (centre(x0 + d) - centre(x0 - d)) / (2 * step)
    return centre(x0), J @ cov_wt @ J.T


def _derived_jacobians(state: RigState, i: int, base: np.ndarray,
                       step: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians (3, 11) of view i's rotation error vector (camera frame, rad) and camera
    centre in the object frame (m) with respect to (w_ca, t_ca, tilt, t_ap, theta_i), by
    central differences of the closed-form pose (a handful of 3x3 products)."""
    x0 = np.r_[base, state.theta[i]]
    T0 = _pose_at(state, x0)
    J_rot = np.zeros((3, 11))
    J_c = np.zeros((3, 11))
    for k in range(11):
        d = np.zeros(11)
        d[k] = step
        Tp, Tm = _pose_at(state, x0 + d), _pose_at(state, x0 - d)
        J_rot[:, k] = (_vee(Tp[:3, :3] @ T0[:3, :3].T) - _vee(Tm[:3, :3] @ T0[:3, :3].T)) / (
            2 * step)
        J_c[:, k] = (_centre(Tp) - _centre(Tm)) / (2 * step)
    return J_rot, J_c


def _pose_at(state: RigState, x: np.ndarray) -> np.ndarray:
    R_ca = exp_so3(x[0:3]) @ state.R_ca0
    R_ap = exp_so3(np.r_[x[6:8], 0.0])
    Rz = rot_z(float(x[10]))
    T = np.eye(4)
    T[:3, :3] = R_ca @ Rz @ R_ap
    T[:3, 3] = R_ca @ Rz @ np.r_[x[8:10], 0.0] + x[3:6]
    return T


def _vee(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation close to the identity (exact to first order, without
    the loss of precision of an arccos)."""
    A = (R - R.T) / 2
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def _centre(T: np.ndarray) -> np.ndarray:
    return -T[:3, :3].T @ T[:3, 3]
