"""Radiance images of the simulated scene: G-buffers per angle, shading per LED, in numpy.

pyrender (through ``reconstruct.rasterize``) only decides visibility; every radiance value is
computed here: point lights with inverse-square falloff, the cosine term, cast shadows from a
depth map rendered at each LED, the ground-truth SVBRDF on the object, the printed albedo on
the plate, and mirror highlights of the LEDs' emitter spheres on the chrome spheres.
Interreflections are not simulated (a dark lab with one LED lit at a time).
"""

from __future__ import annotations

from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields

import numpy as np

from reconstruct.camera import transform
from reconstruct.gbuffer import GBuffer, SampleRays, WorldMesh, render_gbuffer
from reconstruct.gbuffer_kernel import hit_faces
from reconstruct.ggx import Ggx
from reconstruct.lafortune import Lafortune
from reconstruct.rasterize import Rasterizer
from reconstruct.rows import row_norms
from reconstruct.shading import LightGeometry
from reconstruct.shadow import ShadowMap
from rig.cores import cores
from sim.optics import add_point, blur_by_depth
from sim.radiance_sum import RadianceSum
from sim.scene import Scene, Surface

CACHED_VIEWS = 2
CHUNK = 1 << 20
SPECULAR_ITERATIONS = 30
VISIBLE_DEPTH_M = 2e-3  # a sphere sample this close in depth is the mirror point's surface


@dataclass
class View:
    """Everything about one view (turntable angle, board pose) that does not depend on the
    lights.

    The shading samples (N of them) are every supersample of a pixel that sees an edge (of a
    face, a material region or the print) and one exact sample at the centre of every other
    pixel (a smooth integrand: the centre value is its mean to second order, at 1/ss^2 of the
    cost). ``point`` (N, 3) world position, ``normal`` (N, 3), ``label`` (N,) surface,
    ``obj_point`` (N, 3) position in the frame of its part (the object frame; the board frame
    for board samples), ``pixel`` (N,) flat pixel index, ``weight`` (N,) its share of the
    pixel, ``print_albedo`` (N,) the diffuse albedo of plate and board samples (0 on the object
    and the mirrors), computed once per view, ``defocus_px`` (N,) the standard deviation of
    each sample's defocus blur (None: all in focus). ``shadows`` are the shadow maps of the
    LEDs used so far, ``unit_images`` their pixel radiance images (height, width, 3) for a
    radiant intensity of 1 W/sr, ``materials`` the object samples' BRDF parameters once an
    LED has lit them: per material, its samples' indices (ascending) and their parameters.
    """

    angle_deg: float
    poses: list[np.ndarray]
    point: np.ndarray
    normal: np.ndarray
    label: np.ndarray
    obj_point: np.ndarray
    pixel: np.ndarray
    weight: np.ndarray
    print_albedo: np.ndarray
    defocus_px: np.ndarray | None = None
    shadows: dict[int, ShadowMap] = field(default_factory=dict)
    unit_images: dict[int, np.ndarray] = field(default_factory=dict)
    materials: list[tuple[np.ndarray, Lafortune | Ggx]] | None = None


def _rows(params: Lafortune | Ggx, lo: int, hi: int) -> Lafortune | Ggx:
    """The parameters of samples ``lo`` to ``hi`` of per-sample ``params``."""
    return type(params)(**{f.name: getattr(params, f.name)[lo:hi] for f in fields(params)})


