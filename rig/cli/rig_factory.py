"""Building the devices of a rig config: real drivers, and a virtual rig behind them when the
config is simulated."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rig.camera import Camera
from rig.light import ScpiLight
from rig.rig_config import RigConfig
from rig.turntable import GrblTurntable


@dataclass
class Devices:
    """The drivers of one rig, and the virtual rig serving them if simulated."""

    turntable: GrblTurntable
    light: ScpiLight
    camera: Camera
    virtual: Any = None


def ports_served(rig: RigConfig) -> bool:
    """Whether a live lumirig process (``lumirig sim serve``) serves the simulated rig's ports;
    links left by a dead one are stale and get served anew."""
    from sim.pty_port import served_by

    return all(served_by(Path(p)) is not None for p in (rig.turntable.port, rig.light.port))


def scene_snapshot(rig: RigConfig, config_path: Path) -> dict[str, Any] | None:
    """What a simulated rig's captures depend on beyond the rig config: the resolved scene
    config and the hash of its mesh file (None for a real rig)."""
    if rig.simulation is None:
        return None
    from rig.atomic import sha256_file
    from rig.configfile import load_config
    from sim.scene_config import SceneConfig
    from sim.virtual_rig import scene_path

    path = scene_path(rig, config_path)
    scene = load_config(path, SceneConfig)
    snapshot: dict[str, Any] = {"file": str(path), "config": scene.model_dump(mode="json")}
    if not scene.object.procedural:
        mesh = Path(scene.object.mesh)
        mesh = mesh if mesh.is_absolute() else path.parent / mesh
        snapshot["mesh_sha256"] = sha256_file(mesh) if mesh.is_file() else None
    return snapshot


def record_truth(devices: Devices, folder: Path, angles_deg: list[float]) -> None:
    """For a simulated rig, write the scene's ground truth into ``folder`` and have the
    simulated camera log each shot's truth there; nothing for real devices."""
    if devices.virtual is None:
        return
    from sim.truth import write_truth

    write_truth(devices.virtual.scene, folder, angles_deg)
    devices.virtual.camera.truth_log = folder / "shots.jsonl"


def check_scene_mesh(scene_file: Path, scene: Any) -> None:
    """Load a scene's object mesh file as the simulator will (a ConfigError naming the file
    and what is wrong with it); nothing for the procedural object."""
    if scene.object.procedural:
        return
    from sim.procedural_mesh import load_object

    mesh = Path(scene.object.mesh)
    load_object(str(mesh if mesh.is_absolute() else Path(scene_file).parent / mesh),
                scene.object.height_m, scene.plate.diameter_m)


@contextlib.contextmanager
def camera_only(rig: RigConfig, config_path: Path) -> Iterator[Camera | None]:
    """The simulated camera of a simulated rig, without serving or opening any port (for
    checks such as a dry run's); None for a real camera (it is checked when connected)."""
    if rig.camera.backend != "simulated":
        yield None
        return
    from sim.camera import SimulatedCamera
    from sim.virtual_rig import load_scene
    from sim.world import World

    camera = SimulatedCamera(rig.camera, load_scene(rig, config_path), World())
    try:
        yield camera
    finally:
        camera.close()


@contextlib.contextmanager
def build_devices(rig: RigConfig, config_path: Path, serve: bool | None = None,
                  faults: Any = None) -> Iterator[Devices]:
    """Drivers for ``rig``; a simulated rig is served in this process unless its ports are
    already served (``serve`` None), so the simulated camera sees the emulators' world."""
    virtual = None
    if rig.simulation is not None and (serve or (serve is None and not ports_served(rig))):
        from sim.virtual_rig import VirtualRig

        virtual = VirtualRig(rig, config_path, faults).start()
    try:
        if rig.camera.backend == "gphoto2":
            from rig.camera_gphoto2 import Gphoto2Camera

            camera: Camera = Gphoto2Camera(rig.camera)
        elif virtual is not None:
            camera = virtual.camera
        else:
            from sim.camera import SimulatedCamera
            from sim.virtual_rig import load_scene
            from sim.world import World

            # The ports are served elsewhere: this camera sees a world of its own.
            camera = SimulatedCamera(rig.camera, load_scene(rig, config_path), World())
        yield Devices(GrblTurntable(rig.turntable), ScpiLight(rig.light), camera, virtual)
    finally:
        if virtual is not None:
            virtual.stop()

