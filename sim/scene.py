"""The simulated scene built from its config: camera, LEDs, plate, spheres and the object.

Frames (DESIGN.md): ``world`` is the turntable frame, origin on the axis at the plate's top,
+z up. The plate, the spheres and the object turn with the turntable: a point ``p_obj`` of the
object frame is at ``rot_z(angle) @ p_obj`` in the world. The camera and the LEDs are fixed in
the world.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import IntEnum
from pathlib import Path

import numpy as np
import trimesh

from reconstruct.camera import Camera, look_at, rot_z
from reconstruct.rasterize import Part
from sim.charuco_print import CharucoPrint, plate_print
from sim.figurine import figurine
from sim.procedural_mesh import load_object, procedural_object
from sim.scene_config import SceneConfig
from sim.svbrdf import MaterialField

PLATE_SEGMENTS = 180
SPHERE_SUBDIVISIONS = 4
SCAN_DETAIL = 2  # 0.4 mm edges on the default gourd: a few um of sag, far under the scan's noise


class Surface(IntEnum):
    """What a face belongs to; sphere k has label ``SPHERE + k``."""

    OBJECT = 0
    PLATE_TOP = 1
    PLATE_SIDE = 2
    SPHERE = 3
    BOARD = 99


def plate_mesh(
    diameter_m: float, thickness_m: float
) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray]:
    """A disc with its top at z = 0 and its side down to -thickness.

    Returns (mesh, vertex normals (V, 3), face labels (F,)). Top and side have their own
    vertices, so the top's normals are exactly +z and the side's exactly radial.
    """
    r = diameter_m / 2
    a = np.linspace(0, 2 * np.pi, PLATE_SEGMENTS, endpoint=False)
    ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    radial = np.c_[np.cos(a), np.sin(a), np.zeros(len(a))]
    n = len(a)
    vertices = np.concatenate([
        [[0.0, 0.0, 0.0]],
        np.c_[ring, np.zeros(n)],
        np.c_[ring, np.zeros(n)],
        np.c_[ring, np.full(n, -thickness_m)],
    ])
    normals = np.concatenate([np.tile([0.0, 0.0, 1.0], (1 + n, 1)), radial, radial])
    i = np.arange(n)
    j = (i + 1) % n
    top = np.stack([np.zeros_like(i), 1 + i, 1 + j], axis=1)
    t0, t1, b0, b1 = 1 + n + i, 1 + n + j, 1 + 2 * n + i, 1 + 2 * n + j
    side = np.concatenate([np.stack([t0, b0, b1], 1), np.stack([t0, b1, t1], 1)])
    labels = np.r_[np.full(len(top), Surface.PLATE_TOP), np.full(len(side), Surface.PLATE_SIDE)]
    mesh = trimesh.Trimesh(vertices, np.concatenate([top, side]), process=False)
    return mesh, normals, labels


@dataclass
class Scene:
    """The simulated world's fixed geometry and materials."""

    config: SceneConfig
    camera: Camera
    cam_from_world: np.ndarray
    led_positions: np.ndarray
    object_mesh: trimesh.Trimesh
    parts: list[Part]
    normals: list[np.ndarray]
    labels: np.ndarray
    sphere_centres: np.ndarray
    sphere_radii: np.ndarray
    pattern: CharucoPrint
    field: MaterialField
    board: CharucoPrint | None = None
    board_poses: list[np.ndarray] | None = None

    @property
    def eye(self) -> np.ndarray:
        """Camera centre (3,) in the world frame, metres."""
        return -self.cam_from_world[:3, :3].T @ self.cam_from_world[:3, 3]

    @property
    def psf_sigma_px(self) -> np.ndarray:
        """Standard deviation (3,) px of the lens's PSF per channel (zeros with render.psf
        off)."""
        from sim.optics import diffraction_sigma_px

        cam = self.config.camera
        if not self.config.render.psf:
            return np.zeros(3)
        return diffraction_sigma_px(cam.f_number, cam.pixel_pitch_um, cam.wavelengths_nm)

    def defocus_px(self, depth_m: np.ndarray) -> np.ndarray | None:
        """Standard deviation (N,) px of the defocus blur at ``depth_m`` (N,) along the
        optical axis; None where every depth is in focus (no camera.focus_distance_m, or
        render.psf off)."""
        from sim.optics import defocus_sigma_px

        cam = self.config.camera
        if cam.focus_distance_m is None or not self.config.render.psf:
            return None
        return defocus_sigma_px(depth_m, cam.focus_distance_m, float(np.sqrt(cam.fx * cam.fy)),
                                cam.f_number, cam.pixel_pitch_um)

    def scanned_surface(self) -> trimesh.Trimesh:
        """The object's surface as a scanner measures it (object frame, metres): for the
        procedural gourd a tessellation SCAN_DETAIL subdivisions finer than the rendered mesh
        of the same smooth surface (its facets would otherwise be scanned, their normals
        degrees off the ones the images are shaded with), for a figurine one with edges
        half as long; a loaded mesh's own facets."""
        obj = self.config.object
        if obj.mesh == "procedural":
            return procedural_object(obj.height_m, obj.subdivisions + SCAN_DETAIL)
        if obj.procedural:
            return figurine(obj.mesh, obj.height_m, 4 * len(self.object_mesh.faces))
        return self.object_mesh

    def led_intensity(self, current_a: float) -> float:
        """Radiant intensity in W/sr of an LED driven at ``current_a`` (linear in current)."""
        leds = self.config.leds
        return leds.intensity_w_sr * current_a / leds.nominal_current_a

    def poses(self, angle_deg: float, board_pose: int | None = None) -> list[np.ndarray]:
        """World-from-part transforms of every part at a turntable angle, with the board in
        pose ``board_pose`` (or out of sight, far below the plate)."""
        poses = [rot_z(np.radians(angle_deg))]
        if self.board is not None:
            if board_pose is None:
                away = np.eye(4)
                away[2, 3] = -100.0
                poses.append(away)
            else:
                poses.append(self.board_poses[board_pose])
        return poses

    def without_object(self) -> Scene:
        """The same scene with the object taken off the plate (the empty part's world)."""
        keep = self.labels[: len(self.parts[0].faces)] != Surface.OBJECT
        first = Part(self.parts[0].vertices, self.parts[0].faces[keep])
        labels = np.r_[self.labels[: len(keep)][keep], self.labels[len(keep):]]
        return replace(self, parts=[first, *self.parts[1:]], labels=labels)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre (3,) and radius in metres of a sphere holding plate, spheres and object."""
        v = self.parts[0].vertices
        centre = np.array([0.0, 0.0, v[:, 2].max() / 2])
        return centre, float(np.linalg.norm(v - centre, axis=1).max())


def board_part(board: CharucoPrint) -> tuple[Part, np.ndarray]:
    """The board as two triangles in its own frame (printed face towards -z), with normals."""
    w, h = board.squares[0] * board.square_m, board.squares[1] * board.square_m
    v = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]])
    return Part(v, np.array([[0, 1, 2], [0, 2, 3]])), np.tile([0.0, 0.0, -1.0], (4, 1))


def random_board_poses(config: SceneConfig, camera: Camera, cam_from_world: np.ndarray,
                       board: CharucoPrint) -> list[np.ndarray]:
    """Seeded ``world_from_board`` poses that show the whole board to the camera, facing it
    within the configured tilt, at the configured distances."""
    cfg = config.board
    rng = np.random.default_rng(config.seed + 7919)
    w, h = board.squares[0] * board.square_m, board.squares[1] * board.square_m
    corners = np.array([[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]])
    world_from_cam = np.linalg.inv(cam_from_world)
    poses = []
    while len(poses) < cfg.poses:
        axis = rng.normal(size=3)
        axis[2] = 0.0
        axis /= np.linalg.norm(axis)
        tilt = np.radians(rng.uniform(0, cfg.tilt_max_deg))
        spin = np.radians(rng.uniform(-20, 20))
        rot = _rotation(axis, tilt) @ _rotation(np.array([0.0, 0.0, 1.0]), spin)
        depth = rng.uniform(cfg.distance_min_m, cfg.distance_max_m)
        centre_px = np.array([camera.width, camera.height]) * rng.uniform(0.35, 0.65, 2)
        ray = camera.rays(centre_px[None])[0]
        centre = ray * depth
        cam_from_board = np.eye(4)
        cam_from_board[:3, :3] = rot
        cam_from_board[:3, 3] = centre - rot @ np.array([w / 2, h / 2, 0.0])
        pc = corners @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
        uv = camera.project(pc)
        margin = 10
        inside = (uv >= margin).all() and (uv[:, 0] < camera.width - margin).all() and (
            uv[:, 1] < camera.height - margin).all()
        if (pc[:, 2] > 0.05).all() and inside:
            poses.append(world_from_cam @ cam_from_board)
    return poses


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def led_positions(config: SceneConfig) -> np.ndarray:
    """LED positions (L, 3) in metres: explicit, or spread on the configured arc."""
    leds = config.leds
    if leds.positions_m is not None:
        out = np.asarray(leds.positions_m, dtype=np.float64)
    else:
        out = _arc(leds)
    for move in leds.moves:
        out[move.index] += move.offset_m
    return out


def _arc(leds) -> np.ndarray:
    """``leds.count`` positions on the configured arc (L, 3), metres."""
    t = np.linspace(0, 1, leds.count) if leds.count > 1 else np.zeros(1)
    az = np.radians(leds.azimuth_start_deg + leds.azimuth_span_deg * t)
    el = np.radians(leds.elevation_min_deg + (leds.elevation_max_deg - leds.elevation_min_deg) * t)
    d = leds.distance_min_m + (leds.distance_max_m - leds.distance_min_m) * t[::-1]
    return np.stack([d * np.cos(el) * np.cos(az), d * np.cos(el) * np.sin(az), d * np.sin(el)], 1)


def build_scene(config: SceneConfig, base: Path | None = None) -> Scene:
    """Build the scene; a relative mesh path is resolved against ``base``."""
    cam = config.camera
    K = np.array([
        [cam.fx, 0, (cam.width - 1) / 2 if cam.cx is None else cam.cx],
        [0, cam.fy, (cam.height - 1) / 2 if cam.cy is None else cam.cy],
        [0, 0, 1.0],
    ])
    camera = Camera(K, np.asarray(cam.distortion, dtype=np.float64), cam.width, cam.height)
    target = np.asarray(cam.look_at_m)
    el, az = np.radians(cam.elevation_deg), np.radians(cam.azimuth_deg)
    eye = target + cam.distance_m * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    )
    cam_from_world = look_at(eye, target, np.array([0.0, 0.0, 1.0]))
    cam_from_world[:3, 3] -= cam_from_world[:3, :3] @ np.asarray(cam.offset_m)

    obj_cfg = config.object
    if obj_cfg.mesh == "procedural":
        obj = procedural_object(obj_cfg.height_m, obj_cfg.subdivisions)
    elif obj_cfg.procedural:
        obj = figurine(obj_cfg.mesh, obj_cfg.height_m, obj_cfg.triangles)
    else:
        path = Path(obj_cfg.mesh)
        if not path.is_absolute() and base is not None:
            path = base / path
        obj = load_object(str(path), obj_cfg.height_m, config.plate.diameter_m)
    plate, plate_vn, plate_labels = plate_mesh(config.plate.diameter_m, config.plate.thickness_m)

    meshes = [obj, plate]
    normals = [np.asarray(obj.vertex_normals), plate_vn]
    labels = [np.full(len(obj.faces), Surface.OBJECT), plate_labels]
    centres, radii = [], []
    for k, sph in enumerate(config.spheres):
        centre = np.array([*sph.position_m, sph.radius_m])
        s = trimesh.creation.icosphere(SPHERE_SUBDIVISIONS, radius=sph.radius_m)
        s.apply_translation(centre)
        meshes.append(s)
        normals.append((s.vertices - centre) / sph.radius_m)
        labels.append(np.full(len(s.faces), Surface.SPHERE + k))
        centres.append(centre)
        radii.append(sph.radius_m)

    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    vertices = np.concatenate([m.vertices for m in meshes])
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=False)])
    parts = [Part(vertices, faces)]
    part_normals = [np.concatenate(normals)]
    all_labels = np.concatenate(labels)
    board = board_poses = None
    if config.board is not None:
        b = config.board
        board = CharucoPrint.layout((b.squares_x, b.squares_y), b.square_m, b.marker_m,
                                    b.first_id, False, b.paper_albedo, b.ink_albedo)
        part, part_n = board_part(board)
        parts.append(part)
        part_normals.append(part_n)
        all_labels = np.r_[all_labels, np.full(2, Surface.BOARD)]
        board_poses = random_board_poses(config, camera, cam_from_world, board)
    return Scene(
        config=config,
        camera=camera,
        cam_from_world=cam_from_world,
        led_positions=led_positions(config),
        object_mesh=obj,
        parts=parts,
        normals=part_normals,
        labels=all_labels.astype(np.int64),
        sphere_centres=np.asarray(centres).reshape(-1, 3),
        sphere_radii=np.asarray(radii),
        pattern=plate_print(config.plate),
        field=MaterialField.random(obj_cfg.materials, np.asarray(obj.vertices), config.seed,
                                   obj_cfg.layers, np.asarray(obj.faces)),
        board=board,
        board_poses=board_poses,
    )
