"""Resampling: lumitexels on the mesh and their radiance samples from every HDR image.

After the seed: each triangle takes its lumitexels from its best view (the one where most
pixel centres see it unoccluded and facing the camera), one per pixel centre that lands on it.
Each lumitexel then gets one sample per HDR image whose camera sees it (depth test against
the depth map of the calibrated camera, ray-cast exactly through the G-buffer), whose LED
lights it (shadow map from the calibrated LED position), with light and view inside the
grazing limit, the pixel footprint unsaturated and every frame's sigma known.
"""

from __future__ import annotations

import hashlib
import itertools
import logging
import threading
from dataclasses import dataclass

import numba
import numpy as np
import trimesh

from reconstruct.camera import Camera, transform
from reconstruct.chunk_map import ChunkMap, InProcess, split
from reconstruct.config import Lumitexels as LumitexelConfig
from reconstruct.gbuffer import SampleRays, WorldMesh, render_gbuffer
from reconstruct.heap import release_free_memory
from reconstruct.inputs import ImageInput, Inputs
from reconstruct.lumitexels import Lumitexels, local_frames
from reconstruct.rasterize import Part, Rasterizer
from reconstruct.shadow import ShadowMap
from reconstruct.threads import cores, thread_map
from rig.exr import read_exr_rows

log = logging.getLogger("lumirig.reconstruct")
CHUNK = 1 << 20
LIT = 0.999  # shadow-map visibility a sample must reach: penumbrae are left out


@dataclass(frozen=True)
class ViewHits:
    """Pixel centres of one view that see the object: flat ``pixel`` (H,), ``face`` (H,),
    ``bary`` (H, 3) float32, and the view's depth image (height, width) float32 of every
    surface (object and occluders; 0 where nothing is hit)."""

    pixel: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    depth: np.ndarray


