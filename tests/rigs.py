"""Simulated rig configs for device tests, with ports under a temporary folder."""

from __future__ import annotations

from pathlib import Path

from rig.configfile import load_config
from rig.rig_config import RigConfig
from tests.conftest import CONFIGS

TEMPLATE = """\
kind = "rig"
name = "test rig"

[turntable]
port = "{tmp}/turntable"
timeout_s = 0.3
connect_timeout_s = 1.0
settle_s = 0.0
reconnect_delay_s = 0.05
feed_deg_min = 7200.0

[light]
port = "{tmp}/light"
identity = "LED8-SIM"
timeout_s = 0.3
connect_timeout_s = 1.0
settle_s = 0.0
reconnect_delay_s = 0.05
channels = [{channels}]

[camera]
backend = "simulated"

[simulation]
scene = "{scene}"
time_scale = {time_scale}
"""


def sim_rig_file(tmp: Path, time_scale: float = 50.0) -> Path:
    """Write a simulated rig config into ``tmp`` and return its path."""
    channels = ", ".join(f'{{ index = {i}, name = "led{i}", max_current_a = 1.0 }}'
                         for i in range(1, 9))
    path = tmp / "rig.toml"
    path.write_text(TEMPLATE.format(tmp=tmp, channels=channels, time_scale=time_scale,
                                    scene=CONFIGS / "scene" / "default.toml"))
    return path


def sim_rig(tmp: Path, time_scale: float = 50.0) -> RigConfig:
    """A simulated rig config with its ports in ``tmp``."""
    return load_config(sim_rig_file(tmp, time_scale), RigConfig)
