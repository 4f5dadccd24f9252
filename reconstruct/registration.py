"""A scan registered to the calibrated views by its silhouettes.

The unknown is ``object_from_scan``: a rotation, a translation and (for a scan whose units are
unknown) a scale. The start needs nothing from the user: the scan's principal frame is turned
onto the visual hull's in every way an object's axes can be matched (24 axis assignments, each
turned about the hull's most distinct axis in 15 degree steps), and the candidates whose
points fall best inside the masks (and whose holes face away from the cameras: a symmetric
object's silhouettes cannot tell it upside down) are refined in turn until one agrees with
every mask without showing the scan's inside through a hole.
Each is refined as silhouette alignment: the scan's
outline points in every view (its contour generators, found anew at each round as in ICP) are
moved onto the mask's border, residuals in pixels of the mask's signed distance, solved with
pyceres (analytic Jacobians through OpenCV's distortion). Of the refined candidates the one
whose silhouettes agree best with the masks, less the share that shows the inside, wins.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pyceres
import trimesh
from scipy.spatial.transform import Rotation

from reconstruct.camera import Camera, transform
from reconstruct.silhouette import MeshSilhouettes
from reconstruct.threads import thread_map
from reconstruct.visual_hull import SilhouetteView
from rig.errors import LumirigError

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
YAW_STEP_DEG = 15.0
REFINED_CANDIDATES = 4
ACCEPT_IOU = 0.97  # a refined start whose every view agrees this well ends the search
ACCEPT_INSIDE = 0.002  # ... and shows the mesh's inside in at most this share of any silhouette
ROUNDS = 8
HUBER_PX = 1.5
BORDER_FLOOR_PX = 0.2  # a mask border's error where the images place it well (0.15-0.25 px)
COARSE = 4  # the start's scoring runs at a quarter of the resolution
STRAY_FRACTION = 0.01  # a connected piece with fewer faces than this share of the largest
ARCS = 12  # stretches of each view's outline whose mask errors are taken as one
HOLE_SHARE = 0.002  # a scan missing this share of its area has a hole that must face away
SCAN_ACCURACY_M = 5e-5  # a structured-light scanner's stated accuracy (the simulated one's noise)
SHAPE_LENGTH_M = 0.01  # how far a scan's shape error stays alike (decisions/0017)


@dataclass(frozen=True)
class Pose:
    """``object_from_scan`` as scale ``s``, rotation ``R`` (3, 3) and translation ``t`` (3,):
    an object-frame point (metres) is ``s R x + t`` of the scan point ``x``."""

    s: float
    R: np.ndarray
    t: np.ndarray

    def matrix(self) -> np.ndarray:
        """The 4x4 similarity transform."""
        m = np.eye(4)
        m[:3, :3] = self.s * self.R
        m[:3, 3] = self.t
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Scan points (N, 3) in the object frame."""
        return self.s * points @ self.R.T + self.t


@dataclass(frozen=True)
class ViewAgreement:
    """How a registered mesh's silhouette agrees with one view's mask: intersection over
    union, the mean and largest distance (px) of its outline from the mask's border, and the
    pixels (share of the silhouette) that show the mesh's inside through a hole."""

    name: str
    iou: float
    contour_mean_px: float
    contour_max_px: float
    inside_share: float = 0.0


@dataclass(frozen=True)
class Registration:
    """The registered pose, the standard deviations of its parameters (rotation about the
    object frame's axes in degrees (3,), translation in mm (3,), relative scale or None when
    fixed; the scan's stated accuracy in mm included), the per-view agreement and the
    residual RMS (px) of the outline points."""

    pose: Pose
    rotation_std_deg: np.ndarray
    translation_std_mm: np.ndarray
    scale_std_rel: float | None
    views: list[ViewAgreement]
    rms_px: float
    points: int
    scan_accuracy_mm: float