class SceneRenderer:
    """Renders radiance images of a :class:`Scene`; caches G-buffers per turntable angle.

    Use as a context manager, or call :meth:`close`, to drop the caches.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.rays = SampleRays.build(scene.camera, scene.config.render.supersample)
        self.rasterizer = Rasterizer(scene.parts)
        self._views: OrderedDict[tuple[float, int | None], View] = OrderedDict()
        self._centres: np.ndarray | None = None

    def close(self) -> None:
        """Drop the cached views."""
        self._views.clear()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def view(self, angle_deg: float, board_pose: int | None = None) -> View:
        """The light-independent part of a view (cached for the last few views), with the
        board in pose ``board_pose`` (None: no board in sight)."""
        key = (round(float(angle_deg), 9), board_pose)
        if key in self._views:
            self._views.move_to_end(key)
            return self._views[key]
        poses = self.scene.poses(angle_deg, board_pose)
        mesh = WorldMesh.build(self.scene.parts, self.scene.normals, poses)
        gb = self.gbuffer(angle_deg, board_pose, mesh)
        point, normal, face, pixel, weight = self._shading_samples(gb, mesh, poses)
        del gb  # the per-supersample buffer is not cached: only the shading samples are
        label = self.scene.labels[face].astype(np.int8)
        local = self._local(point, label, poses)
        depth = transform(self.scene.cam_from_world, point)[:, 2]
        view = View(angle_deg, poses, point, normal, label, local.astype(np.float32), pixel,
                    weight, self._print_albedo(label, local), self.scene.defocus_px(depth))
        self._views[key] = view
        while len(self._views) > CACHED_VIEWS:
            self._views.popitem(last=False)
        return view

    def gbuffer(self, angle_deg: float, board_pose: int | None = None,
                mesh: WorldMesh | None = None) -> GBuffer:
        """The full per-supersample G-buffer of a view (computed afresh, not cached)."""
        poses = self.scene.poses(angle_deg, board_pose)
        if mesh is None:
            mesh = WorldMesh.build(self.scene.parts, self.scene.normals, poses)
        return render_gbuffer(self.rays, self.rasterizer, mesh, self.scene.cam_from_world, poses)

    def _local(self, point: np.ndarray, label: np.ndarray, poses: list[np.ndarray]) -> np.ndarray:
        local = transform(np.linalg.inv(poses[0]), point)
        on_board = label == Surface.BOARD
        if on_board.any():
            local[on_board] = transform(np.linalg.inv(poses[1]), point[on_board])
        return local

    def _edge_key(self, point: np.ndarray, label: np.ndarray, poses: list[np.ndarray]):
        """Per sample, what must be equal across a pixel for it to count as smooth: the
        material region on the object, the printed albedo on the plate and the board."""
        local = self._local(point, label, poses)
        key = np.zeros(len(point))
        obj = label == Surface.OBJECT
        key[obj] = self.scene.field.region(local[obj])
        top = label == Surface.PLATE_TOP
        key[top] = self.scene.pattern.albedo(local[top, :2])
        board = label == Surface.BOARD
        if board.any():
            key[board] = self.scene.board.albedo(local[board, :2])
        return key

    def _shading_samples(self, gb: GBuffer, mesh: WorldMesh, poses: list[np.ndarray]):
        """(point, normal, face, pixel, weight) of the shading samples (see :class:`View`)."""
        ss2 = self.rays.supersample**2
        pix = self.rays.pixel[gb.index]
        if ss2 == 1:
            return gb.point, gb.normal, gb.face, pix, np.ones(len(pix), np.float32)
        label = self.scene.labels[gb.face]
        key = self._edge_key(gb.point, label, poses)
        starts = np.flatnonzero(np.r_[True, pix[1:] != pix[:-1]])
        counts = np.diff(np.r_[starts, len(pix)])
        group_pix = pix[starts]
        face = gb.face
        smooth = (counts == ss2)
        smooth &= np.minimum.reduceat(face, starts) == np.maximum.reduceat(face, starts)
        smooth &= np.minimum.reduceat(key, starts) == np.maximum.reduceat(key, starts)
        cand_pix, cand_face = group_pix[smooth], face[starts[smooth]]
        world_from_cam = np.linalg.inv(self.scene.cam_from_world)
        dirs = self._centre_dirs()[cand_pix].astype(np.float64) @ world_from_cam[:3, :3].T
        t, bary, ok = hit_faces(world_from_cam[:3, 3], dirs, mesh.triangles, cand_face)
        centre_pix, centre_face = cand_pix[ok], cand_face[ok]
        centre_point = world_from_cam[:3, 3] + t[ok, None] * dirs[ok]
        n = np.einsum("sk,skj->sj", bary[ok], mesh.corner_normals[centre_face])
        centre_normal = (n / row_norms(n)[:, None]).astype(np.float32)
        covered = np.zeros(self.scene.camera.width * self.scene.camera.height, bool)
        covered[centre_pix] = True
        rest = ~covered[pix]
        return (
            np.concatenate([centre_point, gb.point[rest]]),
            np.concatenate([centre_normal, gb.normal[rest]]),
            np.concatenate([centre_face, face[rest]]),
            np.concatenate([centre_pix, pix[rest]]).astype(np.int32),
            np.r_[np.ones(len(centre_pix)), np.full(rest.sum(), 1.0 / ss2)].astype(np.float32),
        )

    def _centre_dirs(self) -> np.ndarray:
        """Ray directions (P, 3) through the centre of every pixel (cached)."""
        if self._centres is None:
            cam = self.scene.camera
            vv, uu = np.divmod(np.arange(cam.width * cam.height), cam.width)
            self._centres = cam.rays(np.stack([uu, vv], axis=1).astype(np.float64)).astype(
                np.float32)
        return self._centres

    def shadow_map(self, view: View, led: int) -> ShadowMap:
        """Depth map from LED ``led`` (0-based) at this view's angle (cached with the view)."""
        if led not in view.shadows:
            centre, radius = self.scene.bounding_sphere()
            cfg = self.scene.config.render
            view.shadows[led] = ShadowMap.render(
                self.rasterizer, self.scene.led_positions[led], centre, radius,
                cfg.shadow_map_px, cfg.shadow_bias_m, view.poses,
            )
        return view.shadows[led]

    def _print_albedo(self, label: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Diffuse albedo (N,) of the printed plate, its side and the board; 0 elsewhere."""
        out = np.zeros(len(label), dtype=np.float32)
        top = label == Surface.PLATE_TOP
        out[top] = self.scene.pattern.albedo(local[top, :2])
        out[label == Surface.PLATE_SIDE] = self.scene.config.plate.paper_albedo
        board = label == Surface.BOARD
        if board.any():
            out[board] = self.scene.board.albedo(local[board, :2])
        return out

    def _materials(self, view: View) -> list[tuple[np.ndarray, Lafortune | Ggx]]:
        """The object samples' BRDF parameters, per material (cached with the view: they do
        not depend on the light)."""
        if view.materials is None:
            field_ = self.scene.field
            obj = np.nonzero(view.label == Surface.OBJECT)[0]
            point = view.obj_point[obj].astype(np.float64)
            region = field_.region(point)
            view.materials = [(obj[region == m], field_.params(m, point[region == m]))
                              for m in range(len(field_.materials))]
        return view.materials

    def _brdf(self, view: View, geom: LightGeometry, sl: slice) -> np.ndarray:
        """BRDF values of the shading samples ``sl``; 0 on the mirrors (handled separately)."""
        out = np.repeat((view.print_albedo[sl] / np.pi)[:, None].astype(np.float64), 3, axis=1)
        for idx, params in self._materials(view):
            lo, hi = np.searchsorted(idx, [sl.start, sl.stop])
            if hi > lo:
                at = idx[lo:hi] - sl.start
                out[at] = _rows(params, lo, hi).eval(geom.cos_i[at], geom.cos_o[at],
                                                     geom.cos_io[at])
        return out

    def sample_radiance(self, angle_deg: float, led: int,
                        board_pose: int | None = None) -> np.ndarray:
        """Radiance (N, 3) float32 of every shading sample in W/(sr m^2) per W/sr of LED
        ``led``."""
        view = self.view(angle_deg, board_pose)
        light = self.scene.led_positions[led]
        shadow = self.shadow_map(view, led)
        self._materials(view)  # before the chunks share it
        out = np.zeros((len(view.point), 3), dtype=np.float32)

        def chunk(sl: slice) -> None:
            point, normal = view.point[sl], view.normal[sl].astype(np.float64)
            geom = LightGeometry.of(point, normal, self.scene.eye, light)
            # Unlit samples get a visibility too (cheaper than gathering the lit ones): times
            # their factor of 0 it adds nothing.
            lit = geom.irradiance_factor() * shadow.visibility(point, normal)
            out[sl] = self._brdf(view, geom, sl) * lit[:, None]

        # Every sample's radiance is its own: chunks on the cores give the same numbers.
        step = min(CHUNK, -(-len(view.point) // cores()) or 1)
        with ThreadPoolExecutor(max_workers=cores()) as pool:
            list(pool.map(chunk, [slice(s, s + step) for s in range(0, len(view.point), step)]))
        return out

    def _albedo(self, view: View) -> np.ndarray:
        """Diffuse albedo (N, 3) of every sample: what a uniform ambient radiance reflects."""
        out = np.repeat(view.print_albedo[:, None].astype(np.float64), 3, axis=1)
        for idx, params in self._materials(view):
            out[idx] = params.rho_d if isinstance(params, Lafortune) else params.diffuse
        return out

    def _image(self, view: View, values: np.ndarray) -> np.ndarray:
        """The image (height, width, 3) the lens forms of per-shading-sample radiance
        ``values`` (N, 3): weighted sums per pixel through the PSF, each sample widened by
        its defocus where the lens has a focus distance."""
        cam = self.scene.camera
        defocus = np.zeros(len(view.pixel)) if view.defocus_px is None else view.defocus_px
        return blur_by_depth(view.pixel, values * view.weight[:, None], defocus,
                             (cam.height, cam.width), self.scene.psf_sigma_px)

    def unit_image(self, angle_deg: float, led: int, board_pose: int | None = None) -> np.ndarray:
        """Pixel radiance (height, width, 3) lit by LED ``led`` at 1 W/sr, highlights included
        (cached with the view: radiance is linear in the LEDs' intensities)."""
        view = self.view(angle_deg, board_pose)
        if led not in view.unit_images:
            image = self._image(view, self.sample_radiance(angle_deg, led, board_pose))
            self._add_highlights(image, view, led)
            view.unit_images[led] = image.astype(np.float32)
        return view.unit_images[led]

    def radiance(self, angle_deg: float, currents: dict[int, float],
                 board_pose: int | None = None) -> np.ndarray:
        """Pixel radiance image (height, width, 3) in W/(sr m^2), linear camera RGB, lit by
        LEDs ``{index (0-based): current A}``; each pixel is the mean over its supersamples."""
        return self.radiance_sum(angle_deg, currents, board_pose).image()

    def radiance_sum(self, angle_deg: float, currents: dict[int, float],
                     board_pose: int | None = None) -> RadianceSum:
        """:meth:`radiance` as the sum of the lit LEDs' unit images times their intensities
        and the ambient term, not yet added up."""
        cam = self.scene.camera
        terms: list[tuple[float, np.ndarray]] = []
        for led, current in currents.items():
            if current > 0:
                terms.append((self.scene.led_intensity(current),
                              self.unit_image(angle_deg, led, board_pose)))
        ambient = self.scene.config.render.ambient
        if ambient > 0:
            view = self.view(angle_deg, board_pose)
            terms.append((ambient, self._image(view, self._albedo(view))))
        return RadianceSum(tuple(terms), (cam.height, cam.width))

    def _add_highlights(self, image: np.ndarray, view: View, led: int) -> None:
        """Add each chrome sphere's mirror image of LED ``led`` at 1 W/sr: the emitter
        sphere's reflection, a fraction of a pixel across, through the lens's PSF (its
        Gaussian widened by the reflection's own extent and by the mirror point's defocus)
        and each pixel's area (:mod:`sim.optics`)."""
        scene = self.scene
        if len(scene.sphere_radii) == 0:
            return
        centres = transform(view.poses[0], scene.sphere_centres)
        light = scene.led_positions[led]
        eye = scene.eye
        p, n = specular_points(centres, scene.sphere_radii, light, eye)
        r_e = scene.config.leds.emitter_radius_m
        to_light = (light - p) / np.linalg.norm(light - p, axis=1, keepdims=True)
        e1 = np.cross(to_light, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(to_light, e1)
        uv = []
        for offset in (np.zeros_like(e1), r_e * e1, r_e * e2):
            q, _ = specular_points(centres, scene.sphere_radii, light + offset, eye)
            uv.append(scene.camera.project(transform(scene.cam_from_world, q)))
        a, b = uv[1] - uv[0], uv[2] - uv[0]
        area_px = np.pi * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        radiance_e = 1.0 / (np.pi * r_e**2)
        vis = self.shadow_map(view, led).visibility(p, n)
        defocus = self.scene.defocus_px(transform(scene.cam_from_world, p)[:, 2])
        for k in range(len(centres)):
            if vis[k] <= 0 or not self._sees(view, p[k], Surface.SPHERE + k):
                continue
            reflectance = scene.config.spheres[k].reflectance
            energy = reflectance * radiance_e * area_px[k] * vis[k]
            # A uniform disc of area A has a standard deviation of sqrt(A / pi) / 2 per axis.
            extent = np.sqrt(area_px[k] / np.pi) / 2.0
            sigma = np.sqrt(self.scene.psf_sigma_px**2 + extent**2
                            + (0.0 if defocus is None else defocus[k] ** 2))
            add_point(image, uv[0][k], energy * np.ones(3), sigma)

    def _sees(self, view: View, point: np.ndarray, label: int) -> bool:
        """Whether the camera sees ``point`` on surface ``label``: the nearest surface in the
        pixel it projects to is that surface, at its depth (not hidden behind another)."""
        cam = self.scene.camera
        local = transform(self.scene.cam_from_world, point[None])
        u, v = np.rint(cam.project(local)[0]).astype(int)
        if not (0 <= u < cam.width and 0 <= v < cam.height):
            return False
        here = np.nonzero(view.pixel == v * cam.width + u)[0]
        if len(here) == 0:
            return False
        depth = transform(self.scene.cam_from_world, view.point[here])[:, 2]
        nearest = int(np.argmin(depth))
        return bool(view.label[here[nearest]] == label
                    and abs(depth[nearest] - local[0, 2]) < VISIBLE_DEPTH_M)


def specular_points(
    centres: np.ndarray, radii: np.ndarray, light: np.ndarray, eye: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mirror-reflection points (K, 3) and normals (K, 3) of ``light`` seen from ``eye`` on
    spheres (``centres`` (K, 3), ``radii`` (K,)), by fixed-point iteration on the normal."""
    n = (light - centres) / np.linalg.norm(light - centres, axis=1, keepdims=True)
    n += (eye - centres) / np.linalg.norm(eye - centres, axis=1, keepdims=True)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for _ in range(SPECULAR_ITERATIONS):
        p = centres + radii[:, None] * n
        h = (light - p) / np.linalg.norm(light - p, axis=1, keepdims=True)
        h += (eye - p) / np.linalg.norm(eye - p, axis=1, keepdims=True)
        n = h / np.linalg.norm(h, axis=1, keepdims=True)
    return centres + radii[:, None] * n, n
