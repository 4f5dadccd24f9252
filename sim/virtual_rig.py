"""The virtual rig: firmware emulators on pseudo-terminals at the rig config's port paths, a
shared world, and the simulated camera looking at it."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from rig.configfile import load_config
from rig.errors import ConfigError
from rig.rig_config import RigConfig
from sim.camera import SimulatedCamera
from sim.faults import Faults
from sim.grbl_emulator import FACTORY_SETTINGS, GrblEmulator
from sim.grbl_homing import BUILDS
from sim.operator import SimulatedOperator
from sim.pty_port import PortPathError, PtyPort
from sim.scene import Scene, build_scene
from sim.scene_config import SceneConfig
from sim.scpi_emulator import ScpiEmulator
from sim.world import World

BOOT_DELAY_S = 2.0  # simulated seconds from DTR reset to banner, as measured on an Arduino
AUX_SWITCH_MM = 3.0  # where a wired Y or Z switch closes, from the axis's power-up position


@dataclass
class FaultPlan:
    """Faults per device of the virtual rig."""

    turntable: Faults = field(default_factory=Faults)
    light: Faults = field(default_factory=Faults)
    camera: Faults = field(default_factory=Faults)


def scene_path(rig: RigConfig, config_path: Path | None) -> Path:
    """The scene file of a simulated rig config (relative to the rig config's folder)."""
    assert rig.simulation is not None
    path = Path(rig.simulation.scene)
    if not path.is_absolute() and config_path is not None:
        path = Path(config_path).parent / path
    return path


def load_scene(rig: RigConfig, config_path: Path | None) -> Scene:
    """The scene of a simulated rig config."""
    path = scene_path(rig, config_path)
    return build_scene(load_config(path, SceneConfig), base=path.parent)


def check_targets(rig: RigConfig, scene: Scene, config_path: Path | None) -> None:
    """Refuse a rig config whose ``[targets]`` differ from what the scene prints and places:
    calibration would then measure a target other than the one the camera sees."""
    if rig.targets is None:
        return
    cfg = scene.config
    pat = scene.pattern
    expect = {
        "plate.squares_x": pat.squares[0], "plate.squares_y": pat.squares[1],
        "plate.square_m": pat.square_m, "plate.marker_m": pat.marker_m,
        "plate.first_id": pat.first_id,
    }
    if rig.targets.plate.paper_albedo is not None:
        expect["plate.paper_albedo"] = pat.paper_albedo
    if scene.board is not None and rig.targets.board is not None:
        b = scene.board
        expect |= {"board.squares_x": b.squares[0], "board.squares_y": b.squares[1],
                   "board.square_m": b.square_m, "board.marker_m": b.marker_m,
                   "board.first_id": b.first_id}
    if rig.targets.spheres is not None:
        expect["spheres.count"] = len(cfg.spheres)
        if cfg.spheres:
            expect["spheres.radius_m"] = cfg.spheres[0].radius_m
    for key, value in expect.items():
        table, name = key.split(".")
        found = getattr(getattr(rig.targets, table), name)
        if abs(found - value) > 1e-9:
            raise ConfigError(f"{config_path or 'rig config'}: targets.{key}: the simulated "
                              f"scene has {value}, the rig config says {found}")


def eeprom(rig: RigConfig) -> dict[int, float] | None:
    """What the emulated GRBL's EEPROM holds (``simulation.firmware``): the factory defaults
    with the rig's ``turntable.firmware`` written, the bare defaults, or nothing (blank)."""
    assert rig.simulation is not None
    if rig.simulation.firmware == "blank":
        return None
    settings = dict(FACTORY_SETTINGS)
    if rig.simulation.firmware == "configured":
        settings |= rig.turntable.firmware_settings()
    return settings


class VirtualRig:
    """Serves a simulated rig config (one with a ``[simulation]`` table)."""

    def __init__(self, rig: RigConfig, config_path: Path | None = None,
                 faults: FaultPlan | None = None, scene: Scene | None = None) -> None:
        if rig.simulation is None:
            raise ConfigError(f"{config_path or 'rig config'}: simulation: required to serve a "
                              "virtual rig (this rig config describes real devices)")
        self.rig = rig
        self.config_path = config_path
        self.faults = faults or FaultPlan()
        scene = scene if scene is not None else load_scene(rig, config_path)
        check_targets(rig, scene, config_path)
        self.scene = scene
        self.world = World()
        sim = rig.simulation
        self.grbl = GrblEmulator(self.world, sim.time_scale, BOOT_DELAY_S / sim.time_scale,
                                 self.faults.turntable, eeprom(rig),
                                 plate_start_deg=sim.plate_start_deg, switch_deg=sim.switch_deg,
                                 aux_switch_mm={a: AUX_SWITCH_MM if a in sim.extra_switches
                                                else None for a in "YZ"},
                                 homing_build=BUILDS[sim.homing_build])
        channels = max(len(scene.led_positions), max(c.index for c in rig.light.channels))
        self.scpi = ScpiEmulator(self.world, channels, self.faults.light)
        self.ports = [PtyPort(Path(rig.turntable.port), self.grbl),
                      PtyPort(Path(rig.light.port), self.scpi)]
        self.camera = SimulatedCamera(rig.camera, scene, self.world, sim.seed, self.faults.camera)
        self.operator = SimulatedOperator(self.world, len(scene.board_poses or []))

    def start(self) -> VirtualRig:
        """Create the ports and serve them; a port path lumirig may not serve is a ConfigError
        naming its key."""
        started = []
        try:
            for key, port in zip(("turntable.port", "light.port"), self.ports, strict=True):
                try:
                    port.start()
                except PortPathError as exc:
                    raise ConfigError(f"{self.config_path or 'rig config'}: {key}: {exc}") from None
                started.append(port)
        except ConfigError:
            for port in started:
                port.stop()
            self.camera.close()
            raise
        return self

    def stop(self) -> None:
        """Stop serving and remove the port paths."""
        for port in self.ports:
            port.stop()
        self.camera.close()

    def __enter__(self) -> VirtualRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def describe(self) -> dict[str, str]:
        """The port paths and what serves them."""
        return {
            "turntable": str(self.ports[0].path),
            "light": str(self.ports[1].path),
            "camera": "simulated (in this process)",
        }

    def write_ports(self, path: Path) -> None:
        """Write the port paths as JSON."""
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.describe(), indent=2) + "\n")