class ObjectScene:
    """The object mesh and the chrome spheres, rasterized in the object frame."""

    def __init__(self, mesh: trimesh.Trimesh, occluders: list[tuple[np.ndarray, float]]):
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self.vertex_normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        parts = [Part(self.vertices, self.faces)]
        normals = [self.vertex_normals]
        for centre, radius in occluders:
            sphere = trimesh.creation.icosphere(subdivisions=3, radius=radius)
            parts.append(Part(np.asarray(sphere.vertices) + centre, np.asarray(sphere.faces)))
            normals.append(np.asarray(sphere.vertex_normals))
        self.parts, self.normals = parts, normals
        self.rasterizer = Rasterizer(parts)
        self.world = WorldMesh.build(parts, normals, [np.eye(4)] * len(parts))
        points = np.concatenate([p.vertices for p in parts])
        self.centre = (points.min(axis=0) + points.max(axis=0)) / 2
        self.radius = float(np.linalg.norm(points - self.centre, axis=1).max())

    @property
    def n_faces(self) -> int:
        """Faces of the object mesh (occluder faces are numbered after them)."""
        return len(self.faces)

    def surface(self, face: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) and unit interpolated normals (N, 3) at barycentrics of faces."""
        corners = self.faces[face]
        b = bary.astype(np.float64)
        point = np.einsum("nk,nkj->nj", b, self.vertices[corners])
        normal = np.einsum("nk,nkj->nj", b, self.vertex_normals[corners])
        return point, normal / np.linalg.norm(normal, axis=1, keepdims=True)


def view_hits(scene: ObjectScene, rays: SampleRays, cam_from_object: np.ndarray) -> ViewHits:
    """The pixel-centre G-buffer of one view (``rays`` with one sample per pixel), rendered
    over the object's box in the image and the reach of a footprint's ring around it."""
    poses = [np.eye(4)] * len(scene.parts)
    cam = rays.camera
    p_cam = transform(cam_from_object, scene.vertices)
    if np.all(p_cam[:, 2] > 0):  # else the whole frame: the box would not bound it
        uv = cam.project(p_cam)
        margin = 4  # pixels: a footprint and its ring reach two beyond a lumitexel's pixel
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - margin
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + margin
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width - 1), min(y1, cam.height - 1)
        if x0 > x1 or y0 > y1:  # wholly outside the frame
            none = np.zeros(0, dtype=np.int64)
            return ViewHits(none, none, np.zeros((0, 3), dtype=np.float32),
                            np.zeros((cam.height, cam.width), dtype=np.float32))
        rays = rays.crop(x0, y0, x1, y1)
    gb = render_gbuffer(rays, scene.rasterizer, scene.world, cam_from_object, poses)
    depth = np.zeros(cam.width * cam.height, dtype=np.float32)
    depth[rays.pixel[gb.index]] = gb.depth
    on_object = gb.face < scene.n_faces
    return ViewHits(rays.pixel[gb.index][on_object], gb.face[on_object],
                    gb.bary[on_object], depth.reshape(cam.height, cam.width))


def _eye(cam_from_object: np.ndarray) -> np.ndarray:
    return -cam_from_object[:3, :3].T @ cam_from_object[:3, 3]


def choose_lumitexels(scene: ObjectScene, hits: list[ViewHits], views: list[np.ndarray],
                      cos_limit: float) -> dict[str, np.ndarray]:
    """Per triangle its best view, and the lumitexels: that view's pixel centres on it.

    Returns ``position`` (L, 3), ``normal`` (L, 3), ``face`` (L,), ``bary`` (L, 3),
    ``best_view`` (L,).
    """
    counts = np.zeros((len(hits), scene.n_faces), dtype=np.int64)
    facing = []
    for v, (h, pose) in enumerate(zip(hits, views, strict=True)):
        point, normal = scene.surface(h.face, h.bary)
        to_eye = _eye(pose) - point
        cos_o = np.einsum("ij,ij->i", normal, to_eye) / np.linalg.norm(to_eye, axis=1)
        ok = cos_o > cos_limit
        facing.append(ok)
        counts[v] = np.bincount(h.face[ok], minlength=scene.n_faces)
    best = counts.argmax(axis=0)
    covered = counts.max(axis=0) > 0
    parts = {k: [] for k in ("face", "bary", "best_view")}
    for v, (h, ok) in enumerate(zip(hits, facing, strict=True)):
        keep = ok & (best[h.face] == v) & covered[h.face]
        parts["face"].append(h.face[keep].astype(np.int32))
        parts["bary"].append(h.bary[keep])
        parts["best_view"].append(np.full(int(keep.sum()), v, dtype=np.int16))
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["position"], normal = scene.surface(out["face"], out["bary"])
    out["normal"] = normal.astype(np.float32)
    return out


def _footprint(uv: np.ndarray, width: int, height: int):
    """Bilinear footprint of distorted pixel positions (N, 2): the top-left pixel (N,) x and
    y, weights (N, 4) of (x, y), (x+1, y), (x, y+1), (x+1, y+1), and whether it is inside."""
    x0 = np.floor(uv[:, 0]).astype(np.int64)
    y0 = np.floor(uv[:, 1]).astype(np.int64)
    inside = (x0 >= 1) & (y0 >= 1) & (x0 < width - 2) & (y0 < height - 2)
    x0, y0 = np.clip(x0, 1, width - 3), np.clip(y0, 1, height - 3)
    fx, fy = uv[:, 0] - x0, uv[:, 1] - y0
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return x0, y0, w, inside


_RING = [(dx, dy) for dy in (-1, 0, 1, 2) for dx in (-1, 0, 1, 2)]


@dataclass(frozen=True)
class ViewSight:
    """What one view sees of the lumitexels, whatever the light: ``index`` (m,) of the
    lumitexels facing it inside the grazing limit whose pixel footprint and its ring all show
    their surface, their footprint's top-left pixel ``x0``, ``y0`` (m,) and bilinear weights
    ``w`` (m, 4), and the unit directions ``to_eye`` (m, 3) in the object frame."""

    index: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    w: np.ndarray
    to_eye: np.ndarray


def view_sight(camera: Camera, cam_from_object: np.ndarray, depth: np.ndarray,
               position: np.ndarray, normal: np.ndarray,
               config: LumitexelConfig) -> ViewSight:
    """The lumitexels at ``position`` (L, 3) with ``normal`` that one view sees (its depth
    image (height, width) of every surface)."""
    cos_limit = np.cos(np.radians(config.grazing_limit_deg))
    to_eye = _eye(cam_from_object) - position
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    cos_o = np.einsum("ij,ij->i", normal, to_eye)
    idx = np.nonzero(cos_o > cos_limit)[0]
    p_cam = transform(cam_from_object, position[idx])
    uv = camera.project(p_cam)
    x0, y0, w, inside = _footprint(uv, camera.width, camera.height)
    z = p_cam[:, 2]
    # A head-on normal's cosine can round a hair above 1.
    slope = np.sqrt(np.maximum(1 - cos_o[idx] ** 2, 0.0)) / cos_o[idx]
    slope_px = np.sqrt(2) * z / camera.K[0, 0] * slope  # depth change over one pixel, m
    # The footprint's pixels and their neighbours must all show this surface: a pixel
    # integrates its whole area, so one beside an occlusion edge or the silhouette mixes in
    # what lies beyond it.
    seen = inside.copy()
    for dx, dy in _RING:
        d = depth[y0 + dy, x0 + dx]
        reach = 1.0 + max(abs(dx - 0.5), abs(dy - 0.5))
        seen &= (d > 0) & (np.abs(d - z) < config.depth_tolerance_m + reach * slope_px)
    idx = idx[seen]
    return ViewSight(idx, x0[seen], y0[seen], w[seen], to_eye[idx])


def image_samples(
    scene: ObjectScene, sight: ViewSight, image: ImageInput, position: np.ndarray,
    frames: np.ndarray, config: LumitexelConfig, shadow_px: int,
) -> dict[str, np.ndarray]:
    """The samples of one HDR image for lumitexels at ``position`` (L, 3) with local
    ``frames`` (L, 3, 3) (rows: tangent, bitangent, normal; :func:`local_frames`), of those
    its view sees (``sight``).

    Returns ``lumitexel`` (n,) indices, ``light_dir`` and ``view_dir`` (n, 3) local, ``value``
    and ``sigma`` (n, 3) in 1/sr.
    """
    cos_limit = np.cos(np.radians(config.grazing_limit_deg))
    idx = sight.index
    normal = frames[:, 2]
    to_light = image.light_object_m - position[idx]
    dist = np.linalg.norm(to_light, axis=1)
    to_light /= dist[:, None]
    near = np.einsum("ij,ij->i", normal[idx], to_light) > cos_limit
    if not near.any():
        return _empty()
    shadow = ShadowMap.render(scene.rasterizer, image.light_object_m, scene.centre,
                              scene.radius, shadow_px, config.shadow_bias_m)
    lit = np.zeros(len(idx), dtype=bool)
    lit[near] = fully_lit(shadow, position[idx[near]], normal[idx[near]])
    keep = np.nonzero(lit)[0]
    if not len(keep):
        return _empty()
    x0, y0, w = sight.x0[keep], sight.y0[keep], sight.w[keep]
    top = int(y0.min())
    channels, meta = read_exr_rows(image.path, ["RGB", "saturated", "sigma"], top,
                                   int(y0.max()) + 1, cores())
    value, sig, good = _footprint_values(
        x0, y0 - top, w, np.asarray(meta.get("cfa_2x2", [[0, 1], [1, 2]]), dtype=np.int64),
        top % 2, channels["RGB"], channels["saturated"], channels["sigma"])
    keep = keep[good]
    lumitexel = idx[keep]
    factor = dist[keep, None] ** 2 / image.scale
    frame = frames[lumitexel]
    return {
        "lumitexel": lumitexel,
        "light_dir": np.einsum("nij,nj->ni", frame, to_light[keep]).astype(np.float32),
        "view_dir": np.einsum("nij,nj->ni", frame, sight.to_eye[keep]).astype(np.float32),
        "value": (value[good] * factor).astype(np.float32),
        "sigma": (sig[good] * factor).astype(np.float32),
    }


def fully_lit(shadow: ShadowMap, position: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Whether the light reaches each point (S, 3) with normal (S, 3) over the whole of its
    filtered shadow-map footprint (S,): a point in a penumbra texel, which may lie inside the
    geometric shadow by up to a texel, gives no sample."""
    return shadow.visibility(position, normal) >= LIT