def clean_scan(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int]:
    """The scan without stray pieces (connected pieces smaller than ``STRAY_FRACTION`` of the
    largest), and how many faces were dropped."""
    pieces = mesh.split(only_watertight=False)
    if len(pieces) == 0:
        raise LumirigError("the scan has no connected triangles")
    largest = max(len(p.faces) for p in pieces)
    kept = [p for p in pieces if len(p.faces) >= STRAY_FRACTION * largest]
    out = trimesh.util.concatenate(kept) if len(kept) > 1 else kept[0]
    return out, len(mesh.faces) - len(out.faces)


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (N, 3, 3) of vectors (N, 3)."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def _left_jacobian(w: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian (3, 3) at rotation vector ``w``."""
    theta = float(np.linalg.norm(w))
    k = _skew(w[None])[0]
    if theta < 1e-8:
        return np.eye(3) + 0.5 * k
    return (np.eye(3) + (1 - np.cos(theta)) / theta**2 * k
            + (theta - np.sin(theta)) / theta**3 * k @ k)


def _projection_jacobian(camera: Camera, pc: np.ndarray) -> np.ndarray:
    """d(distorted pixel)/d(camera point) (N, 2, 3) of OpenCV's model."""
    k1, k2, p1, p2, k3 = np.r_[np.ravel(camera.dist)[:5], np.zeros(5)][:5]
    z = pc[:, 2]
    x, y = pc[:, 0] / z, pc[:, 1] / z
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
    dxd_dx = radial + x * dradial * 2 * x + 2 * p1 * y + p2 * 6 * x
    dxd_dy = x * dradial * 2 * y + 2 * p1 * x + p2 * 2 * y
    dyd_dx = y * dradial * 2 * x + p1 * 2 * x + 2 * p2 * y
    dyd_dy = radial + y * dradial * 2 * y + p1 * 6 * y + 2 * p2 * x
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    J = np.zeros((len(pc), 2, 3))
    for row, (a, b), f in ((0, (dxd_dx, dxd_dy), fx), (1, (dyd_dx, dyd_dy), fy)):
        J[:, row, 0] = f * a / z
        J[:, row, 1] = f * b / z
        J[:, row, 2] = -f * (a * x + b * y) / z
    return J


class OutlineCost(pyceres.CostFunction):
    """Residuals (N,) in pixels: the mask's signed distance at each outline point's image,
    Huber-weighted from the round's start; blocks: rotation vector (3, applied before the
    round's rotation), translation (3, metres), log scale (1)."""

    def __init__(self, points: np.ndarray, view_of: np.ndarray, views: list[SilhouetteView],
                 camera: Camera, weights: np.ndarray) -> None:
        super().__init__()
        self.set_num_residuals(len(points))
        self.set_parameter_block_sizes([3, 3, 1])
        self.points, self.view_of, self.views = points, view_of, views
        self.camera, self.weights = camera, weights

    def evaluate(self, w: np.ndarray, t: np.ndarray, log_s: float, jacobian: bool = False):
        """Residuals (N,) and, with ``jacobian``, their Jacobians (N, 3), (N, 3), (N, 1)."""
        R = Rotation.from_rotvec(w).as_matrix()
        s = float(np.exp(log_s))
        ry = self.points @ R.T
        obj = s * ry + t
        res = np.zeros(len(obj))
        grads = np.zeros((len(obj), 2))
        pcs = np.zeros_like(obj)
        for k, view in enumerate(self.views):
            sel = self.view_of == k
            pc = transform(view.cam_from_object, obj[sel])
            value, grad, ok = view.field.sample(self.camera.project(pc))
            ok &= self.camera.in_domain(pc)
            res[sel] = np.where(ok, value, 0.0)
            grads[sel] = np.where(ok[:, None], grad, 0.0)
            pcs[sel] = pc
        res *= self.weights
        if not jacobian:
            return res, None
        C = np.stack([v.cam_from_object[:3, :3] for v in self.views])[self.view_of]
        dr_dpc = np.einsum("ni,nij->nj", grads * self.weights[:, None],
                           _projection_jacobian(self.camera, pcs))
        dr_dobj = np.einsum("nj,njk->nk", dr_dpc, C)
        dobj_dw = -s * _skew(ry) @ _left_jacobian(w)
        return res, (np.einsum("nk,nkj->nj", dr_dobj, dobj_dw), dr_dobj,
                     (dr_dobj * (s * ry)).sum(axis=1, keepdims=True))

    def Evaluate(self, parameters, residuals, jacobians) -> bool:  # noqa: N802 (pyceres API)
        w, t, log_s = np.array(parameters[0]), np.array(parameters[1]), parameters[2][0]
        res, jac = self.evaluate(w, t, log_s, jacobians is not None)
        residuals[:] = res
        if jacobians is not None:
            for k in range(3):
                if jacobians[k] is not None:
                    jacobians[k][:] = np.ascontiguousarray(jac[k]).ravel()
        return True


