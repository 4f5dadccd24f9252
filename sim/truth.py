"""Ground truth of a simulated scene, written beside a capture (``DIR/truth/``).

``truth.json`` holds the camera, per-view poses, LEDs, spheres, the plate's board and the
material field; ``object.ply`` the mesh in the object frame; ``materials_at_vertices.npz`` the
material parameters evaluated at the mesh vertices. ``docs/formats.md`` describes each field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from reconstruct.camera import rot_z
from reconstruct.ggx import Ggx
from rig import __version__
from rig.atomic import write_atomic
from sim.scene import Scene
from sim.svbrdf import MaterialField

FORMAT_VERSION = 1


def _pose(m: np.ndarray) -> list[list[float]]:
    return np.asarray(m).tolist()


def truth_dict(scene: Scene, angles_deg: list[float]) -> dict[str, Any]:
    """The contents of ``truth.json`` for views at ``angles_deg``."""
    cfg = scene.config
    pat = scene.pattern
    leds = cfg.leds
    return {
        "format_version": FORMAT_VERSION,
        "software": {"lumirig": __version__},
        "scene": cfg.model_dump(mode="json"),
        "conventions": {
            "world": "turntable frame: origin on the axis at the plate top, +z up",
            "object_from_world": "rot_z(-angle): a turntable angle turns the object by +angle "
                                 "about +z (counter-clockwise seen from above)",
            "camera": "OpenCV: x right, y down, z forward; pixel centres at integers",
            "poses": "4x4 row-major matrices, cam_from_X maps X-frame points to camera frame",
            "units": "metres, seconds, radians unless a key says _deg",
        },
        "camera": {
            "width": scene.camera.width,
            "height": scene.camera.height,
            "K": scene.camera.K.tolist(),
            "distortion_k1_k2_p1_p2_k3": scene.camera.dist.tolist(),
            "cam_from_world": _pose(scene.cam_from_world),
            "centre_world_m": scene.eye.tolist(),
        },
        "views": [
            {"angle_deg": a, "cam_from_object": _pose(scene.cam_from_world @ rot_z(np.radians(a)))}
            for a in angles_deg
        ],
        "turntable_axis": {"point_world_m": [0.0, 0.0, 0.0], "direction_world": [0.0, 0.0, 1.0]},
        "leds": [
            {
                "index": i,
                "scpi_channel": i + 1,
                "position_world_m": p.tolist(),
                "intensity_w_sr": leds.intensity_w_sr,
                "at_current_a": leds.nominal_current_a,
                "intensity_per_ampere_w_sr": leds.intensity_w_sr / leds.nominal_current_a,
                "emitter_radius_m": leds.emitter_radius_m,
            }
            for i, p in enumerate(scene.led_positions)
        ],
        "spheres": [
            {"centre_object_m": c.tolist(), "radius_m": float(r), "reflectance": s.reflectance}
            for c, r, s in zip(scene.sphere_centres, scene.sphere_radii, cfg.spheres, strict=True)
        ],
        "plate": {
            "dictionary": cfg.plate.pattern.dictionary,
            "board_squares": list(pat.squares),
            "square_m": pat.square_m,
            "marker_m": pat.marker_m,
            "marker_ids": pat.marker_ids.tolist(),
            "marker_corners_object_m": pat.marker_corners.tolist(),
            "chessboard_corners_object_m": pat.chessboard_corners.tolist(),
            "chessboard_corner_on_plate": pat.corners_on(cfg.plate.diameter_m / 2).tolist(),
            "paper_albedo": pat.paper_albedo,
            "ink_albedo": pat.ink_albedo,
        },
        "board": None if scene.board is None else {
            "dictionary": "DICT_APRILTAG_36h11",
            "board_squares": list(scene.board.squares),
            "square_m": scene.board.square_m,
            "marker_m": scene.board.marker_m,
            "marker_ids": scene.board.marker_ids.tolist(),
            "marker_corners_board_m": scene.board.marker_corners.tolist(),
            "chessboard_corners_board_m": scene.board.chessboard_corners.tolist(),
        },
        "board_poses": [
            {"index": i, "world_from_board": _pose(p),
             "cam_from_board": _pose(scene.cam_from_world @ p)}
            for i, p in enumerate(scene.board_poses or [])
        ],
        "materials": scene.field.to_json(),
    }


def write_truth(scene: Scene, out: Path, angles_deg: list[float]) -> Path:
    """Write the truth directory ``out``; returns the path of ``truth.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = truth_dict(scene, angles_deg)
    path = out / "truth.json"
    write_atomic(path, json.dumps(data, indent=1, allow_nan=False).encode() + b"\n")
    write_atomic(out / "object.ply", scene.object_mesh.export(file_type="ply"))
    v = np.asarray(scene.object_mesh.vertices)
    arrays: dict[str, np.ndarray] = {"vertices_m": v, "region": scene.field.region(v)}
    for m in range(len(scene.field.materials)):
        params = scene.field.params(m, v)
        for name, value in vars(params).items():
            arrays[f"material{m}_{name}"] = np.ascontiguousarray(value)
        arrays[f"material{m}_family"] = np.array(
            "ggx" if isinstance(params, Ggx) else "lafortune"
        )
    tmp = out / ".tmp-materials_at_vertices.npz"
    np.savez_compressed(tmp, **arrays)
    write_atomic(out / "materials_at_vertices.npz", tmp.read_bytes())
    tmp.unlink()
    return path


def material_field(truth: dict[str, Any]) -> MaterialField:
    """The material field of a loaded ``truth.json``, to evaluate it at any point."""
    return MaterialField.from_json(truth["materials"])