def _footprint_values(x0: np.ndarray, r0: np.ndarray, w: np.ndarray, cfa: np.ndarray,
                      parity: int, rgb: np.ndarray, saturated: np.ndarray,
                      sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bilinear value (n, 3) of each footprint (top-left pixel ``x0`` and row ``r0`` in
    the rows read, weights ``w`` (n, 4)), its sigma per channel (n, 3): the mean of the
    footprint's photosites of that colour (``cfa`` 2x2 at image rows of the rows' first
    ``parity``), and whether it is good: no pixel saturated or with an unknown sigma, every
    colour measured."""
    n = len(x0)
    value, sig, good = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=np.bool_)
    _footprints(x0.astype(np.int64), r0.astype(np.int64), np.ascontiguousarray(w), cfa,
                parity, rgb, saturated, sigma, value, sig, good)
    return value, sig, good


@numba.njit(cache=True, nogil=True)
def _footprints(x0, r0, w, cfa, parity, rgb, saturated, sigma, value, sig, good) -> None:
    for s in range(x0.shape[0]):
        for c in range(3):
            value[s, c] = 0.0
            sig[s, c] = 0.0
        h0 = h1 = h2 = 0
        bad = False
        for k in range(4):
            x, r = x0[s] + k % 2, r0[s] + k // 2
            for c in range(3):
                value[s, c] += w[s, k] * rgb[r, x, c]
            bad |= saturated[r, x] > 0 or sigma[r, x] < 0
            c = cfa[(r + parity) % 2, x % 2]
            sig[s, c] += sigma[r, x]
            if c == 0:
                h0 += 1
            elif c == 1:
                h1 += 1
            else:
                h2 += 1
        sig[s, 0] /= max(h0, 1)
        sig[s, 1] /= max(h1, 1)
        sig[s, 2] /= max(h2, 1)
        bad |= h0 == 0 or h1 == 0 or h2 == 0
        good[s] = not bad


def _empty() -> dict[str, np.ndarray]:
    z3 = np.zeros((0, 3), dtype=np.float32)
    return {"lumitexel": np.zeros(0, dtype=np.int64), "light_dir": z3, "view_dir": z3,
            "value": z3, "sigma": z3}


def heldout_images(count: int, every: int) -> np.ndarray:
    """Whether each of ``count`` images (sorted by angle, then LED) is kept out of fitting:
    one in each stretch of ``every``, shifted by one from stretch to stretch, so that with
    as many LEDs as ``every`` each angle gives up a different LED (none when 0)."""
    if every == 0:
        return np.zeros(count, dtype=bool)
    index = np.arange(count)
    return (index + index // every) % every == every // 2


@dataclass(frozen=True)
class SceneSource:
    """What builds the :class:`ObjectScene` in any process (a Dask worker too): the mesh,
    the occluders and a ``token`` naming them; the scene is built once per process."""

    mesh: trimesh.Trimesh
    occluders: list[tuple[np.ndarray, float]]
    token: str

    @classmethod
    def of(cls, mesh: trimesh.Trimesh, occluders: list[tuple[np.ndarray, float]]) -> SceneSource:
        """The source of ``mesh`` with ``occluders`` (centre (3,), radius m)."""
        h = hashlib.sha256(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
        for centre, radius in occluders:
            h.update(np.asarray([*centre, radius], dtype=np.float64).tobytes())
        return cls(mesh, occluders, h.hexdigest())

    def scene(self) -> ObjectScene:
        """This process's scene of the source (the last one built is kept)."""
        global _LAST_SCENE
        with _SCENE_LOCK:
            if _LAST_SCENE is None or _LAST_SCENE[0] != self.token:
                _LAST_SCENE = (self.token, ObjectScene(self.mesh, self.occluders), {})
            return _LAST_SCENE[1]

    def rays(self, camera: Camera) -> SampleRays:
        """One ray per pixel centre of ``camera``, kept with the scene."""
        self.scene()
        key = (camera.K.tobytes(), np.asarray(camera.dist).tobytes(), camera.width,
               camera.height)
        with _SCENE_LOCK:
            cache = _LAST_SCENE[2]
            if key not in cache:
                cache[key] = SampleRays.build(camera, 1)
            return cache[key]