def _outline(silhouettes: MeshSilhouettes, views: list[SilhouetteView],
             pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outline points (N, 3, scan frame) of every view at ``pose``, the scan's normals there
    (N, 3) and their view (N,)."""
    matrix = pose.matrix()
    found = thread_map(lambda view: silhouettes.contour_points(view.cam_from_object, matrix),
                       views)
    owner = [np.full(len(p), k) for k, (p, _) in enumerate(found)]
    return (np.concatenate([p for p, _ in found]), np.concatenate([n for _, n in found]),
            np.concatenate(owner))


def _round_cost(silhouettes: MeshSilhouettes, views: list[SilhouetteView], camera: Camera,
                pose: Pose) -> tuple[OutlineCost, np.ndarray]:
    """The cost of one round: the outline at ``pose``, Huber weights from its residuals; and
    the scan's normals at the outline points (N, 3, turned by the pose's rotation)."""
    pts, normals, owner = _outline(silhouettes, views, pose)
    if len(pts) < 10:
        raise LumirigError("registration: the scan's outline left every view")
    y = pts @ pose.R.T
    r0, _ = OutlineCost(y, owner, views, camera, np.ones(len(y))).evaluate(
        np.zeros(3), pose.t, np.log(pose.s))
    a = np.abs(r0)
    weights = np.where(a <= HUBER_PX, 1.0, np.sqrt(HUBER_PX / np.maximum(a, 1e-12)))
    weights = weights * _border_weights(y, owner, views, camera, pose)
    return OutlineCost(y, owner, views, camera, weights), normals @ pose.R.T


def _border_weights(points: np.ndarray, view_of: np.ndarray, views: list[SilhouetteView],
                    camera: Camera, pose: Pose) -> np.ndarray:
    """Per outline point (N,), turned by the pose's rotation (N, 3), the weight its view's
    mask border deserves where the point falls (:meth:`MaskField.border_weight`): a border
    the images cannot place, such as the object's foot in its own shadow, counts for less."""
    weights = np.ones(len(points))
    for k, view in enumerate(views):
        sel = view_of == k
        uv = camera.project(transform(view.cam_from_object, pose.s * points[sel] + pose.t))
        weights[sel] = view.field.border_weight(uv, BORDER_FLOOR_PX)
    return weights


def refine(silhouettes: MeshSilhouettes, views: list[SilhouetteView], camera: Camera,
           pose: Pose, scale_free: bool, accuracy_m: float = SCAN_ACCURACY_M
           ) -> tuple[Pose, np.ndarray, float, int]:
    """Silhouette alignment from ``pose``: the refined pose, the covariance (7, 7) of
    (rotation vector, translation, log scale), the RMS (px) of the outline residuals and how
    many there are. The covariance is the fit's (:func:`_covariance`) plus that of the
    scan's shape error of ``accuracy_m`` (metres; :func:`_shape_covariance`), which its own
    silhouettes cannot show: a scanner's grid cuts an object's ridges, and the outline
    runs along them."""
    for _ in range(ROUNDS):
        cost, _ = _round_cost(silhouettes, views, camera, pose)
        w, t, log_s = np.zeros(3), pose.t.copy(), np.array([np.log(pose.s)])
        problem = pyceres.Problem()
        problem.add_residual_block(cost, None, [w, t, log_s])
        if not scale_free:
            problem.set_parameter_block_constant(log_s)
        options = pyceres.SolverOptions()
        options.linear_solver_type = pyceres.LinearSolverType.DENSE_QR
        options.max_num_iterations = 20
        pyceres.solve(options, problem, pyceres.SolverSummary())
        step = max(float(np.linalg.norm(w)), float(np.linalg.norm(t - pose.t)) / 0.1,
                   abs(float(log_s[0]) - np.log(pose.s)))
        pose = Pose(float(np.exp(log_s[0])), Rotation.from_rotvec(w).as_matrix() @ pose.R, t)
        if step < 1e-5:
            break
    cost, normals = _round_cost(silhouettes, views, camera, pose)
    at = (np.zeros(3), pose.t, np.log(pose.s))
    res, jac = cost.evaluate(*at, jacobian=True)
    J = np.concatenate(jac, axis=1)[:, : 7 if scale_free else 6]
    grown = OutlineCost(cost.points + accuracy_m / pose.s * normals, cost.view_of, cost.views,
                        camera, cost.weights).evaluate(*at)[0]
    shape = _shape_covariance(np.linalg.pinv(J), grown - res, pose.s * cost.points + pose.t)
    cov = np.zeros((7, 7))
    cov[: J.shape[1], : J.shape[1]] = _covariance(J, res, _arcs(cost, camera, pose)) + shape
    return pose, cov, float(np.sqrt(np.mean(res**2))), len(res)