_LAST_SCENE: tuple[str, ObjectScene, dict] | None = None
_SCENE_LOCK = threading.Lock()


def _visibility(shared: tuple[SceneSource, Camera, list[np.ndarray]],
                views: range) -> list[ViewHits]:
    """The pixel-centre G-buffers of ``views`` (one piece of the visibility step)."""
    source, camera, poses = shared
    scene, rays = source.scene(), source.rays(camera)
    # Rendering takes turns on the one GL context; the exact ray casts run side by side.
    return thread_map(lambda v: view_hits(scene, rays, poses[v]), views)


def _sampling(shared: tuple[SceneSource, Camera, np.ndarray, np.ndarray, LumitexelConfig],
              images: list[tuple[int, ImageInput, np.ndarray, np.ndarray]],
              ) -> list[tuple[int, dict[str, np.ndarray]]]:
    """The samples of ``images`` (index, image, cam_from_object, depth of its view): one
    piece of the sampling step. What a view sees is worked out once for its images; views,
    then images, run on one thread per core (reading an EXR and most of numpy release the
    GIL)."""
    source, camera, position, normal, config = shared
    scene = source.scene()
    frames = local_frames(normal)
    views = [list(g) for _, g in itertools.groupby(images, key=lambda item: item[1].view)]
    sights = thread_map(lambda group: view_sight(camera, group[0][2], group[0][3], position,
                                                 normal, config), views)

    def one(item: tuple[int, ImageInput, ViewSight]) -> tuple[int, dict[str, np.ndarray]]:
        i, image, sight = item
        got = image_samples(scene, sight, image, position, frames, config,
                            config.shadow_map_px)
        got["view"] = np.full(len(got["lumitexel"]), i, dtype=np.int16)
        return i, got

    return thread_map(one, [(i, image, sight) for group, sight in zip(views, sights,
                                                                      strict=True)
                            for i, image, _, _ in group])


def _pieces(count: int, run: ChunkMap) -> list[range]:
    """``count`` views cut into the runner's pieces; in this process, as many views per
    piece as there are cores, for its threads to share."""
    return split(count, run.pieces or -(-count // cores()))


def resample(mesh: trimesh.Trimesh, inputs: Inputs, config: LumitexelConfig,
             progress=None, chunks: ChunkMap | None = None,
             ) -> tuple[Lumitexels, Lumitexels | None]:
    """Lumitexels of ``mesh`` (object frame, metres) from the images of ``inputs``, and the
    same lumitexels with the samples of the held-out images (None without any).

    ``progress`` (optional) is called with (stage, done, total); ``chunks`` runs the views'
    rendering and the images' sampling (default: in this process, one after another).
    """
    tick = progress or (lambda *a: None)
    run = chunks or InProcess()
    source = SceneSource.of(mesh, inputs.occluders)
    scene = source.scene()
    poses = [pose for _, pose in inputs.views]
    pieces = _pieces(len(poses), run)
    hits = [h for part in run(_visibility, (source, inputs.camera, poses), pieces, len(pieces),
                              lambda d, n: tick("visibility", d, n)) for h in part]
    cos_limit = np.cos(np.radians(config.grazing_limit_deg))
    chosen = choose_lumitexels(scene, hits, poses, cos_limit)
    position = chosen["position"]
    normal = chosen["normal"].astype(np.float64)
    held = heldout_images(len(inputs.images), config.heldout_every)
    # A piece takes whole views: what a view sees is worked out once for all its images.
    by_view = [list(g) for _, g in itertools.groupby(range(len(inputs.images)),
                                                      key=lambda i: inputs.images[i].view)]
    groups = [[i for v in part for i in by_view[v]] for part in _pieces(len(by_view), run)]
    depths = [h.depth for h in hits]
    del hits  # sampling needs the views' depth images only
    work = ([(i, inputs.images[i], poses[inputs.images[i].view],
              depths[inputs.images[i].view]) for i in group] for group in groups)
    found = dict(p for part in run(_sampling, (source, inputs.camera, position, normal, config),
                                   work, len(groups), lambda d, n: tick("samples", d, n))
                 for p in part)
    parts = [found[i] for i in range(len(inputs.images))]
    release_free_memory()  # what the sampling threads freed, before the gather's copies
    meta = {
        "views": [name for name, _ in inputs.views],
        "hdr_views": [str(image.path.name) for image in inputs.images],
        "faces": int(scene.n_faces),
        "faces_covered": len(np.unique(chosen["face"])),
        "units": {"position": "m, object frame", "value": "f_r cos(theta_i), 1/sr",
                  "directions": "unit, local frame: z normal, x tangent (world x made "
                                "orthogonal to the normal; world y where the normal is near x)"},
        "heldout_views": [str(image.path.name) for image, h in zip(inputs.images, held,
                                                                    strict=True) if h],
    }

    def gather(images: list[dict[str, np.ndarray]], role: str) -> Lumitexels:
        # Field by field, each image's part put straight into its rows and let go: the
        # samples are the largest thing resampling holds, and every copy of all of them at
        # once (a concatenation before the sort) is one more.
        lumitexel = np.concatenate([p.pop("lumitexel") for p in images])
        order = np.argsort(lumitexel, kind="stable")
        counts = np.bincount(lumitexel, minlength=len(position))
        del lumitexel
        offsets = np.zeros(len(position) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        row = np.empty(len(order), dtype=np.int32 if len(order) < 2**31 else np.int64)
        row[order] = np.arange(len(order), dtype=row.dtype)
        del order
        fields = {}
        for k in ("light_dir", "view_dir", "value", "sigma", "view"):
            first = images[0][k]
            out = np.empty((len(row), *first.shape[1:]), dtype=first.dtype)
            start = 0
            for p in images:
                part = p.pop(k)
                out[row[start: start + len(part)]] = part
                start += len(part)
            fields[k] = out
        return Lumitexels(
            position=position, normal=chosen["normal"], face=chosen["face"],
            bary=chosen["bary"], best_view=chosen["best_view"], offsets=offsets,
            **fields, meta={**meta, "samples": role},
        )

    fitted = gather([p for p, h in zip(parts, held, strict=True) if not h], "fit")
    heldout = gather([p for p, h in zip(parts, held, strict=True) if h], "heldout") \
        if held.any() else None
    return fitted, heldout