def _shape_covariance(solve: np.ndarray, change: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The pose's covariance (P, P) from the scan's shape error: ``change`` (N,) is how each
    outline residual moves when the surface moves out by the scan's accuracy at its point
    (N, 3, object frame, metres), ``solve`` (P, N) the fit's least-squares solution. The
    error is an offset of the whole surface plus one that varies over it, correlated over
    ``SHAPE_LENGTH_M`` (Gaussian, cut at three lengths), each of the accuracy's size; the
    outline points are pooled in cells of half that length."""
    from scipy.spatial import cKDTree

    pull = solve * change[None, :]
    cell, of = np.unique(np.floor(points / (SHAPE_LENGTH_M / 2)).astype(np.int64), axis=0,
                         return_inverse=True)
    of = of.ravel()
    pooled = np.zeros((len(cell), solve.shape[0]))
    np.add.at(pooled, of, pull.T)
    centre = np.zeros((len(cell), 3))
    np.add.at(centre, of, points)
    centre /= np.bincount(of, minlength=len(cell))[:, None]
    i, j = cKDTree(centre).query_pairs(3 * SHAPE_LENGTH_M, output_type="ndarray").T
    near = np.exp(-((centre[i] - centre[j]) ** 2).sum(axis=1) / (2 * SHAPE_LENGTH_M**2))
    between = (pooled[i] * near[:, None]).T @ pooled[j]
    whole = pooled.sum(axis=0)
    return np.outer(whole, whole) + pooled.T @ pooled + between + between.T


def _arcs(cost: OutlineCost, camera: Camera, pose: Pose) -> np.ndarray:
    """The arc (N,) int of each outline point: its view and which of ``ARCS`` equal turns
    about the view's outline centre its image falls in."""
    obj = pose.s * cost.points + pose.t
    arc = np.zeros(len(obj), np.int64)
    for k, view in enumerate(cost.views):
        sel = cost.view_of == k
        uv = camera.project(transform(view.cam_from_object, obj[sel]))
        d = uv - uv.mean(axis=0)
        turn = np.floor((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi) * ARCS)
        arc[sel] = k * ARCS + np.clip(turn.astype(np.int64), 0, ARCS - 1)
    return arc


def _covariance(J: np.ndarray, res: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """The parameters' covariance (P, P) from Jacobian ``J`` (N, P) and residuals (N,): the
    larger (per parameter) of the textbook one, scaled by the residual variance, and the
    cluster-robust one with each arc of outline a cluster. A mask's errors are not
    independent along its border (a shadow or a dark rim moves a stretch of it), which the
    textbook covariance takes for as many independent measurements as there are points."""
    A = np.linalg.pinv(J.T @ J)
    var = float(res @ res) / max(len(res) - J.shape[1], 1)
    scores = np.zeros((int(arc.max()) + 1, J.shape[1]))
    np.add.at(scores, arc, J * res[:, None])
    groups = int((np.abs(scores).sum(axis=1) > 0).sum())
    robust = A @ (scores.T @ scores) @ A * groups / max(groups - 1, 1)
    textbook = A * var
    scale = np.sqrt(np.maximum(np.diag(robust), np.diag(textbook))
                    / np.maximum(np.diag(textbook), 1e-300))
    return textbook * np.outer(scale, scale)


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid (3,), principal axes (3, 3, columns) and variances (3,) of points (N, 3)."""
    c = points.mean(axis=0)
    lam, vec = np.linalg.eigh(np.cov((points - c).T))
    if np.linalg.det(vec) < 0:
        vec[:, 2] *= -1
    return c, vec, lam


def _axis_maps() -> list[np.ndarray]:
    """The 24 proper signed permutation matrices (axis assignments)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


def candidates(scan: trimesh.Trimesh, hull: trimesh.Trimesh, views: list[SilhouetteView],
               camera: Camera, scale: float | None, seed: int = 0) -> list[Pose]:
    """Start poses, best first: the scan's principal frame on the hull's in every axis
    assignment and turn about the hull's most distinct axis, scored by how well scan points
    fall inside the masks and cover them. ``scale`` None: from the two shapes' spreads."""
    p = np.asarray(trimesh.sample.sample_surface(scan, 4000, seed=seed)[0])
    q = np.asarray(trimesh.sample.sample_surface(hull, 4000, seed=seed)[0])
    cp, ep, lp = _principal(p)
    cq, eq, lq = _principal(q)
    s = scale if scale is not None else float(np.sqrt(lq.sum() / lp.sum()))
    gaps = np.array([min(abs(lq[k] - lq[j]) for j in range(3) if j != k) for k in range(3)])
    axis = eq[:, int(np.argmax(gaps / lq))]
    yaws = [Rotation.from_rotvec(axis * np.radians(a)).as_matrix()
            for a in np.arange(0, 360, YAW_STEP_DEG)]
    small = [(v, _coarse_mask(v)) for v in views]
    hole = _hole(scan)
    size = float(np.linalg.norm(hole))
    hole = hole / max(size, 1e-300) * min(size / HOLE_SHARE, 1.0)
    eyes = np.array([np.linalg.inv(v.cam_from_object)[:3, 3] - cq for v in views])
    eyes /= np.linalg.norm(eyes, axis=1, keepdims=True)
    scored = []
    for g in _axis_maps():
        for yaw in yaws:
            R = yaw @ eq @ g @ ep.T
            t = cq - s * R @ cp
            facing = np.maximum(eyes @ (R @ hole), 0.0).mean()
            scored.append((_score(s * p @ R.T + t, small, camera) - facing, Pose(s, R, t)))
    scored.sort(key=lambda x: -x[0])
    return [pose for _, pose in scored]



def _hole(scan: trimesh.Trimesh) -> np.ndarray:
    """The scan's missing surface as one vector (3,): the direction its holes face (minus
    the vector area of its faces, zero for a closed surface) times their share of the area.
    A scanner leaves its holes where it cannot look, underneath, where the cameras of a
    turntable cannot look either; a start that turns them to the cameras is scored down by
    as much as its hole faces them (in full from ``HOLE_SHARE`` of the area missing: the
    silhouettes of a symmetric object match as well upside down, a few hundredths apart)."""
    area = np.asarray(scan.area_faces)
    missing = -(np.asarray(scan.face_normals) * area[:, None]).sum(axis=0)
    return missing / max(float(area.sum()), 1e-300)


def _coarse_mask(view: SilhouetteView) -> np.ndarray:
    inside = view.field.sdf <= 0
    h, w = inside.shape
    return inside[: h // COARSE * COARSE, : w // COARSE * COARSE].reshape(
        h // COARSE, COARSE, w // COARSE, COARSE).any(axis=(1, 3))


def _score(points: np.ndarray, small: list[tuple[SilhouetteView, np.ndarray]],
           camera: Camera) -> float:
    """Mean over views of (share of points inside the mask) x (share of the mask hit)."""
    total = 0.0
    for view, mask in small:
        pc = transform(view.cam_from_object, points)
        uv = camera.project(pc) / COARSE
        col, row = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
        ok = (col >= 0) & (col < mask.shape[1]) & (row >= 0) & (row < mask.shape[0])
        ok &= camera.in_domain(pc)
        hit = np.zeros_like(mask)
        hit[row[ok], col[ok]] = True
        inside = mask[row[ok], col[ok]].sum() / len(points)
        total += inside * (hit & mask).sum() / max(mask.sum(), 1)
    return total / len(small)


def agreement(silhouettes: MeshSilhouettes, views: list[SilhouetteView], pose: Pose,
              masks: list[np.ndarray]) -> list[ViewAgreement]:
    """Per view, the registered silhouette against the mask, over the pixels and outline
    points whose side the images tell (``MaskField.unknown`` left out)."""
    out = []
    for view, mask in zip(views, masks, strict=True):
        faces = silhouettes.first_faces(view.cam_from_object, pose.matrix())
        drawn = faces >= 0
        known = True if view.field.unknown is None else ~view.field.unknown
        iou = float((drawn & mask & known).sum() / max(((drawn | mask) & known).sum(), 1))
        pts, _ = silhouettes.contour_points(view.cam_from_object, pose.matrix())
        cam_from_scan = view.cam_from_object @ pose.matrix()
        pc = transform(cam_from_scan, pts)
        uv = silhouettes.camera.project(pc)
        d, _, ok = view.field.sample(uv)
        ok &= silhouettes.camera.in_domain(pc) & view.field.known(uv)
        d = np.abs(d[ok]) if ok.any() else np.array([np.inf])
        inside = silhouettes.inside_seen(view.cam_from_object, pose.matrix(), faces)
        out.append(ViewAgreement(view.name, iou, float(d.mean()), float(d.max()),
                                 inside / max(int(drawn.sum()), 1)))
    return out


def register(scan: trimesh.Trimesh, hull: trimesh.Trimesh, views: list[SilhouetteView],
             masks: list[np.ndarray], camera: Camera, scale: float | None,
             accuracy_m: float = SCAN_ACCURACY_M) -> Registration:
    """Register ``scan`` (cleaned) to the views; ``scale`` fixed (metres per scan unit) or
    None to estimate it; ``accuracy_m`` the scan's accuracy (metres), which the standard
    deviations include."""
    silhouettes = MeshSilhouettes(camera, scan)
    best = None
    for start in candidates(scan, hull, views, camera, scale)[:REFINED_CANDIDATES]:
        pose, cov, rms, n = refine(silhouettes, views, camera, start, scale is None,
                                   accuracy_m)
        agree = agreement(silhouettes, views, pose, masks)
        score = float(np.mean([a.iou - a.inside_share for a in agree]))
        if best is None or score > best[0]:
            best = (score, pose, cov, rms, n, agree)
        if min(a.iou for a in agree) >= ACCEPT_IOU and \
                max(a.inside_share for a in agree) <= ACCEPT_INSIDE:
            break
    _, pose, cov, rms, n, agree = best
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return Registration(pose, np.degrees(std[:3]), std[3:6] * 1000.0,
                        float(std[6]) if scale is None else None, agree, rms, n,
                        accuracy_m * 1000.0)
